"""A hand in an image, in metres: the pinhole camera, the two depth modes, and the ``marker`` backend's detection
of a coloured glove or wristband (seed 003, PRESS; docs/HANDS.md §2).

Depth (PRESS measured 4.7 cm RMSE with a fixed depth, 5.9 cm with an estimated one; both are offered):
- ``fixed``: the hand is taken to move in a plane ``fixed_depth`` m in front of the camera;
- ``estimated``: from the hand's apparent size, ``depth = f · hand_size / size_px`` (a pinhole camera).

The camera frame is docs/WIRE.md §10's: x right, y up, z toward the camera (a point in front has z < 0).
Pixels: x right, y down, the centre of the top-left pixel at (0, 0), as in ``color_detect``.

The marker is found as ``color_detect`` finds body markers (HSV range, opening, largest blob), then:
- its *palm*: the largest circle inside the blob (a distance transform's maximum), whose diameter is the
  hand's size in pixels, and whose centre — the centroid of the pixels at least ``CORE`` of that radius from
  the edge — is the hand's position. The palm's nearest edge is not where the fingers are, so neither moves
  when the fingers open or close;
- closed or open: by a second colour ``patch`` (on the fingers or palm: hidden in a fist) whose area falls
  under ``patch_ratio`` of the hand's, or, without one, by the blob's area against its convex hull's
  (*solidity*: a fist is nearly convex, spread fingers are not).

No Zenoh here (docs/CONVENTIONS.md).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import cv2
import numpy as np

from services.tracker.color_detect import HsvRange

CORE = 0.85  # the palm centre: pixels at least this fraction of the largest inscribed radius inside (our
#              choice: at 0.5 the open fingers pulled the centroid 3 px toward them, at 0.85 under 1 px)
_KERNEL = np.ones((3, 3), np.uint8)


class HandConfigError(ValueError):
    """A bad camera model or detector setting; the message names it."""


@dataclass(frozen=True)
class Pinhole:
    """A pinhole camera (px): focal lengths and principal point. Distortion is left to the image."""

    fx: float
    fy: float
    cx: float
    cy: float

    @classmethod
    def from_fov(cls, size: tuple[int, int], fov_deg: float) -> "Pinhole":
        """A camera of horizontal field of view ``fov_deg`` and square pixels, centred (an uncalibrated webcam)."""
        w, h = size
        f = (w / 2) / math.tan(math.radians(fov_deg) / 2)
        return cls(f, f, (w - 1) / 2, (h - 1) / 2)

    @classmethod
    def from_matrix(cls, matrix: Any) -> "Pinhole":
        """From a 3×3 camera matrix (``camera_matrix`` of an intrinsics file, docs/TRACKERS.md)."""
        try:
            k = np.asarray(matrix, dtype=np.float64).reshape(3, 3)
        except (TypeError, ValueError):
            raise HandConfigError("camera_matrix: expected 3x3 numbers") from None
        if not (np.all(np.isfinite(k)) and k[0, 0] > 0 and k[1, 1] > 0):
            raise HandConfigError("camera_matrix: focal lengths must be positive and finite")
        return cls(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2]))

    def back_project(self, u: float, v: float, depth: float) -> list[float]:
        """The camera-frame point (m) of pixel (u, v) at ``depth`` m in front of the camera."""
        return [(u - self.cx) * depth / self.fx, -(v - self.cy) * depth / self.fy, -depth]

    def project(self, point: Sequence[float]) -> tuple[float, float]:
        """The pixel of a camera-frame point (m) in front of the camera (z < 0)."""
        x, y, z = point
        depth = -z
        return self.cx + self.fx * x / depth, self.cy - self.fy * y / depth


@dataclass(frozen=True)
class DepthModel:
    """How deep the hand is: ``fixed`` at ``fixed_depth`` m, or ``estimated`` from its size in pixels."""

    mode: str = "fixed"
    fixed_depth: float = 0.6     # m; our choice (a person at a desk webcam)
    hand_size: float = 0.08      # m; the marker's palm diameter (a hand is ~8 cm across the palm)
    min_depth: float = 0.1       # m: a nearer estimate is noise (a blob too big to be a hand at arm's length)
    max_depth: float = 5.0

    def depth(self, camera: Pinhole, size_px: float) -> float:
        """Depth (m) of a hand whose size (the same measure as ``hand_size``) is ``size_px`` pixels."""
        if self.mode == "fixed":
            return self.fixed_depth
        if not size_px > 0:
            return float("nan")
        z = (camera.fx + camera.fy) / 2 * self.hand_size / size_px
        return min(self.max_depth, max(self.min_depth, z))


@dataclass
class MarkerHand:
    """One frame's marker detection (pixels)."""

    u: float              # palm centre, px
    v: float
    size_px: float        # palm's inscribed diameter, px
    area: int             # the hand blob's area, px
    solidity: float       # blob area / convex hull area
    patch_area: int       # the patch colour's pixels on or beside the hand (0 without a patch)
    closed: bool


