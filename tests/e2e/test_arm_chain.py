"""The arm's whole graph end to end, as ``sbd`` processes over Zenoh (``sbd.procs.Harness``: a router of its own,
every service a client of it): ``sim-arm`` or the Dynamixel chain on an emulated bus, the arm kinematics
(``--model arm --body so101``, docs/ALGORITHMS.md §2.3), and the motions service (docs/MOTIONS.md).

Geometry is checked against the body's own MuJoCo model (``bodies.mjcf.build_model``), not the kinematics'
code; times come from the messages' own stamps (one machine, one wall clock)."""
from __future__ import annotations

import math
import time
import uuid

import mujoco
import numpy as np
import pytest

from bodies import load_body
from bodies.mjcf import build_model
from common.bus import Bus, BusConfig
from sbd import graph
from sbd.bench.latency import ModeOwner
from sbd.procs import Harness
from services.devices.dynamixel.emulator import DynamixelEmulator
from support import Collector, wait_status

pytestmark = pytest.mark.slow  # starts the graph's processes

SO101 = load_body("so101")
NAMES = list(SO101.names)
LOWER = np.array([j.lower for j in SO101.joints])
UPPER = np.array([j.upper for j in SO101.joints])
REACH_M = 0.002          # the goal: an effector target reached within 2 mm …
REACH_S = 1.0            # … in 1 s
UP_S = 90.0              # generous: a loaded machine starts MuJoCo and Zenoh slowly


class Tcp:
    """The SO-101's tool centre point from joint positions: its MuJoCo model's ``tcp`` site (base frame)."""

    def __init__(self) -> None:
        self.model = build_model(SO101, fixed_base=True, touch=False)
        self.data = mujoco.MjData(self.model)
        self.qadr = [self.model.jnt_qposadr[self.model.joint(n).id] for n in NAMES]
        self.site = self.model.site("tcp").id

    def __call__(self, q) -> np.ndarray:
        self.data.qpos[self.qadr] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.site].copy()


TCP = Tcp()


class ArmGraph:
    """A harness with its router, and a client bus of the test's on it; the mode owned by the test (republished
    on every poll of ``wait``, as ui-buttons does once a second)."""

    def __init__(self, logs) -> None:
        self.session = f"arm-{uuid.uuid4().hex[:8]}"
        self.harness = Harness(self.session, logs=logs, out=None)
        self.logs = logs
        self.harness.start(graph.router())
        self.bus = Bus(BusConfig(session=self.session, mode="client", connect=[self.harness.router]))
        self.mode = ModeOwner(self.bus, "idle")

    def start(self, specs: list[graph.ServiceSpec]) -> None:
        self.harness.start_all(specs)
        self.harness.wait_alive(self.bus, specs, timeout=UP_S)

    def wait(self, predicate, timeout: float, what: str):
        return self.harness.wait_for(predicate, timeout, what, every=self.mode, interval=0.02)

    def status(self, service: str, instance: str) -> dict:
        return wait_status(self.bus, service, instance)

    def set_mode(self, mode: str, *services: tuple[str, str]) -> None:
        """Publish ``mode`` until every one of ``services`` says it is in it."""
        self.mode.mode, self.mode.last = mode, 0.0
        for service, instance in services:
            self.wait(lambda: self.status(service, instance)["mode"] == mode, 20, f"{service}/{instance} in {mode}")

    def close(self, failed: bool) -> None:
        self.bus.close()
        self.harness.close()
        if failed:
            for log in sorted(self.logs.glob("*.log")):
                print(f"--- {log.name} ---\n{log.read_text(errors='replace')[-6000:]}")


@pytest.fixture
def arm_graph(tmp_path, request):
    g = ArmGraph(tmp_path / "logs")
    yield g
    rep = getattr(request.node, "rep_call", None)
    g.close(failed=bool(rep and rep.failed))


def reached(state: Collector, goal: np.ndarray, since: float, within: float = REACH_M) -> dict | None:
    """The first ``state`` message stamped at or after ``since`` whose effector is within ``within`` m of
    ``goal``."""
    for msg in state.messages:
        if msg["t"] >= since and "effector" in msg and np.linalg.norm(np.array(msg["effector"]) - goal) <= within:
            return msg
    return None


