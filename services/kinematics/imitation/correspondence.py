"""The correspondence between a demonstrator's body and the arm's (seed 004), pure: body markers → effector targets
(docs/IMITATION.md §2).

The demonstrator's markers come in metres in the camera's frontal plane, x to the camera's right, y up (a
calibrated vertical plane; a third coordinate, a depth where the source has one, counts in the lengths but is not
mapped: the seed's motions are planar). The rules:

- **origin**: the demonstrator's shoulder is the origin of the robot's workspace: the wrist's offset from the
  shoulder is what is mapped, and it lands at ``origin`` (the robot's shoulder, carried forward into the plane the
  arm draws in; the base frame, x forward, y left, z up);
- **scale** = the robot's ``reach`` (in that plane) over the demonstrator's arm length (shoulder–elbow plus
  elbow–wrist), measured live, so a tall and a short person both fill the robot's reach;
- **mirror** (on by default, the seed's "mirror effect"): the robot faces the person and moves as their mirror
  image, its effector going to the side of the world the person's hand goes to; off, it uses its own arm's side
  as the person uses theirs;
- **head and neck keep the scale honest**: the arm's apparent length changes as the person steps nearer or farther
  (a calibrated plane is right at one distance only), and an estimate over many frames lags behind. The head–neck
  length is rigid, nearly always seen and never foreshortened by the arm's own motion, so the arm length is the
  body's proportion (arm over head–neck, a median over ``window`` frames: it holds while the person moves) times
  the head–neck length of the last ``head_window`` frames. Without head and neck the arm's own recent length is
  used.

A marker lost for a frame is never guessed: without the shoulder or the wrist there is no target that frame.
No Zenoh here (docs/CONVENTIONS.md).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from common.config import ConfigError, check_fields, option

BODY_PARTS = ("head", "neck", "shoulder", "elbow", "wrist")


class CorrespondenceError(ConfigError):
    """A bad correspondence setting; the message names it."""


@dataclass
class CorrespondenceConfig:
    """How a demonstrator's wrist becomes the arm's effector target."""

    # the SO-101's shoulder-lift axis is 0.117 m above its base; carried forward to x = 0.22 m, the middle of its
    # comfortable reach (docs/HANDS.md §4's box), the plane it draws in
    origin: tuple[float, ...] = option((0.22, 0.0, 0.117), "m, base frame: where the demonstrator's shoulder "
                                       "lands (default: the SO-101's shoulder in its drawing plane)")
    # our choice: an arm stretched sideways maps 0.2 m from the shoulder, where the SO-101 still reaches in that
    # plane (the letters a person writes in front of the chest land within ~0.12 m of it; docs/IMITATION.md §2)
    reach: float = option(0.2, "m: the robot's reach in its drawing plane, what the demonstrator's arm length "
                               "scales to", gt=0)
    mirror: bool = option(True, "the robot moves as the person's mirror image (seed 004); off: as their double")
    window: int = option(90, "frames the body's proportion (arm over head-neck) is a median of (3 s at 30 fps; "
                             "our choice)", ge=1)
    head_window: int = option(5, "frames the head-neck length is a median of (our choice: at 30 fps it lags two "
                                 "frames, 2.5 mm of a letter while a person steps back 60% in a second)", ge=1)
    hold_s: float = option(0.5, "s a length measured in an earlier frame stands in for one not seen now", gt=0)

    def __post_init__(self) -> None:
        check_fields(self, CorrespondenceError)
        if len(self.origin) != 3 or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in self.origin):
            raise CorrespondenceError(f"option 'origin': expected three finite numbers, got {list(self.origin)}")


@dataclass(frozen=True)
class Mapped:
    """One frame's effector target and the figures it was made with."""

    position: tuple[float, float, float]   # m, base frame
    scale: float                           # robot m per demonstrator m
    arm_length: float                      # m, the demonstrator's arm as used this frame
    head_neck: float | None                # m, this frame's head-neck length (smoothed), None without


def _vec(points: Mapping[str, Sequence[float]], name: str) -> np.ndarray | None:
    p = points.get(name)
    if p is None:
        return None
    v = np.asarray(p, dtype=float).reshape(-1)
    if v.size < 2 or not np.all(np.isfinite(v)):
        return None
    return np.pad(v[:3], (0, max(0, 3 - v.size)))


class Correspondence:
    """``update(t, points)`` per frame → ``Mapped`` or None (no shoulder or wrist, or no arm length yet)."""

    def __init__(self, config: CorrespondenceConfig | None = None) -> None:
        self.config = c = config or CorrespondenceConfig()
        self.origin = np.array(c.origin, dtype=float)
        self.ratios: deque[float] = deque(maxlen=c.window)        # arm / head-neck, frames with all five
        self.head_neck: deque[tuple[float, float]] = deque(maxlen=c.head_window)  # (t, length)
        self.arm: deque[tuple[float, float]] = deque(maxlen=c.head_window)        # (t, shoulder-elbow-wrist)
        self.counts = {"frames": 0, "mapped": 0, "no_shoulder": 0, "no_wrist": 0, "no_length": 0}

    def reset(self) -> None:
        """Forget the person (another demonstrator steps in)."""
        self.ratios.clear()
        self.head_neck.clear()
        self.arm.clear()

    def _recent(self, held: deque[tuple[float, float]], t: float) -> float | None:
        values = [v for when, v in held if t - when <= self.config.hold_s]
        return float(np.median(values)) if values else None

    def arm_length(self, t: float) -> tuple[float | None, float | None]:
        """(the arm length to scale by, the head-neck length) at ``t`` from what was measured so far."""
        hn = self._recent(self.head_neck, t)
        if hn is not None and self.ratios:
            return float(np.median(self.ratios)) * hn, hn
        return self._recent(self.arm, t), hn

    def update(self, t: float, points: Mapping[str, Sequence[float]]) -> Mapped | None:
        """One frame's markers (name → [x, y(, z)] m, lost ones absent) → its target, or None."""
        self.counts["frames"] += 1
        p = {n: _vec(points, n) for n in BODY_PARTS}
        head, neck, shoulder, elbow, wrist = (p[n] for n in BODY_PARTS)
        arm = None
        if shoulder is not None and elbow is not None and wrist is not None:
            arm = float(np.linalg.norm(elbow - shoulder) + np.linalg.norm(wrist - elbow))
            self.arm.append((t, arm))
        if head is not None and neck is not None:
            hn = float(np.linalg.norm(head - neck))
            if hn > 0:
                self.head_neck.append((t, hn))
                if arm is not None:
                    self.ratios.append(arm / hn)
        if shoulder is None:
            self.counts["no_shoulder"] += 1
            return None
        if wrist is None:
            self.counts["no_wrist"] += 1
            return None
        length, hn = self.arm_length(t)
        if length is None or length <= 0:
            self.counts["no_length"] += 1
            return None
        self.counts["mapped"] += 1
        return self.map(wrist - shoulder, length, hn)

    def map(self, offset: np.ndarray, arm_length: float, head_neck: float | None = None) -> Mapped:
        """The wrist's ``offset`` from the shoulder (plane m) for an arm of ``arm_length`` → the target."""
        c = self.config
        s = c.reach / arm_length
        # plane x is the camera's right, which is the robot's right (-y) as it faces the person
        side = -1.0 if c.mirror else 1.0
        x, y, z = self.origin + np.array([0.0, side * s * offset[0], s * offset[1]])
        return Mapped((float(x), float(y), float(z)), s, arm_length, head_neck)
