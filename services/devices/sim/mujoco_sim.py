"""An arm or a humanoid (``bodies.articulated``) simulated in MuJoCo, time in whole model timesteps, no Zenoh.

``BodySim`` is what the ``sim-arm`` and ``sim-humanoid`` devices step in real time and what the IK bench steps
on simulated time. The model is ``bodies.mjcf.build_model`` (names: docs/BODIES.md §2): a position actuator per
joint with the body's gains and torque limit, joint ranges enforced by MuJoCo, a touch sensor per box face.

Speed limits are a servo's profile, as on the real servos: a commanded goal is not handed to the actuator at
once; the goal the actuator sees (``data.ctrl``) moves toward it at most at the joint's ``max_speed`` (or the
command's lower velocity limit), so the joint follows a ramp and never runs faster than that (plus the
servo's own small lag). Limp is a servo with torque off: the actuator's gains are zeroed, the joint is moved by
gravity and by hand, and still reads back; a later command on that joint engages it again from where it is.
"""
from __future__ import annotations

import math
from typing import Iterable, Mapping

import mujoco
import numpy as np

from bodies.articulated import FACES, ArticulatedBody
from bodies.mjcf import build_model
from bodies.servo import ACCEL_TIME_S, profile_step

TOUCH_THRESHOLD_N = 0.05  # N of normal force on a face before it reads pressed (our choice: above solver noise)


class UnknownJoints(ValueError):
    """A command named joints the body lacks (``names``); nothing of it was applied."""

    def __init__(self, names: list[str], known: Iterable[str]) -> None:
        self.names = list(names)
        super().__init__(f"unknown joints {', '.join(map(repr, self.names))} (the body's: {', '.join(known)})")


class UnknownSensor(KeyError):
    """A poke named a touch face the body lacks."""

    def __init__(self, name: str) -> None:
        self.name = name
        super().__init__(f"unknown touch sensor {name!r} (faces are '<link>/<face>' of a link with a box)")

    def __str__(self) -> str:
        return str(self.args[0])