def settle_index(samples: list[dict], goal: np.ndarray, within: float = REACH_M) -> int | None:
    """The index of the sample from which every later one is within ``within`` m of ``goal`` (the settling time's
    definition: a servo may pass through the band once before it stays in it), or None."""
    errors = [float(np.linalg.norm(np.array(m["effector"]) - goal)) for m in samples]
    first = None
    for i, e in enumerate(errors):
        if e > within:
            first = None
        elif first is None:
            first = i
    return first


def after(collector: Collector, since: float) -> list[dict]:
    return [m for m in collector.messages if m["t"] >= since]


# -- 1. sim-arm + kinematics ---------------------------------------------------------------------------------
def test_sim_arm_reaches_a_target_in_a_second_flags_an_unreachable_one_and_holds(arm_graph):
    g = arm_graph
    g.start(graph.arm_chain("arm1", "so101"))
    state, joints, cmds = Collector(), Collector(), Collector()
    g.bus.subscribe("state", state, "arm1")
    g.bus.subscribe("joints", joints, "arm1")
    g.bus.subscribe("cmd", cmds, "arm1")
    target = g.bus.publisher("target", "arm1")
    g.wait(lambda: target.matched and state.messages, 20, "kinematics on target/arm1 and the arm's state")
    g.set_mode("play", ("kinematics", "arm1"), ("device", "arm1"))

    # two reachable targets, each from rest: the second 0.12 m from the first, across the workspace
    figures = []
    for q in ([0.0, -0.5, 0.5, 0.5, 0.0, 0.0], [0.4, -0.2, 0.2, 0.7, 0.0, 0.0]):
        goal = TCP(q)
        start = np.array(state.messages[-1]["effector"])
        t0 = time.time()
        target.put({"t": t0, "kind": "effector", "position": goal.tolist()})
        g.wait(lambda: reached(state, goal, t0), 10, f"the TCP within 2 mm of {goal.round(4)}")
        # settled within 2 mm in 1 s, and it stays there with no more targets: 1.5 s of state past the 1 s
        g.wait(lambda: (s := after(state, t0)) and s[-1]["t"] >= t0 + REACH_S + 1.5, 10, "2.5 s of state")
        samples = after(state, t0)
        at = settle_index(samples, goal)
        errors = np.linalg.norm(np.array([m["effector"] for m in samples]) - goal, axis=1)
        entered = reached(state, goal, t0)
        held = np.array([m["effector"] for m in samples[at or 0:]])
        still = held[-10:]
        figures.append({"move_m": round(float(np.linalg.norm(goal - start)), 4),
                        "enter_s": round(entered["t"] - t0, 3),
                        "settle_s": None if at is None else round(samples[at]["t"] - t0, 3),
                        "overshoot_mm": round(float(errors[samples.index(entered):].max()) * 1e3, 3),
                        "final_err_mm": round(float(errors[-1]) * 1e3, 3),
                        "still_spread_mm": round(float(np.linalg.norm(still - still.mean(axis=0), axis=1).max())
                                                 * 1e3, 3)})
        assert at is not None and samples[at]["t"] - t0 <= REACH_S, figures[-1]
        assert figures[-1]["still_spread_mm"] < 0.3 and figures[-1]["final_err_mm"] < 1.0, figures[-1]
    st = g.status("kinematics", "arm1")
    assert st["unreachable"] is False and st["distance_m"] < REACH_M

    # an unreachable target, 0.6 m out (the stretched arm reaches 0.39 m): flagged, approached, ranges kept
    far = np.array([0.6, 0.0, 0.2])
    t1 = time.time()
    target.put({"t": t1, "kind": "effector", "position": far.tolist()})
    st = g.wait(lambda: (s := g.status("kinematics", "arm1"))["unreachable"] and s, 10, "the target flagged")
    # the arm stretched toward it and stopped: two state samples a second apart agree to 0.5 mm
    g.wait(lambda: (s := after(state, t1)) and len(s) >= 20
           and np.linalg.norm(np.subtract(s[-1]["effector"], s[-11]["effector"])) < 0.0005, 15, "the arm settled")
    st = g.status("kinematics", "arm1")
    assert st["unreachable"] is True
    settled = np.array(after(state, t1)[-1]["effector"])
    # the status's distance is the commanded pose's; the arm is at that pose
    assert abs(np.linalg.norm(far - settled) - st["distance_m"]) < REACH_M, (settled, st["distance_m"])
    assert np.linalg.norm(far - settled) < np.linalg.norm(far - goal)  # it did come closer
    commanded = np.array([c["position"] for c in after(cmds, t1) if c["kind"] == "joints"])
    read = np.array([m["position"] for m in after(joints, t1)])
    assert len(commanded) > 20 and len(read) > 50
    assert np.all(commanded >= LOWER) and np.all(commanded <= UPPER)  # every command inside the ranges
    chatter = float(np.abs(np.diff(commanded[-20:], axis=0)).max())  # the last 0.5 s of commands: at rest
    assert chatter < 1e-3, f"the commands jump {chatter:.4f} rad a tick at an unreachable target"
    margin = float(min((read - LOWER).min(), (UPPER - read).min()))
    assert margin > -0.01, f"a joint read {-margin:.4f} rad past its range"  # MuJoCo's soft limit, at most

    # targets stop and play ends: the kinematics sends one stop, the arm holds past the 0.25 s watchdog
    g.set_mode("idle", ("kinematics", "arm1"))
    t2 = time.time()
    g.wait(lambda: any(c["kind"] == "stop" for c in after(cmds, t2 - 1.0)), 5, "the kinematics' stop")
    g.wait(lambda: len(after(state, t2)) >= 11, 10, "1 s of state in idle")
    idle = np.array([m["effector"] for m in after(state, t2)])
    drift = float(np.linalg.norm(idle - settled, axis=1).max())
    assert drift < 0.0005, drift
    assert g.status("device", "arm1")["stops"] >= 1
    print(f"\narm chain, sim: reach {figures}; unreachable: settled {np.linalg.norm(far - settled):.4f} m from "
          f"the target (status {st['distance_m']:.4f}), commands still to {chatter:.1e} rad, joint margin "
          f"{margin:.4f} rad; idle drift {drift * 1e3:.3f} mm")


