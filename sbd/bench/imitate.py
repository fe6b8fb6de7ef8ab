"""``sbd bench imitation [--json] [--people 5] [--letters e,s,a,o,c,z] [--seed 1] [--features strokes|grid]``: the
simulated demonstrator writes letters in the air, each person differently (size, slant, speed, arm length),
through the synthetic camera → body-marker detection → correspondence → arm model → simulated SO-101, on simulated
time; each demonstration is learnt (smoothed, matched against the movement library, added or merged), rehearsed
on the body model, then performed (docs/IMITATION.md §6).

The chain is the services' own code without the bus: the colour tracker's detection (``detect_colors`` and the
plane calibration), the correspondence (``services/kinematics/imitation``), the arm model as the kinematics
service runs it (a goal held, one command per 40 Hz tick), the sim-arm device's ``BodySim``, the motions service's
``smooth`` edit and movement ``Library``. Figures:

- tracking RMSE: the performed path against the learnt demonstration (the program's point in force at each tick),
  per movement, while the program plays (goal ≤ 5 mm on every reachable one);
- the library after all demonstrations: movements, and the demonstrations matched to their own letter (the first
  of a letter added as new, every later one merged into it; goal: one movement per letter, all matched, with the
  threshold the library chooses itself);
- rehearsal: the path the body model predicts against the one performed, as paths (each performed point's
  distance to the predicted polyline: the servos' lag moves the arm along its path, not off it; goal ≤ 2 mm at
  most, every movement), and the same at equal times;
- latency from a marker frame to the joint command: the frame's processing (detection, correspondence, one
  solve; thread CPU time, as ``sbd bench ik`` counts) plus the wait for the kinematics' next 40 Hz tick, on the
  simulated clock (goal p99 ≤ 30 ms).

``--json`` prints ``{"tracking_rmse_m", "library": {"movements", "matched", "demonstrations"}, "rehearsal_m",
"latency_ms": {"p50", "p99"}, ...}`` as its last line. FAIL and exit 1 when a goal is not met.
"""
from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from bodies import load_body
from common.timing import percentiles_ms
from services.devices.sim.mujoco_sim import BodySim
from services.kinematics.arm import ArmModel, ArmProfile
from services.kinematics.imitation.correspondence import Correspondence, CorrespondenceConfig
from sbd.bench.ik import drive_arm
from common.smoothing import oversmoothed
from services.kinematics.imitation.rehearse import RATE_HZ, path_distance, rehearse
from services.motions.library import DEFAULT_FEATURES, FEATURES, Library
from services.motions.program import apply_edit, parse_program
from services.tracker import body_synthetic as bs
from services.tracker.body_markers import DEFAULT_HSV, BodyColorOptions, track_markers
from services.tracker.color_detect import parse_color_markers

FPS = 30.0
MAX_RMSE_M, MAX_REHEARSAL_M, MAX_P99_MS = 0.005, 0.002, 30.0
WINDOW_PX = BodyColorOptions.window  # the tracker's default search window
LEAD_IN_S = 2.0     # s the arm is given to reach a program's first point before it plays (as sbd bench ik)


@dataclass
class Chain:
    """The parts of the imitation chain, built once."""

    body: object = field(default_factory=lambda: load_body("so101"))
    camera: bs.PlaneCamera = field(default_factory=bs.PlaneCamera)
    config: CorrespondenceConfig = field(default_factory=CorrespondenceConfig)

    def __post_init__(self) -> None:
        self.calibration = self.camera.calibration()
        self.ranges = parse_color_markers([f"{k}:{v}" for k, v in DEFAULT_HSV.items()])
        self.model = ArmModel(ArmProfile(body=self.body))
        self.last: dict[str, tuple[float, float]] = {}

    def points(self, image: np.ndarray) -> dict[str, list[float]]:
        """The body-marker tracker's ``points`` of one frame (``BodyColorTracker.process``)."""
        found = self.last = track_markers(image, self.ranges, self.last, WINDOW_PX)
        names = list(found)
        if not names:
            return {}
        plane = self.calibration.image_to_floor(np.array([found[n] for n in names]))
        return {n: [float(p[0]), float(p[1]), 0.0] for n, p in zip(names, plane) if np.all(np.isfinite(p))}