class BodySim:
    """``body`` in MuJoCo, starting at rest in its neutral pose. ``fixed_base``: a floating trunk is welded at its
    start height; ``touch``: the face sensors (off saves a little time where nothing reads them);
    ``accel_time``: s for a goal's ramp to reach a joint's speed limit from rest."""

    def __init__(self, body: ArticulatedBody, *, fixed_base: bool = False, touch: bool = True,
                 accel_time: float = ACCEL_TIME_S) -> None:
        self.body = body
        self.model: mujoco.MjModel = build_model(body, fixed_base=fixed_base, touch=touch)
        self.data: mujoco.MjData = mujoco.MjData(self.model)
        m = self.model
        self.names: tuple[str, ...] = body.names
        joints = body.joints
        jids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in self.names]
        self._aid = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in self.names], int)
        self._qadr = np.array([m.jnt_qposadr[j] for j in jids], int)
        self._vadr = np.array([m.jnt_dofadr[j] for j in jids], int)
        self._index = {n: i for i, n in enumerate(self.names)}
        self._lower = np.array([j.lower for j in joints])
        self._upper = np.array([j.upper for j in joints])
        self.max_speed = np.array([j.max_speed for j in joints])
        self._speed = self.max_speed.copy()          # per-joint ramp speed of the current command
        if not accel_time > 0:
            raise ValueError(f"accel_time: must be > 0, got {accel_time!r}")
        self._accel = self.max_speed / accel_time    # rad/s², the ramps' acceleration
        self._u = np.zeros(len(self.names))          # rad/s, the ramps' speed now
        self._ramping = False
        self._kp = m.actuator_gainprm[self._aid, 0].copy()
        self._bias = m.actuator_biasprm[self._aid, 1:3].copy()   # (-kp, -kv): the position servo's bias
        self._limp = np.zeros(len(self.names), bool)
        first = int(self._aid[0]) if len(self._aid) else 0
        in_order = np.array_equal(self._aid, np.arange(first, first + len(self._aid)))
        self._ctrl = self.data.ctrl[first:first + len(self._aid)] if in_order else None  # a view, not a copy
        self._root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body.links[0].name)
        self._tcp = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "tcp") if body.tcp is not None else -1
        self.sensors: tuple[str, ...] = tuple(body.touch_faces()) if touch else ()
        self._sadr = {s: int(m.sensor_adr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, s)])
                      for s in self.sensors}
        self._geom_link = {mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, link.name): link.name
                           for link in body.links if link.size is not None}
        self._poke_until: dict[str, float] = {}
        self._carry = 0.0   # simulated seconds asked for but not yet a whole timestep
        rest = np.array([body.rest[n] for n in self.names])
        self.data.qpos[self._qadr] = rest
        self.data.ctrl[self._aid] = rest
        self.goal = rest.copy()                      # the commanded goals (ctrl ramps toward them)
        mujoco.mj_forward(m, self.data)

    # -------------------------------------------------------------------------------------------- time
    @property
    def time(self) -> float:
        """Simulated seconds since the start."""
        return float(self.data.time)

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    def step(self, seconds: float) -> None:
        """Advance ``seconds`` of simulated time in whole timesteps (a remainder is kept for the next call)."""
        dt = self.timestep
        self._carry += seconds
        n = int(self._carry / dt + 1e-9)
        if n <= 0:
            return
        self._carry -= n * dt
        m, d, aid = self.model, self.data, self._aid
        k = 0
        moving = self._ramping or not np.array_equal(self.goal, d.ctrl[aid])
        while k < n and moving:
            self._ramp(dt)
            mujoco.mj_step(m, d)
            k += 1
            moving = self._ramping  # a ramp still short of its goal always has a speed
        if k < n:  # every goal reached: nothing to ramp, MuJoCo steps on its own
            mujoco.mj_step(m, d, nstep=n - k)

    def _ramp(self, dt: float) -> None:
        """Move each actuator's goal one timestep toward the commanded goal by the servos' motion profile
        (``bodies.servo``), on a view of ``data.ctrl`` where the actuators are in joint order."""
        ctrl = self._ctrl if self._ctrl is not None else self.data.ctrl[self._aid]
        new, u = profile_step(self.goal, ctrl, self._u, self._speed, self._accel, dt)
        self._u = u
        self._ramping = bool(u.any())
        if self._ctrl is not None:
            self._ctrl[:] = new
        else:
            self.data.ctrl[self._aid] = new

    # -------------------------------------------------------------------------------------------- commands
    def command(self, positions: Mapping[str, float], velocity: Mapping[str, float] | None = None) -> list[str]:
        """New goals for the named joints, clamped to their ranges, ramped at their ``max_speed`` or at
        ``velocity`` (rad/s, lower only) from where the actuator's goal is now. A limp joint named here is
        engaged again, its ramp starting from where the joint is. Returns the names whose goal was clamped;
        raises ``UnknownJoints`` (applying nothing) when a name is not the body's."""
        unknown = [n for n in positions if n not in self._index]
        unknown += [n for n in (velocity or {}) if n not in self._index and n not in unknown]
        if unknown:
            raise UnknownJoints(unknown, self.names)
        clamped = []
        for name, value in positions.items():
            i = self._index[name]
            v = float(value)
            if not math.isfinite(v):
                raise ValueError(f"position of {name!r} is not finite: {value!r}")
            g = min(max(v, self._lower[i]), self._upper[i])
            if g != v:
                clamped.append(name)
            self.goal[i] = g
            s = abs(float(velocity[name])) if velocity and name in velocity else self.max_speed[i]
            self._speed[i] = min(s, self.max_speed[i]) if s > 0 else self.max_speed[i]
            if self._limp[i]:
                self._engage(i)
        return clamped

    def hold(self) -> None:
        """Stop where the actuators' goals are now (a ``stop`` command, the watchdog): every ramp ends there.
        The goal, not the measured position: a joint that sags under gravity must not be told to sag further."""
        self.goal[:] = self.data.ctrl[self._aid]
        self._u[:] = 0.0
        self._ramping = False

    def engage(self, names: Iterable[str] | None = None) -> None:
        """Torque on again for the limp ones of ``names`` (all when None), holding where they are now."""
        idx = range(len(self.names)) if names is None else [self._index_of(n) for n in list(names)]
        for i in idx:
            if self._limp[i]:
                self._engage(i)
                self.goal[i] = self.data.ctrl[self._aid[i]]

    def limp(self, names: Iterable[str] | None = None) -> None:
        """Torque off for ``names`` (all joints when None): zero gains; the joints still read back."""
        idx = range(len(self.names)) if names is None else [self._index_of(n) for n in list(names)]
        for i in idx:
            a = self._aid[i]
            self.model.actuator_gainprm[a, 0] = 0.0
            self.model.actuator_biasprm[a, 1:3] = 0.0
            self.goal[i] = self.data.ctrl[a]  # no ramp runs for a limp joint
            self._u[i] = 0.0
            self._limp[i] = True

    def _index_of(self, name: str) -> int:
        if name not in self._index:
            raise UnknownJoints([name], self.names)
        return self._index[name]

    def _engage(self, i: int) -> None:
        a = self._aid[i]
        q = float(np.clip(self.data.qpos[self._qadr[i]], self._lower[i], self._upper[i]))
        self.data.ctrl[a] = q  # start the ramp where a hand (or gravity) left the joint: no jump at full gain
        self.model.actuator_gainprm[a, 0] = self._kp[i]
        self.model.actuator_biasprm[a, 1:3] = self._bias[i]
        self._limp[i] = False

    @property
    def limp_joints(self) -> tuple[str, ...]:
        return tuple(n for n, off in zip(self.names, self._limp) if off)

    # -------------------------------------------------------------------------------------------- readings
    def positions(self) -> np.ndarray:
        """Joint positions, rad, wire order."""
        return self.data.qpos[self._qadr].copy()

    def velocities(self) -> np.ndarray:
        """Joint velocities, rad/s, wire order."""
        return self.data.qvel[self._vadr].copy()

    def effector(self) -> tuple[float, float, float] | None:
        """The TCP site in the root link's frame (an arm's base), m; None for a body without a TCP."""
        if self._tcp < 0:
            return None
        d = self.data
        rot = d.xmat[self._root].reshape(3, 3)
        x, y, z = rot.T @ (d.site_xpos[self._tcp] - d.xpos[self._root])
        return float(x), float(y), float(z)

    def orientation(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw of the root link (a humanoid's trunk) in the world, rad (ZYX Euler angles)."""
        w, x, y, z = (float(v) for v in self.data.xquat[self._root])
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        return roll, pitch, yaw

    def cog_velocity(self) -> tuple[float, float, float]:
        """Velocity of the centre of mass of the root's subtree (the whole body), m/s, world frame."""
        mujoco.mj_subtreeVel(self.model, self.data)
        x, y, z = self.data.subtree_linvel[self._root]
        return float(x), float(y), float(z)

    def touches(self) -> dict[str, bool]:
        """Every face sensor → pressed now: its touch sensor over ``TOUCH_THRESHOLD_N`` from a contact pushing on
        that face, or an active poke. A foot on the floor reads pressed on its sole, as a real pad would."""
        data, now = self.data.sensordata, self.time
        faces = self._contact_faces()
        return {s: bool(data[a] > TOUCH_THRESHOLD_N and s in faces) or self._poke_until.get(s, -1.0) > now
                for s, a in self._sadr.items()}

    def _contact_faces(self) -> set[str]:
        """The faces that contacts push on, by the contact normal in the box's frame. A touch site spans its
        whole face, so a box's corner on the floor lies in the sites of three faces: the normal says which
        one is pressed (the sole, not the sides)."""
        out = set()
        d = self.data
        for c in d.contact[:d.ncon]:
            for geom, sign in ((c.geom1, 1.0), (c.geom2, -1.0)):  # the normal points from geom1 to geom2
                link = self._geom_link.get(int(geom))
                if link is None:
                    continue
                n = d.geom_xmat[geom].reshape(3, 3).T @ (sign * c.frame[:3])  # outward, in the box's frame
                axis = int(np.argmax(np.abs(n)))
                out.add(f"{link}/{FACES[2 * axis + (0 if n[axis] > 0 else 1)]}")
        return out

    def poke(self, sensor: str, seconds: float) -> None:
        """Make ``sensor`` read pressed for ``seconds`` of simulated time from now."""
        if sensor not in self._sadr:
            raise UnknownSensor(sensor)
        if not (math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"seconds: must be a finite number >= 0, got {seconds!r}")
        self._poke_until[sensor] = self.time + float(seconds)
