"""``sbd run tracker --source hand [--camera N | --video FILE] --entity hand [--backend marker|mediapipe]``:
a hand in front of an ordinary webcam (seed 003, PRESS) → ``hand/<entity>`` (docs/WIRE.md §10, docs/HANDS.md):
``{t, position: [x, y, z], closed}`` in the camera's metric frame, ``t`` the frame's capture time, plus
``landmarks`` (21 × [x, y, z], m), ``side`` and ``confidence`` with MediaPipe. A frame without a hand is not
published.

Backends: ``marker`` (the default; OpenCV only): a coloured glove or wristband, ``--glove HSV``, closed by a
second colour ``--patch HSV`` or by the blob's shape (``hand_detect``); ``mediapipe`` (``pip install
sbd[hands]``): the 21 landmarks (``hand_mediapipe``; ``--model FILE`` for the Tasks API).

Depth: ``--depth fixed`` (the default: the hand moves in a plane ``--fixed-depth`` m from the camera, as PRESS's
better mode) or ``estimated`` from the hand's size in pixels (``--hand-size`` m). The camera is ``--intrinsics
FILE`` (a ``camera_matrix``, as ``sbd calibrate camera --intrinsics`` reads) or a webcam of ``--fov`` degrees.

With ``--robot R`` the tracker also drives the arm (PRESS's imitate): while the mode is ``imitate`` or
``record`` and the hand is closed, each frame's position goes through the workspace mapping
(``common/workspace.py``, ``--workspace FILE`` from ``sbd calibrate hand``) to ``target/R`` kind ``effector``.
An open hand lets go: no target, the arm holds its last goal.
"""
from __future__ import annotations

import json
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import cv2
import numpy as np

from common.config import ConfigError, option
from common.config import parse as config_parse
from common.workspace import WorkspaceError, WorkspaceMap, load_workspace
from services.tracker.camera import Frame
from services.tracker.camera_tracker import CameraOptions, CameraTracker
from services.tracker.color_detect import HsvRangeError, parse_hsv_range
from services.tracker.hand_detect import (DepthModel, HandConfigError, MarkerSettings, Pinhole,
                                          detect_marker_hand)

#: modes in which a closed hand drives the arm (docs/WIRE.md §10: imitate mirrors live; record keeps following
#: while the motions service records the path the effector took)
FOLLOW_MODES = ("imitate", "record")
#: the hand's size for the estimated depth, by backend: the marker's palm diameter, MediaPipe's palm length
#: (wrist to middle knuckle); our choice, from an adult hand
HAND_SIZE = {"marker": 0.08, "mediapipe": 0.09}


