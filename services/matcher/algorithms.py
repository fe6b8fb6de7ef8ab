"""Matcher algorithms, chosen by name (``--algorithm``, the ``swap`` queryable).

Every algorithm has the same interface (``MatcherAlgorithm``): it picks a global training frame from the cost
vector each tick and may filter the output values. Datasets, search state and reinforcement weights live in
the engine, so swapping algorithms between two ticks keeps them.

Built in:

- ``dancer`` (default, seed 001): reinforcement weights, sticky patches, short-term blacklist; no smoothing.
- ``master`` (seed 000): the plain best match (no sticky patches, no blacklist, no weights) with its output
  heavily smoothed (exponential smoothing of the target values).
- ``random-patches`` (seed 001's non-interactive baseline): random 2 s patches of training data, ignoring the
  leader, with smoothed transitions (the jump in output decays linearly over ``blend_s``); seeded.

Third-party algorithms: a package declares an entry point in group ``sbd.algorithms`` whose value is
``"module:Class"`` (a ``MatcherAlgorithm`` subclass), or code calls ``register(name, cls)``; both end in
``ALGORITHMS``, the project's registry of things chosen by name (``common.plugins``).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping

import numpy as np

from common.geometry import wrap_angle
from common.config import check_fields, option
from common.plugins import Registry, UnknownName

from .confidence import PARTS, Relation, TrainingData, blend_goals, self_match_costs, toward_typical, typical_relation
from .search import DataIndex
from .selection import PatchSelector, SelectionConfig


class AlgorithmError(ValueError):
    """Unknown algorithm or bad algorithm option; the message names it."""


ALGORITHMS: Registry[type["MatcherAlgorithm"]] = Registry("algorithm", "sbd.algorithms")
DEFAULT = "dancer"


class MatcherAlgorithm:
    """Base class: choose a frame per tick, optionally filter the output values."""

    name: str = ""  # the name it was created by (``create``)
    Config: ClassVar[type] = type(None)

    def __init__(self, config: Any = None, rng: np.random.Generator | int | None = None) -> None:
        self.config = config if config is not None else self.Config()
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        self.index = DataIndex.empty()

    def set_data(self, index: DataIndex) -> None:
        """The datasets changed (new global frame numbering); forget per-play state."""
        self.index = index
        self.reset()

    training: TrainingData | None = None

    @property
    def wants_training(self) -> bool:
        """Whether ``set_training`` should be given the training data (the engine builds it only then)."""
        return False

    def set_training(self, training: TrainingData | None) -> None:
        """The training data behind the frame numbers of ``set_data`` (features, planar goals), for algorithms
        that read more than the costs; None: not known. Call it after ``set_data``."""
        self.training = training

    def reset(self) -> None:
        """A new play session starts (or the live window was lost)."""

    def choose(self, now: float, costs: np.ndarray, inv_weights: np.ndarray) -> int | None:
        """The global frame to play at ``now``, or None."""
        raise NotImplementedError

    def output(self, now: float, values: np.ndarray, angles: np.ndarray, jumped: bool) -> np.ndarray:
        """Filter of the target values (``angles`` marks entries that wrap); identity by default.
        ``jumped``: this tick's frame does not continue last tick's."""
        return values

    def status(self) -> dict:
        return {"algorithm": self.name}


# -- output filters ---------------------------------------------------------------------------------------------
class ExponentialOutput:
    """``y += alpha·(x - y)`` per entry (angle entries by their wrapped difference)."""

    def __init__(self, alpha: float) -> None:
        self.alpha = alpha
        self.y: np.ndarray | None = None

    def reset(self) -> None:
        self.y = None

    def __call__(self, x: np.ndarray, angles: np.ndarray) -> np.ndarray:
        if self.y is None or self.y.shape != x.shape:
            self.y = np.array(x, dtype=np.float64)
            return self.y.copy()
        d = x - self.y
        d[angles] = wrap_angle(d[angles])
        self.y = self.y + self.alpha * d
        self.y[angles] = wrap_angle(self.y[angles])
        return self.y.copy()


class CrossfadeOutput:
    """At a jump, the output keeps last tick's value and the difference decays linearly to 0 over
    ``blend_s`` (an offset blend, as in motion matching); between jumps the values pass through."""

    def __init__(self, blend_s: float) -> None:
        self.blend_s = blend_s
        self.reset()

    def reset(self) -> None:
        self.last: np.ndarray | None = None
        self.offset: np.ndarray | None = None
        self.t0 = 0.0

    def __call__(self, now: float, x: np.ndarray, angles: np.ndarray, jumped: bool) -> np.ndarray:
        if self.last is not None and self.last.shape == x.shape and jumped and self.blend_s > 0:
            off = self.last - x
            off[angles] = wrap_angle(off[angles])
            self.offset, self.t0 = off, now  # ``last`` already carries any blend in progress
        y = np.array(x, dtype=np.float64)
        if self.offset is not None and self.offset.shape == x.shape:
            k = max(0.0, 1.0 - (now - self.t0) / self.blend_s) if self.blend_s > 0 else 0.0
            if k > 0:
                y += k * self.offset
                y[angles] = wrap_angle(y[angles])
            else:
                self.offset = None
        self.last = y.copy()
        return y


# -- built-in algorithms ----------------------------------------------------------------------------------------
@dataclass
class DancerConfig:
    selection: SelectionConfig = field(default_factory=SelectionConfig)  # sticky + blacklist + weights (001)
    # Planar goals when the match is poor (docs/ALGORITHMS.md §4.3; ours, all off by default). They need the
    # training data (``set_training``); without it the goal is the matched frame's, as with them off.
    confidence: bool = False  # blend a poorly matched goal toward the style's typical relation to the person
    confidence_from: float = option(3.0, gt=0)  # cost / self-match scale where the blend starts
    confidence_full: float = option(30.0, gt=0)  # ... where the goal is the typical relation (log-linear between)
    confidence_quantile: float = option(0.5, ge=0, le=1)  # the scale: this quantile of the leave-one-out costs
    confidence_parts: str = option("relation", choices=PARTS)  # moved: distance, bearing and look, or one of them
    top_k: int = option(1, ge=1)  # blend the goals of the k best distinct matches (1: the chosen frame's alone)
    top_k_ratio: float = option(1.5, ge=1)  # a match joins the blend at a cost up to this × the best one's


@ALGORITHMS.register("dancer")
class Dancer(MatcherAlgorithm):
    """Puppet Dancer (seed 001): sticky patches, blacklist, reinforcement weights; output unfiltered. Options
    ``confidence`` and ``top_k`` change a planar goal (``rel``) when the match is poor; the texture (``delta``)
    stays the chosen frame's."""

    Config = DancerConfig

    def __init__(self, config: DancerConfig | None = None, rng: np.random.Generator | int | None = None) -> None:
        super().__init__(config, rng)
        check_fields(self.config, AlgorithmError, "algorithm option {!r}")
        if self.config.confidence_full <= self.config.confidence_from:
            raise AlgorithmError("algorithm option 'confidence_full': must be above confidence_from")
        self.selector = PatchSelector(self.config.selection)
        self._typical: Relation | None = None
        self._scale: float | None = None
        self._goal: list[float] | None = None
        self._alpha = 0.0

    def set_data(self, index: DataIndex) -> None:
        self.index = index
        self.selector.set_data(index)
        if self.training is not None and self.training.index is not index:
            self.set_training(None)  # another numbering: that training data is stale
        self.reset()

    @property
    def wants_training(self) -> bool:
        return bool(self.config.confidence or self.config.top_k > 1)

    def set_training(self, training: TrainingData | None) -> None:
        super().set_training(training)
        cfg = self.config
        self._typical = self._scale = None
        if training is None or training.rel is None or training.index.n == 0:
            return
        if cfg.confidence or cfg.top_k > 1:
            self._typical = typical_relation(training.rel)
        if cfg.confidence:
            # a neighbourhood of two windows: frames that close share the situation, not just overlap
            own = self_match_costs(training, 2 * training.window)
            if own.size:
                self._scale = max(float(np.quantile(own, cfg.confidence_quantile)), 1e-12)

    def reset(self) -> None:
        self.selector.reset()
        self._goal = None

    def choose(self, now: float, costs: np.ndarray, inv_weights: np.ndarray) -> int | None:
        i = self.selector.choose(now, costs, inv_weights)
        self._goal = None
        if i is not None and self._typical is not None:
            self._goal = self._poor_match_goal(i, costs, inv_weights)
        return i

    def _poor_match_goal(self, i: int, costs: Any, inv_weights: np.ndarray) -> list[float] | None:
        """The goal for frame ``i`` under ``confidence``/``top_k``, or None where it stays frame ``i``'s."""
        cfg, rel = self.config, self.training.rel
        goal = None
        if cfg.top_k > 1:
            goal = self._top_k_goal(i, np.asarray(costs), inv_weights)
        self._alpha = 0.0
        if cfg.confidence and self._scale is not None:
            cost = costs.at(i) if hasattr(costs, "at") else float(np.asarray(costs)[i])
            if math.isfinite(cost):
                r = max(cost, 0.0) / self._scale
                self._alpha = min(1.0, max(0.0, math.log(max(r, 1e-300) / cfg.confidence_from) /
                                           math.log(cfg.confidence_full / cfg.confidence_from)))
            if self._alpha > 0:
                goal = toward_typical(goal if goal is not None else rel[i], self._typical, self._alpha,
                                      cfg.confidence_parts)
        return goal

    def _top_k_goal(self, i: int, v: np.ndarray, inv_weights: np.ndarray) -> list[float] | None:
        """The goal of ``i`` blended with up to ``top_k - 1`` other matches (each outside the regions of those
        before it) whose effective cost is within ``top_k_ratio`` of the best, weights 1 / cost; None when no
        other is that close (the chosen frame, a continuation, stays in even when sticky patches kept it)."""
        cfg = self.config
        eff = v * inv_weights if cfg.selection.use_weights and inv_weights is not None else np.array(v, dtype=float)
        picked, vals = [i], [float(eff[i])]
        region = self.selector.region
        lo, hi = region(i)
        eff[lo:hi] = np.inf
        ref = vals[0]
        for _ in range(cfg.top_k - 1):
            j = int(np.argmin(eff))
            c = float(eff[j])
            ref = min(ref, c)
            if not math.isfinite(c) or c > cfg.top_k_ratio * ref:
                break
            picked.append(j)
            vals.append(c)
            lo, hi = region(j)
            eff[lo:hi] = np.inf
        if len(picked) == 1:
            return None
        return blend_goals(self.training.rel[picked], 1.0 / (np.array(vals) + 1e-12))

    def output(self, now: float, values: np.ndarray, angles: np.ndarray, jumped: bool) -> np.ndarray:
        if self._goal is None or values.shape[0] != 6:
            return values
        out = np.array(values, dtype=np.float64)
        out[:3] = self._goal
        return out

    def status(self) -> dict:
        out = {"algorithm": self.name, "blacklist_entries": len(self.selector._black)}
        cfg = self.config
        if cfg.confidence or cfg.top_k > 1:
            out["poor_match"] = {"training": self._typical is not None, "scale": self._scale,
                                 "alpha": round(self._alpha, 4)}
        return out


