"""The ``mediapipe`` hand backend (an optional extra: ``pip install sbd[hands]``; docs/HANDS.md §3): the 21 hand
landmarks from Google's MediaPipe, whichever of its two Python APIs is installed, and the pure conversions of
landmarks into a ``hand/<entity>`` message (metres, closed, side).

- **Tasks API** (``mediapipe.tasks.python.vision.HandLandmarker``, every current wheel): needs the model file
  ``hand_landmarker.task`` — current wheels ship none — given by ``--model FILE``;
- **legacy Solutions API** (``mediapipe.solutions.hands``, wheels up to 0.10.14): bundles its hand model.

Checked by hand with mediapipe 0.10.14 (not a test: it is no test dependency): both APIs are found, the legacy
detector runs (no hand in an empty frame), the Tasks API takes a ``--model`` file and refuses one it cannot read.

``--model`` chooses the Tasks API; without it the legacy API is used where it exists. Nothing is ever
downloaded: a missing model is an error that says what was found and what to pass. ``find_api`` makes the
choice and says it (status ``api``, and a log line at start).

MediaPipe labels handedness as if the image were mirrored (a selfie view); the tracker passes the camera's
image unmirrored, so its "Left" is the person's right hand.

The conversions (no MediaPipe needed; the tests feed them synthetic landmarks, ``hand_synthetic``): the palm
centre (mean of the wrist and the four finger knuckles) back-projected at the depth of the chosen mode, the
estimated depth from the palm's length in pixels (wrist to middle knuckle), each landmark in metres, and
``closed`` when at least three of the four fingers are curled (the tip nearer the wrist than its middle joint).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Callable

import numpy as np

from services.tracker.hand_detect import DepthModel, Pinhole

PALM = (0, 5, 9, 13, 17)          # wrist and the finger knuckles: their mean is the palm centre
FINGERS = ((6, 8), (10, 12), (14, 16), (18, 20))  # (middle joint, tip) of index, middle, ring, pinky
INSTALL_HINT = "pip install 'sbd[hands]'"


class MediapipeError(ValueError):
    """MediaPipe missing, or no hand model for the API installed; the message says what was found."""


@dataclass
class HandLandmarks:
    """One hand as MediaPipe gives it: normalised image landmarks (x, y in 0..1; z relative to the wrist in
    units of the image width, smaller toward the camera), the side of the person's hand, a score."""

    landmarks: np.ndarray   # (21, 3)
    side: str | None        # "left" | "right"
    confidence: float


@dataclass
class MediapipeApi:
    kind: str               # "tasks" | "legacy"
    version: str
    make: Callable[[], Callable[[np.ndarray, int], HandLandmarks | None]]

    def describe(self) -> str:
        what = "Tasks API with --model" if self.kind == "tasks" else "legacy Solutions API (bundled hand model)"
        return f"mediapipe {self.version}: {what}"


def _import_mediapipe() -> ModuleType:
    try:
        import mediapipe  # type: ignore[import-not-found]
    except ImportError as exc:
        raise MediapipeError(f"option 'backend': mediapipe is not installed ({exc}); {INSTALL_HINT}, or use "
                             f"--backend marker (OpenCV only)") from None
    return mediapipe


def _has_legacy_hands(mp: ModuleType) -> bool:
    try:
        return hasattr(mp.solutions, "hands") and hasattr(mp.solutions.hands, "Hands")
    except AttributeError:  # newer wheels dropped mp.solutions
        return False


def _side(mediapipe_label: str | None) -> str | None:
    """MediaPipe's handedness label (for a mirrored image) → the person's hand in our unmirrored image."""
    if mediapipe_label is None:
        return None
    return {"left": "right", "right": "left"}.get(mediapipe_label.lower())


