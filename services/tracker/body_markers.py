"""``sbd run tracker --source color --body head,neck,shoulder,elbow,wrist --calibration FILE --camera 0|FILE
[--markers NAME:HSV,...] --entity demonstrator``: a demonstrator's body markers (seed 004) → ``points/<entity>``
in metres (docs/IMITATION.md §1).

The colour tracker (``color.py``) with a body: each named part of the body is one coloured marker, its colour
``--markers`` gives or, by default, the one ``DEFAULT_HSV`` names (red head, yellow neck, green shoulder, blue
elbow, magenta wrist: the simulated demonstrator's, ``body_synthetic``). A body is published in metres only:
``--body`` needs a ``--calibration`` of the plane the person moves in (a vertical board where they stand, its
reference points given x to the camera's right, y up), and each point is ``[x, y, 0]`` on it. A marker not seen
in a frame is left out of that frame's message, never guessed; status ``body_lost`` counts, per part, the frames
it was missing from. Without ``--body`` this is the colour tracker as it was.

Each body marker is looked for first in a window around where it was in the last frame (``--window`` px a side;
``track_markers``), then, if not there, in the whole frame: a body's markers move a few pixels a frame, and five
small windows cost a tenth of five searches of the whole frame (the frame-to-command latency, docs/IMITATION.md
§6). A window finds the blob nearest the marker's track, where the whole frame would find the largest.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.config import ConfigError, option
from services.tracker.camera import Frame
from services.tracker.color import ColorOptions, ColorTracker
from services.tracker.color_detect import HsvRange, HsvRangeError, detect_colors, parse_color_markers

#: the parts of a demonstrator's body that wear a marker (seed 004), the names the correspondence reads
#: (docs/IMITATION.md §1)
BODY_PARTS = ("head", "neck", "shoulder", "elbow", "wrist")
#: each part's marker colour by default (OpenCV HSV; body_synthetic.MARKER_BGR draws them)
DEFAULT_HSV = {"head": "170-10/120-255/70-255", "neck": "20-40/120-255/70-255", "shoulder": "45-75/120-255/70-255",
               "elbow": "95-120/120-255/70-255", "wrist": "140-165/120-255/70-255"}


@dataclass
class BodyColorOptions(ColorOptions):
    body: list[str] = option([], "body parts that wear a marker (seed 004: head,neck,shoulder,elbow,wrist): "
                                 "publishes them in metres on points/<entity> (needs --calibration); a part "
                                 "without --markers takes its default colour", metavar="PART,...")
    window: int = option(64, "px: the side of the window a body marker is first looked for in, around where it "
                             "was (0: the whole frame every time)", ge=0)

    def validate(self) -> None:
        if self.body:
            unknown = [p for p in self.body if p not in BODY_PARTS]
            if unknown:
                raise ConfigError(f"option 'body': unknown part {unknown[0]!r}; parts: {', '.join(BODY_PARTS)}")
            if len(set(self.body)) != len(self.body):
                raise ConfigError(f"option 'body': a part is given twice in {','.join(self.body)}")
            if not self.calibration:
                raise ConfigError("option 'calibration': --body publishes metres: give the calibration of the "
                                  "plane the person moves in (sbd calibrate camera)")
            try:
                given = parse_color_markers(self.markers)
            except HsvRangeError as exc:
                raise ConfigError(f"option 'markers': {exc}") from None
            extra = [n for n in given if n not in self.body]
            if extra:
                raise ConfigError(f"option 'markers': {extra[0]!r} is not a part of --body {','.join(self.body)}")
            self.markers = [*self.markers, *(f"{p}:{DEFAULT_HSV[p]}" for p in self.body if p not in given)]
        super().validate()


def track_markers(image: np.ndarray, ranges: dict[str, HsvRange], last: dict[str, tuple[float, float]],
                  window: int, min_area: int = 20) -> dict[str, tuple[float, float]]:
    """Each marker's blob centroid (px), looked for in the ``window``-px square around its ``last`` position
    first, then in the whole frame; markers found nowhere are left out. A window's blob counts when its centroid
    is at least a quarter window from the window's edges (a marker up to that radius is then whole in it)."""
    found: dict[str, tuple[float, float]] = {}
    h, w = image.shape[:2]
    half, margin = window // 2, window // 4
    for name, r in ranges.items():
        at = last.get(name)
        if at is None or window <= 0:
            continue
        x0, y0 = max(0, int(at[0]) - half), max(0, int(at[1]) - half)
        x1, y1 = min(w, int(at[0]) + half + 1), min(h, int(at[1]) + half + 1)
        if x1 - x0 < 3 or y1 - y0 < 3:
            continue
        hit = detect_colors(image[y0:y1, x0:x1], {name: r}, min_area).get(name)
        # a centroid near the window's edge may be of a blob the edge cuts: the whole frame decides then
        if hit is not None and margin <= hit[0] <= x1 - x0 - 1 - margin and margin <= hit[1] <= y1 - y0 - 1 - margin:
            found[name] = (hit[0] + x0, hit[1] + y0)
    rest = {n: r for n, r in ranges.items() if n not in found}
    if rest:
        found.update(detect_colors(image, rest, min_area))
    return found


class BodyColorTracker(ColorTracker):
    """Coloured blobs → ``points/<entity>``; with ``--body``, a demonstrator's body markers in metres."""

    Options = BodyColorOptions

    def __init__(self, options: BodyColorOptions) -> None:
        super().__init__(options)
        self.body_lost = {p: 0 for p in options.body}
        self.last: dict[str, tuple[float, float]] = {}

    def process(self, frame: Frame) -> bool:
        if not self.options.body:
            return super().process(frame)
        found = track_markers(frame.image, self.ranges, self.last, self.options.window, self.options.min_area)
        self.last = found
        self.missing = [n for n in self.ranges if n not in found]
        published = False
        if found:
            assert self.calibration is not None  # --body requires one
            names = list(found)
            plane = self.calibration.image_to_floor(np.array([found[n] for n in names], dtype=np.float64))
            points = {n: [float(p[0]), float(p[1]), 0.0] for n, p in zip(names, plane) if np.all(np.isfinite(p))}
            for name in points:
                self.seen[name] += 1
            if points:
                self.pub.put({"t": frame.t, "points": points})
                published = True
        for part in self.missing:
            if part in self.body_lost:
                self.body_lost[part] += 1
        return published

    def status(self) -> dict:
        out = super().status()
        if self.options.body:
            out.update({"body": list(self.options.body), "body_lost": dict(self.body_lost)})
        return out
