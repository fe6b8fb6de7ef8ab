"""The touch interpreter of seed 002 and its ridge-regression baseline — pure, no Zenoh (docs/TOUCH.md §3, §4).

An example is ``(touch pattern T_i, context C_i) → joint modification M_i``: the pattern is the press time of
each sensor (s), the context the joint angles ``P`` (rad), the trunk's orientation ``O`` (roll, pitch, yaw,
rad) and the centre of gravity's velocity ``V`` (m/s). For an input ``(T, P, O, V)`` the output is
``M = Σ_i w_i M_i`` (distance-weighted nearest neighbour with k = ∞) with

- ``w_i = 0`` when a sensor pressed in example i is not pressed now (no knowledge: no change), else
  ``w_i = α_i · β_i``;
- ``α_i = Π_{s: T_i[s]>0} T[s] / T_i[s]`` (a longer press, a larger change);
- ``γ_i = Σ_{s: T_i[s]=0} T[s]² + |P − P_i|² + |O − O_i|² + |V − V_i|²``, floored at ``epsilon``;
- ``β_i = (1/γ_i) / Σ_j (1/γ_j)`` over the examples not excluded (``beta="normalised"``, the default: one
  example scales linearly with the press time, several blend by context, an exact context match takes all the
  weight), or the literal ``β_i = 1/γ_i`` (``beta="literal"``; docs/TOUCH.md §3 compares them).

The query is vectorised over the examples and touches only the columns of the sensors pressed now, so it stays
well under a millisecond with 10 000 examples (``sbd bench touch``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np

EPSILON = 1e-9       # γ's floor (an exact match would divide by zero); ours
RIDGE_RHO = 0.1      # ridge regression's ρ (seed 002, Table 1: tuned by cross-validation)
BETAS = ("normalised", "literal")


class TouchError(ValueError):
    """A malformed pattern, context or example; the message names the field at fault."""


def _vector(name: str, value: object, size: int | None = None) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TouchError(f"{name}: expected an array of numbers, got {value!r}") from None
    if a.ndim != 1:
        raise TouchError(f"{name}: expected a flat array of numbers")
    if size is not None and a.shape[0] != size:
        raise TouchError(f"{name}: expected {size} numbers, got {a.shape[0]}")
    if not np.all(np.isfinite(a)):
        raise TouchError(f"{name}: every number must be finite")
    return a


def check_pattern(touch: Mapping[str, float], what: str = "touch") -> dict[str, float]:
    """A pattern ``{sensor: seconds pressed}`` with every time finite and > 0 (zeros are dropped)."""
    if not isinstance(touch, Mapping):
        raise TouchError(f"{what}: expected a map of sensor -> seconds pressed")
    out = {}
    for s, v in touch.items():
        if not isinstance(s, str) or not s:
            raise TouchError(f"{what}: sensor names must be non-empty strings, got {s!r}")
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise TouchError(f"{what}[{s!r}]: expected a press time >= 0 s, got {v!r}")
        if v > 0:
            out[s] = float(v)
    return out


@dataclass(frozen=True)
class Context:
    """What the robot was doing at the chosen instant: joints ``P`` (rad, the interpreter's joint order),
    trunk orientation ``O`` (roll, pitch, yaw, rad), centre-of-gravity velocity ``V`` (m/s)."""

    joints: np.ndarray
    orientation: np.ndarray = field(default_factory=lambda: np.zeros(3))
    cog_velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @classmethod
    def of(cls, joints: Sequence[float], orientation: Sequence[float] = (0.0, 0.0, 0.0),
           cog_velocity: Sequence[float] = (0.0, 0.0, 0.0)) -> "Context":
        return cls(_vector("context.joints", joints), _vector("context.orientation", orientation, 3),
                   _vector("context.cog_velocity", cog_velocity, 3))

    def vector(self) -> np.ndarray:
        """``[P, O, V]``: the coordinates γ measures distances in."""
        return np.concatenate([self.joints, self.orientation, self.cog_velocity])


@dataclass(frozen=True)
class Example:
    """A taught example: the pattern (sensor → s), its context and the intended modification (rad, per joint)."""

    touch: Mapping[str, float]
    context: Context
    modification: np.ndarray


@dataclass(frozen=True)
class Interpretation:
    """The output ``M`` and what made it: the examples that were not excluded and their weights."""

    modification: np.ndarray
    used: np.ndarray          # indices of the examples with w_i > 0 (insertion order)
    weights: np.ndarray       # w_i of those

    @property
    def known(self) -> bool:
        """False when no example applies (nothing is changed)."""
        return bool(self.used.size)


def _grown(a: np.ndarray, rows: int) -> np.ndarray:
    out = np.zeros((rows, *a.shape[1:]), a.dtype)
    out[:a.shape[0]] = a
    return out


class Interpreter:
    """Seed 002's distance-weighted nearest neighbour (k = ∞) over the examples added so far, for joints ``names``.

    Stored as postings: for each sensor, the examples that pressed it. A query gathers the postings of the
    sensors pressed now; an example is kept when every sensor it pressed is among them (its count of postings
    there equals its count of pressed sensors), and only the kept examples are weighed."""

    def __init__(self, names: Sequence[str], beta: str = "normalised", epsilon: float = EPSILON) -> None:
        if beta not in BETAS:
            raise TouchError(f"beta: expected one of {BETAS}, got {beta!r}")
        if not epsilon > 0:
            raise TouchError(f"epsilon: must be > 0, got {epsilon!r}")
        self.names = tuple(names)
        self.beta = beta
        self.epsilon = float(epsilon)
        self.examples: list[Example] = []
        self._post: dict[str, tuple[np.ndarray, int]] = {}   # sensor -> (example indices, how many)
        j = len(self.names)
        self._C = np.zeros((16, j + 6))       # contexts [P, O, V], one row per example (grown by doubling)
        self._M = np.zeros((16, j))           # modifications
        self._npressed = np.zeros(16, int)    # sensors pressed per example
        self._logsum = np.zeros(16)           # Σ_s log T_i[s] over the sensors example i pressed

    def __len__(self) -> int:
        return len(self.examples)

    @property
    def sensors(self) -> list[str]:
        return list(self._post)

    def _check_context(self, c: Context) -> np.ndarray:
        if c.joints.shape != (len(self.names),):
            raise TouchError(f"context.joints: expected {len(self.names)} joint angles, got {c.joints.shape[0]}")
        return c.vector()

    def add(self, example: Example) -> None:
        """One more example (the pattern must press a sensor; the modification covers every joint)."""
        touch = check_pattern(example.touch, "example.touch")
        if not touch:
            raise TouchError("example.touch: an example needs at least one pressed sensor")
        ctx = self._check_context(example.context)
        mod = _vector("example.modification", example.modification, len(self.names))
        k = len(self.examples)
        if k == self._C.shape[0]:
            self._C, self._M, self._npressed, self._logsum = (_grown(a, 2 * k) for a in
                                                              (self._C, self._M, self._npressed, self._logsum))
        for s in touch:
            ids, used = self._post.get(s, (np.zeros(4, int), 0))
            if used == ids.shape[0]:
                ids = _grown(ids, 2 * used)
            ids[used] = k
            self._post[s] = (ids, used + 1)
        self._C[k], self._M[k], self._npressed[k] = ctx, mod, len(touch)
        self._logsum[k] = sum(math.log(v) for v in touch.values())
        self.examples.append(Example(touch, example.context, mod))

    def extend(self, examples: Iterable[Example]) -> None:
        for e in examples:
            self.add(e)

    def query(self, touch: Mapping[str, float], context: Context) -> Interpretation:
        """``M`` for the pattern ``touch`` in ``context``; zero (``known`` False) when no example applies."""
        touch = check_pattern(touch)
        ctx = self._check_context(context)
        none = Interpretation(np.zeros(len(self.names)), np.zeros(0, int), np.zeros(0))
        known = [s for s in touch if s in self._post]
        if not known:
            return none
        n = len(self.examples)
        tc = np.array([touch[s] for s in known])
        # sensors no example ever pressed: T_i[s] = 0 for every i, so they add T[s]² to every γ
        unknown = sum(v * v for s, v in touch.items() if s not in self._post)
        posts = [self._post[s] for s in known]
        ids = np.concatenate([p[:m] for p, m in posts])
        lengths = [m for _, m in posts]
        count = np.bincount(ids, minlength=n)
        # kept: every sensor the example pressed is pressed now (w_i = 0 for the others)
        idx = np.flatnonzero(count == self._npressed[:n])
        if not idx.size:
            return none
        # over the kept examples the sums over their pressed sensors are sums over their postings here
        log_now = np.bincount(ids, np.repeat(np.log(tc), lengths), minlength=n)[idx]
        sq_now = np.bincount(ids, np.repeat(tc * tc, lengths), minlength=n)[idx]
        alpha = np.exp(log_now - self._logsum[idx])
        d = self._C[idx] - ctx
        gamma = (tc @ tc - sq_now) + unknown + np.einsum("ij,ij->i", d, d)
        inv = 1.0 / np.maximum(gamma, self.epsilon)
        beta = inv / inv.sum() if self.beta == "normalised" else inv
        w = alpha * beta
        return Interpretation(w @ self._M[idx], idx, w)


# -- the baseline: ridge regression (seed 002, Table 1) ---------------------------------------------------------
def ridge_fit(X: np.ndarray, Y: np.ndarray, rho: float = RIDGE_RHO) -> np.ndarray:
    """``A = (XᵀX + ρI)⁻¹ XᵀY``: the linear model ``Y ≈ X A`` (rows of X are inputs, rows of Y outputs)."""
    X, Y = np.asarray(X, float), np.asarray(Y, float)
    if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0]:
        raise TouchError(f"ridge: X {X.shape} and Y {Y.shape} need one row per example")
    if not rho > 0:
        raise TouchError(f"rho: must be > 0, got {rho!r}")
    return np.linalg.solve(X.T @ X + rho * np.eye(X.shape[1]), X.T @ Y)


class Ridge:
    """Ridge regression on the input rows ``I_i = [T_i, P_i, O_i, V_i]`` (T over the training set's sensors)."""

    def __init__(self, examples: Sequence[Example], rho: float = RIDGE_RHO) -> None:
        if not examples:
            raise TouchError("ridge: no examples to fit")
        self.sensors = sorted({s for e in examples for s in e.touch})
        X = np.array([self.row(e.touch, e.context) for e in examples])
        Y = np.array([np.asarray(e.modification, float) for e in examples])
        self.A = ridge_fit(X, Y, rho)

    def row(self, touch: Mapping[str, float], context: Context) -> np.ndarray:
        """The input row: press times of the known sensors (others dropped), then the context."""
        return np.concatenate([[touch.get(s, 0.0) for s in self.sensors], context.vector()])

    def predict(self, touch: Mapping[str, float], context: Context) -> np.ndarray:
        return self.row(touch, context) @ self.A


def mean_error(predict, examples: Sequence[Example]) -> float:
    """Table 1's figure: the mean Euclidean distance of ``predict(touch, context)`` to each example's ``M``."""
    if not examples:
        raise TouchError("mean_error: no examples to test on")
    return float(np.mean([np.linalg.norm(predict(e.touch, e.context) - e.modification) for e in examples]))