# -- 2. kinematics + the Dynamixel chain (Koch profile) on the emulator ----------------------------------------
RAD_PER_TICK = 2 * math.pi / 4096   # X series, written out (docs/DEVICES.md §3.4): the test checks the arithmetic
CENTRE = 2048                       # joint zero with the shipped offsets 0 and directions +1


def test_an_effector_target_becomes_koch_goal_positions_on_the_target(arm_graph):
    g = arm_graph
    ids = [1, 2, 3, 4, 5, 6]
    with DynamixelEmulator(2, {i: "XL430-W250" for i in ids}) as emu:
        g.start(graph.arm_chain("arm1", "so101", driver="dynamixel", device_args=(
            "--port", emu.port, "--protocol", "2", "--role", "follower", "--profile", "koch_arm")))
        joints = Collector()
        g.bus.subscribe("joints", joints, "arm1")
        target = g.bus.publisher("target", "arm1")
        g.wait(lambda: target.matched and joints.messages, 20, "kinematics on target/arm1 and the chain's joints")
        assert joints.messages[-1]["name"] == NAMES
        g.set_mode("play", ("kinematics", "arm1"), ("device", "arm1"))

        def tcp_of(register: str) -> np.ndarray:
            return TCP([(emu.register(i, register) - CENTRE) * RAD_PER_TICK for i in ids])

        goal = TCP([0.3, -0.4, 0.4, 0.6, 0.0, 0.0])
        start = tcp_of("present_position")
        t0 = time.monotonic()
        target.put({"t": time.time(), "kind": "effector", "position": goal.tolist()})
        g.wait(lambda: np.linalg.norm(tcp_of("goal_position") - goal) <= REACH_M, 15,
               f"goal positions putting the TCP within 2 mm of {goal.round(4)}")
        goals_s = time.monotonic() - t0
        # then the goals come to rest (the same ticks over 0.25 s): what the chain is left holding
        ticks = lambda: [emu.register(i, "goal_position") for i in ids]  # noqa: E731
        seen = [(time.monotonic(), ticks())]

        def steady() -> bool:
            seen.append((time.monotonic(), ticks()))
            return any(t <= seen[-1][0] - 0.25 and v == seen[-1][1] for t, v in seen) and \
                all(v == seen[-1][1] for t, v in seen if t >= seen[-1][0] - 0.25)

        g.wait(steady, 10, "the goal positions at rest")
        # the servos follow their goals: the present positions land there too
        g.wait(lambda: np.linalg.norm(tcp_of("present_position") - goal) <= REACH_M, 15,
               "present positions on the target")
        present_s = time.monotonic() - t0  # checked after the goals' rest
        err_goal = float(np.linalg.norm(tcp_of("goal_position") - goal))
        err_present = float(np.linalg.norm(tcp_of("present_position") - goal))
        assert [emu.register(i, "torque_enable") for i in ids] == [1] * 6
        assert emu.faults == []
        st = g.status("kinematics", "arm1")
        assert st["unreachable"] is False and st["commands"] > 0
        print(f"\narm chain, Koch on the emulator: moved {np.linalg.norm(goal - start):.4f} m; goals within 2 mm "
              f"after {goals_s:.2f} s, present positions after {present_s:.2f} s; errors through FK: goals "
              f"{err_goal * 1e3:.3f} mm, present {err_present * 1e3:.3f} mm")
        g.harness.stop("kinematics", "arm")  # before the emulator's pty closes under the device


