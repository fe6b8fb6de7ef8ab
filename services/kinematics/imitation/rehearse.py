"""Mental rehearsal (seed 004): an action performed on the body model, by the arm model's inverse kinematics and its
forward kinematics, without commanding the robot (docs/IMITATION.md §4). Pure: no Zenoh.

The path is played as the motions service plays a program and the kinematics service follows it: each point is
the goal from its time on, and every tick (the kinematics' 40 Hz) one command steps toward the goal within the
body's limits, integrating on the last command, as the kinematics does. The body schema then performs each
command as the robot's servos will (``ServoModel``: the motion profile that ramps a joint's goal within its
speed and acceleration, docs/DEVICES.md §6.1, and the position servo's lag; speeds and gains from the body
file), and the joints it predicts are read back into the next tick's command as the robot's would be; their
forward kinematics is the predicted path of the tool centre point. Unreachable: a stretch of ticks in which the
model flags the goal unreachable (not there, and no progress), or, once the arm has come onto the path (the
lead-in from where it starts is not counted), the command is more than ``off_m`` from the goal (an unreachable
goal the arm still strains toward); each is reported with its times and how far the command stays from it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from bodies import ArticulatedBody
from bodies.servo import ACCEL_TIME_S, profile_step
from services.kinematics.arm import ArmModel

RATE_HZ = 40.0    # the kinematics service's tick (services/kinematics/service.py)
SETTLE_S = 0.5    # s rehearsed after the last point: the arm's time to reach it (our choice)
OFF_M = 0.01      # m off the goal that counts as not following (ours: a letter at 10 cm/s lags 3 mm)


class ServoModel:
    """How the robot's servos perform a stream of joints commands: the body schema's motor model.

    A command's goal is not reached at once. The servo's motion profile (docs/DEVICES.md §6.1) moves the goal the
    position servo sees toward it at the joint's ``max_speed`` (or the command's lower velocity), accelerating to
    that speed in ``accel_time`` and decelerating to stop on the goal; the position servo follows that goal with a
    first-order lag of ``(kv + damping) / kp`` (where a PD servo tracking a ramp settles: its torque ``kp e``
    balancing the velocity terms). Stepped at the body's timestep, whole steps per tick as the simulator counts
    them. Speeds, gains and timestep are the body file's; the profile's acceleration is the servos' setting.
    Without the profile the prediction cut none of the corners the servos cut: 2.1 mm off the performed path at a
    letter's sharpest turn (docs/IMITATION.md §4)."""

    def __init__(self, body: ArticulatedBody, accel_time: float = ACCEL_TIME_S) -> None:
        if not accel_time > 0:
            raise ValueError(f"accel_time: must be > 0, got {accel_time!r}")
        joints = body.joints
        self.max_speed = np.array([j.max_speed for j in joints])
        self.lower = np.array([j.lower for j in joints])
        self.upper = np.array([j.upper for j in joints])
        self.accel = self.max_speed / accel_time
        self.timestep = float(body.timestep)
        servo = body.servo
        self.lag_s = (servo.kv + servo.damping) / servo.kp
        self._follow = 1.0 - math.exp(-self.timestep / self.lag_s) if self.lag_s > 0 else 1.0
        self.reset(np.array([body.rest[n] for n in body.names]))

    def reset(self, q: Sequence[float]) -> None:
        """At rest at the joints ``q`` (wire order)."""
        self.q = np.array(q, dtype=float)        # the joints
        self.ramp = self.q.copy()               # the goal the position servo sees now
        self.goal = self.q.copy()               # the goal commanded
        self.speed = self.max_speed.copy()      # the command's speed limit
        self.u = np.zeros_like(self.q)          # the ramp's speed now
        self._carry = 0.0

    def command(self, position: Sequence[float], velocity: Sequence[float] | None = None) -> None:
        self.goal = np.clip(np.asarray(position, dtype=float), self.lower, self.upper)
        v = self.max_speed if velocity is None else np.abs(np.asarray(velocity, dtype=float))
        self.speed = np.where(v > 0, np.minimum(v, self.max_speed), self.max_speed)

    def step(self, seconds: float) -> np.ndarray:
        """The joints after ``seconds`` more (a remainder under a timestep is carried to the next call)."""
        ts = self.timestep
        self._carry += seconds
        n = int(self._carry / ts + 1e-9)
        self._carry -= n * ts
        for _ in range(n):
            self.ramp, self.u = profile_step(self.goal, self.ramp, self.u, self.speed, self.accel, ts)
            self.q += (self.ramp - self.q) * self._follow
        return self.q