@dataclass
class HandOptions(CameraOptions):
    entity: str = option("hand", "entity: publishes hand/<entity>", id=True)
    video: str | None = option(None, "a video file to play instead of --camera", metavar="FILE")
    backend: str = option("marker", "marker: a coloured glove (OpenCV only); mediapipe: 21 landmarks "
                                    "(pip install 'sbd[hands]')", choices=("marker", "mediapipe"))
    model: str | None = option(None, "mediapipe: the hand_landmarker.task model (Tasks API; never downloaded)",
                               metavar="FILE")
    glove: str = option("45-75/120-255/80-255", "marker: the glove's or wristband's HSV range (default: green; "
                        "sample one with sbd calibrate color)", metavar="H0-H1/S0-S1/V0-V1")
    patch: str | None = option(None, "marker: HSV range of a second colour on the fingers, hidden in a fist",
                               metavar="H0-H1/S0-S1/V0-V1")
    closed_by: str = option("auto", "marker: what tells a fist: patch, shape (the blob's area over its convex "
                            "hull's), auto (patch if given)", choices=("auto", "patch", "shape"))
    solidity: float = option(0.85, "marker, shape: closed at or above this area / convex hull area", gt=0, le=1)
    patch_ratio: float = option(0.03, "marker, patch: open while the patch covers this fraction of the hand",
                                gt=0, lt=1)
    min_area: int = option(150, "marker: px; smaller blobs are not a hand", ge=1)
    depth: str = option("fixed", "fixed: the hand moves in a plane --fixed-depth m away (PRESS's better mode); "
                        "estimated: from the hand's size in pixels", choices=("fixed", "estimated"))
    fixed_depth: float = option(0.6, "m from the camera, --depth fixed", gt=0)
    hand_size: float | None = option(None, "m, --depth estimated: the marker's palm diameter (default 0.08) or "
                                           "MediaPipe's wrist-to-middle-knuckle length (0.09)", gt=0)
    swap_sides: bool = option(True, "mediapipe: swap its handedness label (it assumes a mirrored selfie image; "
                                    "--no-swap-sides where a version labels unmirrored images right)")
    intrinsics: str | None = option(None, "JSON/TOML with camera_matrix (3x3): the calibrated camera",
                                    metavar="FILE")
    fov: float = option(60.0, "degrees: horizontal field of view of an uncalibrated webcam", gt=1, lt=179)
    robot: str | None = option(None, "also publish target/<robot> (effector) while the hand is closed in "
                                     "imitate or record", id=True)
    workspace: str | None = option(None, "the workspace mapping (sbd calibrate hand --out); default: "
                                         "common/workspace.py's", metavar="FILE")

    def validate(self) -> None:
        if self.video is not None:
            self.camera = self.video
        super().validate()
        if self.calibration:
            raise ConfigError("option 'calibration': the hand tracker does not use a floor calibration; give the "
                              "camera's --intrinsics")
        try:
            marker_settings(self)
        except HsvRangeError as exc:  # the message starts with the range's name, glove or patch
            raise ConfigError(f"option {str(exc).split()[0]!r}: {exc}") from None
        except HandConfigError as exc:
            raise ConfigError(f"option 'closed_by': {exc}") from None
        if self.model is not None and self.backend != "mediapipe":
            raise ConfigError("option 'model': only the mediapipe backend takes a model")


def marker_settings(o: HandOptions) -> MarkerSettings:
    return MarkerSettings(parse_hsv_range(o.glove, "glove"), parse_hsv_range(o.patch, "patch") if o.patch else None,
                          o.closed_by, o.min_area, o.solidity, o.patch_ratio)


def load_camera_matrix(path: str) -> Pinhole:
    """The pinhole of an intrinsics file (JSON or TOML with ``camera_matrix``)."""
    try:
        text = Path(path).read_bytes()
        data = tomllib.loads(text.decode()) if path.endswith(".toml") else json.loads(text)
    except FileNotFoundError:
        raise HandConfigError(f"{path!r}: no such file") from None
    except (ValueError, UnicodeDecodeError) as exc:
        raise HandConfigError(f"{path!r}: {exc}") from None
    if not isinstance(data, dict) or "camera_matrix" not in data:
        raise HandConfigError(f"{path!r}: field 'camera_matrix': missing")
    return Pinhole.from_matrix(data["camera_matrix"])


def marker_message(image: np.ndarray, t: float, settings: MarkerSettings, camera: Pinhole,
                   depth: DepthModel) -> dict | None:
    """The marker backend's ``hand`` message of one BGR frame captured at ``t``, or None without a hand."""
    found = detect_marker_hand(image, settings)
    if found is None:
        return None
    return {"t": t, "position": camera.back_project(found.u, found.v, depth.depth(camera, found.size_px)),
            "closed": found.closed}


def follow_target(msg: dict, mode: str, workspace: WorkspaceMap | None) -> dict | None:
    """The ``target`` a ``hand`` message gives in ``mode``: a closed hand in a follow mode, mapped into the robot's
    workspace; None otherwise (an open hand lets go)."""
    if not (msg["closed"] and mode in FOLLOW_MODES) or workspace is None:
        return None
    return {"t": msg["t"], "kind": "effector", "position": workspace.to_robot(msg["position"])}


