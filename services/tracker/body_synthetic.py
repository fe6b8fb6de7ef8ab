"""A simulated demonstrator with known ground truth (seed 004; docs/IMITATION.md §5): a planar arm wearing the five
body markers (head, neck, shoulder, elbow, wrist), writing letters and paths in the air, drawn into synthetic
frames by a camera facing the person, with marker noise. Used by the tests, ``sbd bench imitation`` and ``sbd demo
--imitate``.

Coordinates: the demonstrator's frontal plane as the camera sees it, metres, x to the camera's right, y up. The
person faces the camera, so their right shoulder is on the camera's left; a letter written normally from the
person's side is seen mirrored. The camera maps the plane to pixels by a scale and an offset (``PlaneCamera``),
and ``calibration()`` is the homography the body-marker tracker is given (a vertical board in the person's plane).
A person who steps back by a factor ``k`` in depth appears ``1/k`` times smaller about the camera's axis.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Iterator

import numpy as np

from services.tracker.floor import Calibration, fit_homography
from services.tracker.synthetic import draw_disc, floor_image

#: BGR colours of the markers and the HSV ranges that find them (hues ~0 red, 30 yellow, 60 green, 105 blue,
#: 150 magenta in OpenCV units): the defaults of ``--body`` (body_markers.DEFAULT_COLOURS).
MARKER_BGR = {"head": (30, 30, 220), "neck": (30, 220, 220), "shoulder": (40, 200, 40), "elbow": (220, 80, 30),
              "wrist": (200, 40, 200)}
SKIN_BGR = (150, 160, 175)   # the arm and the body drawn between the markers: grey, unsaturated (no marker's range)
RADIUS_PX = 8.0

# -- letters and paths --------------------------------------------------------------------------------------------


def _arc(cx: float, cy: float, r: float, a0: float, a1: float, n: int = 48) -> np.ndarray:
    a = np.linspace(math.radians(a0), math.radians(a1), n)
    return np.column_stack([cx + r * np.cos(a), cy + r * np.sin(a)])


def _line(p0: tuple[float, float], p1: tuple[float, float], n: int = 16) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)[:, None]
    return np.asarray(p0) * (1 - s) + np.asarray(p1) * s


def _join(*parts: np.ndarray) -> np.ndarray:
    return np.vstack([parts[0], *[p[1:] if np.allclose(p[0], parts[0][-1]) else p for p in parts[1:]]])


#: one stroke each, in a unit box (x right, y up, as the writer sees it)
STROKES: dict[str, np.ndarray] = {
    "e": _join(_line((0.1, 0.5), (0.9, 0.5)), _arc(0.5, 0.5, 0.4, 0.0, 320.0)),
    "s": _join(_arc(0.5, 0.75, 0.25, 20.0, 270.0), _arc(0.5, 0.25, 0.25, 90.0, -160.0)),
    "a": _join(_arc(0.5, 0.45, 0.38, 60.0, 360.0), _line((0.88, 0.45), (0.88, 0.9)), _line((0.88, 0.9), (0.9, 0.0))),
    "o": _arc(0.5, 0.5, 0.45, 90.0, 450.0, 64),
    "c": _arc(0.5, 0.5, 0.45, 50.0, 310.0),
    "z": _join(_line((0.1, 0.9), (0.9, 0.9)), _line((0.9, 0.9), (0.1, 0.1)), _line((0.1, 0.1), (0.9, 0.1))),
    "line": _line((0.0, 0.2), (1.0, 0.8), 32),
    "wave": np.column_stack([np.linspace(0, 1, 64), 0.5 + 0.35 * np.sin(np.linspace(0, 2 * math.pi, 64))]),
}
LETTERS = ("e", "s", "a", "o", "c", "z")
PATHS = ("line", "wave")


def resample(points: np.ndarray, n: int) -> np.ndarray:
    """``n`` points evenly spaced by arc length along a polyline."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    q = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(q, s, points[:, j]) for j in range(points.shape[1])])