def find_api(model: str | None, mp: ModuleType | None = None) -> MediapipeApi:
    """The API to use: Tasks with ``model``, else the legacy bundled model; ``MediapipeError`` otherwise."""
    mp = mp if mp is not None else _import_mediapipe()
    version = str(getattr(mp, "__version__", "?"))
    if model is not None:
        if not os.path.isfile(model):
            raise MediapipeError(f"option 'model': {model!r}: no such file (a hand_landmarker.task model; "
                                 f"it is never downloaded)")
        try:
            vision = mp.tasks.vision
            base = mp.tasks.BaseOptions
        except AttributeError:
            raise MediapipeError(f"option 'model': mediapipe {version} has no Tasks API (mediapipe.tasks."
                                 f"vision.HandLandmarker); drop --model to use its bundled legacy model") from None
        return MediapipeApi("tasks", version, lambda: _tasks_detector(mp, vision, base, model))
    if _has_legacy_hands(mp):
        return MediapipeApi("legacy", version, lambda: _legacy_detector(mp))
    raise MediapipeError(f"option 'model': mediapipe {version} has no bundled hand model (no "
                         f"mediapipe.solutions.hands; wheels after 0.10.14 ship none): pass --model "
                         f"hand_landmarker.task (a file you have; it is never downloaded), or install "
                         f"mediapipe==0.10.14")


def _tasks_detector(mp: Any, vision: Any, base: Any, model: str) -> Callable[[np.ndarray, int], HandLandmarks | None]:
    options = vision.HandLandmarkerOptions(base_options=base(model_asset_path=model),
                                           running_mode=vision.RunningMode.VIDEO, num_hands=1)
    landmarker = vision.HandLandmarker.create_from_options(options)
    last = [-1]

    def detect(rgb: np.ndarray, t_ms: int) -> HandLandmarks | None:
        t_ms = max(t_ms, last[0] + 1)  # VIDEO mode needs strictly increasing timestamps
        last[0] = t_ms
        result = landmarker.detect_for_video(mp.Image(image_format=mp.ImageFormat.SRGB, data=rgb), t_ms)
        if not result.hand_landmarks:
            return None
        lm = np.array([[p.x, p.y, p.z] for p in result.hand_landmarks[0]], dtype=np.float64)
        cat = result.handedness[0][0] if result.handedness and result.handedness[0] else None
        return HandLandmarks(lm, _side(cat.category_name if cat else None), float(cat.score) if cat else 1.0)

    return detect


def _legacy_detector(mp: Any) -> Callable[[np.ndarray, int], HandLandmarks | None]:
    hands = mp.solutions.hands.Hands(static_image_mode=False, max_num_hands=1, min_detection_confidence=0.5,
                                     min_tracking_confidence=0.5)

    def detect(rgb: np.ndarray, t_ms: int) -> HandLandmarks | None:
        result = hands.process(rgb)
        if not result.multi_hand_landmarks:
            return None
        lm = np.array([[p.x, p.y, p.z] for p in result.multi_hand_landmarks[0].landmark], dtype=np.float64)
        cat = result.multi_handedness[0].classification[0] if result.multi_handedness else None
        return HandLandmarks(lm, _side(cat.label if cat else None), float(cat.score) if cat else 1.0)

    return detect


# -- conversions (pure) ---------------------------------------------------------------------------------------
def landmarks_closed(landmarks: np.ndarray) -> bool:
    """A fist: at least three of index, middle, ring and pinky have their tip nearer the wrist than their
    middle joint (scale- and distance-free; any consistent frame, normalised or metric)."""
    lm = np.asarray(landmarks, dtype=np.float64)
    wrist = lm[0]
    curled = sum(np.linalg.norm(lm[tip] - wrist) < np.linalg.norm(lm[pip] - wrist) for pip, tip in FINGERS)
    return curled >= 3


def landmarks_to_metres(norm: np.ndarray, size: tuple[int, int], camera: Pinhole,
                        depth: DepthModel) -> tuple[list[float], np.ndarray]:
    """(palm centre, the 21 landmarks) in the camera frame, metres, from MediaPipe's normalised landmarks of
    a ``size`` (width, height) image. The estimated depth takes ``depth.hand_size`` as the palm's length
    (wrist to middle knuckle)."""
    w, h = size
    lm = np.asarray(norm, dtype=np.float64)
    u, v = lm[:, 0] * w - 0.5, lm[:, 1] * h - 0.5   # normalised → pixel centres (docs/HANDS.md §3)
    length_px = float(np.hypot(u[9] - u[0], v[9] - v[0]))
    z0 = depth.depth(camera, length_px)
    # z is in image widths, smaller nearer the camera: a landmark's depth is the wrist's plus z · width px
    # back-projected at the wrist's depth
    depths = z0 + lm[:, 2] * w * z0 / camera.fx
    pts = np.array([camera.back_project(float(u[i]), float(v[i]), float(depths[i])) for i in range(len(lm))])
    centre = pts[list(PALM)].mean(axis=0)
    return [float(c) for c in centre], pts
