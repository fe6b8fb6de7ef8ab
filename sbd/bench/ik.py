"""``sbd bench ik [--json]``: the SO-101 tracks a circle (r 5 cm), a square (8 cm) and a triangle (10 cm) at 40 Hz
on simulated time, through the arm model (resolved motion rate control, docs/ALGORITHMS.md §2.3) and the
simulated arm (``BodySim``, the sim-arm device's model), beside a reference solver on the same path.

Each tick the model is given the path's point at the end of the tick and the arm's joints as read; its command
goes to the simulated arm, which runs the tick; the TCP it reached is compared with that point. Figures: the
model's time per solve (p50, p99, ms), the tracking RMSE (Euclidean and per axis) after one lap to settle,
against the reference: each point solved to 1e-9 m (damped least squares iterated to convergence; scipy is not
a dependency) and its joints commanded to a second simulated arm the same way, so the reference's RMSE is what
the arm's servos cost with a perfect solver. Solve time is the thread's CPU time (``time.thread_time``): on a
shared machine the wall time also counts the waits for a core, which are no cost of the solver; both are
printed. And the real-time factor of the simulated humanoid (OP3, on one
core, stepped flat out holding its neutral pose). Goals (``goals``; FAIL and exit 1 when one is not met): RMSE
at most 2 mm on every path the reference reaches, solve p99 at most 0.5 ms, humanoid real-time factor at
least 5. ``--json`` prints the figures as the last line.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from typing import Callable, Sequence

import numpy as np

from bodies import load_body
from common.timing import percentiles_ms
from services.devices.sim.mujoco_sim import BodySim
from services.kinematics.arm import ArmModel, ArmProfile

RATE_HZ = 40.0
SPEED_M_S = 0.05          # m/s along each path (our choice: a hand drawing a shape in the air, PRESS)
START = {"shoulder_pan": 0.0, "shoulder_lift": -0.5, "elbow_flex": 0.5, "wrist_flex": 0.5, "wrist_roll": 0.0,
         "gripper": 0.0}  # a bent pose in front of the base; the paths lie around its TCP
MAX_RMSE_M, MAX_P99_MS, MIN_RTF = 0.002, 0.5, 5.0
REFERENCE_TOL_M = 1e-9


def drive_arm(model: ArmModel, sim: BodySim, goal: dict, dt: float) -> float:
    """One kinematics tick: the arm model's command toward ``goal`` from the simulated arm's joints, obeyed as the
    sim-arm obeys ``cmd`` joints. Returns the solve's CPU seconds (``time.thread_time``: a loaded machine's waits
    for a core left out)."""
    c0 = time.thread_time()
    cmd = model.command(goal, sim.positions(), dt)
    solve = time.thread_time() - c0
    sim.command(dict(zip(cmd.name, cmd.position)), dict(zip(cmd.name, cmd.velocity)))
    return solve


def _polygon(corners: np.ndarray) -> Callable[[float], np.ndarray]:
    """A closed polygon through ``corners`` (k × 2), by arc length s in 0..1."""
    edges = np.roll(corners, -1, axis=0) - corners
    lengths = np.linalg.norm(edges, axis=1)
    cum = np.concatenate(([0.0], np.cumsum(lengths))) / lengths.sum()

    def at(s: float) -> np.ndarray:
        s %= 1.0
        i = min(int(np.searchsorted(cum, s, side="right")) - 1, len(corners) - 1)
        return corners[i] + edges[i] * ((s - cum[i]) / (cum[i + 1] - cum[i]))

    return at


def shapes() -> dict[str, tuple[Callable[[float], np.ndarray], float]]:
    """name → (point in the plane by arc length 0..1, perimeter m): circle r 5 cm, square 8 cm, triangle 10 cm."""
    r, a, t = 0.05, 0.08, 0.10
    h = t * math.sqrt(3) / 2
    tri = np.array([[0.0, 2 * h / 3], [-t / 2, -h / 3], [t / 2, -h / 3]])
    return {"circle": (lambda s: r * np.array([math.cos(2 * math.pi * s), math.sin(2 * math.pi * s)]),
                       2 * math.pi * r),
            "square": (_polygon(np.array([[-a / 2, -a / 2], [a / 2, -a / 2], [a / 2, a / 2], [-a / 2, a / 2]])),
                       4 * a),
            "triangle": (_polygon(tri), 3 * t)}


def _arm_at_start(body) -> BodySim:
    sim = BodySim(body, touch=False)
    sim.command(START)
    sim.step(2.0)
    return sim


def _reference(model: ArmModel, points: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, bool]:
    """Each point solved to ``REFERENCE_TOL_M`` from the last solution (no speed limit); and whether all were."""
    out = np.empty((len(points), len(q)))
    reached = True
    for k, p in enumerate(points):
        model.reset()
        target = {"kind": "effector", "position": p.tolist()}
        for _ in range(200):
            q = np.array(model.command(target, q, 1e3).position)
            if model.distance_m < REFERENCE_TOL_M:
                break
        reached &= model.distance_m < 1e-6
        out[k] = q
    return out, reached


def track(name: str, shape: Callable[[float], np.ndarray], perimeter: float, laps: float, body,
          model: ArmModel, reference: ArmModel) -> dict:
    """One path: the model through a simulated arm, and the reference through another."""
    dt = 1.0 / RATE_HZ
    names = body.names
    sim, ref_sim = _arm_at_start(body), _arm_at_start(body)
    centre = np.array(sim.effector())
    # the path in the arm's y-z plane through the start's TCP (x forward: a shape drawn on a wall in front)
    lap_s = perimeter / SPEED_M_S
    ticks = int(round((1.0 + laps) * lap_s / dt))  # one lap to settle, then the measured laps
    times = (np.arange(ticks) + 1) * dt
    points = np.array([centre + np.array([0.0, *shape(t / lap_s)]) - np.array([0.0, *shape(0.0)]) for t in times])
    ref_q, reached = _reference(reference, points, sim.positions())
    # lead-in: the arm at the path's first point before the clock starts (both arms)
    for arm, q in ((sim, ref_q[0]), (ref_sim, ref_q[0])):
        arm.command(dict(zip(names, q.tolist())))
        arm.step(2.0)
    model.reset()
    solve_s, cpu_s, errors, ref_errors = [], [], [], []
    for k, p in enumerate(points):
        target = {"t": float(times[k]), "kind": "effector", "position": p.tolist()}
        current = sim.positions()
        c0, t0 = time.thread_time(), time.perf_counter()
        cmd = model.command(target, current, dt)
        solve_s.append(time.perf_counter() - t0)
        cpu_s.append(time.thread_time() - c0)
        sim.command(dict(zip(cmd.name, cmd.position)), dict(zip(cmd.name, cmd.velocity)))
        ref_sim.command(dict(zip(names, ref_q[k].tolist())))
        sim.step(dt)
        ref_sim.step(dt)
        if times[k] > lap_s:  # after the settling lap
            errors.append(np.array(sim.effector()) - p)
            ref_errors.append(np.array(ref_sim.effector()) - p)
    err, ref_err = np.array(errors), np.array(ref_errors)
    return {"name": name, "reachable": bool(reached), "ticks": ticks, "solve_s": solve_s, "cpu_s": cpu_s,
            "rmse_m": float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))),
            "rmse_axis_m": [float(v) for v in np.sqrt(np.mean(err ** 2, axis=0))],
            "reference_rmse_m": float(np.sqrt(np.mean(np.sum(ref_err ** 2, axis=1)))),
            "reference_rmse_axis_m": [float(v) for v in np.sqrt(np.mean(ref_err ** 2, axis=0))],
            "max_m": float(np.max(np.linalg.norm(err, axis=1)))}


def humanoid_realtime_factor(seconds: float) -> float:
    """Simulated seconds per wall second of the OP3 (touch sensors on, as the device runs it) on one core."""
    sim = BodySim(load_body("op3"))
    pinned = None
    if hasattr(os, "sched_setaffinity"):
        pinned = os.sched_getaffinity(0)
        os.sched_setaffinity(0, {min(pinned)})  # one core, as the goal says
    try:
        t0 = time.perf_counter()
        sim.step(seconds)
        wall = time.perf_counter() - t0
    finally:
        if pinned is not None:
            os.sched_setaffinity(0, pinned)
    return seconds / wall


def numpy_add_us() -> float:
    """µs of one numpy add of two 5-vectors (best of 5 runs): what this machine charges for the small array
    operations a solve is made of (about 0.4 µs on an idle desktop core)."""
    a, b = np.ones(5), np.ones(5)
    best = float("inf")
    for _ in range(5):
        t0 = time.thread_time()
        for _ in range(2000):
            a + b
        best = min(best, (time.thread_time() - t0) / 2000)
    return best * 1e6


def run_bench(laps: float = 1.0, humanoid_s: float = 10.0) -> dict:
    body = load_body("so101")
    profile = ArmProfile(body=body)
    model = ArmModel(profile)
    reference = ArmModel(dataclasses.replace(profile, iterations=20))
    paths = [track(name, shape, perimeter, laps, body, model, reference)
             for name, (shape, perimeter) in shapes().items()]
    wall = percentiles_ms([s for p in paths for s in p.pop("solve_s")])
    cpu = percentiles_ms([s for p in paths for s in p.pop("cpu_s")])
    return {"rmse_m": {p["name"]: round(p["rmse_m"], 7) for p in paths},
            "reference_rmse_m": {p["name"]: round(p["reference_rmse_m"], 7) for p in paths},
            "solve_ms": {"p50": cpu["p50_ms"], "p99": cpu["p99_ms"]},
            "solve_wall_ms": {"p50": wall["p50_ms"], "p99": wall["p99_ms"]},
            "load": round(os.getloadavg()[0], 2), "cores": os.cpu_count(), "numpy_add_us": round(numpy_add_us(), 3),
            "humanoid_realtime_factor": round(humanoid_realtime_factor(humanoid_s), 2),
            "paths": paths, "rate_hz": RATE_HZ, "speed_m_s": SPEED_M_S, "laps": laps,
            "reference": f"damped least squares iterated to {REFERENCE_TOL_M:g} m per point"}


def goals(result: dict) -> list[tuple[str, bool]]:
    """``(what, met)`` for each goal of a ``run_bench`` result."""
    out = [(f"{p['name']}: tracking RMSE {p['rmse_m'] * 1e3:.3f} mm <= {MAX_RMSE_M * 1e3:g} mm",
            p["rmse_m"] <= MAX_RMSE_M) for p in result["paths"] if p["reachable"]]
    p99 = result["solve_ms"]["p99"]
    rtf = result["humanoid_realtime_factor"]
    out += [(f"solve p99 {p99:.3f} ms CPU <= {MAX_P99_MS:g} ms", p99 <= MAX_P99_MS),
            (f"sim-humanoid real-time factor {rtf:.1f} >= {MIN_RTF:g} on one core", rtf >= MIN_RTF)]
    return out


def format_report(result: dict) -> str:
    r = result
    lines = [f"ik: SO-101 at {r['rate_hz']:g} Hz on simulated time, {r['speed_m_s'] * 100:g} cm/s along each path, "
             f"RMSE over {r['laps']:g} lap(s) after one to settle; reference: {r['reference']}, through a "
             f"second simulated arm",
             f"  solve (the arm model, per step), CPU time: p50 {r['solve_ms']['p50']:.3f} ms  "
             f"p99 {r['solve_ms']['p99']:.3f} ms; wall: p50 {r['solve_wall_ms']['p50']:.3f} ms  "
             f"p99 {r['solve_wall_ms']['p99']:.3f} ms (load average {r['load']:g} on {r['cores']} cores: the wall "
             f"time includes waiting for a core; a numpy add of two 5-vectors costs {r['numpy_add_us']:.2f} µs here)"]
    for p in r["paths"]:
        axis = " ".join(f"{v * 1e3:.3f}" for v in p["rmse_axis_m"])
        ref_axis = " ".join(f"{v * 1e3:.3f}" for v in p["reference_rmse_axis_m"])
        lines.append(f"  {p['name']:8s} RMSE {p['rmse_m'] * 1e3:.3f} mm (x y z {axis}; max {p['max_m'] * 1e3:.3f})"
                     f"   reference {p['reference_rmse_m'] * 1e3:.3f} mm (x y z {ref_axis})"
                     f"{'' if p['reachable'] else '   (not reachable: no goal)'}")
    lines.append(f"  sim-humanoid (OP3) real-time factor on one core: {r['humanoid_realtime_factor']:.1f}")
    lines += [f"  goal: {what}: {'ok' if met else 'FAIL'}" for what, met in goals(r)]
    return "\n".join(lines)


def main(argv: Sequence[str] = ()) -> int:
    p = argparse.ArgumentParser(prog="sbd bench ik", description=__doc__.split("\n\n")[0])
    p.add_argument("--laps", type=float, default=1.0, help="laps measured per path after one to settle (default 1)")
    p.add_argument("--humanoid-s", type=float, default=10.0,
                   help="simulated seconds of the humanoid for its real-time factor (default 10)")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object, last")
    a = p.parse_args(list(argv))
    result = run_bench(a.laps, a.humanoid_s)
    failed = [what for what, met in goals(result) if not met]
    print(format_report(result))
    if failed:
        print("sbd bench ik: FAIL")
    if a.json:
        print(json.dumps({**result, "goals_failed": failed}))
    return 1 if failed else 0


if __name__ == "__main__":
    import sys
    raise SystemExit(main(sys.argv[1:]))
