"""``sbd bench touch [--json] [--quick]``: touch programming against slider programming, with simulated users
(docs/TOUCH.md §7).

Simulated users of the three kinds seed 002 observed develop a JUMP and a WALK keyframe motion on the simulated
OP3 (MuJoCo, the trunk on a stand as the seed's rubber band) toward a hidden target motion:

- ``fixed``: one sensor per joint and direction (the joint's link, front = +, back = −), the context plays no part;
- ``elastic``: the user pushes a link and imagines elastic joints: what a push means depends on the posture
  (pushing the shin of the leg that stands squats the leg, of the leg that swings bends the knee; the forearm
  of a bent arm bends the elbow, of a straight one swings the arm);
- ``primitive``: one touch names a limb's motion primitive (the sole: fold or extend the leg; the forearm:
  swing the arm; the upper arm: raise it; the head: nod or turn).

Each pass the motion is played in the simulator and its actual evolution recorded. The users see the links, not
the joint angles (``Eye``: where each link's box is and how it is turned): for each keyframe the user takes the
action that makes the robot look most like the target — the gesture of theirs that helps most (pressed for a time
proportional to the change meant along it, with a little noise) or, when a single slider would help more, that
slider, dragged until it looks right. The interpreter's answer is kept when it looks close to what was meant;
otherwise the user teaches the meaning (the limb moved by hand: one interaction, a new example; ``--carry``
keeps them in the user's store for the next motion). The slider user drags the slider that helps most until it
looks right, one at a time. Every touch, teaching and slider set is one interaction. ``--perceive joints`` is the
first model (every user sees each joint's error itself: the slider user sets the worst joint to its target in one
drag). ``--patterns N`` (default 4): a fixed-map user presses up to N sensors in one pattern, each for its own
joint, once the robot has read each alone (the interpreter reads a combination never taught whole as the sum of
its parts, ``--compose sum``); ``--ideal``: a fixed-map user's touches are read by the user's own map, not the
interpreter (that kind's floor).

Figures: interactions to bring every keyframe within 0.05 rad of the target (touch, per user kind, against the
slider user); seed 002's Table 1 on the examples taught (train JUMP / WALK / COMBINED, test on each; mean
Euclidean error of ridge regression and of the interpreter); the same with the literal β; the query time with
10 000 examples. Goals: the interpreter beats ridge regression on every unseen-dataset row for every user kind;
touch needs at most half the slider interactions (over all user kinds); query p99 ≤ 1 ms.
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass, field
from typing import Callable

import mujoco
import numpy as np
from scipy.optimize import minimize_scalar

from bodies import load_body
from bodies.articulated import ArticulatedBody
from services.devices.sim.mujoco_sim import BodySim
from services.motions.player import schedule
from services.motions.program import parse_program
from services.motions.touch.context import Evolution
from services.motions.touch.interpreter import (COMPOSE, Context, Example, Interpretation, Interpreter, Ridge,
                                                mean_error)

TOL = 0.05            # rad: every joint of every keyframe within this of the target (the goal)
RATE = 1.0            # rad per second of press: how the users turn an intended change into a press time (ours)
PERCEIVE = 0.10       # relative error of a user's judgement of a change (slider and touch alike; ours)
PRESS_NOISE = 0.05    # relative error of a press time (ours)
ACCEPT = 0.35         # a reading within this fraction of what was meant is kept (ours)
PATTERNS = 4          # a fixed-map user presses up to this many sensors a pattern (--patterns; docs/TOUCH.md §7.1)
FIT = 0.6             # --perceive joints: a gesture is used when it explains this cosine of the limb's error (ours)
SEEN_M = 0.1          # m: a link this far off looks as wrong as one turned by a radian (about a limb segment; ours)
MAX_PASSES = 40
TEACHINGS = ("direction", "limb")   # what a teaching shows: the change the touch meant (its gesture's direction,
                                    # the default), or the whole limb posed where it should be; docs/TOUCH.md §7
PERCEPTIONS = ("links", "joints")   # what the users see (Eye), or the joints' errors (the first model)
GOALS = {"ratio": 0.5, "query_p99_ms": 1.0}
KINDS = ("fixed", "elastic", "primitive")
MOTIONS = ("jump", "walk")

SIDE_JOINTS = ("hip_yaw", "hip_roll", "hip_pitch", "knee", "ank_pitch", "ank_roll", "sho_pitch", "sho_roll", "el")
LIMBS = {"head": ("head_pan", "head_tilt"),
         "l_arm": ("l_sho_pitch", "l_sho_roll", "l_el"), "r_arm": ("r_sho_pitch", "r_sho_roll", "r_el"),
         "l_leg": ("l_hip_yaw", "l_hip_roll", "l_hip_pitch", "l_knee", "l_ank_pitch", "l_ank_roll"),
         "r_leg": ("r_hip_yaw", "r_hip_roll", "r_hip_pitch", "r_knee", "r_ank_pitch", "r_ank_roll")}


# -- the hidden targets ----------------------------------------------------------------------------------------
def _posture(names: tuple[str, ...], left: dict[str, float], right: dict[str, float] | None = None,
             head: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """A posture from the left side's joints (``hip_pitch``…) and the right's in the left's sense (mirrored: every
    right joint of the OP3 turns the other way for a symmetric posture), default symmetric."""
    right = left if right is None else right
    p = dict.fromkeys(names, 0.0)
    for j, v in left.items():
        p[f"l_{j}"] = v
    for j, v in right.items():
        p[f"r_{j}"] = -v
    p["head_pan"], p["head_tilt"] = head
    return np.array([p[n] for n in names])


def _fold(a: float) -> dict[str, float]:
    """A leg folded with the foot kept flat (hip −a, knee 2a, ankle a)."""
    return {"hip_pitch": -a, "knee": 2 * a, "ank_pitch": a}


def targets(names: tuple[str, ...], rng: np.random.Generator) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """JUMP and WALK: keyframe times and postures, with a little hidden detail on the joints that move."""
    arm = lambda p, r, e: {"sho_pitch": p, "sho_roll": r, "el": e}   # noqa: E731
    jump = [(0.0, _posture(names, arm(0, 0.4, 0))),
            (0.6, _posture(names, {**_fold(0.7), **arm(0.8, 0.4, 0.3)}, head=(0, 0.2))),
            (1.0, _posture(names, {**_fold(0.1), **arm(-1.8, 0.2, 0)}, head=(0, -0.2))),
            (1.3, _posture(names, {**_fold(0.35), **arm(-1.2, 0.3, 0.2)})),
            (1.8, _posture(names, {**_fold(0.6), **arm(-0.6, 0.4, 0.5)}, head=(0, 0.3))),
            (2.4, _posture(names, arm(0, 0.4, 0)))]
    swing_l = _posture(names, {**_fold(0.4), "hip_roll": 0.1, **arm(0.4, 0.3, 0.2)},
                       {"hip_pitch": 0.15, "ank_pitch": -0.15, "ank_roll": -0.1, **arm(-0.4, 0.3, 0.2)},
                       head=(0.1, 0))
    swing_r = _posture(names, {"hip_pitch": 0.15, "ank_pitch": -0.15, "ank_roll": -0.1, **arm(-0.4, 0.3, 0.2)},
                       {**_fold(0.4), "hip_roll": 0.1, **arm(0.4, 0.3, 0.2)}, head=(-0.1, 0))
    walk = [(0.0, _posture(names, arm(0, 0.3, 0.2))), (0.5, swing_l),
            (1.0, _posture(names, {**_fold(0.1), **arm(0, 0.3, 0.2)})), (1.5, swing_r),
            (2.0, _posture(names, arm(0, 0.3, 0.2)))]
    out = {}
    for name, keys in (("jump", jump), ("walk", walk)):
        t = np.array([k for k, _ in keys])
        p = np.array([q for _, q in keys])
        p = p + np.where(p != 0, rng.normal(0, 0.04, p.shape), 0.0)
        out[name] = (t, p)
    return out


# -- what the users see -------------------------------------------------------------------------------------
class Eye:
    """What a person sees of a posture: where the links' boxes are and how they are turned (the trunk on its
    stand). A person judges a change by where the links go, not by joint angles: the value of a slider is found by
    dragging it until the limb looks right, and the joints of a chain (hip, knee, ankle) all move the links below
    them, so setting them one at a time takes rounds (docs/TOUCH.md §7.1)."""

    def __init__(self, body: ArticulatedBody) -> None:
        sim = BodySim(body, fixed_base=True, touch=False)
        m = self.model = sim.model
        self.data = mujoco.MjData(m)
        self.qadr = np.array([m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)]
                              for n in body.names], int)
        self.lower = np.array([j.lower for j in body.joints])
        self.upper = np.array([j.upper for j in body.joints])
        self.geoms = np.array([g for g in range(m.ngeom) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX], int)
        self.jid = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n) for n in body.names], int)
        below = lambda b, top: b == top or (b > 0 and below(int(m.body_parentid[b]), top))   # noqa: E731
        # the boxes each joint moves: those of the bodies at and below the joint's body
        self.moved = np.array([[below(int(m.geom_bodyid[g]), int(m.jnt_bodyid[j])) for g in self.geoms]
                               for j in self.jid], float)

    def image(self, q: np.ndarray) -> np.ndarray:
        """How every link's box looks for the joints ``q``: its centre (/ SEEN_M) and its axes (flat)."""
        self.data.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        # a link's place (in units of SEEN_M: that far off looks as wrong as a link turned by 1 rad) and its
        # orientation (its axes: a link turned by θ looks θ off, whatever its size)
        return np.concatenate([self.data.geom_xpos[self.geoms].ravel() / SEEN_M,
                               self.data.geom_xmat[self.geoms].ravel()])

    def look(self, q: np.ndarray, goal: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One look at ``q`` against the image ``goal``: the error seen ``e``, how each joint moves it ``J`` (d image
        / d q), and for every joint alone the turn (rad, within its limits) that makes ``q`` look closest to
        ``goal`` and how much closer it looks then (the drop of |e|²) — a slider dragged until it looks right.
        Every link a joint moves turns about the joint's axis, so along one joint |e|² is ``A + B cos a +
        C sin a``: exact, from this one pass of the kinematics."""
        image = self.image(q)
        d, n = self.data, len(q)
        pos = d.geom_xpos[self.geoms]                                   # (G, 3)
        cols = d.geom_xmat[self.geoms].reshape(-1, 3, 3).transpose(0, 2, 1)   # (G, axis, xyz): the box's axes
        gpos = goal[:pos.size].reshape(-1, 3) * SEEN_M
        gcols = goal[pos.size:].reshape(-1, 3, 3).transpose(0, 2, 1)
        axis, anchor, moved = d.xaxis[self.jid], d.xanchor[self.jid], self.moved   # (n, 3), (n, 3), (n, G)
        r, gr = pos[None] - anchor[:, None], gpos[None] - anchor[:, None]    # places turn about the anchor
        dpos = np.cross(axis[:, None], r) * moved[..., None]                  # (n, G, 3)
        dcols = np.cross(axis[:, None, None], cols[None]) * moved[..., None, None]   # (n, G, axis, 3)
        J = np.concatenate([dpos.reshape(n, -1) / SEEN_M, dcols.transpose(0, 1, 3, 2).reshape(n, -1)], axis=1).T
        perp_r = r - np.einsum("ngk,nk->ng", r, axis)[..., None] * axis[:, None]
        perp_c = cols[None] - np.einsum("gak,nk->nga", cols, axis)[..., None] * axis[:, None, None]
        s1 = (np.einsum("ng,ngk->n", moved, gr * perp_r) / SEEN_M ** 2
              + np.einsum("ng,ngak->n", moved, gcols[None] * perp_c))
        s2 = np.einsum("ngk->n", gr * dpos) / SEEN_M ** 2 + np.einsum("ngak->n", gcols[None] * dcols)
        rise = lambda a: 2 * (s1 * (1 - np.cos(a)) - s2 * np.sin(a))   # noqa: E731  |e|²(a) − |e|²(0)
        lo, hi = self.lower - q, self.upper - q
        turns = np.arctan2(s2, s1)
        # one minimum on the circle: outside the limits the better limit is the best within them
        turns = np.where((turns >= lo) & (turns <= hi), turns, np.where(rise(lo) < rise(hi), lo, hi))
        drops = -rise(turns)
        return image - goal, J, turns, drops

    def best_along(self, q: np.ndarray, u: np.ndarray, goal: np.ndarray) -> float:
        """How far along ``u`` (rad) ``q`` looks closest to the image ``goal``: a slider dragged (or a change
        along a gesture judged) while watching — a coarse sweep, then refined; within the joints' limits."""
        moving = np.abs(u) > 0
        lo = np.max(np.where(u[moving] > 0, (self.lower - q)[moving] / u[moving], (self.upper - q)[moving] / u[moving]))
        hi = np.min(np.where(u[moving] > 0, (self.upper - q)[moving] / u[moving], (self.lower - q)[moving] / u[moving]))
        lo, hi = max(lo, -2.5), min(hi, 2.5)
        if not lo < hi:   # already past a limit along u (a reading may overshoot one): no room to judge in
            return 0.0
        cost = lambda a: float(np.sum((self.image(q + a * u) - goal) ** 2))   # noqa: E731
        grid = np.linspace(lo, hi, max(3, int((hi - lo) / 0.25) + 1))
        a0 = grid[int(np.argmin([cost(a) for a in grid]))]
        step = grid[1] - grid[0]
        r = minimize_scalar(cost, bounds=(max(lo, a0 - step), min(hi, a0 + step)), method="bounded",
                            options={"xatol": 1e-3})
        return float(r.x)


# -- the users ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Gesture:
    sensor: str
    direction: np.ndarray   # unit vector over all joints: what one second of press (× RATE) means
    limb: str               # the limbs it moves ("+" between several)
    parts: tuple[tuple[str, int], ...] = ()   # a fixed-map pattern of several sensors: (sensor, its joint) each;
                                              # each pressed for its own joint's change (``sensor`` their names)


def _unit(names: tuple[str, ...], parts: dict[str, float]) -> np.ndarray:
    v = np.array([parts.get(n, 0.0) for n in names])
    return v / np.linalg.norm(v)


class User:
    """A simulated user of one kind: gestures (sensor → meaning), possibly depending on the posture."""

    def __init__(self, kind: str, names: tuple[str, ...], patterns: int = 1) -> None:
        self.kind, self.names, self.patterns = kind, names, patterns
        # the sensors this user has seen the robot read alone (kept) or has taught alone: a fixed-map user combines
        # only those in one pattern, and presses a new sensor alone first (``_pattern``)
        self.known: set[str] = set()
        self.index = {n: k for k, n in enumerate(names)}
        self._cache: dict[tuple, tuple[list[Gesture], np.ndarray]] = {}

    def gestures(self, posture: np.ndarray) -> tuple[list[Gesture], np.ndarray]:
        """The user's gestures in this posture and their directions stacked (one row each); what decides an
        elastic user's meanings (which leg swings, which elbow is bent) keys a cache."""
        q = self.index
        key = () if self.kind != "elastic" else tuple(
            (m * posture[q[f"{s}_knee"]] > -m * posture[q[f"{o}_knee"]] + 0.2, abs(posture[q[f"{s}_el"]]) > 0.3)
            for s, o, m in (("l", "r", 1.0), ("r", "l", -1.0)))
        if key not in self._cache:
            out = self._gestures(dict(zip("lr", key)))
            self._cache[key] = (out, np.array([g.direction for g in out]))
        return self._cache[key]

    def _gestures(self, state: dict[str, tuple[bool, bool]]) -> list[Gesture]:
        n = self.names
        out: list[Gesture] = []
        limb_of = {j: limb for limb, js in LIMBS.items() for j in js}
        if self.kind == "fixed":
            for j in n:
                for face, sign in (("front", 1.0), ("back", -1.0)):
                    out.append(Gesture(f"{j}/{face}", _unit(n, {j: sign}), limb_of[j]))
            return out
        for s in "lr":
            m = 1.0 if s == "l" else -1.0   # the right side turns the other way (mirrored axes)
            leg, arm = f"{s}_leg", f"{s}_arm"
            fold = {f"{s}_hip_pitch": -m, f"{s}_knee": 2 * m, f"{s}_ank_pitch": m}
            if self.kind == "elastic":
                swinging, bent = state[s]   # the leg bent more than the other swings; the elbow bent > 0.3 rad
                shin = {f"{s}_knee": m} if swinging else fold           # a free shin bends the knee only
                thigh = {f"{s}_hip_pitch": -m} if swinging else {f"{s}_hip_pitch": -m, f"{s}_ank_pitch": -m}
                side = {f"{s}_hip_roll": 1.0} if swinging else {f"{s}_hip_roll": 1.0, f"{s}_ank_roll": -1.0}
                forearm = {f"{s}_el": m} if bent else {f"{s}_sho_pitch": m}
                table = [(f"{s}_knee", shin, leg), (f"{s}_hip_pitch", thigh, leg), (f"{s}_hip_roll", side, leg),
                         (f"{s}_el", forearm, arm), (f"{s}_sho_roll", {f"{s}_sho_roll": 1.0}, arm)]
            else:   # primitive: one touch names the limb's motion
                table = [(f"{s}_ank_roll", fold, leg),
                         (f"{s}_hip_pitch", {f"{s}_hip_pitch": -m, f"{s}_ank_pitch": -m}, leg),
                         (f"{s}_hip_roll", {f"{s}_hip_roll": 1.0, f"{s}_ank_roll": -1.0}, leg),
                         (f"{s}_el", {f"{s}_sho_pitch": m, f"{s}_el": 0.5 * m}, arm),
                         (f"{s}_sho_roll", {f"{s}_sho_roll": 1.0, f"{s}_el": 0.3}, arm)]
            for link, parts, limb in table:
                u = _unit(n, parts)
                out += [Gesture(f"{link}/back", u, limb), Gesture(f"{link}/front", -u, limb)]
        for face, parts in (("back", {"head_tilt": 1.0}), ("left", {"head_pan": 1.0})):
            u = _unit(n, parts)
            out += [Gesture(f"head_tilt/{face}", u, "head"),
                    Gesture(f"head_tilt/{'front' if face == 'back' else 'right'}", -u, "head")]
        return out

    def choose(self, error: np.ndarray, posture: np.ndarray, view: "View | None" = None) \
            -> tuple[Gesture, float] | None:
        """The gesture to press and the change it means (rad along it), or None for a slider. ``view`` None (the
        first model): the gesture explaining most of a limb's joint error; else the gesture that would make the
        robot look most like the target, unless one slider would help more."""
        best = None
        gestures, directions = self.gestures(posture)
        if view is None:
            for g in gestures:
                c = float(error @ g.direction)
                limb = np.linalg.norm(error[[self.index[j] for j in LIMBS[g.limb]]])
                fits = c > TOL if self.kind == "fixed" else (c > TOL and c >= FIT * limb)
                if fits and (best is None or c > best[1]):
                    best = (g, c)
            return best
        if self.kind == "fixed":   # its touches are its sliders: the joint a slider user would set, as far
            j = int(np.argmax(view.drops))
            turn = float(view.turns[j])
            if abs(turn) <= TOL / 2:   # a fine adjustment: the slider
                return None
            single = next(g for g in gestures if g.direction[j] * turn > 0), abs(turn)
            return self._pattern(view, gestures, single) \
                if self.patterns > 1 and single[0].sensor in self.known else single
        ju = view.J @ directions.T                              # how each gesture would move what is seen
        norm = np.linalg.norm(ju, axis=0)
        along = -(view.e @ ju) / np.maximum(norm, 1e-9) ** 2   # rad along each gesture, linearised
        gain = np.where((norm > 1e-9) & (along > TOL / 2), (along * norm) ** 2, -1.0)   # drop of |e|²
        k = int(np.argmax(gain))
        # the action that helps most: a slider only when it would help more than any touch of theirs
        if gain[k] < 0 or gain[k] < view.slider_gain():
            return None
        c = view.eye.best_along(view.q, gestures[k].direction, view.goal)
        return (gestures[k], c) if c > 0 else None


    def _pattern(self, view: "View", gestures: list[Gesture], single: tuple[Gesture, float]) -> tuple[Gesture, float]:
        """A fixed-map user's pattern of several sensors (``--patterns N``): the joints a slider user would set, in
        the order it would set them (the most helpful first, the first that of ``single``), that each need more
        than a fine adjustment and whose sensors the robot has read alone, up to N of them, pressed in one pattern,
        each for its own joint's change: their changes in the ratio of their turns alone, the amount along them
        judged as a gesture's is. Kept only when it looks better than the best joint alone."""
        drops, turns = view.drops, view.turns
        face = lambda j: next(g for g in gestures if g.direction[j] * turns[j] > 0)   # noqa: E731
        joints = [j for j in np.argsort(-drops) if abs(turns[j]) > TOL / 2 and face(j).sensor in self.known]
        joints = joints[:self.patterns]
        if len(joints) < 2:
            return single
        u = np.zeros(len(self.names))
        u[joints] = turns[joints]
        u /= np.linalg.norm(u)
        c = view.eye.best_along(view.q, u, view.goal)
        seen = lambda m: float(np.sum((view.eye.image(view.q + m) - view.goal) ** 2))   # noqa: E731
        if c <= 0 or seen(c * u) >= seen(single[1] * single[0].direction):
            return single
        faces = [face(j) for j in joints]
        limbs = "+".join(sorted({g.limb for g in faces}))
        return Gesture("+".join(g.sensor for g in faces), u, limbs,
                       tuple((g.sensor, int(j)) for g, j in zip(faces, joints))), c


@dataclass
class View:
    """One look at a keyframe: the posture ``q``, the target's image ``goal``, the error seen ``e`` and how each
    joint would move it ``J``."""

    eye: Eye
    q: np.ndarray
    goal: np.ndarray
    e: np.ndarray = field(init=False)
    J: np.ndarray = field(init=False)
    turns: np.ndarray = field(init=False)
    drops: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.e, self.J, self.turns, self.drops = self.eye.look(self.q, self.goal)

    def slider(self) -> tuple[int, float]:
        """The slider that helps most (the user knows which: generous) and where, dragged, it looks right."""
        j = int(np.argmax(self.drops))
        return j, float(self.turns[j])

    def slider_gain(self) -> float:
        """How much closer the best slider would look, linearised as a gesture's gain is (a like comparison)."""
        norms = np.linalg.norm(self.J, axis=0)
        return float(np.max(np.where(norms > 1e-9, (self.J.T @ self.e) / np.maximum(norms, 1e-9), 0.0) ** 2))

    def distance(self, a: np.ndarray, b: np.ndarray) -> float:
        """How far apart the postures ``q + a`` and ``q + b`` look (the eye's units: SEEN_M, radians)."""
        return float(np.linalg.norm(self.eye.image(self.q + a) - self.eye.image(self.q + b)))


class MapReading:
    """``--ideal``: a fixed-map user's pattern read by the user's own map — each pressed sensor's joint turned by
    its press time × RATE, summed over the sensors. No interpreter reads a fixed-map user better, so with it the
    fixed-map user's interactions are the floor of that kind (docs/TOUCH.md §7.2). Takes examples and ignores them."""

    def __init__(self, names: tuple[str, ...]) -> None:
        self.index = {n: k for k, n in enumerate(names)}

    def add(self, example: Example) -> None:
        pass

    def extend(self, examples: list[Example]) -> None:
        pass

    def query(self, touch: dict[str, float], context: Context) -> Interpretation:
        m = np.zeros(len(self.index))
        for sensor, seconds in touch.items():
            joint, face = sensor.split("/")
            m[self.index[joint]] += (1.0 if face == "front" else -1.0) * seconds * RATE
        return Interpretation(m, np.zeros(1, int), np.ones(1))


# -- a development session -----------------------------------------------------------------------------------
@dataclass
class Session:
    interactions: int = 0
    touches: int = 0
    presses: int = 0      # sensors pressed over all touches (a pattern may press several)
    kept: int = 0
    teachings: int = 0
    sliders: int = 0
    passes: int = 0
    reached: bool = False
    examples: list[Example] = field(default_factory=list)
    keys: np.ndarray | None = None   # the keyframes developed


def play(sim_factory: Callable[[], BodySim], names: tuple[str, ...], t: np.ndarray, keys: np.ndarray,
         name: str) -> Evolution:
    """The program played on a fresh simulated robot as the motions service plays it (50 Hz, eased), recorded."""
    sim = sim_factory()
    prog = parse_program({"name": name, "kind": "keyframes", "t": t.tolist(), "names": list(names),
                          "points": keys.tolist()})
    times, points = schedule(prog)
    rows, states, last = [], [], 0.0
    for tk, p in zip(times, points):
        sim.step(tk - last)
        last = tk
        sim.command(dict(zip(names, p.tolist())))
        rows.append(sim.positions().copy())
        states.append((sim.orientation(), sim.cog_velocity()))
    o = np.array([s[0] for s in states])
    v = np.array([s[1] for s in states])
    return Evolution(name, 0, names, np.asarray(times), np.array(rows), np.asarray(times), o, v)


def develop(kind: str | None, motion: tuple[np.ndarray, np.ndarray], names: tuple[str, ...], sim_factory,
            rng: np.random.Generator, beta: str = "normalised", examples: list[Example] | None = None,
            teach: str = "direction", eye: Eye | None = None, sense: Callable[[dict], dict] | None = None,
            log: list[dict] | None = None, taught: Callable[[Example], None] | None = None,
            patterns: int = PATTERNS, ideal: bool = False, compose: str = "sum") -> Session:
    """One user (``kind``; None: the slider user) developing one motion from the neutral posture, the
    interpreter starting with ``examples`` (the user's store). ``eye`` None: the users see the joints' errors
    themselves (the first model of this bench); else they see the links (``Eye``). ``sense``: the press the user
    means → the pattern the robot measured (the demo's touches on the simulated robot); ``log`` gets one entry per
    interaction; ``taught`` is called with each new example (the demo's store). ``patterns``: how many sensors a
    fixed-map user may press in one pattern (``User._pattern``); ``ideal``: a fixed-map user's touches are read by
    the map itself (``MapReading``), not by the interpreter; ``compose``: the interpreter's reading of a combination
    never taught whole (docs/TOUCH.md §3.1)."""
    t, target = motion
    keys = np.zeros_like(target)
    s = Session()
    user = User(kind, names, patterns) if kind else None
    if user:   # the user's store: the sensors it taught alone
        user.known.update(s for e in examples or [] if len(e.touch) == 1 for s in e.touch)
    it = MapReading(names) if ideal and kind == "fixed" else Interpreter(names, beta=beta, compose=compose)
    it.extend(examples or [])
    goals = [eye.image(p) for p in target] if eye else None
    while s.passes < MAX_PASSES:
        if np.all(np.abs(keys - target) <= TOL):
            s.reached = True
            break
        s.passes += 1
        evo = play(sim_factory, names, t, keys, "m") if user else None
        for k in range(len(t)):
            for _ in range(3 * len(names)):
                err = target[k] - keys[k]
                if np.all(np.abs(err) <= TOL):
                    break
                ctx = evo.at(float(t[k])) if evo else None
                view = View(eye, keys[k].copy(), goals[k]) if eye else None
                choice = user.choose(err, ctx.joints, view) if user else None
                if choice is None:   # a slider: the worst joint (the one that helps most), set as the user judges it
                    j, step = view.slider() if view else (int(np.argmax(np.abs(err))), 0.0)
                    keys[k, j] += (step if view else err[j]) * (1 + rng.normal(0, PERCEIVE))
                    if log is not None:
                        log.append({"pass": s.passes, "t": float(t[k]), "action": "slider", "joint": names[j],
                                    "to": float(keys[k, j])})
                    s.sliders += 1
                    s.interactions += 1
                    continue
                g, c = choice
                if g.parts:   # several sensors, each for its own joint's change, each judged
                    meant = c * g.direction * (1 + rng.normal(0, PERCEIVE, len(names)))
                    press = {sensor: max(0.02, abs(meant[j]) / RATE * (1 + rng.normal(0, PRESS_NOISE)))
                             for sensor, j in g.parts}
                else:
                    meant = c * (1 + rng.normal(0, PERCEIVE)) * g.direction
                    press = {g.sensor: max(0.02, np.linalg.norm(meant) / RATE * (1 + rng.normal(0, PRESS_NOISE)))}
                press = sense(press) if sense else press
                reading = it.query(press, ctx)
                got = reading.modification
                s.touches += 1
                s.presses += len(press)
                s.interactions += 1
                off, size = (view.distance(got, meant), view.distance(meant, 0 * meant)) if view else \
                    (np.linalg.norm(got - meant), np.linalg.norm(meant))
                kept = bool(got.any() and off <= ACCEPT * size)
                if log is not None:
                    log.append({"pass": s.passes, "t": float(t[k]), "action": "touch", "touch": press,
                                "meant": _changes(names, meant), "interpreted": _changes(names, got),
                                "known": reading.known, "examples_used": int(reading.used.size), "kept": kept})
                if len(press) == 1:   # read or taught alone: this user now knows the robot knows it
                    user.known.update(press)
                if kept:
                    keys[k] += got
                    s.kept += 1
                    continue
                # teaching (one interaction, one example): the limp limb moved by hand shows what the touch meant
                # (``direction``, seed 002's "the posture modification they intended by the applied touch"), or
                # is posed where the whole limb should be (``limb``), each joint as judged
                limb = np.zeros(len(names), bool)
                limb[[user.index[j] for part in g.limb.split("+") for j in LIMBS[part]]] = True
                shown = np.where(limb, err * (1 + rng.normal(0, PERCEIVE, len(names))), 0.0) if teach == "limb" \
                    else meant + rng.normal(0, PERCEIVE * TOL, len(names)) * (np.abs(g.direction) > 0)
                ex = Example(press, ctx, shown)
                it.add(ex)
                s.examples.append(ex)
                if taught:
                    taught(ex)
                if log is not None:
                    log.append({"pass": s.passes, "t": float(t[k]), "action": "teach", "touch": press,
                                "shown": _changes(names, shown)})
                keys[k] += shown
                s.teachings += 1
                s.interactions += 1
        keys = np.clip(keys, -2.5, 2.5)
    s.keys = keys
    return s


def _changes(names: tuple[str, ...], m: np.ndarray, floor: float = 1e-3) -> dict[str, float]:
    """A modification as ``{joint: rad}``, the joints it moves."""
    return {n: round(float(v), 4) for n, v in zip(names, m) if abs(v) > floor}


# -- figures -----------------------------------------------------------------------------------------------
def table1(jump: list[Example], walk: list[Example], names: tuple[str, ...], beta: str = "normalised",
           compose: str = "sum") -> list[dict]:
    sets = {"JUMP": jump, "WALK": walk, "COMBINED": jump + walk}
    rows = []
    for train in sets:
        ridge = Ridge(sets[train])
        it = Interpreter(names, beta=beta, compose=compose)
        it.extend(sets[train])
        for test in sets:
            rows.append({"train": train, "test": test, "unseen": {train, test} == {"JUMP", "WALK"},
                         "ridge": mean_error(ridge.predict, sets[test]),
                         "knn": mean_error(lambda tp, c: it.query(tp, c).modification, sets[test])})
    return rows


def query_time(names: tuple[str, ...], sensors: list[str], rng: np.random.Generator, n: int = 10_000,
               queries: int = 2000) -> dict:
    it = Interpreter(names)
    j = len(names)
    for _ in range(n):
        pressed = rng.choice(sensors, size=int(rng.integers(1, 3)), replace=False)
        it.add(Example({s: float(rng.uniform(0.1, 2)) for s in pressed},
                       Context(rng.normal(0, 0.5, j), rng.normal(0, 0.1, 3), rng.normal(0, 0.1, 3)),
                       rng.normal(0, 0.2, j)))
    probes = []
    for _ in range(queries):
        pressed = rng.choice(sensors, size=int(rng.integers(1, 4)), replace=False)
        probes.append(({s: float(rng.uniform(0.1, 2)) for s in pressed},
                       Context(rng.normal(0, 0.5, j), rng.normal(0, 0.1, 3), rng.normal(0, 0.1, 3))))
    wall, cpu = [], []
    for touch, ctx in probes:
        t0, c0 = time.perf_counter(), time.thread_time()
        it.query(touch, ctx)
        cpu.append(time.thread_time() - c0)
        wall.append(time.perf_counter() - t0)
    # the goal is checked on the thread's CPU time: on a shared machine the wall time's tail is other processes
    w, c = np.array(wall) * 1000.0, np.array(cpu) * 1000.0
    return {"p50": float(np.percentile(c, 50)), "p99": float(np.percentile(c, 99)),
            "wall_p50": float(np.percentile(w, 50)), "wall_p99": float(np.percentile(w, 99)), "examples": n}


def _sessions(kind: str, motions: dict, names: tuple[str, ...], factory, rng: np.random.Generator, carry: bool,
              **kw) -> dict[str, Session]:
    """A user develops JUMP, then WALK; ``carry``: with the examples taught so far (the user's store, §5)."""
    out: dict[str, Session] = {}
    taught: list[Example] = []
    for m in MOTIONS:
        out[m] = develop(kind, motions[m], names, factory, rng, examples=taught if carry else None, **kw)
        taught = taught + out[m].examples
    return out


def run(quick: bool = False, seed: int = 2, teach: str = "direction", perceive: str = "links",
        carry: bool = False, patterns: int = PATTERNS, ideal: bool = False, compose: str = "sum") -> dict:
    body = load_body("op3")
    names = tuple(body.names)
    rng = np.random.default_rng(seed)
    motions = targets(names, rng)
    factory = lambda: BodySim(body, fixed_base=True, touch=False)   # noqa: E731
    eye = Eye(body) if perceive == "links" else None
    slider = {m: develop(None, motions[m], names, factory, rng, eye=eye) for m in MOTIONS}
    out: dict = {"table1": [], "interactions": {}, "by_user": {}, "literal": {}, "teach": teach,
                 "perceive": perceive, "carry": carry, "patterns": patterns, "ideal": ideal, "compose": compose}
    total_touch, by_kind = 0, {}
    for kind in KINDS:
        sessions = _sessions(kind, motions, names, factory, rng, carry, teach=teach, eye=eye, patterns=patterns,
                             ideal=ideal, compose=compose)
        by_kind[kind] = sum(x.interactions for x in sessions.values())
        total_touch += by_kind[kind]
        out["by_user"][kind] = {m: {k: getattr(x, k) for k in ("interactions", "touches", "presses", "kept",
                                                               "teachings", "sliders", "passes", "reached")}
                                for m, x in sessions.items()}
        if not all(x.examples for x in sessions.values()):   # --ideal: the map reads every touch, nothing taught
            continue
        for row in table1(sessions["jump"].examples, sessions["walk"].examples, names, compose=compose):
            out["table1"].append({"user": kind, **row})
        if not quick:
            lit = _sessions(kind, motions, names, factory, rng, carry, beta="literal", teach=teach, eye=eye,
                            patterns=patterns, compose=compose)
            out["literal"][kind] = {
                "interactions": sum(x.interactions for x in lit.values()),
                "unseen_knn": [r["knn"] for r in table1(sessions["jump"].examples, sessions["walk"].examples,
                                                         names, beta="literal", compose=compose) if r["unseen"]]}
    sliders = sum(x.interactions for x in slider.values())
    out["interactions"] = {"touch": total_touch / len(KINDS), "slider": sliders,
                           "slider_reached": all(x.reached for x in slider.values()),
                           "by_kind": {k: {"touch": n, "ratio": n / sliders} for k, n in by_kind.items()}}
    out["_slider"] = slider
    out["query_ms"] = query_time(names, body.touch_faces(), rng, queries=500 if quick else 2000)
    return out


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd bench touch", description=__doc__)
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON line last")
    parser.add_argument("--quick", action="store_true", help="leave out the literal-β runs (a test's budget)")
    parser.add_argument("--teach", choices=TEACHINGS, default="direction",
                        help="what a teaching shows: the change the touch meant (default), or the whole limb posed "
                             "where it should be")
    parser.add_argument("--perceive", choices=PERCEPTIONS, default="links",
                        help="what the simulated users see: the links (default), or the joints' errors themselves "
                             "(the first model)")
    parser.add_argument("--carry", action="store_true",
                        help="WALK starts with the examples JUMP taught (the user's store); the default starts every "
                             "motion afresh, so that Table 1's datasets are independent")
    parser.add_argument("--patterns", type=int, default=PATTERNS, metavar="N",
                        help="a fixed-map user may press up to N sensors in one pattern, each for its own joint "
                             f"(default {PATTERNS}; 1: one sensor a touch)")
    parser.add_argument("--ideal", action="store_true",
                        help="read the fixed-map user's touches by the user's own map instead of the interpreter "
                             "(the floor of that kind's interactions)")
    parser.add_argument("--compose", choices=COMPOSE, default="sum",
                        help="how the interpreter reads a combination of sensors never taught whole: the sum of its "
                             "taught parts' readings (default), or the seed's rule alone (none)")
    parser.add_argument("--seed", type=int, default=2, help="the seed of the targets' detail and every user's noise "
                        "(default 2: the figures of docs/TOUCH.md §7.2)")
    args = parser.parse_args(argv)
    if args.patterns < 1:
        parser.error(f"--patterns: expected a number >= 1, got {args.patterns}")
    out = run(quick=args.quick, seed=args.seed, teach=args.teach, perceive=args.perceive, carry=args.carry,
              patterns=args.patterns, ideal=args.ideal, compose=args.compose)
    failed = False
    print(f"{'user':10} {'train':9} {'test':9} {'ridge':>9} {'knn':>9}")
    for r in out["table1"]:
        ok = r["knn"] < r["ridge"] or not r["unseen"]
        failed |= not ok
        print(f"{r['user']:10} {r['train']:9} {r['test']:9} {r['ridge']:9.4f} {r['knn']:9.4f}"
              f"{('  unseen ' + ('ok' if ok else 'FAIL')) if r['unseen'] else ''}")
    for kind in sorted(set(out["by_user"]) - {r["user"] for r in out["table1"]}):
        print(f"{kind:10} no Table 1: read by the user's own map (--ideal), nothing taught")
    for kind, m in out["by_user"].items():
        print(f"{kind:10} " + "  ".join(
            f"{name}: {x['interactions']} ({x['touches']} touches of {x['presses']} presses, {x['kept']} kept, "
            f"{x['teachings']} taught, {x['sliders']} sliders{'' if x['reached'] else ', NOT REACHED'})"
            for name, x in m.items()))
        failed |= not all(x["reached"] for x in m.values())
        if kind in out["literal"]:
            lit = out["literal"][kind]
            print(f"{'':10} literal β: {lit['interactions']} interactions, unseen knn "
                  + ", ".join(f"{e:.4f}" for e in lit["unseen_knn"]))
    i = out["interactions"]
    ok = i["touch"] <= GOALS["ratio"] * i["slider"] and i["slider_reached"]
    failed |= not ok
    print(f"slider     " + "  ".join(f"{m}: {x.interactions}" for m, x in out.pop("_slider").items()))
    kinds = ", ".join(f"{k} {x['touch']} ({x['ratio']:.2f})" for k, x in i["by_kind"].items())
    print(f"interactions (within {TOL} rad at every keyframe): touch {i['touch']:.1f} (mean of the user kinds: "
          f"{kinds}), "
          f"slider {i['slider']}  goal touch ≤ half  {'ok' if ok else 'FAIL'}"
          + ("  (--ideal: a bound, the fixed-map user read by its own map, not by the interpreter)" if args.ideal
             else ""))
    q = out["query_ms"]
    ok = q["p99"] <= GOALS["query_p99_ms"]
    failed |= not ok
    print(f"query, {q['examples']} examples: CPU p50 {q['p50']:.3f} ms, p99 {q['p99']:.3f} ms (wall p50 "
          f"{q['wall_p50']:.3f}, p99 {q['wall_p99']:.3f})  goal ≤ 1 ms  "
          f"{'ok' if ok else 'FAIL'}")
    if args.json:
        print(json.dumps(out))
    return 1 if failed else 0
