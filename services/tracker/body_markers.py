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
"""
from __future__ import annotations

from dataclasses import dataclass

from common.config import ConfigError, option
from services.tracker.color import ColorOptions, ColorTracker
from services.tracker.color_detect import HsvRangeError, parse_color_markers
from services.tracker.camera import Frame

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


class BodyColorTracker(ColorTracker):
    """Coloured blobs → ``points/<entity>``; with ``--body``, a demonstrator's body markers in metres."""

    Options = BodyColorOptions

    def __init__(self, options: BodyColorOptions) -> None:
        super().__init__(options)
        self.body_lost = {p: 0 for p in options.body}

    def process(self, frame: Frame) -> bool:
        published = super().process(frame)
        for part in self.missing:
            if part in self.body_lost:
                self.body_lost[part] += 1
        return published

    def status(self) -> dict:
        out = super().status()
        if self.options.body:
            out.update({"body": list(self.options.body), "body_lost": dict(self.body_lost)})
        return out
