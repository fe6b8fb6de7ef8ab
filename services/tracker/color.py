"""``sbd run tracker --source color --camera 0|FILE|URL --markers head:HSV,neck:HSV,... --entity demonstrator``.

Coloured body markers (seed 004: head, neck, shoulder, elbow, wrist) → ``{t, points: {name: [x, y, z]}}``, ``t``
the frame's capture time. With ``--calibration``: on ``points/<entity>``, each point on the calibrated plane in
metres ``[x, y, 0]``. Without one: on ``pixels/<entity>``, each point its pixel ``[x, y, 0]`` (x right, y down) —
``points`` is in metres, so image coordinates have a channel of their own (docs/WIRE.md §3.3). A marker not seen in
a frame is left out of that frame's message; a frame with none is not published. HSV syntax: ``color_detect`` and
docs/TRACKERS.md.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from common.config import ConfigError, option
from services.tracker.camera import Frame
from services.tracker.camera_tracker import CameraOptions, CameraTracker
from services.tracker.color_detect import HsvRangeError, detect_colors, parse_color_markers


@dataclass
class ColorOptions(CameraOptions):
    entity: str = option("demonstrator", "entity: publishes points/<entity> (pixels/<entity> without a calibration)",
                         id=True)
    markers: list[str] = option([], "body markers NAME:H0-H1/S0-S1/V0-V1 (OpenCV HSV: hue 0-179, s, v 0-255; "
                                    "H0 > H1 wraps around red; * for a whole span), e.g. head:170-10/120-255/70-255",
                                metavar="NAME:HSV,...")
    min_area: int = option(20, "px: smaller blobs are not markers", ge=1)

    def validate(self) -> None:
        super().validate()
        if not self.markers:
            raise ConfigError("option 'markers': give each marker's colour, e.g. --markers head:170-10/120-255/70-255 "
                              "(sample one with: sbd calibrate color)")
        try:
            parse_color_markers(self.markers)
        except HsvRangeError as exc:
            raise ConfigError(f"option 'markers': {exc}") from None


class ColorTracker(CameraTracker):
    """Coloured blobs → ``points/<entity>``."""

    Options = ColorOptions

    def __init__(self, options: ColorOptions) -> None:
        super().__init__(options)
        self.ranges = parse_color_markers(options.markers)
        self.seen = {name: 0 for name in self.ranges}
        self.missing: list[str] = list(self.ranges)

    def default_id(self) -> str:
        return self.options.entity

    @property
    def channel(self) -> str:
        """``points`` (metres) with a calibration, else ``pixels``: never pixels on a channel in metres."""
        return "points" if self.calibration is not None else "pixels"

    def setup_outputs(self) -> None:
        self.pub = self.publisher(self.channel, self.options.entity)

    def process(self, frame: Frame) -> bool:
        found = detect_colors(frame.image, self.ranges, self.options.min_area)
        self.missing = [n for n in self.ranges if n not in found]
        for name in found:
            self.seen[name] += 1
        if not found:
            return False
        names = list(found)
        px = np.array([found[n] for n in names], dtype=np.float64)
        if self.calibration is not None:
            px = self.calibration.image_to_floor(px)
        points = {n: [float(p[0]), float(p[1]), 0.0] for n, p in zip(names, px) if np.all(np.isfinite(p))}
        if not points:
            return False
        self.pub.put({"t": frame.t, "points": points})
        return True

    def status(self) -> dict:
        return {**self.camera_status(), "entity": self.options.entity, "channel": self.channel,
                "units": "m" if self.calibration is not None else "px", "seen": dict(self.seen),
                "missing": self.missing}
