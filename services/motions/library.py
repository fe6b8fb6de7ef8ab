"""The movement library of seed 004 — pure (docs/MOTIONS.md §7).

A movement's features (``features.py``, chosen by name: ``strokes`` by default, the seed's ``grid``) are
compared with every stored movement's; when the nearest is within the threshold, that movement is updated by
interpolation (both resampled by arc length to a common length and averaged, weighted by how many it already
holds), otherwise the new one is added. The threshold, unless set, follows from the library itself: a share of
the median nearest-neighbour distance between its movements (closer to a movement than the stored movements are
to one another is "the same movement"), the features' default under three movements.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .features import DEFAULT_FEATURES, FEATURES, LENGTH, PLANE, Features, GridFeatures, resample_path

__all__ = ["DEFAULT_FEATURES", "FEATURES", "LENGTH", "PLANE", "Library", "Match", "Movement", "features",
           "resample_path"]

_GRID = GridFeatures()


def features(points: np.ndarray) -> np.ndarray:
    """The seed's grid features of a path: (64,) shares summing to 1 (``FEATURES.get("grid").of``)."""
    return _GRID.of(points)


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
    features: str = DEFAULT_FEATURES        # a name in FEATURES
    _kind: Features = field(init=False, repr=False)
    _features: np.ndarray = field(init=False, repr=False)
    _loo: float | None = None               # the leave-one-out threshold, recomputed after a change

    def __post_init__(self) -> None:
        self._kind = FEATURES.get(self.features)
        self._features = np.array([self._kind.of(m.points) for m in self.movements]).reshape(
            len(self.movements), self._kind.size)

    def chosen_threshold(self) -> float:
        if self.threshold is not None:
            return self.threshold
        if self._loo is None:
            self._loo = self._leave_one_out()
        return self._loo

    def _leave_one_out(self) -> float:
        kind = self._kind
        if len(self.movements) < 3:
            return kind.default_threshold
        d = kind.distances(self._features, self._features)   # [i, j]: movement i's distance from j
        np.fill_diagonal(d, np.inf)
        return kind.spread_share * float(np.median(d.min(axis=1)))

    def distances(self, points: np.ndarray) -> np.ndarray:
        """The distance of ``points`` from each stored movement, in library order."""
        return self._kind.distances(self._features, self._kind.of(points))

    def match(self, points: np.ndarray) -> Match:
        if not self.movements:
            return Match(None, None, self.chosen_threshold())
        d = self.distances(points)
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
            self._features[m.index] = self._kind.of(old.points)
            self._loo = None
            return "update", old, m
        mv = Movement(name, new, 1)
        self.movements.append(mv)
        self._features = np.vstack([self._features, self._kind.of(new)[None, :]])
        self._loo = None
        return "add", mv, m
