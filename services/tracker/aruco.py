"""``sbd run tracker --source aruco --camera 0|FILE|URL --markers 7+8:person,12:robot1 --calibration FILE``, or
for one entity ``--markers 12 --entity robot1`` (docs/WIRE.md §6.2: every tracker source takes ``--entity``).

People and robots wearing ArUco markers, seen by one camera, become ``pose/<entity>`` on the floor (docs/WIRE.md §3.1),
stamped with the frame's capture time. One marker: its centre and the direction its top edge faces; two markers
(``L+R``, a person's shoes): their midpoint, heading from the person's motion. A marker missing for up to
``--max-gap`` seconds is predicted; after that nothing is published for it until it is seen again.
See docs/TRACKERS.md.
"""
from __future__ import annotations

from dataclasses import dataclass

from common.config import ConfigError, option
from services.tracker.aruco_detect import (DEFAULT_DICTIONARY, DEFAULT_REFINE, DICTIONARIES, REFINEMENTS,
                                           MarkerSpecError, detect, dictionary_size, make_detector, marker_pose,
                                           parse_markers)
from services.tracker.camera import Frame
from services.tracker.camera_tracker import CameraOptions, CameraTracker
from services.tracker.tracking import EntityTrack, TrackConfig

DEFAULTS = TrackConfig()


@dataclass
class ArucoOptions(CameraOptions):
    markers: list[str] = option([], "who wears which markers: ID:ENTITY, L+R:ENTITY (a person's two shoes), "
                                    "ID:ENTITY@HEIGHT (m above the floor), e.g. 7+8:person,12:robot1",
                                metavar="SPEC,...")
    entity: str | None = option(None, "entity of the --markers items that name none (ID, L+R, ID@HEIGHT)", id=True)
    dictionary: str = option(DEFAULT_DICTIONARY, "ArUco dictionary", choices=DICTIONARIES, metavar="DICT_...")
    refine: str = option(DEFAULT_REFINE, "corner refinement (contour: the most accurate heading, "
                                    "docs/TRACKERS.md)", choices=tuple(REFINEMENTS))
    max_gap: float = option(DEFAULTS.max_gap, "s a missing marker is predicted before it counts as lost "
                                              "(0: never predicted)")
    heading_window: float = option(DEFAULTS.heading_window, "s of a person's motion their heading is measured over")
    heading_min_distance: float = option(DEFAULTS.heading_min_distance,
                                         "m a person must move within the window to update their heading")

    def validate(self) -> None:
        super().validate()
        if not self.markers:
            raise ConfigError("option 'markers': say who wears which marker, e.g. --markers 7+8:person,12:robot1")
        try:
            parse_markers(self.marker_items(), dictionary_size(self.dictionary))
        except MarkerSpecError as exc:
            raise ConfigError(f"option 'markers': {exc}") from None
        if not self.calibration:
            raise ConfigError("option 'calibration': the aruco tracker needs a floor calibration "
                              "(make one with: sbd calibrate camera)")
        try:
            self.track_config().validate()
        except ValueError as exc:
            raise ConfigError(f"option {exc}") from None

    def marker_items(self) -> list[str]:
        """``--markers`` with ``--entity`` filled in where an item names no entity (``12`` → ``12:robot1``)."""
        if self.entity is None:
            return list(self.markers)
        out = []
        for item in self.markers:
            if ":" not in item:
                ids, at, height = item.strip().partition("@")
                item = f"{ids}:{self.entity}{at}{height}"
            out.append(item)
        return out

    def track_config(self) -> TrackConfig:
        return TrackConfig(max_gap=self.max_gap, heading_window=self.heading_window,
                           heading_min_distance=self.heading_min_distance)


class ArucoTracker(CameraTracker):
    """ArUco markers on people and robots → ``pose/<entity>``."""

    Options = ArucoOptions

    def __init__(self, options: ArucoOptions) -> None:
        super().__init__(options)
        self.specs = parse_markers(options.marker_items(), dictionary_size(options.dictionary))
        assert self.calibration is not None
        for spec in self.specs:
            if spec.height and not self.calibration.supports_height:
                raise ConfigError(f"option 'markers': {spec.entity} is {spec.height} m above the floor, which needs "
                                  "an intrinsics calibration (sbd calibrate camera --intrinsics FILE)")
        self.detector = make_detector(options.dictionary, options.refine)
        self.tracks = {s.entity: EntityTrack(s.entity, s.ids, options.track_config()) for s in self.specs}
        self.marker_ids = {i for s in self.specs for i in s.ids}
        self.reference_ids = set(self.calibration.reference.get("ids", []))
        self.other_ids: set[int] = set()  # ids seen that are neither tracked nor reference markers

    def default_id(self) -> str:
        return self.options.entity or "aruco"

    def setup_outputs(self) -> None:
        self.pubs = {s.entity: self.publisher("pose", s.entity) for s in self.specs}

    def process(self, frame: Frame) -> bool:
        found = detect(self.detector, frame.image)
        observations = {}
        for spec in self.specs:
            for i in spec.ids:
                if i in found:
                    try:
                        observations[i] = marker_pose(found[i], self.calibration, spec.height)
                    except ValueError:
                        pass  # above the horizon: not on the floor
        self.other_ids.update(set(found) - self.marker_ids - self.reference_ids)
        published = False
        for spec in self.specs:
            track = self.tracks[spec.entity]
            before = track.state
            pose = track.step(frame.t, observations)
            if track.state != before and "lost" in (before, track.state):
                self.log.info("%s %s", spec.entity, "lost" if track.state == "lost" else "seen")
            if pose is not None:
                x, y, theta = pose
                self.pubs[spec.entity].put({"t": frame.t, "x": x, "y": y, "theta": theta})
                published = True
        return published

    def status(self) -> dict:
        return {**self.camera_status(), "dictionary": self.options.dictionary,
                "entities": {e: t.status() for e, t in self.tracks.items()},
                "lost": sorted(e for e, t in self.tracks.items() if t.state == "lost"),
                "other_ids": sorted(self.other_ids)}
