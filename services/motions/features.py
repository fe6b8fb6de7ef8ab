"""The movement library's features, chosen by name (docs/MOTIONS.md §7; ``FEATURES``) — pure.

A feature kind turns a path (m, base frame) into a fixed-length vector, measures how far a path's vector is from
each stored one, and says how the library's threshold follows from the distances between its movements:

- ``grid`` (seed 004's): the path drawn into an 8×8 grid of the frontal plane at a common scale, each cell's
  share of the points; squared distance. Scale-robust; it forgets the stroke's order, so a slant moves a letter
  further than ``e`` is from ``o`` (docs/IMITATION.md §4).
- ``strokes`` (the default): the path resampled by arc length to 32 points in the frontal plane, centred and
  scaled to a unit RMS radius, compared point by point (mean squared distance) after the shear that best
  removes the slant between the two, bounded to ``MAX_SHEAR``. It keeps the stroke's order and direction, and a
  writer's slant costs nothing.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np

from common.plugins import Registry

LENGTH = 64              # points every movement is resampled to; ours
PLANE = (1, 2)           # base-frame axes compared: y (left), z (up): a person faces the robot


def resample_path(points: np.ndarray, n: int = LENGTH) -> np.ndarray:
    """``n`` points evenly spaced along the path (by arc length; a path that does not move repeats its start)."""
    pts = np.asarray(points, dtype=np.float64)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1) if len(pts) > 1 else np.zeros(0)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(pts[:1], n, axis=0)
    q = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(q, s, pts[:, j]) for j in range(pts.shape[1])])


class Features(Protocol):
    """A kind of movement features."""

    size: int                 # the vector's length
    default_threshold: float  # the threshold of a library too small to measure its spread (under 3 movements)
    spread_share: float       # the threshold's share of the median nearest-neighbour distance (Library)

    def of(self, points: np.ndarray) -> np.ndarray:
        """The features of a path ((n, 3), m): (size,)."""

    def distances(self, stored: np.ndarray, f: np.ndarray) -> np.ndarray:
        """The distances of the features ``f`` ((size,), or (q, size): several at once) from each row of
        ``stored`` ((m, size)): (m,), or (q, m)."""


class GridFeatures:
    """Seed 004's grid: each of N×M cells' share of the path's points, at a common scale (centred on the path's
    box, the longer side filling the grid); squared distance. The threshold: half the median nearest-neighbour
    distance, 0.05 under three movements (the seed's rule as first built here)."""

    default_threshold = 0.05
    spread_share = 0.5

    def __init__(self, grid: tuple[int, int] = (8, 8)) -> None:
        self.grid = grid
        self.size = grid[0] * grid[1]

    def of(self, points: np.ndarray) -> np.ndarray:
        p = resample_path(points)[:, PLANE]
        lo, hi = p.min(axis=0), p.max(axis=0)
        scale = max(float((hi - lo).max()), 1e-9)
        u = (p - (lo + hi) / 2.0) / scale + 0.5          # the longer side spans 0..1, centred
        cells = np.minimum((u * np.array(self.grid)).astype(int), np.array(self.grid) - 1).clip(0)
        hist = np.zeros(self.grid)
        np.add.at(hist, (cells[:, 0], cells[:, 1]), 1.0)
        return (hist / len(p)).ravel()

    def distances(self, stored: np.ndarray, f: np.ndarray) -> np.ndarray:
        if f.ndim == 1:
            return ((stored - f) ** 2).sum(axis=1)
        d = (f * f).sum(axis=1)[:, None] + (stored * stored).sum(axis=1)[None, :] - 2.0 * f @ stored.T
        return np.maximum(d, 0.0)


#: the largest slant removed before comparing two paths: a shear of the sideways axis by up to 0.5 times the
#: height (27° from upright either way; ours: handwriting slants vary by about ±20° between writers)
MAX_SHEAR = 0.5


class StrokeFeatures:
    """The path in stroke order: ``n`` points by arc length in the frontal plane, centred on their mean and
    scaled to a unit RMS radius (the sideways coordinates, then the upward ones). Distance: the mean squared
    distance between corresponding points once the new path is sheared (its sideways axis by ``k`` times its
    height, ``k`` the least-squares fit clipped to ``±max_shear``) onto the stored one and scaled back to a unit
    radius — a slant, which a writer changes freely, is not a different movement; a rotation, a mirror image or
    the strokes taken in another order are.

    Threshold (measured on ``sbd bench imitation``, docs/IMITATION.md §4): an eighth of the median
    nearest-neighbour distance between the stored movements; 0.1 under three (the points a third of the
    letter's radius apart, RMS). Repeats of a letter came within 0.041 of that median, new letters from 0.43."""

    default_threshold = 0.1
    spread_share = 0.125

    def __init__(self, n: int = 32, max_shear: float = MAX_SHEAR) -> None:
        self.n = n
        self.max_shear = max_shear
        self.size = 2 * n

    def of(self, points: np.ndarray) -> np.ndarray:
        p = resample_path(points, self.n)[:, PLANE]
        p = p - p.mean(axis=0)
        radius = float(np.sqrt((p ** 2).sum(axis=1).mean()))
        return (p / max(radius, 1e-12)).T.ravel()

    def distances(self, stored: np.ndarray, f: np.ndarray) -> np.ndarray:
        n = self.n
        many = f.reshape(-1, self.size)                          # (q, size)
        side, up = many[:, :n], many[:, n:]
        a_side, a_up = stored[:, :n], stored[:, n:]
        # |a - s (side + k up, up)|² expanded into products of the stored rows with the new paths (matrix
        # products: a library of 1 000 in well under a millisecond). k: the least-squares shear onto each row,
        # clipped; s: the sheared path's scale back to a unit radius.
        uu = (up * up).sum(axis=1)[:, None]
        su = (side * up).sum(axis=1)[:, None]
        ss = (side * side).sum(axis=1)[:, None]
        a_s, a_u, a_up_up = side @ a_side.T, up @ a_side.T, up @ a_up.T        # (q, m)
        k = np.clip((a_u - su) / np.maximum(uu, 1e-12), -self.max_shear, self.max_shear)
        sheared = ss + 2.0 * k * su + k * k * uu + uu          # |(side + k up, up)|²
        scale = np.sqrt(n / np.maximum(sheared, 1e-24))
        rows = (stored * stored).sum(axis=1)[None, :]
        d = np.maximum(rows + scale * scale * sheared - 2.0 * scale * (a_s + k * a_u + a_up_up), 0.0) / n
        return d[0] if f.ndim == 1 else d


FEATURES: Registry[Features] = Registry("movement features", "sbd.movement_features",
                                        {"grid": GridFeatures(), "strokes": StrokeFeatures()})
DEFAULT_FEATURES = "strokes"
