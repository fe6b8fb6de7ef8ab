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
        """(m,) distances of the features ``f`` from each row of ``stored`` ((m, size))."""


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
        return ((stored - f) ** 2).sum(axis=1)


#: the largest slant removed before comparing two paths: a shear of the sideways axis by up to 0.5 times the
#: height (27° from upright either way; ours: handwriting slants vary by about ±20° between writers)
MAX_SHEAR = 0.5


class StrokeFeatures:
    """The path in stroke order: ``n`` points by arc length in the frontal plane, centred on their mean and
    scaled to a unit RMS radius, flattened (sideways, up; point by point). Distance: the mean squared distance
    between corresponding points once the new path is sheared (its sideways axis by ``k`` times its height, ``k``
    the least-squares fit clipped to ``±max_shear``) onto the stored one — a slant, which a writer changes
    freely, is not a different movement; a rotation, a mirror image or the strokes taken in another order are.

    Threshold (measured on ``sbd bench imitation``, docs/IMITATION.md §4): an eighth of the median
    nearest-neighbour distance between the stored movements; 0.1 under three (the points a third of the
    letter's radius apart, RMS). Repeats of a letter came within 0.04 of that median, new letters from 0.42."""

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
        return (p / max(radius, 1e-12)).ravel()

    def distances(self, stored: np.ndarray, f: np.ndarray) -> np.ndarray:
        a = stored.reshape(len(stored), self.n, 2)
        b = f.reshape(self.n, 2)
        side, up = b[:, 0], b[:, 1]
        # the shear k minimising |a_side - (b_side + k b_up)|², per stored movement, in closed form; the sheared
        # path is scaled back to a unit radius (a shear stretches it)
        k = ((a[:, :, 0] - side) @ up) / max(float(up @ up), 1e-12)
        k = np.clip(k, -self.max_shear, self.max_shear)
        sheared_side = side + k[:, None] * up                     # (m, n); centred still: up has zero mean
        radius = np.sqrt(((sheared_side ** 2).sum(axis=1) + float(up @ up)) / self.n)
        scale = 1.0 / np.maximum(radius, 1e-12)
        d_side = a[:, :, 0] - sheared_side * scale[:, None]
        d_up = a[:, :, 1] - up[None, :] * scale[:, None]
        return ((d_side ** 2).sum(axis=1) + (d_up ** 2).sum(axis=1)) / self.n


FEATURES: Registry[Features] = Registry("movement features", "sbd.movement_features",
                                        {"grid": GridFeatures(), "strokes": StrokeFeatures()})
DEFAULT_FEATURES = "strokes"