@dataclass(frozen=True)
class MarkerSettings:
    hand: HsvRange
    patch: HsvRange | None = None
    closed_by: str = "auto"       # auto (patch when there is one, else shape) | patch | shape
    min_area: int = 150           # px
    solidity: float = 0.85        # shape: closed at or above this solidity (our choice: a disc is ~0.98, five
    #                               spread fingers bring it to ~0.6-0.75)
    patch_ratio: float = 0.03     # patch: open while the patch covers at least this fraction of the hand's area

    def __post_init__(self) -> None:
        if self.closed_by not in ("auto", "patch", "shape"):
            raise HandConfigError(f"closed_by: expected auto, patch or shape, got {self.closed_by!r}")
        if self.closed_by == "patch" and self.patch is None:
            raise HandConfigError("closed_by: 'patch' needs a patch colour")

    @property
    def by_patch(self) -> bool:
        return self.closed_by == "patch" or (self.closed_by == "auto" and self.patch is not None)


def _palm(mask: np.ndarray) -> tuple[float, float, float] | None:
    """(u, v, inscribed diameter) of the palm of a one-blob mask (see the module's docstring)."""
    dist = cv2.distanceTransform(mask, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    r_max = float(dist.max())
    if r_max <= 1.0:
        return None
    ys, xs = np.nonzero(dist >= CORE * r_max)
    # the largest inscribed circle's radius does not change when the fingers open (they are not where the
    # palm's nearest edge is): ~1% under the drawn radius on synthetic frames, which hand_size calibrates away
    return float(xs.mean()), float(ys.mean()), 2 * r_max


def detect_marker_hand(image_bgr: np.ndarray, settings: MarkerSettings) -> MarkerHand | None:
    """The hand in one BGR frame, or None when no blob of the hand's colour is ``min_area`` or larger."""
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
    mask = cv2.morphologyEx(settings.hand.mask(hsv), cv2.MORPH_OPEN, _KERNEL)
    patch_mask = None
    if settings.patch is not None:
        patch_mask = cv2.morphologyEx(settings.patch.mask(hsv), cv2.MORPH_OPEN, _KERNEL)
        # a patch on the glove is part of the hand: the hand's blob is the union, so the patch leaves no hole
        mask = cv2.bitwise_or(mask, patch_mask)
    # the largest outer contour is the hand (findContours is several times cheaper than labelling every
    # component of the frame); filled, so a hole (a patch not seen, a reflection) is still hand
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        return None
    contour = max(contours, key=cv2.contourArea)
    x, y, w, h = cv2.boundingRect(contour)
    one = np.zeros((h + 2, w + 2), np.uint8)  # the blob alone, with a border so the edge counts as outside
    cv2.drawContours(one, [contour], 0, 255, cv2.FILLED, offset=(1 - x, 1 - y))
    area = int(np.count_nonzero(one))
    if area < settings.min_area:
        return None
    palm = _palm(one)
    if palm is None:
        return None
    u, v, size = palm[0] + x - 1, palm[1] + y - 1, palm[2]
    solidity = min(1.0, cv2.contourArea(contour) / max(cv2.contourArea(cv2.convexHull(contour)), 1.0))
    patch_area = 0
    if patch_mask is not None:
        patch_area = int(np.count_nonzero(cv2.bitwise_and(patch_mask[y:y + h, x:x + w], one[1:-1, 1:-1])))
    if settings.by_patch:
        closed = patch_area < settings.patch_ratio * area
    else:
        closed = solidity >= settings.solidity
    return MarkerHand(u, v, size, area, solidity, patch_area, closed)