def imitate(chain: Chain, demo: bs.Demonstration, seed: int, noise_px: float = 0.7,
            hidden=None) -> dict:
    """Live imitation on simulated time: frames at 30 fps through the chain, the simulated arm following the
    mapped wrist at the kinematics' tick. Returns the mapped demonstration, the arm's path and the latencies."""
    corr = Correspondence(chain.config)
    chain.last = {}
    sim = BodySim(chain.body, touch=False)
    model, dt = chain.model, 1.0 / RATE_HZ
    model.reset()
    goal = None
    mapped_t, mapped_p, true_p, latency, compute, arm = [], [], [], [], [], []
    next_tick = 0.0
    pending: list[tuple[float, float]] = []   # (frame t, its compute s) waiting for a tick's command
    for t, image, truth in bs.frames(demo, chain.camera, FPS, seed, noise_px, hidden):
        while next_tick <= t + 1e-12:  # the kinematics' ticks before this frame
            if goal is not None:
                solve = drive_arm(model, sim, goal, dt)
                # the frames this tick's command answers: those processed by now (a frame whose processing ends
                # after this tick is answered by the next one)
                for ft, cs in [f for f in pending if f[0] + f[1] <= next_tick]:
                    latency.append(next_tick - ft + solve)
                    compute.append(cs + solve)
                pending = [f for f in pending if f[0] + f[1] > next_tick]
                arm.append((next_tick, *sim.effector()))
            sim.step(dt)
            next_tick += dt
        c0 = time.thread_time()
        m = corr.update(t, chain.points(image))
        if m is not None:
            goal = {"kind": "effector", "position": list(m.position)}
            pending.append((t, time.thread_time() - c0))
            mapped_t.append(t)
            mapped_p.append(m.position)
            true_offset = truth["wrist"] - truth["shoulder"]   # the true mapping: the arm as long as it looks
            true_p.append(corr.map(true_offset, demo.person.arm_length / demo.depth(t)).position)
    return {"t": np.array(mapped_t), "points": np.array(mapped_p), "truth": np.array(true_p),
            "latency_s": latency, "compute_s": compute, "arm": np.array(arm), "counts": dict(corr.counts)}


def perform(chain: Chain, t: np.ndarray, points: np.ndarray) -> dict:
    """Play a learnt path on the simulated arm as the motions service and the kinematics would (each point the
    goal from its time on, one command a tick), after a lead-in to its first point; and rehearse it first, from
    the joints the arm is at when it starts."""
    model, dt = chain.model, 1.0 / RATE_HZ
    sim = BodySim(chain.body, touch=False)
    model.reset()
    first = {"kind": "effector", "position": points[0].tolist()}
    for _ in range(int(LEAD_IN_S / dt)):
        cmd = model.command(first, sim.positions(), dt)
        sim.command(dict(zip(cmd.name, cmd.position)), dict(zip(cmd.name, cmd.velocity)))
        sim.step(dt)
    start = sim.positions()
    plan = rehearse(model, t, points, start)
    model.reset()
    performed = []
    for i, now in enumerate(plan.t):
        cmd = model.command({"kind": "effector", "position": plan.goal[i].tolist()}, sim.positions(), dt)
        sim.command(dict(zip(cmd.name, cmd.position)), dict(zip(cmd.name, cmd.velocity)))
        sim.step(dt)
        performed.append(sim.effector())
    performed = np.array(performed)
    # tick i's command is reached one tick later: compare the arm after tick i with the goal of tick i
    during = plan.t <= t[-1]
    err = np.linalg.norm(performed - plan.goal, axis=1)[during]
    apart = path_distance(performed, plan.predicted)
    lag = np.linalg.norm(performed - plan.predicted, axis=1)   # at the same tick: the servos' lag included
    return {"rmse_m": float(np.sqrt(np.mean(err ** 2))), "max_m": float(err.max()),
            "rehearsal_max_m": float(apart.max()), "rehearsal_rms_m": float(np.sqrt(np.mean(apart ** 2))),
            "rehearsal_same_tick_max_m": float(lag.max()),
            "reachable": plan.reachable, "unreachable": plan.summary()["unreachable"],
            "performed": performed, "predicted": plan.predicted, "goal": plan.goal}


def learn(library: Library, name: str, t: np.ndarray, points: np.ndarray) \
        -> tuple[str, str, np.ndarray, np.ndarray]:
    """The imitate service's path for a demonstration, with the motions service's functions: a program, its
    ``smooth`` edit (guarded), ``library_add``. Returns the action, the movement and the program's t and points."""
    prog = parse_program({"name": name, "kind": "effector", "t": (t - t[0]).tolist(), "points": points.tolist()})
    smooth = apply_edit(prog, "smooth")
    if oversmoothed(prog.points, smooth.points):   # as the imitate service does (common/smoothing.py)
        smooth = apply_edit(apply_edit(prog, "resample"), "smooth")
    action, movement, _ = library.learn(name, smooth.points)
    return action, movement.name, smooth.t, smooth.points