class HandTracker(CameraTracker):
    """A hand in a webcam's frames → ``hand/<entity>`` (and, with ``--robot``, ``target/<robot>``)."""

    Options = HandOptions

    def __init__(self, options: HandOptions) -> None:
        o = options
        self.fixed_camera: Pinhole | None = None
        if o.intrinsics:
            try:
                self.fixed_camera = load_camera_matrix(o.intrinsics)
            except HandConfigError as exc:
                raise ConfigError(f"option 'intrinsics': {exc}") from None
        self.depth_model = DepthModel(o.depth, o.fixed_depth, o.hand_size or HAND_SIZE[o.backend])
        self.workspace: WorkspaceMap | None = None
        if o.robot is not None:
            try:
                self.workspace = load_workspace(o.workspace) if o.workspace else WorkspaceMap()
            except WorkspaceError as exc:
                raise ConfigError(f"option 'workspace': {exc}") from None
        self.api = None
        self.detect_landmarks: Callable[[np.ndarray, int], Any] | None = None
        if o.backend == "mediapipe":
            from services.tracker.hand_mediapipe import MediapipeError, find_api
            try:
                self.api = find_api(o.model)
            except MediapipeError as exc:
                raise ConfigError(str(exc)) from None
            try:  # the model loads here: a bad file is a bad option, not a crash of the loop
                self.detect_landmarks = self.api.make()
            except Exception as exc:  # MediaPipe raises RuntimeError (and others) for a file it cannot read
                raise ConfigError(f"option 'model': {self.api.describe()} could not load the hand model: "
                                  f"{exc}") from None
        self.settings = marker_settings(o)
        super().__init__(options)  # opens the camera last: a bad option fails before a device is taken
        self.camera_model: Pinhole | None = self.fixed_camera
        self.counts = {"hands": 0, "no_hand": 0, "closed": 0, "targets": 0}
        self.last_closed: bool | None = None

    def default_id(self) -> str:
        return self.options.entity

    def setup_outputs(self) -> None:
        if self.api is not None:
            self.log.info("hand backend: %s", self.api.describe())
        self.pub = self.publisher("hand", self.options.entity)
        self.target_pub = self.publisher("target", self.options.robot) if self.options.robot else None

    def _camera(self, frame: Frame) -> Pinhole:
        if self.camera_model is None:  # the first frame gives the image size of the uncalibrated webcam
            h, w = frame.image.shape[:2]
            self.camera_model = Pinhole.from_fov((w, h), self.options.fov)
        return self.camera_model

    def observe(self, frame: Frame) -> dict | None:
        """The ``hand`` message of one frame, or None without a hand."""
        camera = self._camera(frame)
        if self.detect_landmarks is None:
            return marker_message(frame.image, frame.t, self.settings, camera, self.depth_model)
        from services.tracker.hand_mediapipe import landmarks_closed, landmarks_to_metres
        rgb = cv2.cvtColor(frame.image, cv2.COLOR_BGR2RGB)
        found = self.detect_landmarks(rgb, int(frame.t * 1000))
        if found is None:
            return None
        h, w = frame.image.shape[:2]
        position, landmarks = landmarks_to_metres(found.landmarks, (w, h), camera, self.depth_model)
        msg = {"t": frame.t, "position": position, "closed": landmarks_closed(found.landmarks),
               "landmarks": landmarks.tolist(), "confidence": min(1.0, max(0.0, found.confidence))}
        if found.side is not None:
            msg["side"] = found.side if self.options.swap_sides else {"left": "right", "right": "left"}[found.side]
        return msg

    def process(self, frame: Frame) -> bool:
        msg = self.observe(frame)
        if msg is None or not all(np.isfinite(msg["position"])):
            self.counts["no_hand"] += 1
            return False
        self.pub.put(msg)
        self.counts["hands"] += 1
        self.counts["closed"] += msg["closed"]
        self.last_closed = msg["closed"]
        target = follow_target(msg, self.mode, self.workspace) if self.target_pub is not None else None
        if target is not None:
            self.target_pub.put(target)
            self.counts["targets"] += 1
        return True

    def status(self) -> dict:
        o = self.options
        cam = self.camera_model
        return {**self.camera_status(), "entity": o.entity, "backend": o.backend,
                "api": self.api.describe() if self.api else "opencv colour marker", "depth": o.depth,
                "camera_model": "intrinsics" if self.fixed_camera else f"fov {o.fov:g} deg",
                "focal_px": round(cam.fx, 2) if cam else None, "robot": o.robot, "closed": self.last_closed,
                **self.counts}