def min_jerk(tau: np.ndarray) -> np.ndarray:
    """0..1 → 0..1, zero speed and acceleration at both ends (a hand's stroke)."""
    tau = np.clip(tau, 0.0, 1.0)
    return tau ** 3 * (10 - 15 * tau + 6 * tau ** 2)


# -- the demonstrator -----------------------------------------------------------------------------------------------


@dataclass
class Person:
    """A demonstrator's body, in the plane as the camera sees it (m)."""

    shoulder: tuple[float, float] = (-0.20, 0.0)   # their right shoulder: on the camera's left of the neck
    upper_arm: float = 0.30
    forearm: float = 0.27
    head_neck: float = 0.22                        # head marker (forehead) to neck marker (its base)
    shoulder_width: float = 0.20                   # neck to shoulder, sideways

    @property
    def arm_length(self) -> float:
        return self.upper_arm + self.forearm

    def neck(self) -> np.ndarray:
        return np.array([self.shoulder[0] + self.shoulder_width, self.shoulder[1] + 0.04])

    def head(self) -> np.ndarray:
        return self.neck() + np.array([0.0, self.head_neck])

    def elbow(self, wrist: np.ndarray) -> np.ndarray:
        """The elbow of the planar arm reaching ``wrist`` (elbow below the shoulder–wrist line, as when writing)."""
        s = np.asarray(self.shoulder, float)
        d = wrist - s
        dist = float(np.linalg.norm(d))
        a, b = self.upper_arm, self.forearm
        dist = min(max(dist, abs(a - b) + 1e-6), a + b - 1e-6)
        along = (a * a - b * b + dist * dist) / (2 * dist)
        h = math.sqrt(max(a * a - along * along, 0.0))
        u = d / max(float(np.linalg.norm(d)), 1e-9)
        normal = np.array([u[1], -u[0]])  # to the right of shoulder→wrist: below it for a wrist on the right
        if normal[1] > 0:
            normal = -normal
        return s + u * along + normal * h

    def markers(self, wrist: np.ndarray) -> dict[str, np.ndarray]:
        return {"head": self.head(), "neck": self.neck(), "shoulder": np.asarray(self.shoulder, float),
                "elbow": self.elbow(wrist), "wrist": np.asarray(wrist, float)}


@dataclass
class Demonstration:
    """A person writing one stroke: where the wrist is at each time."""

    stroke: str
    person: Person = field(default_factory=Person)
    size: float = 0.20            # m, the stroke's box
    slant: float = 0.0            # rad, the letter's shear (italic to the writer's right for > 0)
    duration: float = 3.0         # s of writing
    centre: tuple[float, float] = (0.18, 0.02)  # m, from the shoulder (toward the body's centre and up)
    hold: float = 0.5             # s still at the start and at the end
    step_back: float = 1.0        # depth factor reached at the end (1: the person stays put)

    @property
    def total(self) -> float:
        return self.duration + 2 * self.hold

    def wrist(self, t: float) -> np.ndarray:
        """The wrist in the person's plane (before any stepping back)."""
        pts = resample(STROKES[self.stroke], 200)
        u = (pts - 0.5) * self.size
        u[:, 0] += np.tan(self.slant) * u[:, 1]
        u[:, 0] = -u[:, 0]  # written from the person's side: the camera sees it mirrored
        k = float(min_jerk(np.array((t - self.hold) / self.duration)))
        i = k * (len(u) - 1)
        j = min(int(i), len(u) - 2)
        p = u[j] + (u[j + 1] - u[j]) * (i - j)
        return np.asarray(self.person.shoulder) + np.asarray(self.centre) + p

    def depth(self, t: float) -> float:
        """The person's depth over the calibrated plane's (1 at the start)."""
        return 1.0 + (self.step_back - 1.0) * float(min_jerk(np.array(t / self.total)))

    def markers(self, t: float, axis: tuple[float, float] = (0.0, 0.0)) -> dict[str, np.ndarray]:
        """The five markers as the calibrated plane sees them at ``t`` (scaled about the camera's ``axis``)."""
        k = self.depth(t)
        a = np.asarray(axis)
        return {n: a + (p - a) / k for n, p in self.person.markers(self.wrist(t)).items()}


