"""The workspace mapping of seed 003 (PRESS): a tracked hand's position in the camera frame → an end-effector
position in the robot's base frame, by scaling the hand's box (camera metres) into the arm's reachable box.

Frames (docs/WIRE.md §10): the hand is in the camera's metric frame (x right, y up, z toward the camera: a
hand in front of the camera has z < 0); the target in the robot's base frame (REP-103: x forward, y left,
z up). ``axes`` says which camera axis, with which sign, drives each robot axis: the default ``-z,-x,y`` is a
robot facing the person beside the camera, as a mirror (the hand pushed toward the robot moves the effector
forward, the hand moving to the image's right — the person's left — moves it to the robot's right).

With ``uniform`` (the default) one scale serves all three axes, the largest that fits the hand's box into the
robot's, so a circle drawn in the air stays a circle; otherwise each axis is stretched on its own. A position
outside the hand's box maps outside the robot's and is clamped onto it (the arm is never sent where it cannot
reach). The hand's box is calibrated from a sweep of the hand (``fit_box``; ``sbd calibrate hand``,
docs/HANDS.md §4).

Used by the hand tracker (``--robot R`` turns a closed hand into ``target/R``); it lives in ``common`` so that
the kinematics, the motions service and the benches can use the same mapping. No Zenoh here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from common.config import ConfigError, check_fields, from_mapping, load_toml, option

AXIS_NAMES = ("x", "y", "z")


class WorkspaceError(ConfigError):
    """A bad workspace mapping; the message names the field."""


def parse_axes(axes: Sequence[str]) -> tuple[tuple[int, float], ...]:
    """``("-z", "-x", "y")`` → ``((2, -1.0), (0, -1.0), (1, 1.0))``: for each robot axis, the camera axis and
    its sign. Each camera axis is used once."""
    if len(axes) != 3:
        raise WorkspaceError(f"option 'axes': expected three axes (robot x, y, z), got {list(axes)}")
    out = []
    for item in axes:
        text = item.strip().lower()
        sign = -1.0 if text.startswith("-") else 1.0
        name = text.lstrip("+-")
        if name not in AXIS_NAMES:
            raise WorkspaceError(f"option 'axes': {item!r} is not one of x, y, z, -x, -y, -z")
        out.append((AXIS_NAMES.index(name), sign))
    if len({a for a, _ in out}) != 3:
        raise WorkspaceError(f"option 'axes': {list(axes)} uses a camera axis twice")
    return tuple(out)


@dataclass
class WorkspaceConfig:
    """The mapping's settings, as the TOML file ``sbd calibrate hand`` writes (keys of the same names)."""

    # our choice: a hand sweeping ±25 cm sideways, ±20 cm up and down, 40..80 cm from the camera
    hand_low: tuple[float, ...] = option((-0.25, -0.20, -0.80), "m, camera frame: the hand's box, low corner")
    hand_high: tuple[float, ...] = option((0.25, 0.20, -0.40), "m, camera frame: the hand's box, high corner")
    # our choice: the SO-101's comfortable reach in front of its base (docs/HANDS.md §4; the bench's shapes
    # lie around (0.23, 0, 0.16))
    robot_low: tuple[float, ...] = option((0.15, -0.12, 0.06), "m, robot base frame: the reachable box, low corner")
    robot_high: tuple[float, ...] = option((0.31, 0.12, 0.26), "m, robot base frame: the reachable box, high corner")
    axes: tuple[str, ...] = option(("-z", "-x", "y"), "camera axis (and sign) that drives robot x, y, z")
    uniform: bool = option(True, "one scale for all axes (shapes keep their proportions)")

    def __post_init__(self) -> None:
        check_fields(self, WorkspaceError)
        for low, high in (("hand_low", "hand_high"), ("robot_low", "robot_high")):
            lo, hi = getattr(self, low), getattr(self, high)
            for name, v in ((low, lo), (high, hi)):
                if len(v) != 3 or not all(isinstance(c, (int, float)) and math.isfinite(c) for c in v):
                    raise WorkspaceError(f"option {name!r}: expected three finite numbers, got {list(v)}")
            for k in range(3):
                if not hi[k] > lo[k]:
                    raise WorkspaceError(f"option {high!r}: {AXIS_NAMES[k]} {hi[k]} is not above "
                                         f"{low} {lo[k]}")
        parse_axes(self.axes)


class WorkspaceMap:
    """``to_robot(position)``: a camera-frame hand position → a reachable robot-frame effector position."""

    def __init__(self, config: WorkspaceConfig | None = None) -> None:
        self.config = config or WorkspaceConfig()
        c = self.config
        self.axes = parse_axes(c.axes)
        self.robot_low = np.array(c.robot_low, float)
        self.robot_high = np.array(c.robot_high, float)
        hand_low, hand_high = np.array(c.hand_low, float), np.array(c.hand_high, float)
        # the hand's box seen along the robot's axes (a negative sign flips an interval)
        idx = [a for a, _ in self.axes]
        signs = np.array([s for _, s in self.axes])
        ends = np.stack([hand_low[idx] * signs, hand_high[idx] * signs])
        self.src_low, self.src_high = ends.min(axis=0), ends.max(axis=0)
        self.index, self.signs = idx, signs
        scale = (self.robot_high - self.robot_low) / (self.src_high - self.src_low)
        self.scale = np.full(3, scale.min()) if c.uniform else scale
        # centre on centre: the middle of the hand's box lands in the middle of the robot's
        self.offset = (self.robot_low + self.robot_high) / 2 - self.scale * (self.src_low + self.src_high) / 2

    def to_robot(self, position: Sequence[float], clamp: bool = True) -> list[float]:
        """The effector position (robot base frame, m) for a hand at ``position`` (camera frame, m)."""
        p = np.asarray(position, float)
        out = self.offset + self.scale * (p[self.index] * self.signs)
        if clamp:
            out = np.clip(out, self.robot_low, self.robot_high)
        return [float(v) for v in out]

    def to_camera(self, effector: Sequence[float]) -> list[float]:
        """The inverse of ``to_robot`` without clamping: where the hand must be for ``effector``."""
        e = (np.asarray(effector, float) - self.offset) / self.scale
        out = np.zeros(3)
        out[self.index] = e * self.signs
        return [float(v) for v in out]


def fit_box(positions: Sequence[Sequence[float]], quantile: float = 0.02,
            margin: float = 0.02) -> tuple[list[float], list[float]]:
    """The hand's box from a sweep: the ``quantile``..``1-quantile`` range of each axis (outliers left out),
    widened by ``margin`` m each side. Needs at least 10 positions."""
    p = np.asarray(positions, float).reshape(-1, 3)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) < 10:
        raise WorkspaceError(f"hand box: need at least 10 positions, got {len(p)}")
    lo, hi = np.quantile(p, [quantile, 1 - quantile], axis=0)
    lo, hi = lo - margin, hi + margin
    return [float(v) for v in lo], [float(v) for v in hi]


def load_workspace(path: str) -> WorkspaceMap:
    """A mapping from a TOML file (``sbd calibrate hand --out``); errors name the file and the key."""
    try:
        return WorkspaceMap(from_mapping(WorkspaceConfig, load_toml(path), source=path))
    except WorkspaceError:
        raise
    except ConfigError as exc:  # an unknown key, a wrong type, a missing file: one error type for the caller
        raise WorkspaceError(str(exc)) from None