def separation(paths: dict[str, list[np.ndarray]], kind: str = DEFAULT_FEATURES) -> dict:
    """How well the library's features tell the letters apart: the largest feature distance between two
    demonstrations of one letter against the smallest between two letters (the threshold must fall between
    them for every demonstration to match its own letter)."""
    feats = FEATURES.get(kind)
    f = {k: [feats.of(p) for p in v] for k, v in paths.items()}

    def d(a: np.ndarray, b: np.ndarray) -> float:
        return float(feats.distances(a[None, :], b)[0])

    within = [d(a, b) for v in f.values() for i, a in enumerate(v) for b in v[i + 1:]]
    names = list(f)
    between = [(d(a, b), x, y) for i, x in enumerate(names) for y in names[i + 1:] for a in f[x] for b in f[y]]
    closest = min(between) if between else (float("nan"), "", "")
    return {"within_max": max(within, default=float("nan")), "between_min": closest[0],
            "closest_pair": [closest[1], closest[2]]}


def run_bench(people: int = 5, letters: Sequence[str] = bs.LETTERS, seed: int = 1,
              noise_px: float = 0.7, features: str = DEFAULT_FEATURES) -> dict:
    chain = Chain()
    library = Library(features=features)
    demos = []
    learnt: dict[str, list[np.ndarray]] = {}
    for k, variation in enumerate(bs.variations(seed, people)):
        for j, letter in enumerate(letters):   # each person writes every letter: the library sees them mixed
            demo = bs.Demonstration(letter, **variation)
            live = imitate(chain, demo, seed * 1000 + k * 10 + j, noise_px)
            action, movement, st, smooth = learn(library, letter, live["t"], live["points"])
            learnt.setdefault(letter, []).append(smooth)
            perf = perform(chain, st, smooth)
            noise = path_distance(live["points"], live["truth"])
            smooth_err = path_distance(smooth, live["truth"])
            demos.append({"letter": letter, "person": k, "action": action, "movement": movement,
                          "own": movement == letter, "frames": int(len(live["t"])),
                          "mapped_noise_rms_m": float(np.sqrt(np.mean(noise ** 2))),
                          "smoothed_rms_m": float(np.sqrt(np.mean(smooth_err ** 2))),
                          "smoothed_max_m": float(smooth_err.max()),
                          "latency_s": live["latency_s"], "compute_s": live["compute_s"],
                          **{k2: v for k2, v in perf.items() if k2 not in ("performed", "predicted", "goal")}})
    reach = [d for d in demos if d["reachable"]]
    latency = percentiles_ms([s for d in demos for s in d.pop("latency_s")])
    compute = percentiles_ms([s for d in demos for s in d.pop("compute_s")])
    return {"tracking_rmse_m": max((d["rmse_m"] for d in reach), default=float("nan")),
            "library": {"movements": len(library.movements), "matched": sum(d["own"] for d in demos),
                        "demonstrations": len(demos), "threshold": library.chosen_threshold(),
                        "features": features,
                        "names": [m.name for m in library.movements], "counts": [m.count for m in library.movements]},
            "rehearsal_m": max(d["rehearsal_max_m"] for d in demos),
            "latency_ms": {"p50": latency["p50_ms"], "p99": latency["p99_ms"]},
            "compute_ms": {"p50": compute["p50_ms"], "p99": compute["p99_ms"]},
            "features": separation(learnt, features), "letters": list(letters), "people": people,
            "reachable": len(reach),
            "demos": demos,
            "noise_px": noise_px, "load": round(os.getloadavg()[0], 2), "cores": os.cpu_count()}


def goals(r: dict) -> list[tuple[str, bool]]:
    lib = r["library"]
    n_letters = len(r["letters"])
    return [(f"tracking RMSE {r['tracking_rmse_m'] * 1e3:.2f} mm (worst reachable movement) <= "
             f"{MAX_RMSE_M * 1e3:g} mm", r["tracking_rmse_m"] <= MAX_RMSE_M),
            (f"library: {lib['movements']} movements == {n_letters}", lib["movements"] == n_letters),
            (f"library: {lib['matched']}/{lib['demonstrations']} matched to their own letter",
             lib["matched"] == lib["demonstrations"]),
            (f"rehearsal: predicted vs performed {r['rehearsal_m'] * 1e3:.2f} mm at most <= "
             f"{MAX_REHEARSAL_M * 1e3:g} mm", r["rehearsal_m"] <= MAX_REHEARSAL_M),
            (f"latency frame -> joint command p99 {r['latency_ms']['p99']:.1f} ms <= {MAX_P99_MS:g} ms",
             r["latency_ms"]["p99"] <= MAX_P99_MS)]


