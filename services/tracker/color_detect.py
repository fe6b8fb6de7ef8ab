"""Coloured-blob body markers (seed 004: head, neck, shoulder, elbow, wrist in distinct colours): the HSV range
syntax, blob detection, and sampling a range from an image region.

HSV ranges are in OpenCV's 8-bit units: hue 0-179 (degrees / 2), saturation and value 0-255. The syntax of one
range is ``H0-H1/S0-S1/V0-V1`` (inclusive), e.g. ``0-10/120-255/70-255``; a component may be ``*`` (its whole
span). A hue range with ``H0 > H1`` wraps around red: ``170-10`` is 170..179 and 0..10. A marker is
``NAME:RANGE``, e.g. ``head:170-10/120-255/70-255``.

A marker's position is the centroid (sub-pixel) of the largest connected blob of pixels in its range, after a
3×3 morphological opening that removes speckle; blobs under ``min_area`` pixels are not markers. Pixel
coordinates: x to the right, y down, the centre of the top-left pixel at (0, 0).

No Zenoh here (docs/CONVENTIONS.md).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import cv2
import numpy as np

from common.keys import InvalidIdError, check_id

H_MAX, SV_MAX = 179, 255
_PART = re.compile(r"^\s*(?:(\*)|(\d+)\s*-\s*(\d+))\s*$")


class HsvRangeError(ValueError):
    """A bad HSV range or colour marker; the message names it."""


@dataclass(frozen=True)
class HsvRange:
    """An inclusive HSV box in OpenCV units; ``h0 > h1`` wraps around 179 → 0."""

    h0: int
    h1: int
    s0: int
    s1: int
    v0: int
    v1: int

    @property
    def wraps(self) -> bool:
        return self.h0 > self.h1

    def contains(self, h: int, s: int, v: int) -> bool:
        in_h = (self.h0 <= h <= self.h1) if not self.wraps else (h >= self.h0 or h <= self.h1)
        return in_h and self.s0 <= s <= self.s1 and self.v0 <= v <= self.v1

    def mask(self, hsv: np.ndarray) -> np.ndarray:
        """uint8 mask (255 inside) of an HSV image (``cv2.COLOR_BGR2HSV``)."""
        if not self.wraps:
            return cv2.inRange(hsv, (self.h0, self.s0, self.v0), (self.h1, self.s1, self.v1))
        low = cv2.inRange(hsv, (0, self.s0, self.v0), (self.h1, self.s1, self.v1))
        high = cv2.inRange(hsv, (self.h0, self.s0, self.v0), (H_MAX, self.s1, self.v1))
        return cv2.bitwise_or(low, high)

    def __str__(self) -> str:
        return f"{self.h0}-{self.h1}/{self.s0}-{self.s1}/{self.v0}-{self.v1}"


def parse_hsv_range(text: str, what: str = "range") -> HsvRange:
    """``"H0-H1/S0-S1/V0-V1"`` (``*`` for a whole component) → ``HsvRange``."""
    parts = text.split("/")
    if len(parts) != 3:
        raise HsvRangeError(f"{what} {text!r}: expected H0-H1/S0-S1/V0-V1 (e.g. 170-10/120-255/70-255)")
    values = []
    for part, name, top in zip(parts, "hsv", (H_MAX, SV_MAX, SV_MAX)):
        m = _PART.match(part)
        if m is None:
            raise HsvRangeError(f"{what} {text!r}: {name} range {part!r}: expected LOW-HIGH or *")
        lo, hi = (0, top) if m[1] else (int(m[2]), int(m[3]))
        if lo > top or hi > top:
            raise HsvRangeError(f"{what} {text!r}: {name} range {part!r}: values go from 0 to {top}")
        if name != "h" and lo > hi:
            raise HsvRangeError(f"{what} {text!r}: {name} range {part!r}: low > high (only hue wraps)")
        values += [lo, hi]
    return HsvRange(*values)


def parse_color_markers(items: list[str]) -> dict[str, HsvRange]:
    """``["head:170-10/120-255/70-255", ...]`` → ``{"head": HsvRange, ...}`` (names are ids, once each)."""
    out: dict[str, HsvRange] = {}
    for item in items:
        name, sep, spec = item.partition(":")
        if not sep:
            raise HsvRangeError(f"marker {item!r}: expected NAME:H0-H1/S0-S1/V0-V1")
        name = name.strip()
        try:
            check_id(name, "marker name")
        except InvalidIdError as exc:
            raise HsvRangeError(f"marker {item!r}: {exc}") from None
        if name in out:
            raise HsvRangeError(f"marker {item!r}: {name!r} is given twice")
        out[name] = parse_hsv_range(spec, f"marker {name!r}")
    return out


def find_blob(mask: np.ndarray, min_area: int = 20) -> tuple[float, float, int] | None:
    """``(x, y, area)`` of the largest 8-connected blob of ``mask`` (its pixel centroid), or None."""
    n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if n <= 1:
        return None
    areas = stats[1:, cv2.CC_STAT_AREA]
    k = int(np.argmax(areas))
    if areas[k] < min_area:
        return None
    cx, cy = centroids[k + 1]
    return float(cx), float(cy), int(areas[k])


_KERNEL = np.ones((3, 3), np.uint8)


def detect_colors(image_bgr: np.ndarray, ranges: dict[str, HsvRange], min_area: int = 20) \
        -> dict[str, tuple[float, float]]:
    """Each marker's blob centroid in pixels; markers not seen are left out."""
    hsv = cv2.cvtColor(image_bgr, cv2.COLOR_BGR2HSV)
    out = {}
    for name, r in ranges.items():
        mask = cv2.morphologyEx(r.mask(hsv), cv2.MORPH_OPEN, _KERNEL)
        blob = find_blob(mask, min_area)
        if blob is not None:
            out[name] = (blob[0], blob[1])
    return out