def _master_selection() -> SelectionConfig:
    return SelectionConfig(sticky=False, blacklist=False, use_weights=False)


@dataclass
class MasterConfig:
    selection: SelectionConfig = field(default_factory=_master_selection)  # plain best match (seed 000)
    output_alpha: float = option(0.2, gt=0, le=1)  # exponential smoothing of the target values per tick; ours (000: "heavy")


@ALGORITHMS.register("master")
class Master(MatcherAlgorithm):
    """The original Puppet Master (seed 000): best match every tick, output smoothed."""

    Config = MasterConfig

    def __init__(self, config: MasterConfig | None = None, rng: np.random.Generator | int | None = None) -> None:
        super().__init__(config, rng)
        check_fields(self.config, AlgorithmError, "{}")
        self.selector = PatchSelector(self.config.selection)
        self.smoother = ExponentialOutput(self.config.output_alpha)

    def set_data(self, index: DataIndex) -> None:
        self.index = index
        self.selector.set_data(index)
        self.reset()

    def reset(self) -> None:
        self.selector.reset()
        self.smoother.reset()

    def choose(self, now: float, costs: np.ndarray, inv_weights: np.ndarray) -> int | None:
        return self.selector.choose(now, costs, inv_weights)

    def output(self, now: float, values: np.ndarray, angles: np.ndarray, jumped: bool) -> np.ndarray:
        return self.smoother(values, angles)


