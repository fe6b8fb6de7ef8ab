"""Synthetic hands with known ground truth (docs/HANDS.md §6): a coloured glove drawn into frames through a pinhole
camera (for the ``marker`` backend's tests and benches), and the 21 MediaPipe hand landmarks of a hand pose (for
the ``mediapipe`` backend's conversions and the sign recogniser). Nothing here is downloaded or learnt.

The glove: the palm a disc of ``palm`` m diameter, five fingers (each narrower than half the palm, so the
detector's palm core leaves them out) when open, none when closed; optionally a patch of a second colour on
each fingertip (hidden in a fist).

Landmarks follow MediaPipe's numbering: 0 wrist; thumb 1-4; index 5-8; middle 9-12; ring 13-16; pinky 17-20
(knuckle, two joints, tip). Positions in the camera frame (docs/WIRE.md §10: x right, y up, z toward the
camera), metres.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable, Sequence

import cv2
import numpy as np

from services.tracker.hand_detect import Pinhole
from services.tracker.synthetic import draw_disc, floor_image, write_video

GLOVE_BGR = (60, 200, 60)      # green: hue ~60 (OpenCV units)
PATCH_BGR = (200, 60, 200)     # magenta: hue ~150
GLOVE_HSV = "45-75/120-255/80-255"
PATCH_HSV = "140-160/100-255/80-255"
FINGER_ANGLES = (-80.0, -39.0, -13.0, 13.0, 39.0)  # degrees from straight up: thumb, index, middle, ring, pinky
_SHIFT = 4


def _poly(frame: np.ndarray, points: np.ndarray, bgr: tuple[int, int, int]) -> None:
    pts = np.round(points * (1 << _SHIFT)).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(frame, [pts], bgr, cv2.LINE_AA, _SHIFT)


def draw_hand(frame: np.ndarray, camera: Pinhole, position: Sequence[float], closed: bool, palm: float = 0.08,
              glove: tuple[int, int, int] = GLOVE_BGR, patch: tuple[int, int, int] | None = None) -> float:
    """Draw the glove with its palm centred on the camera-frame ``position`` (m); returns the palm's diameter
    in pixels."""
    u, v = camera.project(position)
    depth = -position[2]
    r = camera.fx * palm / 2 / depth
    draw_disc(frame, (u, v), r, glove)
    if not closed:
        width, length = 0.36 * r, 1.25 * r
        for k, angle in enumerate(FINGER_ANGLES):
            a = math.radians(angle)
            d = np.array([math.sin(a), -math.cos(a)])      # along the finger (image y is down)
            n = np.array([-d[1], d[0]]) * width / 2
            base = np.array([u, v]) + d * 0.7 * r
            tip = base + d * (length * (0.8 if k == 0 else 1.0))
            _poly(frame, np.array([base - n, base + n, tip + n, tip - n]), glove)
            if patch is not None:
                draw_disc(frame, tuple(tip - d * width * 0.6), width * 0.55, patch)
    return 2 * r


def hand_path(t: float, centre: Sequence[float] = (0.0, 0.0, -0.6), radius: float = 0.12,
              depth_swing: float = 0.0, period: float = 4.0) -> list[float]:
    """A camera-frame position (m) on a circle in front of the camera at time ``t`` (s), its depth swinging by
    ``depth_swing`` m."""
    a = 2 * math.pi * t / period
    return [centre[0] + radius * math.cos(a), centre[1] + radius * math.sin(a),
            centre[2] + depth_swing * math.sin(a / 2)]


def render_hand_video(path: str | Path, camera: Pinhole, positions: Sequence[Sequence[float]],
                      closed: Sequence[bool], fps: float = 30.0, patch: bool = False, seed: int = 0,
                      size: tuple[int, int] = (640, 480)) -> int:
    """An MJPG video of the glove at ``positions`` (open or ``closed`` per frame); returns the frames written."""
    background = floor_image(size, seed)

    def frames() -> Iterable[np.ndarray]:
        for p, c in zip(positions, closed):
            frame = background.copy()
            draw_hand(frame, camera, p, c, patch=PATCH_BGR if patch else None)
            yield frame

    return write_video(path, frames(), fps)


# -- landmarks ---------------------------------------------------------------------------------------------
# an open right hand, palm toward the camera, fingers up: (x, y) in palm lengths (wrist to middle knuckle),
# our approximation of a real hand's proportions
_KNUCKLES = {1: (0.35, 0.25), 5: (0.30, 1.0), 9: (0.0, 1.0), 13: (-0.27, 0.95), 17: (-0.50, 0.85)}
_SEGMENTS = {1: (0.45, 0.35, 0.3), 5: (0.45, 0.27, 0.22), 9: (0.5, 0.3, 0.24), 13: (0.45, 0.28, 0.22),
             17: (0.35, 0.22, 0.2)}
_DIRECTIONS = {1: -50.0, 5: -8.0, 9: 0.0, 13: 8.0, 17: 18.0}  # degrees from up, toward the thumb negative


def hand_landmarks(position: Sequence[float] = (0.0, 0.0, -0.6), curl: Sequence[float] | float = 0.0,
                   palm: float = 0.09, roll: float = 0.0, side: str = "right") -> np.ndarray:
    """21 landmarks (camera frame, m) of a hand whose wrist-to-middle-knuckle length is ``palm`` m, its palm
    centre (the mean of landmarks 0, 5, 9, 13, 17) at ``position``, turned by ``roll`` rad in the image plane,
    each finger (thumb, index, middle, ring, pinky) curled by ``curl`` (0 straight, 1 a fist: the tip folded back
    toward the palm)."""
    curls = np.full(5, float(curl)) if np.isscalar(curl) else np.asarray(curl, dtype=np.float64)
    if curls.shape != (5,):
        raise ValueError(f"curl: expected one number or five, got {curls.size}")
    return hand_landmarks_many(np.asarray(position, float)[None], curls[None], palm, roll, side)[0]


def hand_landmarks_many(positions: np.ndarray, curls: np.ndarray, palm: float = 0.09, roll: float = 0.0,
                        side: str = "right") -> np.ndarray:
    """``hand_landmarks`` of n frames at once: ``positions`` (n, 3), ``curls`` (n, 5) → (n, 21, 3)."""
    positions, curls = np.asarray(positions, float).reshape(-1, 3), np.asarray(curls, float).reshape(-1, 5)
    n = len(positions)
    pts = np.zeros((n, 21, 3))
    for f, base in enumerate((1, 5, 9, 13, 17)):
        kx, ky = _KNUCKLES[base]
        heading = math.radians(_DIRECTIONS[base])
        p = np.tile([kx, ky, 0.0], (n, 1))
        pts[:, base] = p
        bend = curls[:, f] * (math.radians(100) if f == 0 else math.radians(115))  # per joint, our choice
        for j, length in enumerate(_SEGMENTS[base]):
            pitch = np.minimum(bend * (j + 1) / (1.0 if f else 2.0), math.pi)
            # a finger bends toward the camera (+z) and back down the palm as it curls
            up, out = np.cos(pitch), np.sin(pitch)
            p = p + length * np.column_stack([math.sin(heading) * up, math.cos(heading) * up, out])
            pts[:, base + 1 + j] = p
    if side == "left":
        pts[..., 0] *= -1
    c, s = math.cos(roll), math.sin(roll)
    pts[..., :2] = pts[..., :2] @ np.array([[c, s], [-s, c]])
    pts *= palm
    pts -= pts[:, [0, 5, 9, 13, 17]].mean(axis=1, keepdims=True)
    return pts + positions[:, None, :]


def project_landmarks(landmarks: np.ndarray, camera: Pinhole, size: tuple[int, int]) -> np.ndarray:
    """MediaPipe's normalised image landmarks (x, y in 0..1 of the width and height; z relative to the wrist,
    in units of the image width, smaller toward the camera) of camera-frame landmarks."""
    w, h = size
    out = np.zeros((len(landmarks), 3))
    depth0 = -landmarks[0, 2]
    for i, p in enumerate(landmarks):
        u, v = camera.project(p)
        out[i] = ((u + 0.5) / w, (v + 0.5) / h, -(p[2] - landmarks[0, 2]) * camera.fx / depth0 / w)
    return out


# -- a simulated signer ------------------------------------------------------------------------------------
# Hand messages (``position``, ``closed``, ``landmarks``) of a seeded person performing the signs of
# docs/HANDS.md §5, each performance a little faster or slower, larger or smaller, elsewhere, with 2 mm of
# tracking noise: what the sign recogniser's tests and ``sbd bench press`` teach and query.
SIGNER_FPS = 30.0
#: moving signs: word → (path in m over s in 0..1, curl over s, closed); our choice of signs
SIGN_MOVES = {
    "up": (lambda s: (0, 0.15 * s, 0), lambda s: 0.0, False),
    "down": (lambda s: (0, -0.15 * s, 0), lambda s: 0.0, False),
    "right": (lambda s: (0.15 * s, 0, 0), lambda s: 0.0, False),
    "play": (lambda s: (0.06 * math.cos(2 * math.pi * s), 0.06 * math.sin(2 * math.pi * s), 0), lambda s: 1.0, True),
    "bigger": (lambda s: (0, 0, 0), lambda s: 1.0 - s, False),
    "smaller": (lambda s: (0, 0, 0), lambda s: s, False),
}
#: held hand shapes: word → the five fingers' curls
SIGN_SHAPES = {"stop": [0, 0, 0, 0, 0], "record": [1, 0, 1, 1, 1], "undo": [1, 0, 0, 1, 1]}


def signer_frames(positions: np.ndarray, curls: np.ndarray, closed: bool, rng: np.random.Generator,
                  roll: float = 0.0, palm: float = 0.09) -> list[dict]:
    """Hand messages (less ``t``) of a hand at ``positions`` (n, 3) with finger ``curls`` (n, 5), tracked with
    2 mm of noise on each landmark."""
    lm = hand_landmarks_many(positions, curls, palm, roll) + rng.normal(0, 0.002, (len(positions), 21, 3))
    centres = lm[:, [0, 5, 9, 13, 17]].mean(axis=1)
    return [{"position": c.tolist(), "closed": bool(closed), "landmarks": m.tolist()} for c, m in zip(centres, lm)]


def signed(word: str, rng: np.random.Generator, t0: float = 0.0) -> tuple[list[float], list[dict]]:
    """(times, frames) of one performance of ``word`` (a key of ``SIGN_MOVES`` or ``SIGN_SHAPES``)."""
    fps = SIGNER_FPS
    origin = np.array([0.0, 0.0, -0.6]) + rng.normal(0, 0.04, 3)
    roll, palm = rng.normal(0, 0.08), rng.uniform(0.08, 0.10)
    if word in SIGN_SHAPES:
        n = int(rng.uniform(0.8, 1.2) * fps)
        curl = np.clip(np.array(SIGN_SHAPES[word]) + rng.normal(0, 0.05, 5), 0, 1)
        frames = signer_frames(origin + rng.normal(0, 0.003, (n, 3)), np.tile(curl, (n, 1)), False, rng, roll, palm)
    else:
        path, curl, closed = SIGN_MOVES[word]
        n = int(rng.uniform(0.85, 1.15) * fps)  # a 1 s sign, ±15 %
        size = rng.uniform(0.85, 1.15)
        s = np.arange(n) / (n - 1)
        positions = origin + size * np.array([path(v) for v in s])
        frames = signer_frames(positions, np.array([[curl(v)] * 5 for v in s]), closed, rng, roll, palm)
    return [t0 + k / fps for k in range(len(frames))], frames


def wander(seconds: float, rng: np.random.Generator, t0: float = 0.0) -> tuple[list[float], list[dict]]:
    """A random movement that is no sign: a smooth random walk of the hand, the fingers curling at random."""
    n = int(seconds * SIGNER_FPS)
    pos = np.array([0.0, 0.0, -0.6]) + np.cumsum(rng.normal(0, 0.006, (n, 3)), axis=0)
    curls = np.clip(0.5 + np.cumsum(rng.normal(0, 0.04, (n, 5)), axis=0), 0, 1)
    return [t0 + k / SIGNER_FPS for k in range(n)], signer_frames(pos, curls, False, rng)
