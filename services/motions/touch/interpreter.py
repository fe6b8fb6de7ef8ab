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

Ours, beyond the seed (``compose="sum"``, the default; ``compose="none"`` is the seed's rule alone): a pattern
whose pressed set is not that of any stored example — a combination never taught whole — is read as the SUM of
the readings of its parts, each part a set of sensors some example pressed, chosen greedily largest first and
disjoint, each read by the rule above in the same context. A pattern taught whole is read by the seed's rule
(docs/TOUCH.md §3.1).

The query weighs only the examples of the taught subsets of the pattern (examples are indexed by pressed set),
vectorised over them, so it stays well under a millisecond with 10 000 examples (``sbd bench touch``).
"""
from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence

import numpy as np

EPSILON = 1e-9       # γ's floor (an exact match would divide by zero); ours
RIDGE_RHO = 0.1      # ridge regression's ρ (seed 002, Table 1: tuned by cross-validation)
BETAS = ("normalised", "literal")
COMPOSE = ("sum", "none")   # a combination never taught whole: the sum of its parts' readings, or the seed's rule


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
    parts: tuple[tuple[str, ...], ...] = ()   # composed (``compose="sum"``): the parts summed, each its sensors
                                              # (sorted); empty when the pattern was read whole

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

    Indexed by pressed set: each set of sensors some example pressed, its examples, and for each sensor the sets
    that hold it. The examples the w = 0 rule keeps for a pattern are those of its taught subsets (sets of its
    sensors), at most 2^k − 1 of them for k sensors pressed, so a query finds them without looking at the other
    examples and weighs only theirs; what an example's α and γ need of the pattern is the same for every example of
    one set, so it is summed once a set."""

    def __init__(self, names: Sequence[str], beta: str = "normalised", epsilon: float = EPSILON,
                 compose: str = "sum") -> None:
        if beta not in BETAS:
            raise TouchError(f"beta: expected one of {BETAS}, got {beta!r}")
        if compose not in COMPOSE:
            raise TouchError(f"compose: expected one of {COMPOSE}, got {compose!r}")
        if not epsilon > 0:
            raise TouchError(f"epsilon: must be > 0, got {epsilon!r}")
        self.names = tuple(names)
        self.beta, self.compose = beta, compose
        self.epsilon = float(epsilon)
        self.examples: list[Example] = []
        self._sets: list[frozenset[str]] = []               # the pressed sets taught, in order of first use
        self._set_id: dict[frozenset[str], int] = {}
        self._members: list[tuple[np.ndarray, int]] = []    # set -> (its examples' indices, how many)
        self._holding: dict[str, list[int]] = {}            # sensor -> the sets that press it
        j = len(self.names)
        self._nc = j + 6                      # an example's row: its context [P, O, V], then its modification
        self._CM = np.zeros((16, self._nc + j))   # one row per example (grown by doubling): one gather a query
        self._logsum = np.zeros(16)           # Σ_s log T_i[s] over the sensors example i pressed

    def __len__(self) -> int:
        return len(self.examples)

    @property
    def sensors(self) -> list[str]:
        return list(self._holding)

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
        if k == self._CM.shape[0]:
            self._CM, self._logsum = _grown(self._CM, 2 * k), _grown(self._logsum, 2 * k)
        pressed = frozenset(touch)
        if pressed not in self._set_id:
            self._set_id[pressed] = len(self._sets)
            self._sets.append(pressed)
            self._members.append((np.zeros(4, int), 0))
            for sensor in pressed:
                self._holding.setdefault(sensor, []).append(self._set_id[pressed])
        at = self._set_id[pressed]
        ids, used = self._members[at]
        if used == ids.shape[0]:
            ids = _grown(ids, 2 * used)
        ids[used] = k
        self._members[at] = (ids, used + 1)
        self._CM[k, :self._nc], self._CM[k, self._nc:] = ctx, mod
        self._logsum[k] = sum(math.log(v) for v in touch.values())
        self.examples.append(Example(touch, example.context, mod))

    def extend(self, examples: Iterable[Example]) -> None:
        for e in examples:
            self.add(e)

    def _within(self, pressed: frozenset[str], known: list[str]) -> list[int]:
        """The taught subsets of the pattern (set ids): its sensors' subsets looked up when there are fewer of
        those than sets holding its sensors, else those sets filtered."""
        holding = [self._holding[s] for s in known]
        if 2 ** len(known) <= sum(map(len, holding)):
            found = (self._set_id.get(frozenset(c)) for r in range(1, len(known) + 1)
                     for c in itertools.combinations(known, r))
            return sorted(k for k in found if k is not None)
        return sorted(k for k in set(itertools.chain.from_iterable(holding)) if self._sets[k] <= pressed)

    def query(self, touch: Mapping[str, float], context: Context) -> Interpretation:
        """``M`` for the pattern ``touch`` in ``context``; zero (``known`` False) when no example applies."""
        touch = check_pattern(touch)
        ctx = self._check_context(context)
        none = Interpretation(np.zeros(len(self.names)), np.zeros(0, int), np.zeros(0))
        known = [s for s in touch if s in self._holding]
        pressed = frozenset(touch)
        # kept: the examples whose every pressed sensor is pressed now (w_i = 0 for the others)
        within = self._within(pressed, known) if known else []
        if not within:
            return none
        total = sum(v * v for v in touch.values())
        if self.compose == "none" or pressed in self._set_id:   # taught whole: the seed's rule
            return self._read(touch, ctx, within, np.zeros(len(within), int), np.array([total]))
        # a combination never taught whole: the sum of its parts' readings, each part read as the pattern of its
        # own sensors alone (docs/TOUCH.md §3.1)
        parts = self._cover(pressed, within)
        part_of = [next((p for p, part in enumerate(parts) if self._sets[k] <= part), -1) for k in within]
        within, part = zip(*[(k, p) for k, p in zip(within, part_of) if p >= 0])   # a set across parts: w = 0
        got = self._read(touch, ctx, list(within), np.array(part),
                         np.array([sum(touch[s] ** 2 for s in p) for p in parts]))
        return Interpretation(got.modification, got.used, got.weights, tuple(tuple(sorted(p)) for p in parts))

    def _read(self, touch: Mapping[str, float], ctx: np.ndarray, sets: list[int], part: np.ndarray,
              own: np.ndarray) -> Interpretation:
        """The weighed sum over the examples of ``sets`` in the context ``ctx``, set k in part ``part[k]`` (all 0:
        the pattern read whole), the press times² of part p's sensors summing to ``own[p]`` (γ: those the example did
        not press); the normalised β sums to 1 within each part."""
        if len(sets) == 1:   # the common case (one sensor pressed, or a pattern taught only whole): no gathers
            ids, m = self._members[sets[0]]
            idx = ids[:m]
            logs, base = self._sums(touch, sets[0])
            base = own[0] - base
            each = None
        else:
            members = [self._members[k] for k in sets]
            idx = np.concatenate([ids[:m] for ids, m in members])
            of = np.repeat(np.arange(len(sets)), [m for _, m in members])   # each example's set
            logs, squares = np.array([self._sums(touch, k) for k in sets]).T
            logs, base, each = logs[of], (own[part] - squares)[of], part[of]
        rows = self._CM[idx]
        d = rows[:, :self._nc] - ctx
        alpha = np.exp(logs - self._logsum[idx])
        inv = 1.0 / np.maximum(base + np.einsum("ij,ij->i", d, d), self.epsilon)
        if self.beta == "normalised":
            inv /= inv.sum() if each is None else np.bincount(each, inv)[each]
        w = alpha * inv
        return Interpretation(w @ rows[:, self._nc:], idx, w)

    def _sums(self, touch: Mapping[str, float], k: int) -> tuple[float, float]:
        """What α and γ need of the pattern for the examples of set k: Σ log T[s] and Σ T[s]² over its sensors."""
        sensors = self._sets[k]
        return sum(math.log(touch[s]) for s in sensors), sum(touch[s] ** 2 for s in sensors)

    def _cover(self, pressed: frozenset[str], taught: list[int]) -> list[frozenset[str]]:
        """Disjoint parts of the pattern, each a pressed set some example has (``taught``: the taught subsets of
        the pattern), greedily the largest first (ties: the set with more examples, then by name, so the cover is
        deterministic). Sensors in no taught subset left are left out (w = 0: nothing is known of them alone)."""
        order = sorted(taught, key=lambda k: (-len(self._sets[k]), -self._members[k][1], sorted(self._sets[k])))
        left, parts = set(pressed), []
        for k in order:
            if self._sets[k] <= left:
                parts.append(self._sets[k])
                left -= self._sets[k]
        return parts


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
