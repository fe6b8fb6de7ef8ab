"""ArUco markers → floor poses: the detector, the ``--markers`` syntax, and one marker's pose on the floor.

Conventions (docs/TRACKERS.md):

- A marker's position is its centre: the four detected corners are mapped to the floor first and averaged there
  (the mean of a square's corners is its centre once perspective is removed).
- A marker's heading is the direction its *top edge* faces (the top of the printed marker image): stick it on a
  robot with its top toward the robot's front, on a shoe with its top toward the toes. Measured on the floor from
  the top-minus-bottom and the right-minus-left edge midpoints together (the right edge vector turned by ±90°,
  the sign from the handedness of the mapping, so a mirrored floor frame still works).

No Zenoh here (docs/CONVENTIONS.md).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

import cv2
import numpy as np

from common.keys import InvalidIdError, check_id
from services.tracker.floor import Calibration

DICTIONARIES = tuple(sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_")))
REFINEMENTS = {"none": cv2.aruco.CORNER_REFINE_NONE, "subpix": cv2.aruco.CORNER_REFINE_SUBPIX,
               "contour": cv2.aruco.CORNER_REFINE_CONTOUR, "apriltag": cv2.aruco.CORNER_REFINE_APRILTAG}
DEFAULT_DICTIONARY = "DICT_4X4_50"  # our choice: 4×4 bits, 50 ids (large cells, read from far away)
DEFAULT_REFINE = "contour"  # corner refinement: the most accurate on synthetic JPEG frames (sbd bench tracker)

_SPEC = re.compile(r"^(?P<ids>\d+(?:\+\d+)?):(?P<entity>[^@]+)(?:@(?P<height>[-+0-9.eE]+))?$")


class MarkerSpecError(ValueError):
    """A bad ``--markers`` item; the message names it."""


@dataclass(frozen=True)
class MarkerSpec:
    """One tracked entity: one marker (heading from its orientation) or two (a person's shoes: left+right;
    the midpoint, heading from motion)."""

    entity: str
    ids: tuple[int, ...]
    height: float = 0.0  # m above the floor plane (needs an intrinsics calibration when not 0)


def parse_markers(items: list[str], dictionary_size: int | None = None) -> list[MarkerSpec]:
    """``["7:person", "12:robot1@0.3", "7+8:person"]`` → specs. ``ID:ENTITY`` one marker; ``L+R:ENTITY`` two
    (left shoe, right shoe); ``@H`` the markers' height above the floor in metres."""
    specs: list[MarkerSpec] = []
    used: dict[int, str] = {}
    for item in items:
        m = _SPEC.match(item.strip())
        if m is None:
            raise MarkerSpecError(f"marker {item!r}: expected ID:ENTITY, ID+ID:ENTITY or ID:ENTITY@HEIGHT "
                                  f"(e.g. 7:person, 7+8:person, 12:robot1@0.3)")
        ids = tuple(int(v) for v in m["ids"].split("+"))
        try:
            entity = check_id(m["entity"], "entity")
        except InvalidIdError as exc:
            raise MarkerSpecError(f"marker {item!r}: {exc}") from None
        height = 0.0
        if m["height"] is not None:
            try:
                height = float(m["height"])
            except ValueError:
                raise MarkerSpecError(f"marker {item!r}: height {m['height']!r} is not a number") from None
            if not math.isfinite(height):
                raise MarkerSpecError(f"marker {item!r}: height must be finite")
        if len(set(ids)) != len(ids):
            raise MarkerSpecError(f"marker {item!r}: the same id twice")
        for i in ids:
            if dictionary_size is not None and i >= dictionary_size:
                raise MarkerSpecError(f"marker {item!r}: id {i} is not in the dictionary (ids 0-{dictionary_size - 1})")
            if i in used:
                raise MarkerSpecError(f"marker {item!r}: id {i} is already {used[i]!r}")
            used[i] = entity
        if any(s.entity == entity for s in specs):
            raise MarkerSpecError(f"marker {item!r}: entity {entity!r} is given twice")
        specs.append(MarkerSpec(entity, ids, height))
    return specs


def get_dictionary(name: str) -> cv2.aruco.Dictionary:
    if name not in DICTIONARIES:
        raise ValueError(f"unknown ArUco dictionary {name!r}; known: {', '.join(DICTIONARIES)}")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, name))


def dictionary_size(name: str) -> int:
    return int(get_dictionary(name).bytesList.shape[0])


def make_detector(dictionary: str = DEFAULT_DICTIONARY, refine: str = DEFAULT_REFINE) -> cv2.aruco.ArucoDetector:
    """An ``ArucoDetector`` for ``dictionary`` with corner refinement ``refine`` (none|subpix|contour|apriltag)."""
    if refine not in REFINEMENTS:
        raise ValueError(f"unknown corner refinement {refine!r}; known: {', '.join(REFINEMENTS)}")
    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = REFINEMENTS[refine]
    return cv2.aruco.ArucoDetector(get_dictionary(dictionary), params)


def detect(detector: cv2.aruco.ArucoDetector, image: np.ndarray) -> dict[int, np.ndarray]:
    """Markers in ``image`` (BGR or grey): id → corners ``(4, 2)`` px in the marker's own order (top-left,
    top-right, bottom-right, bottom-left). An id seen more than once in the frame is ambiguous and left out."""
    grey = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    corners, ids, _ = detector.detectMarkers(grey)
    out: dict[int, np.ndarray] = {}
    if ids is None:
        return out
    seen: dict[int, int] = {}
    for c, i in zip(corners, ids.reshape(-1)):
        seen[int(i)] = seen.get(int(i), 0) + 1
        out[int(i)] = np.asarray(c, dtype=np.float64).reshape(4, 2)
    for i, n in seen.items():
        if n > 1:
            del out[i]
    return out


def quad_centre(corners: np.ndarray) -> np.ndarray:
    """The image of a square's centre: where the diagonals of its four corners cross (perspective-correct)."""
    p0, p1, p2, p3 = np.asarray(corners, dtype=np.float64).reshape(4, 2)
    d1, d2 = p2 - p0, p3 - p1
    den = d1[0] * d2[1] - d1[1] * d2[0]
    if abs(den) < 1e-12:
        return (p0 + p1 + p2 + p3) / 4
    s = ((p1[0] - p0[0]) * d2[1] - (p1[1] - p0[1]) * d2[0]) / den
    return p0 + s * d1


def heading_from_corners(floor_corners: np.ndarray) -> float:
    """The direction (rad, CCW from +x) a marker's top edge faces, from its corners on the floor."""
    c0, c1, c2, c3 = np.asarray(floor_corners, dtype=np.float64).reshape(4, 2)
    up = (c0 + c1 - c2 - c3) / 2
    right = (c1 + c2 - c0 - c3) / 2
    sign = 1.0 if right[0] * up[1] - right[1] * up[0] > 0 else -1.0  # cross(right, up) > 0: not mirrored
    # up ≈ right turned by +90° (not mirrored) or -90° (mirrored)
    turned = np.array([-sign * right[1], sign * right[0]])
    v = up + turned
    return math.atan2(v[1], v[0])


def marker_pose(corners: np.ndarray, calibration: Calibration, height: float = 0.0) -> tuple[float, float, float]:
    """A marker's floor pose ``(x, y, theta)`` from its image corners."""
    floor = calibration.image_to_floor(corners, height)
    if not np.all(np.isfinite(floor)):
        raise ValueError("marker corners do not map onto the floor")
    centre = floor.mean(axis=0)
    return float(centre[0]), float(centre[1]), heading_from_corners(floor)
