"""Synthetic camera scenes with known ground truth: a pinhole camera looking down at a floor, ArUco markers lying
on it at given floor poses, coloured discs at given pixels. Used by ``sbd bench tracker`` and by the tests, which
write the frames to a video and check that the trackers recover the poses.

Marker texture convention (the one ``aruco_detect`` reads back): the top row of ``generateImageMarker``'s image is
the marker's *top*; a marker at floor pose ``(x, y, theta)`` has its top edge facing ``theta``.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Sequence

import cv2
import numpy as np

from services.tracker.aruco_detect import get_dictionary


@dataclass
class SyntheticCamera:
    """A pinhole camera without distortion: ``K`` and its pose (``rvec``, ``tvec``: floor → camera)."""

    K: np.ndarray
    rvec: np.ndarray
    tvec: np.ndarray
    size: tuple[int, int] = (640, 480)

    @property
    def floor_to_image_h(self) -> np.ndarray:
        """The 3×3 homography of the floor plane (z = 0, metres) into the image (px)."""
        R, _ = cv2.Rodrigues(self.rvec)
        return self.K @ np.column_stack([R[:, 0], R[:, 1], self.tvec.reshape(3)])

    def project(self, floor_points: np.ndarray | Sequence, height: float = 0.0) -> np.ndarray:
        pts = np.asarray(floor_points, dtype=np.float64).reshape(-1, 2)
        obj = np.column_stack([pts, np.full(len(pts), height)])
        img, _ = cv2.projectPoints(obj, self.rvec, self.tvec, self.K, np.zeros(5))
        return img.reshape(-1, 2)


def look_at_camera(position: Sequence[float], target: Sequence[float], size: tuple[int, int] = (640, 480),
                   focal: float = 600.0) -> SyntheticCamera:
    """A camera at ``position`` (m, z up) looking at ``target``."""
    pos, tgt = np.asarray(position, float), np.asarray(target, float)
    f = tgt - pos
    f /= np.linalg.norm(f)
    r = np.cross(f, [0.0, 0.0, 1.0])
    r /= np.linalg.norm(r)
    d = np.cross(f, r)
    R = np.vstack([r, d, f])  # rows: camera x (right), y (down), z (forward) in floor coordinates
    rvec, _ = cv2.Rodrigues(R)
    tvec = -R @ pos
    K = np.array([[focal, 0, (size[0] - 1) / 2], [0, focal, (size[1] - 1) / 2], [0, 0, 1]], dtype=np.float64)
    return SyntheticCamera(K, rvec.reshape(3), tvec.reshape(3), size)


def default_camera(size: tuple[int, int] = (640, 480)) -> SyntheticCamera:
    """Looks down at about 50° on a 2 m × 1.5 m patch of floor (x 0..2, y 0..1.5)."""
    return look_at_camera((1.0, -0.9, 1.9), (1.0, 0.8, 0.0), size)


def floor_image(size: tuple[int, int] = (640, 480), seed: int = 0) -> np.ndarray:
    """A grey, mildly textured floor (BGR)."""
    rng = np.random.default_rng(seed)
    noise = rng.normal(0, 12, (size[1] // 8 + 1, size[0] // 8 + 1)).astype(np.float32)
    noise = cv2.resize(noise, size, interpolation=cv2.INTER_CUBIC)
    grey = np.clip(140 + noise, 0, 255).astype(np.uint8)
    return cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)


_TEXTURES: dict[tuple[str, int, int, int], np.ndarray] = {}


def marker_texture(dictionary: str, marker_id: int, cell_px: int = 16,
                   margin_cells: int = 1) -> tuple[np.ndarray, float]:
    """A marker image with a white quiet zone, and the fraction of its side that is the black marker square."""
    key = (dictionary, marker_id, cell_px, margin_cells)
    d = get_dictionary(dictionary)
    cells = d.markerSize + 2
    if key not in _TEXTURES:
        img = cv2.aruco.generateImageMarker(d, marker_id, cells * cell_px)
        img = cv2.copyMakeBorder(img, margin_cells * cell_px, margin_cells * cell_px, margin_cells * cell_px,
                                 margin_cells * cell_px, cv2.BORDER_CONSTANT, value=255)
        _TEXTURES[key] = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
    return _TEXTURES[key], cells / (cells + 2 * margin_cells)


def square_corners(x: float, y: float, theta: float, side: float) -> np.ndarray:
    """Floor corners of a square of ``side`` m centred at (x, y) whose top edge faces ``theta``: top-left,
    top-right, bottom-right, bottom-left (as seen from above)."""
    h = side / 2
    f = np.array([np.cos(theta), np.sin(theta)]) * h
    left = np.array([-np.sin(theta), np.cos(theta)]) * h
    c = np.array([x, y])
    return np.array([c + f + left, c + f - left, c - f - left, c - f + left])


def paste(frame: np.ndarray, texture: np.ndarray, image_corners: np.ndarray) -> None:
    """Warp ``texture`` onto ``frame`` (in place) so that its corners land on ``image_corners`` (px, TL TR BR BL),
    with anti-aliased edges."""
    h, w = texture.shape[:2]
    src = np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]], dtype=np.float32)
    x0, y0 = np.floor(image_corners.min(axis=0)).astype(int) - 1
    x1, y1 = np.ceil(image_corners.max(axis=0)).astype(int) + 2
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, frame.shape[1]), min(y1, frame.shape[0])
    if x1 <= x0 or y1 <= y0:
        return
    dst = (image_corners - [x0, y0]).astype(np.float32)
    H = cv2.getPerspectiveTransform(src, dst)
    size = (x1 - x0, y1 - y0)
    warped = cv2.warpPerspective(texture, H, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    alpha = _coverage(H, (w, h), size)
    roi = frame[y0:y1, x0:x1].astype(np.float32)
    a = alpha[..., None]
    frame[y0:y1, x0:x1] = np.clip(roi * (1 - a) + warped.astype(np.float32) * a + 0.5, 0, 255).astype(np.uint8)


def _coverage(H: np.ndarray, texture_size: tuple[int, int], size: tuple[int, int], ss: int = 4) -> np.ndarray:
    """Fraction of each destination pixel covered by the warped texture (``ss``×``ss`` supersampling)."""
    w, h = texture_size
    S = np.array([[ss, 0, (ss - 1) / 2], [0, ss, (ss - 1) / 2], [0, 0, 1]], dtype=np.float64)
    big = cv2.warpPerspective(np.ones((h, w), np.float32), S @ H, (size[0] * ss, size[1] * ss),
                              flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return cv2.resize(big, size, interpolation=cv2.INTER_AREA)


def draw_marker(frame: np.ndarray, camera: SyntheticCamera, dictionary: str, marker_id: int,
                pose: tuple[float, float, float], side: float = 0.12, height: float = 0.0) -> np.ndarray:
    """Draw marker ``marker_id`` (black square ``side`` m) at floor ``pose``; returns its true image corners."""
    texture, frac = marker_texture(dictionary, marker_id)
    outer = square_corners(*pose, side / frac)
    paste(frame, texture, camera.project(outer, height))
    return camera.project(square_corners(*pose, side), height)


def draw_disc(frame: np.ndarray, centre: tuple[float, float], radius: float, bgr: tuple[int, int, int]) -> None:
    """A filled anti-aliased disc centred at sub-pixel ``centre`` (px)."""
    shift = 4
    c = (int(round(centre[0] * (1 << shift))), int(round(centre[1] * (1 << shift))))
    cv2.circle(frame, c, int(round(radius * (1 << shift))), bgr, -1, cv2.LINE_AA, shift)


def write_video(path: str | Path, frames: Iterable[np.ndarray], fps: float = 30.0) -> int:
    """Write BGR frames as MJPG (works with opencv-python-headless); returns the number written."""
    writer = None
    n = 0
    try:
        for frame in frames:
            if writer is None:
                size = (frame.shape[1], frame.shape[0])
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
                if not writer.isOpened():
                    raise RuntimeError(f"cannot write {path} (MJPG)")
            writer.write(frame)
            n += 1
    finally:
        if writer is not None:
            writer.release()
    return n