# -- 3. motions + kinematics + sim-arm -----------------------------------------------------------------------
def circle(centre: np.ndarray, radius: float, duration: float, rate: float = 40.0) -> tuple[np.ndarray, np.ndarray]:
    """A circle in the frontal (y–z) plane starting and ending at ``centre + (0, radius, 0)``, its angle eased
    (quintic smoothstep: at rest at both ends, so the arm is not asked for a step in speed)."""
    t = np.arange(int(round(duration * rate)) + 1) / rate
    s = t / duration
    angle = 2 * math.pi * (10 * s**3 - 15 * s**4 + 6 * s**5)
    points = centre + radius * np.stack([np.zeros_like(angle), np.cos(angle), np.sin(angle)], axis=1)
    return t, points


def plan_at(t_plan: np.ndarray, points: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The plan linearly interpolated at ``t`` (clamped to its ends)."""
    return np.stack([np.interp(t, t_plan, points[:, k]) for k in range(3)], axis=1)


def path_distance(points: np.ndarray, samples: np.ndarray) -> np.ndarray:
    """Each sample's distance to the plan's polyline (its nearest segment): the shape, whatever the timing."""
    a, b = points[:-1], points[1:]
    ab = b - a
    out = []
    for x in samples:
        u = np.clip(np.einsum("ij,ij->i", x - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18), 0, 1)
        out.append(np.linalg.norm(a + u[:, None] * ab - x, axis=1).min())
    return np.array(out)


def test_a_program_played_on_sim_is_performed_along_its_plan_and_robot_waits_for_sim(arm_graph, tmp_path):
    g = arm_graph
    robot, sim = "arm1", "arm1-sim"
    g.start([graph.motions(robot, sim_robot=sim, data_dir=tmp_path / "motions"),
             *graph.arm_chain(sim, "so101", suffix="-sim")])
    program, targets, state = Collector(), Collector(), Collector()
    g.bus.subscribe("program", program, robot)
    g.bus.subscribe("target", targets, sim)
    g.bus.subscribe("state", state, sim)
    to_sim = g.bus.publisher("target", sim)
    g.wait(lambda: to_sim.matched and state.messages and program.messages, 20, "the graph subscribed")
    # play before any program exists: the motions service has nothing selected to start
    g.set_mode("play", ("kinematics", sim), ("motions", robot))

    def call(op: str, request: dict) -> dict:
        return g.bus.call(g.bus.keys.srv("motions", robot, op), request, timeout=10)

    # the arm to the program's start first (the test's own target), so the play starts from rest there
    t_plan, points = circle(TCP([0.0, -0.5, 0.5, 0.5, 0.0, 0.0]), 0.03, 4.0)
    t0 = time.time()
    to_sim.put({"t": t0, "kind": "effector", "position": points[0].tolist()})
    g.wait(lambda: reached(state, points[0], t0, 0.0005), 15, "the TCP at the program's start")

    call("put", {"program": {"name": "circle", "kind": "effector", "frame": "base", "t": t_plan.tolist(),
                             "points": points.tolist()}})
    with pytest.raises(RuntimeError, match="simulation first"):
        call("play", {"name": "circle", "on": "robot"})
    targets.clear()
    reply = call("play", {"name": "circle", "on": "sim"})
    assert reply["robot"] == sim and reply["points"] == len(t_plan)
    g.wait(lambda: any(m["playing"] and m["program"] == "circle" for m in program.messages), 10, "playing")
    g.wait(lambda: (s := g.status("motions", robot)["last_play"]) and s["complete"], 20, "played through")
    done = g.wait(lambda: [m for m in program.messages if not m["playing"] and m["progress"] == 1.0
                           and m["t"] > targets.messages[-1]["t"]], 10, "program/arm1 done")
    assert done[0]["program"] == "circle" and done[0]["version"] == 1

    # the plan's time 0 is the first target's stamp; the performed path is what the service stored
    sent = targets.messages
    assert len(sent) == len(t_plan) and np.allclose([m["position"] for m in sent], points)
    start = sent[0]["t"]
    # the plan on the clock it went out by: point k at its target's stamp. The player's own lateness against the
    # program's times is its jitter (reported by the service, docs/MOTIONS.md §8), not the arm's tracking
    clock = np.array([m["t"] for m in sent]) - start
    performed = call("get", {"name": "circle", "performed": True})["performed"]
    assert len(performed) == 1 and performed[0]["on"] == "sim"
    pt, pp = np.array(performed[0]["t"]) - start, np.array(performed[0]["points"])
    inside = (pt >= 0) & (pt <= clock[-1])
    pt, pp = pt[inside], pp[inside]
    assert len(pt) >= 0.8 * 10 * t_plan[-1], len(pt)  # state at 10 Hz (at least) over the play
    # the arm's lag: the shift in time of the plan that fits the performed samples best (1 ms steps to 0.2 s)
    lags = np.arange(0.0, 0.2005, 0.001)
    worst = [np.linalg.norm(pp - plan_at(clock, points, pt - lag), axis=1).max() for lag in lags]
    lag = float(lags[int(np.argmin(worst))])
    errors = np.linalg.norm(pp - plan_at(clock, points, pt - lag), axis=1)
    unshifted = float(np.linalg.norm(pp - plan_at(clock, points, pt), axis=1).max())
    nominal = float(np.linalg.norm(pp - plan_at(t_plan, points, pt - lag), axis=1).max())
    off_path = path_distance(points, pp)
    jitter = g.status("motions", robot)["last_play"]["jitter_ms"]
    print(f"\narm chain, motions: {len(pt)} performed samples over {t_plan[-1]:.1f} s; lag {lag * 1e3:.0f} ms; "
          f"error after the lag max {errors.max() * 1e3:.3f} mm, rms {math.sqrt((errors**2).mean()) * 1e3:.3f} mm "
          f"(without the lag {unshifted * 1e3:.3f} mm; against the program's own times {nominal * 1e3:.3f} mm); "
          f"off the planned path max {off_path.max() * 1e3:.3f} mm; player jitter ms "
          f"{ {k: round(v, 2) for k, v in jitter.items()} }")
    # against the clock a sample may be late by a 50 Hz sim tick (a command waits for the next step) plus a 40 Hz
    # kinematics tick on a busy core: at the circle's top speed 45 ms is 4 mm (CI saw 2.4 mm, a quiet run 0.7–4.8).
    # The shape, below, is held to the 2 mm goal whatever the timing
    top_speed = float((np.linalg.norm(np.diff(points, axis=0), axis=1) / np.diff(t_plan)).max())
    assert errors.max() <= REACH_M + top_speed * (1 / 50 + 1 / 40), (lag, errors.max(), top_speed)
    assert lag <= 0.15   # a lag of a few ticks, not a different path
    assert off_path.max() <= REACH_M, off_path.max()  # and on the path's shape, whatever the timing

    # played through on sim, this version may play on the robot; an edit makes a version sim has not played
    assert call("play", {"name": "circle", "on": "robot"})["robot"] == robot
    call("stop", {})
    edited = call("edit", {"name": "circle", "edit": "up", "args": 0.01})
    assert edited["version"] == 2 and edited["sim_played"] is False
    with pytest.raises(RuntimeError, match="simulation first"):
        call("play", {"name": "circle", "on": "robot"})
    assert g.status("motions", robot)["counts"]["refused"] == 2
