"""The frame grabber every camera tracker shares: frames are read in a thread of their own and only the newest is
kept, so a tracker that falls behind drops frames instead of publishing late ones.

``--camera`` is a device index (``0``), a video file, or a URL OpenCV can open (``rtsp://…``, ``http://…``).
A video file plays like a camera: at its own frame rate (or ``fps``), in real time, once (or looping).

Each frame carries its capture time ``t`` (``time.time()`` when the grab returned: for a live camera the moment
the driver handed the frame over; for a file the moment the frame was due) — trackers stamp their messages with
it, so a message's ``t`` is when the scene looked like that, not when it was published.

No Zenoh here (docs/CONVENTIONS.md).
"""
from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Protocol

import cv2
import numpy as np


class CameraError(ValueError):
    """A camera, file or URL that cannot be opened or read; the message names it."""


class Capture(Protocol):
    """What the grabber needs of ``cv2.VideoCapture`` (tests pass fakes)."""

    def grab(self) -> bool: ...
    def retrieve(self) -> tuple[bool, np.ndarray | None]: ...
    def get(self, prop: int) -> float: ...
    def set(self, prop: int, value: float) -> bool: ...
    def release(self) -> None: ...


@dataclass
class Frame:
    image: np.ndarray
    t: float       # capture time, time.time() seconds
    index: int     # frame number from the source (0, 1, ...; restarts when a file loops)
    mono: float    # capture time, time.monotonic() (for latencies)


def is_device(camera: str) -> bool:
    return camera.strip().isdigit()


def is_file(camera: str) -> bool:
    return not is_device(camera) and "://" not in camera


def open_capture(camera: str) -> cv2.VideoCapture:
    """Open a device index, a file or a URL; ``CameraError`` if it does not open."""
    if is_device(camera):
        cap = cv2.VideoCapture(int(camera))
    else:
        if is_file(camera) and not os.path.exists(camera):
            raise CameraError(f"camera {camera!r}: no such file")
        cap = cv2.VideoCapture(camera)
    if not cap.isOpened():
        raise CameraError(f"camera {camera!r}: cannot be opened")
    return cap


def read_frame(path: str, index: int = 0) -> np.ndarray:
    """One image: an image file, frame ``index`` of a video file, or a camera's frame after skipping ``index``."""
    if is_file(path) and index == 0:
        image = cv2.imread(path, cv2.IMREAD_COLOR)
        if image is not None:
            return image
    cap = open_capture(path)
    try:
        if is_device(path):  # a live camera: skip ``index`` frames (auto exposure settles)
            for _ in range(index):
                cap.grab()
        elif index:
            cap.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, image = cap.read()
    finally:
        cap.release()
    if not ok or image is None:
        raise CameraError(f"{path!r}: no frame {index}")
    return image


class FrameGrabber:
    """Reads frames on a daemon thread, keeps only the newest one not yet taken, counts what it dropped."""

    def __init__(self, capture: Capture, *, pace_fps: float = 0.0, loop: bool = False,
                 on_frame: Callable[[], None] | None = None, name: str = "camera") -> None:
        """``pace_fps`` > 0: release frames at that rate (a file played like a camera); 0: as fast as the
        capture delivers them (a live camera paces itself)."""
        self.capture = capture
        self.pace_fps = pace_fps
        self.loop = loop
        self.on_frame = on_frame
        self.name = name
        self.grabbed = 0     # frames read from the source
        self.dropped = 0     # frames replaced by a newer one before anyone took them
        self.taken = 0
        self.eof = False     # the source has no more frames (a file's end, a camera unplugged)
        self.error: str | None = None
        self.size: tuple[int, int] | None = None  # (width, height) of the last frame
        self._cond = threading.Condition()
        self._frame: Frame | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"grab-{name}", daemon=True)

    @classmethod
    def open(cls, camera: str, *, fps: float = 0.0, loop: bool = False,
             on_frame: Callable[[], None] | None = None) -> "FrameGrabber":
        """A grabber for ``--camera``: files are paced at ``fps`` or, when 0, at their own frame rate."""
        cap = open_capture(camera)
        pace = 0.0
        if is_file(camera):
            pace = fps if fps > 0 else (cap.get(cv2.CAP_PROP_FPS) or 30.0)
        return cls(cap, pace_fps=pace, loop=loop and is_file(camera), on_frame=on_frame, name=camera)

    def start(self) -> "FrameGrabber":
        self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout)
        try:
            self.capture.release()
        except Exception:
            pass

    def take(self, timeout: float = 0.0) -> Frame | None:
        """The newest frame not yet taken (waiting up to ``timeout`` s for one), or None."""
        with self._cond:
            if self._frame is None and timeout > 0:
                self._cond.wait_for(lambda: self._frame is not None or self.eof, timeout)
            frame, self._frame = self._frame, None
            if frame is not None:
                self.taken += 1
            return frame

    def _run(self) -> None:
        period = 1.0 / self.pace_fps if self.pace_fps > 0 else 0.0
        start = time.monotonic()
        index = 0   # frame number of the source
        n = 0       # frames released since start (pacing)
        try:
            while not self._stop.is_set():
                if period:
                    due = start + n * period
                    wait = due - time.monotonic()
                    if wait > 0 and self._stop.wait(wait):
                        break
                if not self.capture.grab():
                    if self.loop and index > 0:
                        self.capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
                        index = 0
                        continue
                    break
                t, mono = time.time(), time.monotonic()
                ok, image = self.capture.retrieve()
                if not ok or image is None:
                    break
                self.size = (int(image.shape[1]), int(image.shape[0]))
                frame = Frame(image, t, index, mono)
                with self._cond:
                    if self._frame is not None:
                        self.dropped += 1
                    self._frame = frame
                    self.grabbed += 1
                    self._cond.notify_all()
                index += 1
                n += 1
                if self.on_frame is not None:
                    self.on_frame()
        except Exception as exc:  # a broken driver must not kill the process silently
            self.error = repr(exc)
        finally:
            with self._cond:
                self.eof = True
                self._cond.notify_all()
            if self.on_frame is not None:
                self.on_frame()

    def stats(self) -> dict[str, Any]:
        with self._cond:
            return {"camera": self.name, "grabbed": self.grabbed, "dropped": self.dropped, "taken": self.taken,
                    "eof": self.eof, "error": self.error, "size": list(self.size) if self.size else None,
                    "pace_fps": self.pace_fps}