@dataclass
class RandomPatchesConfig:
    patch_s: float = option(2.0, gt=0)  # length of a random patch, s (seed 001)
    blend_s: float = 0.25  # transition blend at a patch change, s; ours (001: "smoothed transitions")


@ALGORITHMS.register("random-patches")
class RandomPatches(MatcherAlgorithm):
    """Seed 001's non-interactive baseline: random patches of training data, ignoring the leader."""

    Config = RandomPatchesConfig

    def __init__(self, config: RandomPatchesConfig | None = None,
                 rng: np.random.Generator | int | None = None) -> None:
        super().__init__(config, rng)
        check_fields(self.config, AlgorithmError, "{}")
        self.blender = CrossfadeOutput(self.config.blend_s)
        self._playable = np.zeros(0, dtype=np.int64)
        self.reset()

    def set_data(self, index: DataIndex) -> None:
        self.index = index
        ok = np.ones(index.n, dtype=bool)
        ok[index.last_frames] = False
        self._playable = np.flatnonzero(ok)
        self.reset()

    def reset(self) -> None:
        self.prev: int | None = None
        self.t0 = -math.inf
        self.blender.reset()

    def choose(self, now: float, costs: np.ndarray, inv_weights: np.ndarray) -> int | None:
        if self._playable.size == 0:
            return None
        if self.prev is not None and now - self.t0 < self.config.patch_s:
            c = self.prev + 1
            idx = self.index
            if c < idx.n and idx.same_dataset(self.prev, c) and idx.pos[c] + 1 < idx.lengths[idx.dataset[c]]:
                self.prev = c
                return c
        self.prev = int(self._playable[self.rng.integers(self._playable.size)])
        self.t0 = now
        return self.prev

    def output(self, now: float, values: np.ndarray, angles: np.ndarray, jumped: bool) -> np.ndarray:
        return self.blender(now, values, angles, jumped)


