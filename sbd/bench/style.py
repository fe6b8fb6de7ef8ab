"""``sbd bench style``: the demo's record and play in one process, on simulated time, in seconds.

The same parts as ``sbd demo`` — the seeded walker, the scripted teacher, the matcher engine, the kinematics
model, the simulated Create body and the fidelity module — stepped together at 40 Hz without Zenoh or wall
time. It answers "does the style come across?" in seconds instead of minutes, for several seeds, so that a
change to the matcher or the kinematics can be judged on more than one walk. What it leaves out is the bus:
each tick here sees the poses of the same tick (the live graph sees them about 2 ms later), so its figures are
close to, not equal to, the demo's; ``sbd demo --compare`` stays the reference.

Baseline: the pursuit reference (follow at 1 m), scored on the same unseen walks.

Run: ``sbd bench style [--style all] [--seeds 1,2,3] [--record-s 60] [--play-s 60] [--profile create|FILE]
[--blend average|correction] [--wheel-error 0.05]``.
"""
from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np

from common import fidelity
from services.devices.sim.diff_drive_body import DiffDriveBody, DiffDriveBodyConfig
from services.kinematics.diff_drive import DiffDriveModel
from sbd.bench.blend import BenchConfig, bench_profile
from services.kinematics.profiles import BLENDS, DiffDriveProfile, ProfileError, load_diff_drive_profile
from services.kinematics.pursuit import Pursuit
from services.matcher.engine import MatcherConfig, MatcherEngine
from services.tracker.sim_demonstrator import Demonstrator
from services.tracker.sim_walker import make_walker

STYLES = ("polite", "stalker", "happy", "burglar")
ALGORITHMS = ("dancer", "master", "random-patches", "pursuit")
RATE = 40.0
ROBOT_START = (0.0, -1.5, 0.0)  # where the demo's simulated Create starts (sbd demo: --y -1.5)
PLAY_SEED_OFFSET = 1000         # the demo's unseen walk: seed + 1000


@dataclass
class Walk:
    leader: np.ndarray    # (N, 3) poses
    follower: np.ndarray  # (N, 3) poses


def record(style: str, seed: int, seconds: float) -> Walk:
    """The scripted teacher acting out ``style`` beside the walker of ``seed``."""
    walker = make_walker(None, seed=seed)
    teacher = Demonstrator(style, seed=seed)
    dt = 1.0 / RATE
    lead, fol = [], []
    for _ in range(int(round(seconds * RATE))):
        lp = walker.step(dt)
        lead.append(lp)
        fol.append(teacher.step(dt, lp))
    return Walk(np.asarray(lead, float), np.asarray(fol, float))


def train(walk: Walk, options: Mapping[str, Any] | None = None) -> MatcherEngine:
    """A matcher (no store) that has recorded ``walk``."""
    engine = MatcherEngine(MatcherConfig(features="planar", rate=RATE, **dict(options or {})))
    engine.start_recording(0.0)
    for k, (lp, fp) in enumerate(zip(walk.leader, walk.follower)):
        engine.record_tick((k + 1) / RATE, tuple(lp), tuple(fp))
    engine.commit_recording()
    return engine


def play(engine: MatcherEngine | None, seed: int, seconds: float, algorithm: str = "dancer",
         algorithm_options: Mapping[str, Any] | None = None, profile: DiffDriveProfile | None = None,
         wheel_error: float = 0.0) -> Walk:
    """The robot reacting to the walker of ``seed`` (``engine`` None: the pursuit reference). ``wheel_error``:
    relative std of each wheel's fixed speed error and of its per-step noise (0: exact, like the demo's body)."""
    walker = make_walker(None, seed=seed)
    profile = profile or load_diff_drive_profile("create")
    body = DiffDriveBody(DiffDriveBodyConfig(initial_pose=ROBOT_START, wheel_scale_std=wheel_error,
                                             wheel_noise=wheel_error, seed=seed))
    model, pursuit = DiffDriveModel(profile), Pursuit(profile)
    if engine is not None:
        engine.swap(algorithm, algorithm_options)
        engine.start_play(0.0)
    dt = 1.0 / RATE
    t0 = 1000.0  # play starts well after the recording, as in the demo
    body.step(t0)
    lead, fol = [], []
    for k in range(int(round(seconds * RATE))):
        now = t0 + k * dt
        lp, rp = walker.step(dt), body.pose
        lead.append(lp)
        fol.append(rp)
        if engine is None:
            body.command(*pursuit.command(rp, lp, dt), now)
        elif (target := engine.play_tick(now, lp, rp)) is not None:
            body.command(*model.command(target, rp, lp, now), now)
        body.step(now + dt)
    if engine is not None:
        engine.stop_play()
    return Walk(np.asarray(lead, float), np.asarray(fol, float))


def signature(walk: Walk) -> fidelity.Signature:
    return fidelity.signature(walk.leader, walk.follower, RATE)


def score(demo: Walk, gen: Walk) -> float:
    return fidelity.fidelity(signature(demo), signature(gen), mirror=True)