@dataclass
class Rehearsal:
    """What the body model predicts for a path."""

    t: np.ndarray             # (n,) s, the ticks
    goal: np.ndarray          # (n, 3) m, the goal in force at each tick
    predicted: np.ndarray     # (n, 3) m, the TCP by forward kinematics of the joints the servos reach each tick
    joints: np.ndarray        # (n, joints) rad, each tick's command (wire order)
    unreachable: list[tuple[float, float, float]]  # (t0, t1, largest distance m) of each unreachable stretch
    lead_in_s: float          # s until the prediction first came within OFF_M of its goal (inf: never)

    @property
    def error(self) -> np.ndarray:
        return np.linalg.norm(self.predicted - self.goal, axis=1)

    @property
    def reachable(self) -> bool:
        return not self.unreachable

    def summary(self) -> dict:
        """The figures a status or a reply carries (no arrays)."""
        err = self.error
        return {"ticks": int(len(self.t)), "duration_s": float(self.t[-1]) if len(self.t) else 0.0,
                "lead_in_s": round(self.lead_in_s, 3) if math.isfinite(self.lead_in_s) else None,
                "reachable": self.reachable, "max_error_m": float(err.max()) if len(err) else 0.0,
                "unreachable": [[round(a, 3), round(b, 3), round(d, 5)] for a, b, d in self.unreachable]}


def rehearse(model: ArmModel, times: Sequence[float], points: Sequence[Sequence[float]],
             start: Sequence[float] | None = None, rate_hz: float = RATE_HZ, settle_s: float = SETTLE_S,
             off_m: float = OFF_M, servo: ServoModel | None = None) -> Rehearsal:
    """Rehearse the effector path ``points`` (m, base frame) at ``times`` (s from 0) from the joints ``start``
    (wire order, at rest; default the body's rest pose), the servos performing the commands as ``servo``
    (default: the model's body's, ``ServoModel``). The model is reset before and after: its last command is not
    the robot's."""
    t_in = np.asarray(times, dtype=float)
    p_in = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(t_in) != len(p_in) or len(t_in) == 0:
        raise ValueError(f"points: expected one point per time, got {len(p_in)} points for {len(t_in)} times")
    dt = 1.0 / rate_hz
    n = int(math.ceil((t_in[-1] + settle_s) / dt)) + 1
    ticks = np.arange(n) * dt
    q = np.array(model.rest if start is None else start, dtype=float)
    servo = ServoModel(model.profile.body) if servo is None else servo
    servo.reset(q)
    model.reset()
    goal, pred, joints, flags = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, len(q))), np.zeros(n, bool)
    dist = np.zeros(n)
    k = 0
    try:
        for i, now in enumerate(ticks):
            while k + 1 < len(t_in) and t_in[k + 1] <= now + 1e-9:
                k += 1
            target = {"kind": "effector", "position": p_in[k].tolist()}
            resyncs = model.counts["resyncs"]
            cmd = model.command(target, q, dt)   # the joints read: where the servos have them
            servo.command(cmd.position, cmd.velocity)
            q = servo.step(dt).copy()
            joints[i], goal[i] = cmd.position, p_in[k]
            pred[i] = model.fk(q)[0]
            # a tick that restarted from the joints read (servos far behind their commands, on a long way
            # there) loses ground by design: slow, not unreachable
            flags[i] = model.unreachable and model.counts["resyncs"] == resyncs
            dist[i] = model.distance_m
    finally:
        model.reset()
    # the lead-in ends when the arm (the prediction, not the command ahead of it) first comes onto the path
    on = np.flatnonzero((dist <= off_m) & (np.linalg.norm(pred - goal, axis=1) <= off_m))
    lead_in = float(ticks[on[0]]) if len(on) else math.inf
    if len(on):
        flags |= (dist > off_m) & (ticks >= lead_in)
    stretches = []
    i = 0
    while i < n:
        if flags[i]:
            j = i
            while j + 1 < n and flags[j + 1]:
                j += 1
            stretches.append((float(ticks[i]), float(ticks[j]), float(dist[i:j + 1].max())))
            i = j + 1
        else:
            i += 1
    return Rehearsal(ticks, goal, pred, joints, stretches, lead_in)


def path_distance(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Each of ``points``' distance to the polyline ``path`` (both (n, 3), m): how far apart two paths are as
    shapes, whatever the timing along them (a servo's lag moves a point along its path, not off it)."""
    p = np.asarray(points, dtype=float)[:, None, :]
    a, b = np.asarray(path, dtype=float)[:-1][None], np.asarray(path, dtype=float)[1:][None]
    if a.shape[1] == 0:
        return np.linalg.norm(p[:, 0] - np.asarray(path, float)[0], axis=1)
    ab = b - a
    s = np.clip(((p - a) * ab).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-18), 0.0, 1.0)
    return np.linalg.norm(p - (a + s[..., None] * ab), axis=-1).min(axis=1)
