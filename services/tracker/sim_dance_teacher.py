"""A scripted teacher moving seed 001's follower spine (the dog) in reaction to the leader puppet.

``SimDanceTeacher(style, config, seed).step(dt, leader_positions) -> (names, positions)``: ``leader_positions`` are
the leader's joints now, in ``JOINT_NAMES`` order (a sequence of 4 floats) or as a ``{name: rad}`` mapping; the
answer is the follower's joints after ``dt`` seconds, in ``JOINT_NAMES`` order, within ±``joint_limit``.

The teacher reacts to the leader as it was ``delay`` seconds ago (drawn per teacher, ~0.2 s: a person's reaction
time) and moves each joint at most ``max_speed`` rad/s. Styles:

- ``mirror``: copies the leader as a mirror image (they face each other): head_tilt and body_tilt as they are,
  body_roll and body_pan negated;
- ``counter``: the opposite phase of the mirror image: head_tilt and body_tilt negated, body_roll and body_pan as
  the leader's, so the follower leans and turns away when the mirror would lean and turn toward;
- ``sway``: its own slow sway (0.3-0.5 Hz, mostly body_roll, some pan and head), ignoring the leader's moves but
  swaying wider the more energetic the leader is (low-passed mean joint speed).

Each teacher has a slightly imperfect gain per joint (0.85-1.0) and a slow random drift (a few hundredths of a
radian), so two demonstrations differ. Deterministic for a seed.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from services.tracker.sim_puppet import JOINT_NAMES, SimPuppet
from services.tracker.sim_walker import check_dt, make_rng

DANCE_STYLES: tuple[str, ...] = ("mirror", "counter", "sway")

_MIRROR = np.array([1.0, -1.0, -1.0, 1.0])  # head_tilt, body_roll, body_pan, body_tilt


class UnknownDanceStyleError(ValueError):
    """The dance style name is not known; the message lists the known ones."""


class DanceTeacherError(ValueError):
    """A dance-teacher setting or input is invalid; the message names the field or joint."""


@dataclass(frozen=True)
class DanceTeacherConfig:
    """Settings of ``SimDanceTeacher``."""

    delay: tuple[float, float] = (0.15, 0.25)  # s, reaction delay range; our choice (a person reacts in ~0.2 s)
    max_speed: float = 6.0  # rad/s per joint; our choice (below a Dynamixel AX-12's ~11 rad/s no-load)
    joint_limit: float = 1.0  # rad, every joint stays within ±this; our choice (a servo spine's range)
    gain: tuple[float, float] = (0.85, 1.0)  # per-joint copying gain range; our choice (imperfect teacher)
    drift: float = 0.03  # rad, size of the slow random drift added to every joint; our choice
    drift_tau: float = 2.0  # s, time constant of that drift; our choice
    sway_hz: tuple[float, float] = (0.3, 0.5)  # Hz, range of the sway style's own frequency; our choice
    sway_amplitude: tuple[float, float] = (0.15, 0.8)  # rad of body_roll at a still / an energetic leader; ours
    energy_ref: float = 2.0  # rad/s of mean leader joint speed that counts as fully energetic; our choice
    energy_tau: float = 1.0  # s, low-pass time constant of the leader's energy; our choice

    def __post_init__(self) -> None:
        lo, hi = self.delay
        if not (0 <= lo <= hi and math.isfinite(hi)):
            raise DanceTeacherError(f"delay: expected 0 <= low <= high, got {self.delay!r}")
        for name in ("max_speed", "joint_limit", "drift_tau", "energy_ref", "energy_tau"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise DanceTeacherError(f"{name}: expected a positive number, got {v!r}")
        if not (math.isfinite(self.drift) and self.drift >= 0):
            raise DanceTeacherError(f"drift: expected a number >= 0, got {self.drift!r}")
        for name in ("gain", "sway_hz", "sway_amplitude"):
            lo, hi = getattr(self, name)
            if not (0 <= lo <= hi and math.isfinite(hi)):
                raise DanceTeacherError(f"{name}: expected 0 <= low <= high, got {getattr(self, name)!r}")


def leader_vector(leader_positions: Sequence[float] | Mapping[str, float]) -> np.ndarray:
    """The leader's joints as a (4,) array in ``JOINT_NAMES`` order, validated."""
    if isinstance(leader_positions, Mapping):
        vals = []
        for name in JOINT_NAMES:
            if name not in leader_positions:
                raise DanceTeacherError(f"leader_positions: joint {name!r} missing")
            vals.append(leader_positions[name])
    else:
        vals = list(leader_positions)
        if len(vals) != len(JOINT_NAMES):
            raise DanceTeacherError(f"leader_positions: expected {len(JOINT_NAMES)} values "
                                    f"({', '.join(JOINT_NAMES)}), got {len(vals)}")
    out = np.empty(len(JOINT_NAMES))
    for i, (name, v) in enumerate(zip(JOINT_NAMES, vals)):
        if isinstance(v, bool):
            raise DanceTeacherError(f"leader_positions: {name}: expected a number, got {v!r}")
        try:
            out[i] = float(v)
        except (TypeError, ValueError):
            raise DanceTeacherError(f"leader_positions: {name}: expected a number, got {v!r}") from None
        if not math.isfinite(out[i]):
            raise DanceTeacherError(f"leader_positions: {name}: not finite ({v!r})")
    return out