def format_report(r: dict) -> str:
    lib = r["library"]
    lines = [f"imitation: {r['people']} simulated demonstrators x {len(r['letters'])} letters "
             f"({' '.join(r['letters'])}), synthetic camera at {FPS:g} fps with {r['noise_px']:g} px marker noise, "
             f"SO-101 at {RATE_HZ:g} Hz on simulated time (load {r['load']:g} on {r['cores']} cores)"]
    for d in r["demos"]:
        lines.append(f"  person {d['person']} {d['letter']:>5s}: {d['action']:6s} -> {d['movement']:5s} "
                     f"track {d['rmse_m'] * 1e3:5.2f} mm (max {d['max_m'] * 1e3:5.2f})  rehearsal "
                     f"{d['rehearsal_max_m'] * 1e3:4.2f} mm (same tick "
                     f"{d['rehearsal_same_tick_max_m'] * 1e3:4.2f})  off the true "
                     f"path: mapped {d['mapped_noise_rms_m'] * 1e3:4.2f}, smoothed {d['smoothed_rms_m'] * 1e3:4.2f} "
                     f"(max {d['smoothed_max_m'] * 1e3:4.2f}) mm RMS"
                     f"{'' if d['reachable'] else '  unreachable ' + str(d['unreachable'])}")
    held = " ".join(f"{n}x{c}" for n, c in zip(lib["names"], lib["counts"]))
    lines.append(f"  library: {lib['movements']} movements ({held}: name x demonstrations), threshold "
                 f"{lib['threshold']:.4f} (chosen by the library)")
    sep = r["features"]
    lines.append(f"  {lib['features']} features: within a letter up to {sep['within_max']:.4f}, between letters "
                 f"from {sep['between_min']:.4f} ({' and '.join(sep['closest_pair'])}): "
                 + ("separable" if sep["within_max"] < sep["between_min"] else "no threshold separates them"))
    lines.append(f"  latency frame -> command: p50 {r['latency_ms']['p50']:.1f} ms  p99 {r['latency_ms']['p99']:.1f}"
                 f" ms (the frame's processing alone: p50 {r['compute_ms']['p50']:.1f}  p99 "
                 f"{r['compute_ms']['p99']:.1f} ms CPU; the rest is the wait for the kinematics' tick)")
    lines += [f"  goal: {what}: {'ok' if met else 'FAIL'}" for what, met in goals(r)]
    return "\n".join(lines)


def main(argv: Sequence[str] = ()) -> int:
    p = argparse.ArgumentParser(prog="sbd bench imitation", description=__doc__.split("\n\n")[0])
    p.add_argument("--people", type=int, default=5, help="demonstrators, each writing every letter (default 5)")
    p.add_argument("--letters", default=",".join(bs.LETTERS), help="letters (default e,s,a,o,c,z)")
    p.add_argument("--seed", type=int, default=1, help="seed of the demonstrators and the noise (default 1)")
    p.add_argument("--noise-px", type=float, default=0.7, help="marker noise, px (default 0.7)")
    p.add_argument("--features", choices=FEATURES, default=DEFAULT_FEATURES,
                   help=f"the movement library's features (default {DEFAULT_FEATURES}; grid: the seed's)")
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object, last")
    a = p.parse_args(list(argv))
    letters = [s.strip() for s in a.letters.split(",") if s.strip()]
    unknown = [s for s in letters if s not in bs.STROKES]
    if unknown or a.people < 1:
        p.error(f"--letters: unknown {unknown[0]!r}; known: {', '.join(bs.STROKES)}" if unknown
                else "--people: at least 1")
    r = run_bench(a.people, letters, a.seed, a.noise_px, a.features)
    failed = [what for what, met in goals(r) if not met]
    print(format_report(r))
    if failed:
        print("sbd bench imitation: FAIL")
    if a.json:
        out = {k: v for k, v in r.items() if k != "demos"}
        out["demos"] = [{k: v for k, v in d.items()} for d in r["demos"]]
        print(json.dumps({**out, "goals_failed": failed}))
    return 1 if failed else 0