def sample_range(hsv_pixels: np.ndarray, trim: float = 0.02, margin: tuple[int, int, int] = (4, 30, 30)) -> HsvRange:
    """The HSV range of a marker from pixels of it (``(N, 3)`` or an HSV image region): the ``trim``..``1-trim``
    quantiles of each component (hue taken around its circular mean, so red that wraps works), widened by
    ``margin`` (h, s, v) and clipped to the valid spans."""
    px = np.asarray(hsv_pixels).reshape(-1, 3).astype(np.float64)
    if len(px) == 0:
        raise HsvRangeError("region: no pixels")
    if not 0 <= trim < 0.5:
        raise HsvRangeError("trim: must be in [0, 0.5)")
    ang = px[:, 0] * (2 * math.pi / (H_MAX + 1))
    mean = math.atan2(np.sin(ang).mean(), np.cos(ang).mean()) * (H_MAX + 1) / (2 * math.pi)
    dev = (px[:, 0] - mean + (H_MAX + 1) / 2) % (H_MAX + 1) - (H_MAX + 1) / 2
    lo_d, hi_d = np.quantile(dev, [trim, 1 - trim])
    width = hi_d - lo_d + 2 * margin[0]
    if width >= H_MAX:
        h0, h1 = 0, H_MAX
    else:
        h0 = int(math.floor(mean + lo_d - margin[0])) % (H_MAX + 1)
        h1 = int(math.ceil(mean + hi_d + margin[0])) % (H_MAX + 1)
    (s_lo, s_hi), (v_lo, v_hi) = (np.quantile(px[:, k], [trim, 1 - trim]) for k in (1, 2))
    clip = lambda v: int(min(SV_MAX, max(0, v)))  # noqa: E731
    return HsvRange(h0, h1, clip(math.floor(s_lo - margin[1])), clip(math.ceil(s_hi + margin[1])),
                    clip(math.floor(v_lo - margin[2])), clip(math.ceil(v_hi + margin[2])))