@dataclass
class PlaneCamera:
    """A camera facing the demonstrator's plane: pixels = (x - left) · ppm, (top - y) · ppm."""

    size: tuple[int, int] = (640, 480)
    ppm: float = 600.0          # px per metre in the plane
    left: float = -0.50
    top: float = 0.45

    def to_px(self, p: np.ndarray) -> np.ndarray:
        p = np.asarray(p, float).reshape(-1, 2)
        return np.column_stack([(p[:, 0] - self.left) * self.ppm, (self.top - p[:, 1]) * self.ppm])

    def axis(self) -> tuple[float, float]:
        """The plane point on the camera's optical axis (the image's centre)."""
        w, h = self.size
        return (self.left + (w - 1) / 2 / self.ppm, self.top - (h - 1) / 2 / self.ppm)

    def calibration(self) -> Calibration:
        """The image → plane homography, fitted as ``sbd calibrate camera`` would from four board points."""
        plane = np.array([[self.left + 0.1, self.top - 0.1], [self.left + 0.9, self.top - 0.1],
                          [self.left + 0.9, self.top - 0.7], [self.left + 0.1, self.top - 0.7]])
        return fit_homography(self.to_px(plane), plane, self.size)


def render(camera: PlaneCamera, markers: dict[str, np.ndarray], background: np.ndarray,
           rng: np.random.Generator | None = None, noise_px: float = 0.0,
           hidden: tuple[str, ...] = ()) -> np.ndarray:
    """One frame: the body (grey) and the markers not ``hidden``, each marker's centre jittered by ``noise_px``."""
    import cv2

    frame = background.copy()
    px = {n: camera.to_px(p)[0] for n, p in markers.items()}
    for a, b in (("head", "neck"), ("neck", "shoulder"), ("shoulder", "elbow"), ("elbow", "wrist")):
        cv2.line(frame, tuple(int(v) for v in px[a]), tuple(int(v) for v in px[b]), SKIN_BGR, 6, cv2.LINE_AA)
    for name, bgr in MARKER_BGR.items():
        if name in hidden or name not in px:
            continue
        c = px[name] + (rng.normal(0.0, noise_px, 2) if rng is not None and noise_px > 0 else 0.0)
        draw_disc(frame, (float(c[0]), float(c[1])), RADIUS_PX, bgr)
    return frame


def frames(demo: Demonstration, camera: PlaneCamera | None = None, fps: float = 30.0, seed: int = 0,
           noise_px: float = 0.7, hidden: Callable[[int], tuple[str, ...]] | None = None) \
        -> Iterator[tuple[float, np.ndarray, dict[str, np.ndarray]]]:
    """``(t, frame, true markers in the plane)`` at ``fps`` over the whole demonstration."""
    camera = camera or PlaneCamera()
    rng = np.random.default_rng(seed)
    background = floor_image(camera.size, seed=seed)
    n = int(round(demo.total * fps)) + 1
    for i in range(n):
        t = i / fps
        m = demo.markers(t, camera.axis())
        yield t, render(camera, m, background, rng, noise_px, hidden(i) if hidden else ()), m


def variations(seed: int, n: int) -> list[dict]:
    """``n`` demonstrators' differences (seeded): size, slant, speed, arm length, where they write."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        arm = float(rng.uniform(0.50, 0.68))
        out.append({"person": Person(upper_arm=0.53 * arm, forearm=0.47 * arm, head_neck=float(0.38 * arm
                                     * rng.uniform(0.92, 1.08)), shoulder_width=float(0.34 * arm)),
                    "size": float(rng.uniform(0.16, 0.26)), "slant": float(rng.uniform(-0.2, 0.2)),
                    "duration": float(rng.uniform(2.0, 3.5)),
                    "centre": (float(rng.uniform(0.14, 0.22)), float(rng.uniform(-0.04, 0.06)))})
    return out