def run_style(style: str, seed: int, record_s: float, play_s: float, options: Mapping[str, Any] | None = None,
              algorithms: tuple[str, ...] = ALGORITHMS, profile: DiffDriveProfile | None = None,
              wheel_error: float = 0.0) -> tuple[dict[str, float], Walk, Walk]:
    """Fidelity per algorithm for one style and seed; also the demonstration and dancer's generation."""
    demo = record(style, seed, record_s)
    demo_sig = signature(demo)
    engine = train(demo, options)
    scores, dancer = {}, None
    for name in algorithms:
        own = (options or {}).get("algorithm_options") if name == "dancer" else None
        gen = play(None if name == "pursuit" else engine, seed + PLAY_SEED_OFFSET, play_s, name, own, profile,
                   wheel_error)
        scores[name] = fidelity.fidelity(demo_sig, signature(gen), mirror=True)
        if name == "dancer":
            dancer = gen
    return scores, demo, dancer


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd bench style", description=__doc__.split("\n\n")[0])
    parser.add_argument("--style", default="all", choices=[*STYLES, "all"])
    parser.add_argument("--seeds", default="1,2,3", help="comma-separated demo seeds (default 1,2,3; the demo: 1)")
    parser.add_argument("--record-s", type=float, default=60.0)
    parser.add_argument("--play-s", type=float, default=60.0)
    parser.add_argument("--options", default="{}", help="JSON overrides of the matcher config (e.g. "
                                                        "'{\"group_weights\": {\"follower_motion\": 2}}')")
    parser.add_argument("--profile", default="create", help="kinematics profile, a shipped name or a TOML file "
                                                            "(default create)")
    parser.add_argument("--blend", choices=BLENDS, help="the profile's blend (default: the profile's own; "
                                                       "average: seed 000's, for comparison)")
    parser.add_argument("--wheel-error", type=float, default=0.0,
                        help="relative wheel speed error of the simulated body, fixed and per step (default 0: "
                             "exact, as in sbd demo; 0.05: a worn robot on a rough floor)")
    parser.add_argument("--json", help="also write the figures to this file")
    args = parser.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    styles = list(STYLES) if args.style == "all" else [args.style]
    options = json.loads(args.options)
    try:
        profile = bench_profile(BenchConfig(profile=args.profile, blend=args.blend))
    except ProfileError as exc:
        parser.error(str(exc))
    started = time.monotonic()
    table: dict[str, dict[str, list[float]]] = {}
    confusion_hits = []
    print(f"sbd bench style: record {args.record_s:.0f} s, play {args.play_s:.0f} s on the unseen walk "
          f"(seed + {PLAY_SEED_OFFSET}), seeds {seeds}; fidelity, lower is better; baseline: pursuit")
    print(f"  profile {profile.name}: blend {profile.blend!r}, ratio {profile.blend_high}, horizon {profile.horizon_s} s, "
          f"deadband {profile.deadband_m} m; wheel error {args.wheel_error}")
    pairs = won = 0
    for seed in seeds:
        demos, gens = {}, {}
        for style in styles:
            scores, demo, gen = run_style(style, seed, args.record_s, args.play_s, options, profile=profile,
                                          wheel_error=args.wheel_error)
            pairs += 1
            won += scores["dancer"] < min(scores["random-patches"], scores["pursuit"])
            for name, v in scores.items():
                table.setdefault(style, {}).setdefault(name, []).append(v)
            demos[style], gens[style] = signature(demo), signature(gen)
            print(f"  seed {seed:>3} {style:<8} " + "  ".join(f"{k} {v:.3f}" for k, v in scores.items()),
                  flush=True)
        if len(styles) > 1:
            conf = fidelity.confusion(gens, demos)
            own = sum(min(conf[g], key=conf[g].get) == g for g in styles)
            confusion_hits.append(own)
            print(f"  seed {seed:>3} confusion: {own} of {len(styles)} closest to their own demonstration")
    print(f"  {'mean':<13}" + "".join(f"{a:>16}" for a in ALGORITHMS))
    wins = 0
    for style in styles:
        row = {a: float(np.mean(v)) for a, v in table[style].items()}
        beat = row["dancer"] < min(row["random-patches"], row["pursuit"])
        wins += beat
        print(f"  {style:<13}" + "".join(f"{row[a]:>16.3f}" for a in ALGORITHMS) + ("  dancer best" if beat else ""))
    print(f"  dancer beats random-patches and pursuit on {wins} of {len(styles)} styles (means over seeds), "
          f"on {won} of {pairs} single walks")
    if confusion_hits:
        print(f"  confusion: {confusion_hits} of {len(styles)} per seed")
    print(f"sbd bench style: done in {time.monotonic() - started:.1f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"seeds": seeds, "blend": profile.blend, "fidelity": table, "confusion_own": confusion_hits,
                       "single_walks": {"dancer_best": won, "of": pairs}}, f, indent=2)
    return 0
