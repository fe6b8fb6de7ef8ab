"""What the camera trackers (``aruco``, ``color``) share on the bus: the camera options, the frame grabber's life
cycle, one frame processed per tick (the grabber wakes the loop on every frame and keeps only the newest, so a slow
tracker drops frames rather than publishing late ones), and the status fields ``fps``, ``latency`` (capture →
publish) and the grabber's counters.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

from common.config import ConfigError, option
from common.service import Service
from common.timing import percentiles_ms
from services.tracker.camera import CameraError, Frame, FrameGrabber
from services.tracker.floor import Calibration, CalibrationError, load_calibration
from services.tracker.options import TrackerOptions

HISTORY = 300  # frames the latency and processing-time percentiles are taken over (10 s at 30 fps)
FPS_FRAMES = 60  # frames the frame rate is measured over (2 s at 30 fps)


@dataclass
class CameraOptions(TrackerOptions):
    camera: str = option("0", "camera: a device index, a video file or a URL", metavar="0|FILE|URL")
    calibration: str | None = option(None, "image -> floor calibration file, JSON or TOML (sbd calibrate camera)",
                                     metavar="FILE")
    camera_fps: float = option(0.0, "frame rate a video file plays at (0: the file's own)", ge=0)
    loop: bool = option(False, "play a video file again and again")

    def validate(self) -> None:
        super().validate()
        if not self.camera.strip():
            raise ConfigError("option 'camera': empty")


class CameraTracker(Service):
    """Base of the camera trackers: subclasses implement ``process(frame) -> bool`` (True if it published)."""

    name = "tracker"
    Options = CameraOptions
    rate_hz = 10.0  # the loop's fallback rate; every frame wakes it at once

    def __init__(self, options: CameraOptions) -> None:
        super().__init__(options)
        self.calibration: Calibration | None = None
        if options.calibration:
            try:
                self.calibration = load_calibration(options.calibration)
            except CalibrationError as exc:
                raise ConfigError(f"option 'calibration': {exc}") from None
        try:
            self.grabber = FrameGrabber.open(options.camera, fps=options.camera_fps, loop=options.loop,
                                             on_frame=self.wake.set)
        except CameraError as exc:
            raise ConfigError(f"option 'camera': {exc}") from None
        self.frames = 0
        self.published_frames = 0
        self.frame_times: deque[float] = deque(maxlen=FPS_FRAMES)  # monotonic ends of the last processed frames
        self.latency: deque[float] = deque(maxlen=HISTORY)   # capture -> publish, s
        self.processing: deque[float] = deque(maxlen=HISTORY)  # time in process(), s
        self._size_warned = False
        self._eof_logged = False

    def setup(self) -> None:
        self.setup_outputs()
        self.grabber.start()

    def setup_outputs(self) -> None:
        """Declare publishers (``self.bus`` is open)."""

    def process(self, frame: Frame) -> bool:
        raise NotImplementedError

    def tick(self, now: float) -> None:
        frame = self.grabber.take()
        if frame is None:
            if self.grabber.eof and not self._eof_logged:
                self._eof_logged = True
                self.log.info("camera %s: no more frames (%s)", self.options.camera,
                              self.grabber.error or "end of stream")
            return
        self._check_size(frame)
        start = time.monotonic()
        published = self.process(frame)
        done = time.monotonic()
        self.frames += 1
        self.frame_times.append(done)
        self.processing.append(done - start)
        if published:
            self.published_frames += 1
            self.latency.append(done - frame.mono)

    def _check_size(self, frame: Frame) -> None:
        cal = self.calibration
        if cal is None or cal.image_size is None or self._size_warned:
            return
        size = (frame.image.shape[1], frame.image.shape[0])
        if tuple(cal.image_size) != size:
            self._size_warned = True
            self.log.warning("frames are %dx%d but the calibration was made for %dx%d: floor positions will be "
                             "wrong", *size, *cal.image_size)

    def fps(self) -> float:
        """Frames processed per second over the last ``FPS_FRAMES`` frames; 0 when none came for a second."""
        times = list(self.frame_times)
        if len(times) < 2 or time.monotonic() - times[-1] > 1.0 or times[-1] <= times[0]:
            return 0.0
        return round((len(times) - 1) / (times[-1] - times[0]), 2)

    def camera_status(self) -> dict:
        return {"source": self.options.source, "fps": self.fps(), "frames": self.frames,
                "published_frames": self.published_frames, "latency": percentiles_ms(self.latency),
                "processing": percentiles_ms(self.processing), **self.grabber.stats(),
                "calibration": self.calibration.kind if self.calibration else None}

    def status(self) -> dict:
        return self.camera_status()

    def teardown(self) -> None:
        self.grabber.stop()