def calibrate_main(argv: list[str]) -> int:
    """``sbd calibrate hand [tracker options] --out FILE``: sweep the hand over the space it should command
    (closed, as when it drives the arm); the box of its positions becomes the workspace mapping's hand box
    (docs/HANDS.md §4). Other keys of an existing ``--out`` (the robot's box, the axes) are kept."""
    import argparse
    import sys

    from common.workspace import WorkspaceConfig, fit_box
    from services.tracker.camera import CameraError, is_file, open_capture
    from services.tracker.floor import dump_toml

    p = argparse.ArgumentParser(prog="sbd calibrate hand", description=calibrate_main.__doc__)
    p.add_argument("--out", required=True, help="the workspace TOML to write (--workspace of the tracker)")
    p.add_argument("--seconds", type=float, default=10.0, help="how long to watch a camera (a video: all of it)")
    p.add_argument("--margin", type=float, default=0.02, help="m added to each side of the box")
    p.add_argument("--quantile", type=float, default=0.02, help="fraction of outliers left out at each end")
    p.add_argument("--all", action="store_true", help="take open hands too (default: closed hands only)")
    a, rest = p.parse_known_args(argv)
    try:
        tracker = HandTracker(config_parse(HandOptions, ["--source", "hand", *rest]))
    except ConfigError as exc:
        print(f"sbd calibrate hand: error: {exc}", file=sys.stderr)
        return 2
    tracker.grabber.stop()  # frames are read here one by one, none dropped
    try:
        cap = open_capture(tracker.options.camera)
    except CameraError as exc:
        print(f"sbd calibrate hand: error: {exc}", file=sys.stderr)
        return 2
    found, frames, start = [], 0, time.monotonic()
    try:
        while is_file(tracker.options.camera) or time.monotonic() - start < a.seconds:
            ok, image = cap.read()
            if not ok:
                break
            msg = tracker.observe(Frame(image, time.time(), frames, time.monotonic()))
            frames += 1
            if msg is not None and (a.all or msg["closed"]):
                found.append(msg["position"])
    finally:
        cap.release()
    out = Path(a.out)
    old = tomllib.loads(out.read_text()) if out.exists() else {}
    base = WorkspaceConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in old.items()})
    try:
        low, high = fit_box(found, a.quantile, 0.0)
    except ValueError as exc:
        print(f"sbd calibrate hand: error: {exc} (of {frames} frames)", file=sys.stderr)
        return 2
    for k in range(3):
        if high[k] - low[k] < 0.01:  # an axis the sweep did not span (the fixed depth) keeps its span
            half = (base.hand_high[k] - base.hand_low[k]) / 2
            mid = (low[k] + high[k]) / 2
            low[k], high[k] = mid - half, mid + half
        else:
            low[k], high[k] = low[k] - a.margin, high[k] + a.margin
    data = {**{f: list(v) if isinstance(v, tuple) else v for f, v in vars(base).items()},
            "hand_low": low, "hand_high": high}
    WorkspaceConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})  # it reads back
    out.write_text(dump_toml(data))
    print(f"hand box from {len(found)} positions of {frames} frames: low {[round(v, 3) for v in low]}, "
          f"high {[round(v, 3) for v in high]} m -> {out}")
    return 0
