"""The movement library of seed 004 — pure (docs/MOTIONS.md §7).

A movement's features: its path, resampled by arc length, drawn into an N×M grid of the frontal plane (the base
frame's y, z: a person faces the robot) at a common scale (centred on its box, the longer side filling the
grid), each cell holding its share of the path's points. A new movement is compared with every stored one by
the squared feature distance; when the best is under the threshold, that movement is updated by interpolation
(both resampled to a common length and averaged, weighted by how many it already holds), otherwise the new
one is added. The threshold, unless set, is half the median leave-one-out nearest-neighbour distance of the
library: closer than the stored movements are to one another is "the same movement".
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

GRID = (8, 8)            # cells (seed 004 draws the path into a grid; the size is ours)
LENGTH = 64              # points every movement is resampled to; ours
PLANE = (1, 2)           # base-frame axes drawn: y (left), z (up)
DEFAULT_THRESHOLD = 0.05  # squared feature distance when the library is too small for leave-one-out; ours


def resample_path(points: np.ndarray, n: int = LENGTH) -> np.ndarray:
    """``n`` points evenly spaced along the path (by arc length; a path that does not move repeats its start)."""
    pts = np.asarray(points, dtype=np.float64)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1) if len(pts) > 1 else np.zeros(0)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(pts[:1], n, axis=0)
    q = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(q, s, pts[:, j]) for j in range(pts.shape[1])])


def features(points: np.ndarray, grid: tuple[int, int] = GRID) -> np.ndarray:
    """The grid features of a path: (N·M,) shares summing to 1."""
    p = resample_path(points)[:, PLANE]
    lo, hi = p.min(axis=0), p.max(axis=0)
    scale = max(float((hi - lo).max()), 1e-9)
    u = (p - (lo + hi) / 2.0) / scale + 0.5          # the longer side spans 0..1, centred
    cells = np.minimum((u * np.array(grid)).astype(int), np.array(grid) - 1).clip(0)
    hist = np.zeros(grid)
    np.add.at(hist, (cells[:, 0], cells[:, 1]), 1.0)
    return (hist / len(p)).ravel()


@dataclass
class Movement:
    name: str
    points: np.ndarray        # (LENGTH, 3)
    count: int = 1            # how many demonstrations it averages


@dataclass
class Match:
    index: int | None         # best stored movement, None when the library is empty
    distance: float | None
    threshold: float

    @property
    def same(self) -> bool:
        return self.index is not None and self.distance is not None and self.distance <= self.threshold


@dataclass
class Library:
    movements: list[Movement] = field(default_factory=list)
    threshold: float | None = None          # None: from the library's spread
    _features: np.ndarray = field(default_factory=lambda: np.zeros((0, GRID[0] * GRID[1])))
    _loo: float | None = None               # the leave-one-out threshold, recomputed after a change

    def __post_init__(self) -> None:
        self._features = np.array([features(m.points) for m in self.movements]).reshape(
            len(self.movements), GRID[0] * GRID[1])

    def chosen_threshold(self) -> float:
        if self.threshold is not None:
            return self.threshold
        if self._loo is None:
            self._loo = self._leave_one_out()
        return self._loo

    def _leave_one_out(self) -> float:
        if len(self.movements) < 3:
            return DEFAULT_THRESHOLD
        f = self._features
        d = (f * f).sum(1)[:, None] + (f * f).sum(1)[None, :] - 2.0 * f @ f.T
        np.fill_diagonal(d, np.inf)
        return 0.5 * float(np.median(d.min(axis=1)))

    def match(self, points: np.ndarray) -> Match:
        if not self.movements:
            return Match(None, None, self.chosen_threshold())
        d = ((self._features - features(points)) ** 2).sum(axis=1)
        k = int(np.argmin(d))
        return Match(k, float(d[k]), self.chosen_threshold())

    def learn(self, name: str, points: np.ndarray) -> tuple[str, Movement, Match]:
        """Update the best match (``"update"``) or add ``points`` as ``name`` (``"add"``)."""
        m = self.match(points)
        new = resample_path(points)
        if m.same:
            old = self.movements[m.index]
            old.points = (old.count * old.points + new) / (old.count + 1)
            old.count += 1
            self._features[m.index] = features(old.points)
            self._loo = None
            return "update", old, m
        mv = Movement(name, new, 1)
        self.movements.append(mv)
        self._features = np.vstack([self._features, features(new)[None, :]])
        self._loo = None
        return "add", mv, m
