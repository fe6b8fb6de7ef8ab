"""Arm kinematic model: resolved motion rate control (docs/ALGORITHMS.md §2.3), and the joints pass-through that
arms and humanoids share.

An ``effector`` target (docs/WIRE.md §10: a tool-centre-point position in the base frame, optional orientation
``w x y z`` and gripper ``0..1``) becomes a ``joints`` command each tick: damped least squares on the TCP's
position Jacobian (MuJoCo's ``mj_jacSite`` on the model's own ``MjModel``/``MjData``, kinematics only, no
dynamics), the orientation as a low-weight task in the position task's null space, a limit-avoiding pull toward
the body's rest pose below both, joint ranges clamped and the whole step scaled so that no joint passes its
``max_speed`` (the direction in joint space is kept). A target the body cannot reach is approached as closely as
it allows and flagged (``unreachable``, ``distance_m``); it never raises. A ``joints`` target passes through
with the same limits.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar, Mapping, Sequence

import numpy as np

from bodies import ArmBody, ArticulatedBody, HumanoidBody, load_body
from common.config import ConfigError, check_fields, option

from .profiles import _Profile
from .spine import MIN_VELOCITY, JointsCommand

#: The bodies the profiles default to: the SO-101 arm, the OP3 humanoid.
_SO101, _OP3 = load_body("so101"), load_body("op3")


#: m², the damping of the null-space projector ``I - Jᵀ (J Jᵀ + ε I)⁻¹ J``. The task's own damping (λ², 1e-4) would
#: leak a share λ²/(σ² + λ²) of the rest-pose pull into the TCP's position every tick (a standing error of 60 µm
#: with one solve a tick); the projector's eigenvalues stay within 0..1 however small ε, so it needs none.
NULL_EPS = 1e-10
#: rad, the most of an orientation error taken on in one tick (our choice: a first-order step much larger moves
#: the TCP off its position by its second-order terms faster than the position task brings it back)
MAX_TURN = 0.1
#: halvings of a step that moved the TCP away from a target it had not reached, the last one to no step (ours)
MAX_HALVINGS = 6


class ArmTargetError(ValueError):
    """A target the model cannot use (wrong kind, a bad field); the message names the field. Nothing is
    commanded for it."""


@dataclass(frozen=True)
class ServoBodyProfile(_Profile):
    """An articulated body and how its joints are commanded."""

    kind: ClassVar[str] = "articulated"
    body: ArticulatedBody
    # a joint read this far from the last command means someone else moved it (a person posed a limp arm):
    # the integration restarts from what is read; under it, the commands integrate on themselves, so a
    # position servo's lag does not slow the arm down (our choice)
    resync: float = option(0.2, "rad between a joint read and its last command that restarts from the joints read",
                           gt=0)

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def names(self) -> tuple[str, ...]:
        return self.body.names


@dataclass(frozen=True)
class HumanoidProfile(ServoBodyProfile):
    """A humanoid (the OP3): its joints, commanded in joint space."""

    kind: ClassVar[str] = "humanoid"
    body: HumanoidBody = _OP3


@dataclass(frozen=True)
class ArmProfile(ServoBodyProfile):
    """An arm with a tool centre point, and the RMRC settings (a body file's ``[kinematics]`` table)."""

    kind: ClassVar[str] = "arm"
    body: ArmBody = _SO101
    damping: float = option(0.01, "m, the damped least squares' lambda (bounds joint motion near a "
                                  "singularity or an unreachable target)", gt=0)
    iterations: int = option(1, "linearised solves per tick (more refine the step: 46 µm → 0.5 µm tracking the "
                                "5 cm circle of sbd bench ik kinematically, at a cost)",
                             ge=1)
    orientation_weight: float = option(0.3, "share of the orientation error corrected per tick, in the "
                                            "position task's null space (0: ignore a target's orientation)",
                                       ge=0, le=1)
    null_gain: float = option(0.05, "share of the way to the rest pose per tick in the tasks' null space, "
                                    "stronger near a joint limit", ge=0, le=1)
    tolerance_m: float = option(0.0005, "m: a TCP this close to its target has reached it; farther, with no "
                                        "progress and no speed limit in the way, the target is unreachable", gt=0)
    stall_m: float = option(0.00005, "m of progress a tick under which a target not reached is unreachable",
                            gt=0)
    gripper_joint: str = option("", "the gripper's joint ('': the one joint off the TCP's chain, if any)")



@dataclass(frozen=True)
class EffectorTarget:
    """The fields of an ``effector`` target the model uses."""

    position: np.ndarray                 # m, base frame
    orientation: np.ndarray | None       # w x y z, unit
    gripper: float | None                # 0 (the joint's lower end) .. 1 (its upper end)
    dt: float | None                     # s to reach it (None: as fast as the joints allow)


@dataclass(frozen=True)
class JointGoal:
    """The fields of a ``joints`` target the model uses: where the joints are to be one tick on."""

    goals: dict[str, float]


def _field(target: Mapping[str, Any], key: str) -> Any:
    if key not in target:
        raise ArmTargetError(f"{key}: missing")
    return target[key]


def _finite(key: str, values: Any, n: int | None = None) -> np.ndarray:
    if type(values) is not list and (isinstance(values, (str, bytes, Mapping)) or not hasattr(values, "__len__")):
        raise ArmTargetError(f"{key}: expected a list of numbers, got {values!r}")
    if n is not None and len(values) != n:
        raise ArmTargetError(f"{key}: expected {n} numbers, got {len(values)}")
    for v in values:  # numbers only: numpy would read "1.0" or True as a number
        if type(v) is not float and (isinstance(v, bool) or not isinstance(v, (int, float, np.number))):
            raise ArmTargetError(f"{key}: expected a list of numbers, got {values!r}")
    if not all(map(math.isfinite, values)):  # a Python loop: cheaper than numpy's on a handful of numbers
        raise ArmTargetError(f"{key}: must be finite, got {values!r}")
    return np.array(values, dtype=float)


def _number(key: str, value: Any) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise ArmTargetError(f"{key}: expected a number, got {value!r}") from None
    if not math.isfinite(out):
        raise ArmTargetError(f"{key}: must be finite, got {value!r}")
    return out


def parse_effector(target: Mapping[str, Any]) -> EffectorTarget:
    """An ``effector`` target's fields, checked; ``ArmTargetError`` names the first bad one."""
    position = _finite("position", _field(target, "position"), 3)
    orientation = None
    if target.get("orientation") is not None:
        orientation = _finite("orientation", target["orientation"], 4)
        norm = float(np.linalg.norm(orientation))
        if norm < 1e-9:
            raise ArmTargetError("orientation: must not be zero")
        orientation /= norm
    gripper = None
    if target.get("gripper") is not None:
        gripper = _number("gripper", target["gripper"])
        if not 0.0 <= gripper <= 1.0:
            raise ArmTargetError(f"gripper: must be within 0..1, got {gripper!r}")
    dt = None
    if target.get("dt") is not None:
        dt = _number("dt", target["dt"])
        if dt <= 0:
            raise ArmTargetError(f"dt: must be > 0, got {dt!r}")
    return EffectorTarget(position, orientation, gripper, dt)


def _rotvec(m: np.ndarray) -> np.ndarray:
    """The rotation vector (axis · angle, rad) of the rotation matrix ``m``."""
    cos = max(-1.0, min(1.0, (m[0, 0] + m[1, 1] + m[2, 2] - 1.0) / 2.0))
    angle = math.acos(cos)
    v = np.array([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])
    s = math.sin(angle)
    if s > 1e-6:
        return v * (angle / (2.0 * s))
    if cos > 0:  # near identity: first order
        return v / 2.0
    # near a half turn: the axis from the diagonal
    axis = np.sqrt(np.maximum((np.diag(m) + 1.0) / 2.0, 0.0))
    axis *= np.sign(v + (v == 0))
    return axis * angle


def _quat_matrix(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class ServoBodyModel:
    """Joints targets through to joints commands, inside the body's ranges and speeds (a humanoid; the base of
    the arm model). Keeps the last command and integrates on it (see ``ServoBodyProfile.resync``)."""

    Profile: ClassVar[type] = HumanoidProfile
    accepts: ClassVar[tuple[str, ...]] = ("joints",)

    def __init__(self, profile: ServoBodyProfile) -> None:
        self.profile = profile
        body = profile.body
        joints = body.joints
        if not joints:
            raise ConfigError(f"option 'links' in {body.source or body.name}: the body has no joints to command")
        self.names = body.names
        self.index = {n: i for i, n in enumerate(self.names)}
        self.lower = np.array([j.lower for j in joints])
        self.upper = np.array([j.upper for j in joints])
        self.max_speed = np.array([j.max_speed for j in joints])
        self.rest = np.array([body.rest[n] for n in self.names])
        # the same as lists of floats: a tick's arithmetic is on a handful of numbers, where a Python float
        # operation costs a tenth of a numpy call on a small array (see _solve)
        self._lower, self._upper = self.lower.tolist(), self.upper.tolist()
        self._speeds = self.max_speed.tolist()
        self._all = list(range(len(self.names)))
        self.q: tuple[float, ...] | None = None  # the last command, wire order
        self._read: list[float] = []  # the joints read this tick
        self.last_limited = False  # the last command was held back by a speed limit
        self._budgets: dict[float, list[float]] = {}  # dt → each joint's most motion in dt
        self.counts = {"speed_limited": 0, "resyncs": 0}

    # -- the state the commands integrate on ----------------------------------------------------------------
    def _start(self, current: Mapping[str, float] | Sequence[float]) -> list[float]:
        if type(current) is dict or isinstance(current, Mapping):
            try:
                read = np.array([current[n] for n in self.names], dtype=float)
            except KeyError as exc:
                raise ArmTargetError(f"current: no position for joint {exc.args[0]!r}") from None
        else:
            read = np.array(current, dtype=float)
            if read.shape != (len(self.names),):
                raise ArmTargetError(f"current: {read.size} positions for {len(self.names)} joints")
        self._read = now = read.tolist()
        last = self.q
        worst = 0.0  # the farthest a joint read is from its last command
        for i in self._all:
            v = now[i]
            if v - v != 0.0:  # inf or nan (a loop of float operations: cheaper than any call here)
                raise ArmTargetError("current: joint positions must be finite")
            if last is not None:
                gap = v - last[i]
                if gap > worst or -gap > worst:
                    worst = gap if gap > 0.0 else -gap
        if last is None or worst > self.profile.resync:
            if last is not None:
                self.counts["resyncs"] += 1
            return list(now)
        return list(last)

    def reset(self) -> None:
        """Forget the last command (the next one starts from the joints read)."""
        self.q = None

    def _limit(self, q0: list[float], goal: list[float], dt: float, whole: list[int] | None = None) -> list[float]:
        """``goal`` clamped to the ranges; then the step from ``q0`` of the joints ``whole`` (indices; None: all)
        scaled as one, so that none of them moves faster than its ``max_speed`` (the step's direction is kept),
        and each other joint's step clipped to its own speed."""
        lower, upper = self._lower, self._upper
        step = []
        for i in self._all:  # explicit loops and conditionals: on this many numbers, a call (min, max, numpy)
            g = goal[i]      # costs more than the arithmetic
            step.append((lower[i] if g < lower[i] else upper[i] if g > upper[i] else g) - q0[i])
        budget = self._budgets.get(dt)
        if budget is None:  # one dt in practice (the service's tick): computed once
            budget = self._budgets[dt] = [s * dt for s in self._speeds]
        whole = self._all if whole is None else whole
        over = 0.0
        for i in whole:
            r = (step[i] if step[i] > 0.0 else -step[i]) / budget[i]
            if r > over:
                over = r
        self.last_limited = limited = over > 1.0
        if limited:
            for i in whole:
                step[i] /= over
        self.counts["speed_limited"] += limited
        out = []
        for i in self._all:
            s, b = step[i], budget[i]
            out.append(q0[i] + (-b if s < -b else b if s > b else s))
        return out

    def _command(self, q: list[float], dt: float) -> JointsCommand:
        self.q = position = tuple(q)
        # the speed to reach the goal in one tick from where the joint is read, not from the last command: a
        # servo lagging behind its commands must catch up, not crawl at the last step's pace
        read, speeds = self._read, self._speeds
        speed = []
        for i in self._all:
            v = abs(q[i] - read[i]) / dt
            v = MIN_VELOCITY if v < MIN_VELOCITY else v
            speed.append(speeds[i] if v > speeds[i] else v)
        return JointsCommand(name=self.names, position=position, velocity=tuple(speed))

    def parse_joints(self, target: Mapping[str, Any]) -> JointGoal:
        names = _field(target, "name")
        if isinstance(names, str) or not all(isinstance(n, str) for n in names):
            raise ArmTargetError(f"name: expected a list of joint names, got {names!r}")
        unknown = [n for n in names if n not in self.index]
        if unknown:
            raise ArmTargetError(f"name: no joint {unknown[0]!r} in body {self.profile.body.name!r}; "
                                 f"joints: {', '.join(self.names)}")
        position = _finite("position", _field(target, "position"), len(names))
        delta = _finite("delta", target.get("delta", [0.0] * len(names)), len(names))
        return JointGoal(dict(zip(names, (position + delta).tolist())))

    def parse(self, target: Any) -> EffectorTarget | JointGoal:
        """A target's fields, checked: ``ArmTargetError`` for a kind this model does not take or a bad field."""
        if isinstance(target, (EffectorTarget, JointGoal)):
            return target
        if type(target) is not dict and not isinstance(target, Mapping):  # typing's isinstance costs µs
            raise ArmTargetError(f"<target>: expected a map, got {type(target).__name__}")
        kind = target.get("kind")
        if kind not in self.accepts:
            raise ArmTargetError(f"kind: a {self.profile.kind} model takes {' or '.join(self.accepts)} targets, "
                                 f"got {kind!r}")
        return parse_effector(target) if kind == "effector" else self.parse_joints(target)

    def command(self, target: Any, current: Mapping[str, float] | Sequence[float], dt: float) -> JointsCommand:
        """The joints command of one tick of ``dt`` s toward ``target`` from ``current`` (by name, or a sequence
        in wire order). A ``joints`` target's joints go to ``position + delta`` (where the target says they are
        one tick on); joints it does not name hold. ``ArmTargetError`` (nothing commanded) for a bad target."""
        if not (math.isfinite(dt) and dt > 0):
            raise ArmTargetError(f"dt: must be finite and > 0, got {dt!r}")
        parsed = self.parse(target)
        q0 = self._start(current)
        return self._solve(parsed, q0, dt)

    def _solve(self, target: EffectorTarget | JointGoal, q0: list[float], dt: float) -> JointsCommand:
        assert isinstance(target, JointGoal)
        goal = list(q0)
        for name, value in target.goals.items():
            goal[self.index[name]] = value
        return self._command(self._limit(q0, goal, dt), dt)

    def status(self) -> dict:
        return dict(self.counts)


class HumanoidModel(ServoBodyModel):
    """A humanoid: joints targets pass through (its motions are joint-space programs)."""

    Profile = HumanoidProfile


class ArmModel(ServoBodyModel):
    """Resolved motion rate control of an arm's tool centre point (docs/ALGORITHMS.md §2.3)."""

    Profile = ArmProfile
    accepts = ("effector", "joints")

    def __init__(self, profile: ArmProfile) -> None:
        super().__init__(profile)
        import mujoco  # here: the other models need no simulator

        self._mujoco = mujoco
        body = profile.body
        where = body.source or body.name
        if body.tcp is None:
            raise ConfigError(f"option 'tcp_link' in {where}: the arm model needs a tool centre point")
        # the kinematics' own model: no touch sites, a floating root welded (the arm's base frame is the world)
        self.mj = body_model = _build(body)
        self.data = mujoco.MjData(body_model)
        self.site = body_model.site("tcp").id
        self.qadr = np.array([body_model.jnt_qposadr[body_model.joint(n).id] for n in self.names])
        self.dadr = np.array([body_model.jnt_dofadr[body_model.joint(n).id] for n in self.names])
        # the TCP's chain: the joints between the root and the TCP's link
        chain_links: set[str] = set()
        link = body.link(body.tcp[0])
        while True:
            chain_links.add(link.name)
            if not link.parent:
                break
            link = body.link(link.parent)
        self.chain = np.array([self.index[ln.joint] for ln in body.links
                               if ln.joint is not None and ln.name in chain_links], dtype=int)
        off = [i for i in range(len(self.names)) if i not in set(self.chain.tolist())]
        if profile.gripper_joint:
            if profile.gripper_joint not in self.index:
                raise ConfigError(f"option 'kinematics.gripper_joint' in {where}: no joint "
                                  f"{profile.gripper_joint!r}; joints: {', '.join(self.names)}")
            self.gripper: int | None = self.index[profile.gripper_joint]
        else:
            self.gripper = off[0] if len(off) == 1 else None
        self.chain = _index(self.chain)
        self._dchain = _index(self.dadr[self.chain])
        self.qadr = _index(self.qadr)
        self._lo, self._hi, self._rest = self.lower[self.chain], self.upper[self.chain], self.rest[self.chain]
        self._lam2 = profile.damping ** 2
        self._jacp = np.zeros((3, body_model.nv))
        self._jacr = np.zeros((3, body_model.nv))
        self._eye = np.eye(len(self._lo))
        half = (self._hi - self._lo) / 2.0
        self._pull_scale, self._pull_floor = profile.null_gain * half, 0.05 * half
        # the tick's solve works on floats (see _solve): the chain's indices and settings as lists, and views of
        # the MjData arrays it reads and writes (MjData's arrays are views of its buffers, fixed at its creation)
        chain_ix = np.arange(len(self.names))[self.chain].tolist()
        self._chain_ix, self._dchain_ix = chain_ix, self.dadr[chain_ix].tolist()
        self._chain_bounds = list(zip(self._lo.tolist(), self._hi.tolist(), self._rest.tolist(),
                                      self._pull_scale.tolist(), self._pull_floor.tolist()))
        self._qpos, self._xpos = self.data.qpos, self.data.site_xpos[self.site]
        self.distance_m = 0.0
        self.unreachable = False
        self.counts.update({"unreachable_ticks": 0, "solves": 0, "backtracked": 0})

    # -- forward kinematics and the Jacobian (MuJoCo's, on our own MjData) -------------------------------------
    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(TCP position, TCP rotation matrix) of the joints ``q`` (wire order), base frame."""
        d = self.data
        d.qpos[self.qadr] = q
        self._mujoco.mj_kinematics(self.mj, d)
        return d.site_xpos[self.site].copy(), d.site_xmat[self.site].reshape(3, 3).copy()

    def jacobian(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(position, rotation) Jacobians of the TCP at ``q``, 3 × joints (wire order): m/rad and rad/rad."""
        self.fk(q)
        self._mujoco.mj_comPos(self.mj, self.data)
        self._mujoco.mj_jacSite(self.mj, self.data, self._jacp, self._jacr, self.site)
        return self._jacp[:, self.dadr].copy(), self._jacr[:, self.dadr].copy()

    def _dls(self, j: np.ndarray) -> np.ndarray:
        """Damped least-squares inverse ``Jᵀ (J Jᵀ + λ² I)⁻¹``."""
        return j.T @ np.linalg.inv(j @ j.T + self._lam2 * np.eye(j.shape[0]))

    def _task_step(self, jp: list[list[float]], e: list[float], er: np.ndarray | None, pull: list[float] | None,
                   free: list[bool] | None = None) -> list[float]:
        """One linearised step of the chain's joints: the position task by damped least squares, then the
        orientation error ``er`` (if any) in its null space at ``orientation_weight``, then ``pull`` in the null
        space of both. ``jp``: the position Jacobian's rows; ``free``: the joints that may move (the columns of
        ``jp`` of the others are zero)."""
        if er is None:  # the position task alone, in floats: one loop over the joints, no call in it
            j0, j1, j2 = jp
            n = range(len(j0))
            a00 = a01 = a02 = a11 = a12 = a22 = p0 = p1 = p2 = 0.0
            for k in n:  # J Jᵀ (its upper triangle) and J pull
                a, b, c = j0[k], j1[k], j2[k]
                a00 += a * a
                a01 += a * b
                a02 += a * c
                a11 += b * b
                a12 += b * c
                a22 += c * c
                if pull is not None:
                    u = pull[k]
                    p0 += a * u
                    p1 += b * u
                    p2 += c * u
            jjt = ((a00, a01, a02), (a01, a11, a12), (a02, a12, a22))
            y0, y1, y2 = _solve3(jjt, e, self._lam2)
            if pull is None:
                return [j0[k] * y0 + j1[k] * y1 + j2[k] * y2 for k in n]
            # plus pull - Jᵀ (J Jᵀ + ε I)⁻¹ J pull: the pull's share in the null space
            z0, z1, z2 = _solve3(jjt, (p0, p1, p2), NULL_EPS)
            y0, y1, y2 = y0 - z0, y1 - z1, y2 - z2
            return [j0[k] * y0 + j1[k] * y1 + j2[k] * y2 + pull[k] for k in n]
        dq = self._task_step_turn(np.array(jp), np.array(e), er, None if pull is None else np.array(pull),
                                  None if free is None else np.array(free))
        return dq.tolist()

    def _task_step_turn(self, jp: np.ndarray, e: np.ndarray, er: np.ndarray, pull: np.ndarray | None,
                        free: np.ndarray | None) -> np.ndarray:
        """``_task_step`` with an orientation task (rarer; in numpy)."""
        jjt = jp @ jp.T
        a_null = jjt + NULL_EPS * np.eye(3)
        jr_full = self._jacr[:, self._dchain]
        if free is not None:
            jr_full = jr_full * free
        dq = jp.T @ np.array(_solve3(jjt.tolist(), e.tolist(), self._lam2))
        null = self._eye - jp.T @ np.linalg.inv(a_null) @ jp
        jr = jr_full @ null
        inv_r = self._dls(jr)
        dq += self.profile.orientation_weight * (inv_r @ (er - jr_full @ dq))
        if pull is not None:
            dq += null @ (self._eye - inv_r @ jr) @ pull
        return dq

    def _solve(self, target: EffectorTarget | JointGoal, q0: list[float], dt: float) -> JointsCommand:
        if isinstance(target, JointGoal):
            self.unreachable, self.distance_m = False, 0.0
            return super()._solve(target, q0, dt)
        # in Python floats on lists, not numpy: each numpy call on a 5-vector costs about as much as a dozen
        # float operations, and a tick is a few hundred of them (sbd bench ik's solve time)
        p, mj, d, site, chain = self.profile, self._mujoco, self.data, self.site, self._chain_ix
        px, py, pz = target.position.tolist()
        q = [min(max(v, lo), hi) for v, lo, hi in zip(q0, self._lower, self._upper)]
        qc = [q[i] for i in chain]
        want_r = _quat_matrix(target.orientation) \
            if target.orientation is not None and p.orientation_weight > 0 else None
        before = None
        for it in range(p.iterations):
            self._qpos[self.qadr] = q
            mj.mj_kinematics(self.mj, d)
            mj.mj_comPos(self.mj, d)
            mj.mj_jacSite(self.mj, d, self._jacp, self._jacr, site)
            x, y, z = self._xpos.tolist()
            e = [px - x, py - y, pz - z]
            if before is None:
                before = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            r0, r1, r2 = self._jacp.tolist()
            dofs = self._dchain_ix
            jp = [[r0[k] for k in dofs], [r1[k] for k in dofs], [r2[k] for k in dofs]]
            er = None
            if want_r is not None:
                er = _rotvec(want_r @ d.site_xmat[site].reshape(3, 3).T)
                turn = math.sqrt(er @ er)
                if turn > MAX_TURN:  # a big turn in one linear step would throw the position task off
                    er *= MAX_TURN / turn
            pull = None
            if it == 0 and p.null_gain > 0:  # once a tick; the later solves take back what it costs the task
                # toward the rest pose, harder near a limit: null_gain / margin, the margin to the nearer end
                # in half ranges (1 in the middle, floored at 0.05), and never past the rest pose
                pull = []
                for v, (lo, hi, rest, scale, floor) in zip(qc, self._chain_bounds):
                    margin = v - lo if v - lo < hi - v else hi - v
                    gain = scale / (floor if margin < floor else margin)
                    pull.append((rest - v) * (1.0 if gain > 1.0 else gain))
            dq = self._task_step(jp, e, er, pull)
            wanted, clamped = [], []
            for v, s, (lo, hi, *_) in zip(qc, dq, self._chain_bounds):
                w = v + s
                wanted.append(w)
                clamped.append(lo if w < lo else hi if w > hi else w)
            if clamped != wanted:
                # the joints that hit a limit stop there; the others solve again for what is left of the task
                free = [c == w for c, w in zip(clamped, wanted)]
                moved = [0.0 if f else c - v for f, c, v in zip(free, clamped, qc)]
                e2 = [a - sum([j * m for j, m in zip(row, moved)]) for a, row in zip(e, jp)]
                if er is not None:
                    er = er - self._jacr[:, self._dchain] @ np.array(moved)
                jp_free = [[j if f else 0.0 for j, f in zip(row, free)] for row in jp]
                pull_free = None if pull is None else [u if f else 0.0 for u, f in zip(pull, free)]
                dq = self._task_step(jp_free, e2, er, pull_free, free)
                wanted = [v + (s + m) for v, s, m in zip(qc, dq, moved)]
                clamped = [min(max(w, lo), hi) for w, (lo, hi, *_) in zip(wanted, self._chain_bounds)]
            qc = clamped
            for i, v in zip(chain, qc):
                q[i] = v
        if target.dt is not None:  # reach it over the target's dt, not at once
            share = min(1.0, dt / target.dt)
            for i, v in zip(chain, qc):
                q[i] = q0[i] + share * (v - q0[i])
        if self.gripper is not None and target.gripper is not None:
            g = self.gripper
            q[g] = self._lower[g] + target.gripper * (self._upper[g] - self._lower[g])
        q = self._limit(q0, q, dt, chain)
        self._qpos[self.qadr] = q
        mj.mj_kinematics(self.mj, d)
        x, y, z = self._xpos.tolist()
        self.distance_m = math.sqrt((px - x) ** 2 + (py - y) ** 2 + (pz - z) ** 2)
        if self.distance_m > before > p.tolerance_m:
            self._backtrack(q, q0, (px, py, pz), before)
        # unreachable: not there, and not getting closer (a speed limit or a local minimum would still show
        # progress of millimetres a tick; a joint limit or the arm's reach shows none)
        self.unreachable = self.distance_m > p.tolerance_m and before - self.distance_m < p.stall_m
        self.counts["unreachable_ticks"] += self.unreachable
        self.counts["solves"] += 1
        return self._command(q, dt)

    def _backtrack(self, q: list[float], q0: list[float], target: tuple[float, float, float], before: float) -> None:
        """Halve the chain's step in ``q`` (in place) until the TCP is no farther from ``target`` than it was
        (``before``), the last halving to no step; sets ``distance_m``. Near the stretched arm's singularity (a
        target out of reach) the linear step overshoots: without this the joints chatter between two poses at
        their speed limit every tick, and the ``unreachable`` flag flickers with them."""
        mj, d, (px, py, pz) = self._mujoco, self.data, target
        base = {i: min(max(q0[i], self._lower[i]), self._upper[i]) for i in self._chain_ix}
        step = {i: q[i] - base[i] for i in self._chain_ix}
        halvings = 0
        while self.distance_m > before and halvings < MAX_HALVINGS:
            halvings += 1
            share = 0.5 ** halvings if halvings < MAX_HALVINGS else 0.0
            for i in self._chain_ix:
                q[i] = base[i] + share * step[i]
            self._qpos[self.qadr] = q
            mj.mj_kinematics(self.mj, d)
            x, y, z = self._xpos.tolist()
            self.distance_m = math.sqrt((px - x) ** 2 + (py - y) ** 2 + (pz - z) ** 2)
        self.counts["backtracked"] += 1

    def status(self) -> dict:
        return {**self.counts, "unreachable": self.unreachable, "distance_m": self.distance_m}


def _solve3(jjt: list[list[float]], b: list[float], diag: float) -> list[float]:
    """``(J Jᵀ + diag · I)⁻¹ b`` for the 3 × 3 ``J Jᵀ`` (as lists), by cofactors, in floats: numpy's solver
    costs more in call overhead than this whole solve."""
    (a00, a01, a02), (_, a11, a12), (_, _, a22) = jjt
    a00 += diag
    a11 += diag
    a22 += diag
    b0, b1, b2 = b
    c00, c01, c02 = a11 * a22 - a12 * a12, a02 * a12 - a01 * a22, a01 * a12 - a02 * a11
    c11, c12, c22 = a00 * a22 - a02 * a02, a01 * a02 - a00 * a12, a00 * a11 - a01 * a01
    det = a00 * c00 + a01 * c01 + a02 * c02
    return [(c00 * b0 + c01 * b1 + c02 * b2) / det, (c01 * b0 + c11 * b1 + c12 * b2) / det,
            (c02 * b0 + c12 * b1 + c22 * b2) / det]


def _index(idx: np.ndarray) -> Any:
    """A run of consecutive indices as a slice (cheaper to index with), other index arrays as they are."""
    idx = np.asarray(idx, dtype=int)
    if len(idx) and np.array_equal(idx, np.arange(idx[0], idx[0] + len(idx))):
        return slice(int(idx[0]), int(idx[0]) + len(idx))
    return idx


def _build(body: ArticulatedBody) -> Any:
    from bodies.mjcf import build_model

    return build_model(body, fixed_base=True, touch=False)