# -- registry ---------------------------------------------------------------------------------------------------
def register(name: str, cls: type[MatcherAlgorithm]) -> None:
    """Add an algorithm at run time."""
    if not isinstance(cls, type) or not issubclass(cls, MatcherAlgorithm):
        raise AlgorithmError(f"{name}: {cls!r} is not a MatcherAlgorithm subclass")
    ALGORITHMS.add(name, cls)


def names() -> list[str]:
    return ALGORITHMS.names()


def get(name: str) -> type[MatcherAlgorithm]:
    """The class registered as ``name``."""
    try:
        cls = ALGORITHMS.get(name)
    except UnknownName as exc:
        raise AlgorithmError(f"algorithm: {exc}") from None
    except (ImportError, AttributeError) as exc:
        raise AlgorithmError(f"algorithm: {name!r} cannot be loaded ({exc})") from None
    if not isinstance(cls, type) or not issubclass(cls, MatcherAlgorithm):
        raise AlgorithmError(f"algorithm: {name!r} is not a MatcherAlgorithm subclass")
    return cls


def _apply_options(cls: type, base: Any, options: Mapping[str, Any]) -> Any:
    known = {f.name: f for f in dataclasses.fields(cls)}
    changes = {}
    for key, value in options.items():
        if key not in known:
            raise AlgorithmError(f"algorithm option {key!r}: unknown; expected one of {', '.join(known)}")
        current = getattr(base, key)
        if dataclasses.is_dataclass(current) and isinstance(value, Mapping):
            value = _apply_options(type(current), current, value)
        changes[key] = value
    return dataclasses.replace(base, **changes)


def create(name: str, options: Mapping[str, Any] | None = None,
           rng: np.random.Generator | int | None = None) -> MatcherAlgorithm:
    """A new instance of algorithm ``name``; ``options`` override fields of its config dataclass (nested
    dataclasses by nested maps, e.g. ``{"selection": {"sticky_s": 1.0}}``)."""
    cls = get(name)
    config = None
    if dataclasses.is_dataclass(cls.Config):
        config = cls.Config()
        if options:
            config = _apply_options(cls.Config, config, options)
    elif options:
        raise AlgorithmError(f"algorithm {name!r} takes no options")
    algorithm = cls(config, rng)
    algorithm.name = name
    return algorithm