DEMO_MOVEMENTS = ("e", "s", "line", "wave")   # seed 004's experiments: letters and paths


def plot(path: str, name: str, demonstrated: np.ndarray, performed: np.ndarray, predicted: np.ndarray) -> None:
    """The robot's drawing plane (y, z as the robot sees it: its left on the left): the demonstration as mapped
    and learnt, the rehearsal's prediction, and what the arm performed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(4.5, 4.5))
    ax.plot(-demonstrated[:, 1] * 100, demonstrated[:, 2] * 100, "k-", lw=2.5, alpha=0.35,
            label="demonstrated (learnt)")
    ax.plot(-predicted[:, 1] * 100, predicted[:, 2] * 100, "b:", lw=1.2, label="rehearsed")
    ax.plot(-performed[:, 1] * 100, performed[:, 2] * 100, "r-", lw=1.0, label="performed (sim-arm)")
    ax.set_xlabel("-y, cm (seen from behind the robot: its right to the right)")
    ax.set_ylabel("z, cm")
    ax.set_title(name)
    ax.set_aspect("equal")
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def demo_main(argv: Sequence[str] = ()) -> int:
    """``sbd demo --imitate [--headless] [--out DIR] [--seed N]``: one simulated demonstrator writes e and s and
    draws two paths; each is imitated live, learnt (smoothed, into the library), rehearsed and performed on the
    simulated arm; ``DIR`` (out/imitate) gets report.json and a picture per movement."""
    import pathlib

    p = argparse.ArgumentParser(prog="sbd demo --imitate", description=demo_main.__doc__.split("\n\n")[0])
    p.add_argument("--headless", action="store_true", help="no window (the demo never opens one: accepted)")
    p.add_argument("--out", default="out/imitate", help="where the report and the pictures go (out/imitate)")
    p.add_argument("--seed", type=int, default=1, help="the demonstrator and the noise (default 1)")
    p.add_argument("--movements", default=",".join(DEMO_MOVEMENTS), help="what is demonstrated (e,s,line,wave)")
    a = p.parse_args([x for x in argv if x != "--imitate"])
    movements = [m.strip() for m in a.movements.split(",") if m.strip()]
    unknown = [m for m in movements if m not in bs.STROKES]
    if unknown or not movements:
        p.error(f"--movements: unknown {unknown[0]!r}; known: {', '.join(bs.STROKES)}" if unknown
                else "--movements: none given")
    out = pathlib.Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    chain, library = Chain(), Library()
    person = bs.variations(a.seed, 1)[0]
    report = {"movements": [], "seed": a.seed}
    for j, name in enumerate(movements):
        demo = bs.Demonstration(name, **person)
        live = imitate(chain, demo, a.seed * 100 + j)
        action, movement, st, smooth = learn(library, name, live["t"], live["points"])
        perf = perform(chain, st, smooth)
        picture = out / f"{name}.png"
        plot(str(picture), f"{name}: {action} -> {movement}", smooth, perf["performed"], perf["predicted"])
        live_err = np.linalg.norm(live["arm"][:, 1:] - np.array([live["points"][max(0, np.searchsorted(
            live["t"], t, side="right") - 1)] for t in live["arm"][:, 0]]), axis=1)
        on = np.flatnonzero(live_err < 0.005)   # the arm starts at rest: from when it first joined the wrist
        live_err = live_err[on[0]:] if len(on) else live_err
        entry = {"name": name, "action": action, "movement": movement, "frames": int(len(live["t"])),
                 "tracking_rmse_m": perf["rmse_m"], "rehearsal_m": perf["rehearsal_max_m"],
                 "reachable": perf["reachable"], "unreachable": perf["unreachable"],
                 "live_imitation_rmse_m": float(np.sqrt(np.mean(live_err ** 2))), "picture": str(picture)}
        report["movements"].append(entry)
        print(f"{name:5s} {action:6s} -> {movement:5s}  live {entry['live_imitation_rmse_m'] * 1e3:5.2f} mm  "
              f"performed {perf['rmse_m'] * 1e3:5.2f} mm  rehearsal {perf['rehearsal_max_m'] * 1e3:4.2f} mm  "
              f"{picture}")
    report["library"] = {"movements": [m.name for m in library.movements], "threshold": library.chosen_threshold()}
    (out / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"library: {report['library']['movements']}; report: {out / 'report.json'}")
    return 0


if __name__ == "__main__":
    import sys
    raise SystemExit(main(sys.argv[1:]))