def mirror_joints_target(names: Sequence[str], before: Sequence[float], after: Sequence[float], dt: float,
                         frame: int, now: float) -> dict:
    """A joints target (docs/WIRE.md §4.1) that puts a follower spine where the teacher's is now, moving as it
    moved over the last ``dt``: the wizard of oz of seed 001, a person puppeting the robot live."""
    return {"t": now, "kind": "joints", "name": list(names), "position": [float(p) for p in after],
            "delta": [float(a) - float(b) for a, b in zip(after, before)], "dt": dt, "dataset": "imitate",
            "frame": frame, "cost": 0.0}


class SimDanceTeacher:
    """The follower's teacher in ``style`` (see the module docstring)."""

    names: tuple[str, ...] = JOINT_NAMES

    def __init__(self, style: str, config: DanceTeacherConfig | None = None,
                 seed: int | np.random.Generator | np.random.SeedSequence | None = 0) -> None:
        if style not in DANCE_STYLES:
            raise UnknownDanceStyleError(f"style: unknown dance style {style!r} (known: {', '.join(DANCE_STYLES)})")
        self.style = style
        self.config = c = config or DanceTeacherConfig()
        r = self._rng = make_rng(seed)
        self.delay = float(r.uniform(*c.delay))
        self._gain = r.uniform(c.gain[0], c.gain[1], size=4)
        self._sway_hz = float(r.uniform(*c.sway_hz))
        self._sway_phase = r.uniform(0, 2 * math.pi, size=4)
        self._t = 0.0
        self._pos = np.zeros(4)
        self._drift = np.zeros(4)
        self._energy = 0.0
        self._history: deque[tuple[float, np.ndarray]] = deque()
        self._last_leader: np.ndarray | None = None

    @property
    def t(self) -> float:
        return self._t

    @property
    def positions(self) -> tuple[float, ...]:
        return tuple(float(v) for v in self._pos)

    @property
    def energy(self) -> float:
        """The leader's low-passed mean joint speed, rad/s."""
        return self._energy

    def _delayed(self, t: float) -> np.ndarray:
        """The leader's joints at time t (linear interpolation in the history; the oldest before it starts)."""
        h = self._history
        if t <= h[0][0]:
            return h[0][1]
        for (t0, p0), (t1, p1) in zip(reversed(list(h)[:-1]), reversed(list(h)[1:])):
            if t0 <= t <= t1:
                f = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
                return p0 + f * (p1 - p0)
        return h[-1][1]

    def _target(self, lead: np.ndarray) -> np.ndarray:
        c = self.config
        if self.style == "mirror":
            return self._gain * _MIRROR * lead
        if self.style == "counter":
            return -self._gain * _MIRROR * lead
        # sway
        e = min(self._energy / c.energy_ref, 1.0)
        a = c.sway_amplitude[0] + (c.sway_amplitude[1] - c.sway_amplitude[0]) * e
        w = 2 * math.pi * self._sway_hz * self._t
        shape = np.array([0.3 * math.sin(2 * w + self._sway_phase[0]),  # head bobs twice a sway
                          math.sin(w + self._sway_phase[1]),
                          0.5 * math.sin(0.5 * w + self._sway_phase[2]),
                          0.2 * math.sin(w + self._sway_phase[3])])
        return self._gain * a * shape

    def step(self, dt: float, leader_positions: Sequence[float] | Mapping[str, float]
             ) -> tuple[tuple[str, ...], tuple[float, ...]]:
        """Observe the leader now, move for ``dt`` seconds; returns ``(JOINT_NAMES, follower positions)``."""
        dt = check_dt(dt)
        lead = leader_vector(leader_positions)
        c = self.config
        if self._last_leader is not None and dt > 0:
            speed = float(np.mean(np.abs(lead - self._last_leader))) / dt
            self._energy += dt / (c.energy_tau + dt) * (speed - self._energy)
        self._last_leader = lead
        self._history.append((self._t, lead))
        while len(self._history) > 2 and self._history[1][0] <= self._t - self.delay - 0.5:
            self._history.popleft()
        target = self._target(self._delayed(self._t - self.delay))
        if dt > 0 and c.drift > 0:
            a = math.exp(-dt / c.drift_tau)
            self._drift = a * self._drift + c.drift * math.sqrt(1 - a * a) * self._rng.standard_normal(4)
        target = target + self._drift
        lim = c.joint_limit
        target = np.clip(target, -lim, lim)
        step = c.max_speed * dt
        self._pos = np.clip(self._pos + np.clip(target - self._pos, -step, step), -lim, lim)
        self._t += dt
        return JOINT_NAMES, tuple(float(v) for v in self._pos)


def run_dance(style: str, duration: float = 60.0, rate: float = 40.0, seed: int = 0
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Simulate a puppet (seeded from ``seed``) and a teacher in ``style`` together at ``rate`` Hz.

    Returns ``(t, leader, follower)``: times (N,) in s and N×4 joint arrays in ``JOINT_NAMES`` order.
    """
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise DanceTeacherError(f"rate: expected a positive number of Hz, got {rate!r}")
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise DanceTeacherError(f"duration: expected a positive number of seconds, got {duration!r}")
    puppet_seed, teacher_seed = np.random.SeedSequence(seed).spawn(2)
    puppet = SimPuppet(seed=puppet_seed)
    teacher = SimDanceTeacher(style, seed=teacher_seed)
    n = int(round(duration * rate))
    dt = 1.0 / rate
    leader = np.empty((n, 4))
    follower = np.empty((n, 4))
    for k in range(n):
        _, lp = puppet.step(dt)
        leader[k] = lp
        _, fp = teacher.step(dt, lp)
        follower[k] = fp
    return np.arange(1, n + 1) * dt, leader, follower
