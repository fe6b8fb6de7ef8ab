"""Choosing a training frame from the cost vector: Puppet Dancer's answer to jitter (seed 001).

- Reinforcement weights: per training frame, 1 at first; effective cost = cost / weight. ``approve`` multiplies
  the weight of every frame used during the last ``reinforce_s`` by ``approve_factor``, ``disapprove`` by
  ``disapprove_factor``; ``undo`` takes back the last press, restoring the weights it changed bit for bit.
- Sticky patches: the continuation of last tick's choice (that frame + 1, inside the same dataset) has its
  effective cost divided by ``1 + b``; ``b`` falls linearly from ``sticky_bonus`` to 0 over ``sticky_s`` from
  when the current region was chosen. A much better match elsewhere still wins.
- Blacklist: a *region* is the frames of one dataset within ``region_frames`` of a frame. When the choice
  leaves the region of last tick's frame for a frame outside it, that region is barred for ``blacklist_s``.
  A choice elsewhere inside the same region (a short jump) is no leave: nothing is barred and the region keeps
  its start time. The continuation of the current choice is never barred (playing on is not jumping back), and
  when every frame is barred the blacklist is ignored for that tick rather than stalling.
- The last frame of a dataset is never chosen: a target needs the motion from ``i`` to ``i + 1``.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Mapping

import numpy as np

from common.config import check_fields, option

from .search import Costs, DataIndex, VectorCosts


class SelectionError(ValueError):
    """Bad selection input; the message names the argument at fault."""


@dataclass
class SelectionConfig:
    sticky: bool = True          # sticky patches on (seed 001); off for `master` (seed 000)
    sticky_bonus: float = option(1.0, ge=0)  # bonus when a region is chosen: 100% of its score, cost / (1 + b) (seed 001)
    sticky_s: float = option(1.5, gt=0)  # the bonus decays linearly to 0 over this, s (seed 001)
    blacklist: bool = True       # short-term blacklist on (seed 001); off for `master`
    blacklist_s: float = option(2.0, ge=0)  # a region left is barred this long, s (seed 001: 2 s = 80 frames)
    region_frames: int = option(40, ge=0)  # a region: frames of one dataset within this many frames; ours (= window W)
    use_weights: bool = True     # effective cost = cost / reinforcement weight (seed 001); off for `master`

    def check(self) -> None:
        check_fields(self, SelectionError, "{}")


@dataclass
class ReinforcementConfig:
    reinforce_s: float = option(1.0, gt=0)  # a press acts on the frames used during the last 1 s = 40 ticks (seed 001)
    approve_factor: float = option(1.3, gt=0)  # approve: 30% bonus (seed 001)
    disapprove_factor: float = option(0.7, gt=0)  # disapprove: 30% penalty (seed 001)
    min_weight: float = option(1e-3, gt=0)  # weights are clamped to [min_weight, max_weight]; ours
    max_weight: float = option(1e3, gt=0)  # ours
    undo_depth: int = option(32, ge=0)  # presses that can be taken back, newest first; ours (seed 001 asked for undo)

    def check(self) -> None:
        check_fields(self, SelectionError, "{}")
        if self.min_weight > self.max_weight:
            raise SelectionError("min_weight: must be <= max_weight")


_EPS_T = 1e-6  # s; a frame used exactly reinforce_s ago is out of the press (tick-time rounding); ours


class Reinforcement:
    """Per-frame reinforcement weights of all datasets, the frames used recently, and the undo stack."""

    def __init__(self, config: ReinforcementConfig | None = None) -> None:
        self.config = config or ReinforcementConfig()
        self.config.check()
        self.index = DataIndex.empty()
        self.weights = np.ones(0)
        self.inv_weights = np.ones(0)
        self._by_name: dict[str, np.ndarray] = {}
        self._used: deque[tuple[float, int]] = deque()
        self._undo: deque[tuple[str, list[tuple[str, np.ndarray, np.ndarray]]]] = deque()
        self.presses = {"approve": 0, "disapprove": 0, "undo": 0}

    def set_data(self, index: DataIndex, weights: Mapping[str, np.ndarray] | None = None) -> None:
        """Datasets changed: ``weights`` by dataset name override what is held; a dataset with neither gets
        ones. The record of recently used frames is cleared (its frame numbers are stale)."""
        given = dict(weights or {})
        w = np.ones(index.n)
        for k, name in enumerate(index.names):
            src = given.get(name, self._by_name.get(name))
            if src is not None:
                src = np.asarray(src, dtype=np.float64).reshape(-1)
                if src.shape[0] == index.lengths[k] and np.all(np.isfinite(src)) and np.all(src > 0):
                    w[index.starts[k]:index.ends[k]] = src
        self.index = index
        self.weights = w
        self._set_inv(1.0 / w)
        self._by_name = {name: w[index.starts[k]:index.ends[k]] for k, name in enumerate(index.names)}
        self._used.clear()

    def _set_inv(self, inv: np.ndarray) -> None:
        """``inv_weights`` is replaced, never changed in place, and read-only: the pruned search keeps its
        per-block minimum for as long as it gets the same array (see ``search._Blocks.scale_minmax``)."""
        inv.flags.writeable = False
        self.inv_weights = inv

    def weights_of(self, name: str) -> np.ndarray:
        """A copy of the weights of one dataset."""
        try:
            return self._by_name[name].copy()
        except KeyError:
            raise SelectionError(f"dataset: unknown {name!r}") from None

    def note_used(self, now: float, frame: int) -> None:
        """Record the frame chosen at this tick."""
        self._used.append((now, int(frame)))
        horizon = now - self.config.reinforce_s + _EPS_T
        while self._used and self._used[0][0] < horizon:
            self._used.popleft()

    def forget_used(self) -> None:
        self._used.clear()

    def used_frames(self, now: float) -> np.ndarray:
        """Global frames used during the last ``reinforce_s`` (sorted, unique)."""
        horizon = now - self.config.reinforce_s + _EPS_T
        return np.unique(np.array([f for t, f in self._used if horizon <= t <= now + _EPS_T], dtype=np.int64))

    def _press(self, kind: str, now: float, factor: float) -> list[str]:
        frames = self.used_frames(now)
        frames = frames[frames < self.index.n]
        self.presses[kind] += 1
        if frames.size == 0:
            return []
        entry: list[tuple[str, np.ndarray, np.ndarray]] = []
        ds = self.index.dataset[frames]
        for k in np.unique(ds):
            g = frames[ds == k]
            name = self.index.names[int(k)]
            entry.append((name, g - self.index.starts[k], self.weights[g].copy()))
        c = self.config
        self.weights[frames] = np.clip(self.weights[frames] * factor, c.min_weight, c.max_weight)
        inv = self.inv_weights.copy()
        inv[frames] = 1.0 / self.weights[frames]
        self._set_inv(inv)
        if c.undo_depth > 0:
            self._undo.append((kind, entry))
            while len(self._undo) > c.undo_depth:
                self._undo.popleft()
        return [e[0] for e in entry]

    def approve(self, now: float) -> list[str]:
        """Weights of the frames used in the last ``reinforce_s`` × ``approve_factor``; returns the names of
        the datasets whose weights changed (to be saved)."""
        return self._press("approve", now, self.config.approve_factor)

    def disapprove(self, now: float) -> list[str]:
        """Like ``approve`` with ``disapprove_factor``."""
        return self._press("disapprove", now, self.config.disapprove_factor)

    def undo(self) -> list[str]:
        """Take back the newest press still on the stack: the weights it changed get their previous values
        exactly. Returns the names of the datasets changed (empty when there is nothing to undo)."""
        self.presses["undo"] += 1
        if not self._undo:
            return []
        _, entry = self._undo.pop()
        changed = []
        inv = self.inv_weights.copy()
        for name, local, old in entry:
            arr = self._by_name.get(name)
            if arr is None or arr.shape[0] <= int(local.max(initial=-1)):
                continue  # that dataset is gone (reset/removed) or was replaced
            arr[local] = old
            k = self.index.names.index(name)
            g = local + self.index.starts[k]
            inv[g] = 1.0 / self.weights[g]
            changed.append(name)
        if changed:
            self._set_inv(inv)
        return changed

    @property
    def undo_available(self) -> int:
        return len(self._undo)


class PatchSelector:
    """Sticky patches and the short-term blacklist over a cost vector (configurable off for `master`)."""

    def __init__(self, config: SelectionConfig | None = None) -> None:
        self.config = config or SelectionConfig()
        self.config.check()
        self.set_data(DataIndex.empty())

    def set_data(self, index: DataIndex) -> None:
        self.index = index
        self._eff = np.empty(index.n)
        self.reset()

    def reset(self) -> None:
        """Forget the current patch and the blacklist (start of play, datasets changed)."""
        self.prev: int | None = None
        self.region_t0 = 0.0
        self.last_event = "none"      # start | continue | jump | leave | none
        self._black: list[tuple[int, int, float]] = []  # [lo, hi) barred until t

    # -- queries ----------------------------------------------------------------------------------------------
    def continuation(self) -> int | None:
        """Last tick's choice + 1, when that frame exists in the same dataset and can be played."""
        if self.prev is None:
            return None
        c = self.prev + 1
        if c >= self.index.n or not self.index.same_dataset(self.prev, c) or self.index.pos[c] + 1 >= \
                self.index.lengths[self.index.dataset[c]]:
            return None
        return c

    def bonus(self, now: float) -> float:
        c = self.config
        if not c.sticky or self.prev is None:
            return 0.0
        return c.sticky_bonus * max(0.0, 1.0 - (now - self.region_t0) / c.sticky_s)

    def blacklisted(self, now: float) -> list[tuple[int, int, float]]:
        """Barred ``[lo, hi)`` global frame ranges and until when."""
        return [b for b in self._black if b[2] > now]

    def region(self, frame: int) -> tuple[int, int]:
        """``[lo, hi)`` of the region around ``frame`` (clipped to its dataset)."""
        k = int(self.index.dataset[frame])
        r = self.config.region_frames
        return max(int(self.index.starts[k]), frame - r), min(int(self.index.ends[k]), frame + r + 1)

    # -- per tick ---------------------------------------------------------------------------------------------
    def choose(self, now: float, costs: Costs | np.ndarray, inv_weights: np.ndarray | None = None) -> int | None:
        """The frame to play now, or None when no frame has a finite cost. ``costs``: this tick's ``Costs``
        (``WindowedSearch.step``) or the cost vector. The continuation is weighed on its own and the rest is
        one ``Costs.best`` question, bounded by the continuation's value: the same frame as ``np.argmin`` over
        the effective costs, lowest frame on a tie."""
        n = self.index.n
        if not isinstance(costs, Costs):
            costs = np.asarray(costs)
            if costs.shape[0] != n:
                raise SelectionError(f"costs: {costs.shape[0]} entries for {n} frames")
            costs = VectorCosts(costs, self.index, self._eff)
        elif costs.n != n:
            raise SelectionError(f"costs: {costs.n} entries for {n} frames")
        if n == 0:
            return None
        cfg = self.config
        scale = inv_weights if cfg.use_weights and inv_weights is not None else None
        c = self.continuation() if cfg.sticky or cfg.blacklist else None
        exclude: list[tuple[int, int]] = []
        if cfg.blacklist and self._black:
            self._black = [b for b in self._black if b[2] > now]
            exclude = [(lo, hi) for lo, hi, _ in self._black]
        c_val = math.inf
        if c is not None:
            c_cost = costs.at(c) * float(scale[c]) if scale is not None else costs.at(c)
            c_val = c_cost / (1.0 + self.bonus(now)) if cfg.sticky else c_cost
            exclude.append((c, c + 1))
        best, value = costs.best(scale, exclude, skip_last=True, limit=c_val)
        if c is not None and (best is None or c_val < value or (c_val == value and c < best)):
            best, value = c, c_val
        if not math.isfinite(value) and cfg.blacklist and self._black:
            # everything barred: ignore the blacklist this tick rather than stall
            best, value = costs.best(scale, (), skip_last=True)
        if best is None or not math.isfinite(value):
            self.prev = None
            self.last_event = "none"
            return None
        self._advance(now, best, c)
        return best

    def _advance(self, now: float, best: int, c: int | None) -> None:
        prev = self.prev
        if prev is None:
            self.last_event = "start"
            self.region_t0 = now
        elif best == c:
            self.last_event = "continue"
        elif self.index.same_dataset(prev, best) and abs(best - prev) <= self.config.region_frames:
            self.last_event = "jump"
        else:
            self.last_event = "leave"
            self.region_t0 = now
            if self.config.blacklist and self.config.blacklist_s > 0:
                lo, hi = self.region(prev)
                self._black.append((lo, hi, now + self.config.blacklist_s))
        self.prev = best
