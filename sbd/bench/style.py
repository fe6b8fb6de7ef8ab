"""``sbd bench style``: the demo's record and play in one process, on simulated time, in seconds.

The same parts as ``sbd demo`` — the seeded walker, the scripted teacher, the matcher engine, the kinematics
model, the simulated Create body and the fidelity module — stepped together at 40 Hz without Zenoh or wall
time. It answers "does the style come across?" in seconds instead of minutes, for several seeds, so that a
change to the matcher or the kinematics can be judged on more than one walk. What it leaves out is the bus:
each tick here sees the poses of the same tick (the live graph sees them about 2 ms later), so its figures are
close to, not equal to, the demo's; ``sbd demo --compare`` stays the reference.

Baseline: the pursuit reference (follow at 1 m), scored on the same unseen walks.

Ceiling: the teacher itself (the same scripted performer, the same style parameters) acting the style on the
play walk, from the robot's start, scored against its own demonstration exactly as a generation is
(``teacher`` in the figures; it tunes nothing). It shows what the goals below ask of a learner: a generation
can only be as close to 30 s of one walk as the style's own performer is on a new walk, give or take.

Actions: the teacher presses its style's actions at their situations (``STYLE_CUES``) while demonstrating, and
dancer's are scored on the play walk as ``sbd demo`` scores them (``action_score``; ``actions`` in the JSON).

Goals (``goals``; printed as ``goal: ... ok|FAIL`` lines, each with the teacher's own figure, exit 1 when one is
not met): ``dancer`` beats both references on at least 95% of the single walks (76 of 80 for seeds 11-30), and,
with every style, all four generations are closest to their own demonstration on at least 90% of the seeds (18
of 20). Seeds 1-10 and 31-70
are the tuning seeds; 11-30 are held out (docs/ALGORITHMS.md §4.3).

Run: ``sbd bench style [--style all] [--seeds 1-10] [--record-s 60] [--play-s 60] [--walker default|unseen]
[--profile create|FILE] [--blend average|correction] [--wheel-error 0.05] [--jobs 2] [--json]``; ``--json`` prints
the figures as one JSON object, the last line of the output.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from common import actions as acts
from common import fidelity
from services.devices.sim.diff_drive_body import DiffDriveBody, DiffDriveBodyConfig
from services.kinematics.diff_drive import DiffDriveModel
from sbd.bench.blend import BenchConfig, bench_profile
from services.kinematics.profiles import BLENDS, DiffDriveProfile, ProfileError, load_diff_drive_profile
from services.kinematics.pursuit import Pursuit
from services.matcher.engine import MatcherConfig, MatcherEngine
from services.tracker.sim_demonstrator import STYLE_CUES, Demonstrator, DemonstratorConfig
from services.tracker.sim_walker import WALKERS, WalkerConfig, make_walker, walker_config

STYLES = ("polite", "stalker", "happy", "burglar")
ALGORITHMS = ("dancer", "master", "random-patches", "pursuit")
TEACHER = "teacher"  # the ceiling: the style's own performer on the play walk (module docstring)
RATE = 40.0
ROBOT_START = (0.0, -1.5, 0.0)  # where the demo's simulated Create starts (sbd demo: --y -1.5)
PLAY_SEED_OFFSET = 1000         # the demo's unseen walk: seed + 1000
GOAL_WALKS = 0.95               # share of single walks dancer must win (76 of 80); ours
GOAL_SEEDS = 0.90               # share of seeds with all four styles closest to their own demonstration (18 of 20)
ACTION_TOL_S = 1.0              # a generated action within this of the situation's recurrence is a hit (sbd demo's)


@dataclass
class Walk:
    leader: np.ndarray    # (N, 3) poses
    follower: np.ndarray  # (N, 3) poses
    actions: list = field(default_factory=list)  # (tick, action): pressed (record) or sent to the robot (play)


def record(style: str, seed: int, seconds: float, walker_cfg: WalkerConfig | None = None,
           walk_seed: int | None = None, start: tuple[float, float, float] | None = None) -> Walk:
    """The scripted teacher of ``seed`` acting out ``style`` beside the walker of ``walk_seed`` (default: the
    same seed; ``walker_cfg``: its parameter set, default ``WALKERS["default"]``), from ``start`` (default: a
    seeded pose near the person), pressing its style's actions at their situations (``STYLE_CUES``, as the
    demo's teacher does)."""
    walker = make_walker(None, walker_cfg, seed=seed if walk_seed is None else walk_seed)
    teacher = Demonstrator(style, DemonstratorConfig(start=start), seed=seed)
    cues = acts.CueDetector(STYLE_CUES[style])
    dt = 1.0 / RATE
    lead, fol, pressed = [], [], []
    for k in range(int(round(seconds * RATE))):
        lp = walker.step(dt)
        lead.append(lp)
        fol.append(teacher.step(dt, lp))
        pressed += [(k, a) for a in cues.step((k + 1) * dt, lp[0], lp[1])]
    return Walk(np.asarray(lead, float), np.asarray(fol, float), pressed)


def train(walk: Walk, options: Mapping[str, Any] | None = None) -> MatcherEngine:
    """A matcher (no store) that has recorded ``walk``."""
    engine = MatcherEngine(MatcherConfig(features="planar", rate=RATE, **dict(options or {})))
    engine.start_recording(0.0)
    pressed: dict[int, list[str]] = {}
    for k, a in walk.actions:
        pressed.setdefault(k, []).append(a)
    for k, (lp, fp) in enumerate(zip(walk.leader, walk.follower)):
        engine.record_tick((k + 1) / RATE, tuple(lp), tuple(fp), pressed.get(k, ()))
    engine.commit_recording()
    return engine


def play(engine: MatcherEngine | None, seed: int, seconds: float, algorithm: str = "dancer",
         algorithm_options: Mapping[str, Any] | None = None, profile: DiffDriveProfile | None = None,
         wheel_error: float = 0.0, walker_cfg: WalkerConfig | None = None) -> Walk:
    """The robot reacting to the walker of ``seed`` (``engine`` None: the pursuit reference). ``wheel_error``:
    relative std of each wheel's fixed speed error and of its per-step noise (0: exact, like the demo's body)."""
    walker = make_walker(None, walker_cfg, seed=seed)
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
    lead, fol, sent = [], [], []
    for k in range(int(round(seconds * RATE))):
        now = t0 + k * dt
        lp, rp = walker.step(dt), body.pose
        lead.append(lp)
        fol.append(rp)
        if engine is None:
            body.command(*pursuit.command(rp, lp, dt), now)
        elif (target := engine.play_tick(now, lp, rp)) is not None:
            body.command(*model.command(target, rp, lp, now), now)
        if engine is not None:
            sent += [(k, a) for a in engine.pop_actions()]
        body.step(now + dt)
    if engine is not None:
        engine.stop_play()
    return Walk(np.asarray(lead, float), np.asarray(fol, float), sent)


def signature(walk: Walk) -> fidelity.Signature:
    return fidelity.signature(walk.leader, walk.follower, RATE)


def score(demo: Walk, gen: Walk) -> float:
    return fidelity.fidelity(signature(demo), signature(gen), mirror=True)


def action_score(style: str, gen: Walk) -> dict:
    """``common.actions.score`` of the actions a generation sent against where the style's situations occur on
    its walk (its cues run on that person), within ``ACTION_TOL_S``: what ``sbd demo`` reports."""
    t = (np.arange(len(gen.leader)) + 1) / RATE
    expected = acts.cue_events(t, gen.leader[:, :2], STYLE_CUES[style])
    return acts.score([(t[k], a) for k, a in gen.actions], expected, ACTION_TOL_S)


def run_style(style: str, seed: int, record_s: float, play_s: float, options: Mapping[str, Any] | None = None,
              algorithms: tuple[str, ...] = ALGORITHMS, profile: DiffDriveProfile | None = None,
              wheel_error: float = 0.0, walker_cfg: WalkerConfig | None = None) \
        -> tuple[dict[str, float], Walk, Walk]:
    """Fidelity per algorithm for one style and seed; also the demonstration and dancer's generation."""
    demo = record(style, seed, record_s, walker_cfg)
    demo_sig = signature(demo)
    engine = train(demo, options)
    scores, dancer = {}, None
    for name in algorithms:
        own = (options or {}).get("algorithm_options") if name == "dancer" else None
        gen = play(None if name == "pursuit" else engine, seed + PLAY_SEED_OFFSET, play_s, name, own, profile,
                   wheel_error, walker_cfg)
        scores[name] = fidelity.fidelity(demo_sig, signature(gen), mirror=True)
        if name == "dancer":
            dancer = gen
    return scores, demo, dancer


def perform(style: str, seed: int, seconds: float, walker_cfg: WalkerConfig | None = None) -> Walk:
    """The ceiling: the teacher of ``seed`` acting ``style`` on the play walk, from where the robot starts."""
    return record(style, seed, seconds, walker_cfg, walk_seed=seed + PLAY_SEED_OFFSET, start=ROBOT_START)


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"1,2,5"``, ``"11-30"`` or a mix (``"1-3,7"``), in the order given; a seed given twice, an
    empty list or a reversed range is an error naming the part at fault."""
    seeds: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        lo, sep, hi = part.partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise ValueError(f"seeds: {part!r} is not a seed or a range a-b") from None
        if a < 0 or b < a:
            raise ValueError(f"seeds: {part!r}: expected 0 <= first <= last")
        for seed in range(a, b + 1):
            if seed in seeds:
                raise ValueError(f"seeds: {seed} given twice")
            seeds.append(seed)
    if not seeds:
        raise ValueError(f"seeds: no seed in {text!r}")
    return seeds


@dataclass
class Settings:
    """What one bench run holds fixed over its seeds."""

    styles: tuple[str, ...] = STYLES
    record_s: float = 60.0
    play_s: float = 60.0
    options: Mapping[str, Any] | None = None
    profile: DiffDriveProfile | None = None
    wheel_error: float = 0.0
    walker: str = "default"


def run_seed(settings: Settings, seed: int) -> dict[str, Any]:
    """Every style of one seed: fidelity per algorithm, and (with several styles) how many generations are
    closest to their own demonstration, dancer's and the teacher's."""
    cfg = walker_config(settings.walker)
    scores, demos, gens, teachers, actions = {}, {}, {}, {}, {}
    for style in settings.styles:
        scores[style], demo, gen = run_style(style, seed, settings.record_s, settings.play_s, settings.options,
                                             profile=settings.profile, wheel_error=settings.wheel_error,
                                             walker_cfg=cfg)
        demos[style], gens[style] = signature(demo), signature(gen)
        teachers[style] = signature(perform(style, seed, settings.play_s, cfg))
        scores[style][TEACHER] = fidelity.fidelity(demos[style], teachers[style], mirror=True)
        actions[style] = action_score(style, gen)
    own = teacher_own = None
    if len(settings.styles) > 1:
        own, teacher_own = _own(gens, demos), _own(teachers, demos)
    return {"seed": seed, "scores": scores, "own": own, "teacher_own": teacher_own, "actions": actions}


def _own(generations: Mapping[str, fidelity.Signature], demos: Mapping[str, fidelity.Signature]) -> int:
    """How many of the generations are closest to their own style's demonstration."""
    conf = fidelity.confusion(generations, demos)
    return sum(min(conf[g], key=conf[g].get) == g for g in generations)


def _won(scores: Mapping[str, float], who: str = "dancer") -> bool:
    return scores[who] < min(scores["random-patches"], scores["pursuit"])


def run_bench(settings: Settings, seeds: list[int], jobs: int = 1, progress: Any = None) -> dict[str, Any]:
    """The figures of ``seeds`` (in that order; ``jobs`` processes; ``progress(row)`` after each seed)."""
    rows = []
    if jobs > 1 and len(seeds) > 1:
        with ProcessPoolExecutor(max_workers=jobs) as pool:
            for row in pool.map(run_seed, [settings] * len(seeds), seeds):
                rows.append(row)
                if progress:
                    progress(row)
    else:
        for seed in seeds:
            rows.append(run_seed(settings, seed))
            if progress:
                progress(rows[-1])
    fid = {s: {a: [r["scores"][s][a] for r in rows] for a in (*ALGORITHMS, TEACHER)} for s in settings.styles}
    return {"record_s": settings.record_s, "play_s": settings.play_s, "walker": settings.walker, "seeds": seeds,
            **_tally(settings, rows, "dancer", "own"), "walks": len(rows) * len(settings.styles),
            "mean": {s: {a: round(float(np.mean(v)), 4) for a, v in fid[s].items()} for s in settings.styles},
            "fidelity": {s: {a: [round(x, 4) for x in v] for a, v in fid[s].items()} for s in settings.styles},
            TEACHER: _tally(settings, rows, TEACHER, "teacher_own"),
            "actions": _actions_total([r["actions"][s] for r in rows for s in settings.styles])}


def _tally(settings: Settings, rows: list[dict], who: str, own_key: str) -> dict[str, Any]:
    """The goals' counts for ``who`` (dancer, or the teacher's ceiling) over the rows of ``run_seed``."""
    own = [r[own_key] for r in rows] if len(settings.styles) > 1 else None
    return {"walks_won": sum(_won(r["scores"][s], who) for r in rows for s in settings.styles),
            "seeds_4of4": sum(o == len(STYLES) for o in own) if len(settings.styles) == len(STYLES) else None,
            "confusion_own": own}


def _actions_total(walks: list[dict]) -> dict:
    """dancer's action scores over many walks: hits, generated and expected summed; precision and recall of
    the sums (None where nothing was generated or expected)."""
    hits, gen, exp = (sum(w[k] for w in walks) for k in ("hits", "generated", "expected"))
    return {"hits": hits, "generated": gen, "expected": exp, "precision": round(hits / gen, 4) if gen else None,
            "recall": round(hits / exp, 4) if exp else None}


def goals(result: Mapping[str, Any]) -> list[tuple[str, bool]]:
    """``(what, met)`` for each goal of a ``run_bench`` result (the module docstring)."""
    walks, won = result["walks"], result["walks_won"]
    ceiling = result.get(TEACHER) or {}
    need = math.ceil(GOAL_WALKS * walks)
    out = [(f"dancer beats random-patches and pursuit on {won} of {walks} single walks (>= {need}"
            f"{_by_teacher(ceiling.get('walks_won'))})", won >= need)]
    if result["seeds_4of4"] is not None:
        n, hit = len(result["seeds"]), result["seeds_4of4"]
        need = math.ceil(GOAL_SEEDS * n)
        out.append((f"all four styles closest to their own demonstration on {hit} of {n} seeds (>= {need}"
                    f"{_by_teacher(ceiling.get('seeds_4of4'))})", hit >= need))
    return out


def _by_teacher(figure: int | None) -> str:
    return "" if figure is None else f"; the teacher itself: {figure}"


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd bench style", description=__doc__.split("\n\n")[0])
    parser.add_argument("--style", default="all", choices=[*STYLES, "all"])
    parser.add_argument("--seeds", default="1,2,3", help="demo seeds: a list, ranges or both (e.g. 1-10, 11-30, "
                                                        "1,4-6; default 1,2,3; the demo: 1); 1-10 and 31-70 "
                                                        "tune, 11-30 are held out")
    parser.add_argument("--record-s", type=float, default=60.0, help="seconds demonstrated (default 60)")
    parser.add_argument("--play-s", type=float, default=60.0, help="seconds played (default 60)")
    parser.add_argument("--walker", default="default", choices=list(WALKERS),
                        help="the simulated person's parameter set, demonstration and play (default: the one "
                             "tuned on; unseen: another person no tuning looks at)")
    parser.add_argument("--options", default="{}", help="JSON overrides of the matcher config (e.g. "
                                                        "'{\"group_weights\": {\"follower_motion\": 2}}')")
    parser.add_argument("--profile", default="create", help="kinematics profile, a shipped name or a TOML file "
                                                            "(default create)")
    parser.add_argument("--blend", choices=BLENDS, help="the profile's blend (default: the profile's own; "
                                                       "average: seed 000's, for comparison)")
    parser.add_argument("--wheel-error", type=float, default=0.0,
                        help="relative wheel speed error of the simulated body, fixed and per step (default 0: "
                             "exact, as in sbd demo; 0.05: a worn robot on a rough floor)")
    parser.add_argument("--jobs", type=int, default=1, help="seeds run in parallel processes (default 1; the "
                                                            "figures do not depend on it)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON (the last line)")
    args = parser.parse_args(argv)
    try:
        seeds = parse_seeds(args.seeds)
    except ValueError as exc:
        parser.error(str(exc))
    if args.jobs < 1:
        parser.error("--jobs: expected at least 1")
    styles = STYLES if args.style == "all" else (args.style,)
    try:
        options = json.loads(args.options)
    except json.JSONDecodeError as exc:
        parser.error(f"--options: not JSON: {exc}")
    try:
        profile = bench_profile(BenchConfig(profile=args.profile, blend=args.blend))
    except ProfileError as exc:
        parser.error(str(exc))
    settings = Settings(styles, args.record_s, args.play_s, options, profile, args.wheel_error, args.walker)
    started = time.monotonic()
    print(f"sbd bench style: record {args.record_s:g} s, play {args.play_s:g} s on the unseen walk "
          f"(seed + {PLAY_SEED_OFFSET}), walker {args.walker}, seeds {args.seeds}; fidelity, lower is better; "
          f"baseline: pursuit")
    print(f"  profile {profile.name}: blend {profile.blend!r}, ratio {profile.blend_high}, horizon {profile.horizon_s} s, "
          f"deadband {profile.deadband_m} m; wheel error {args.wheel_error}")

    def progress(row: dict[str, Any]) -> None:
        for style, scores in row["scores"].items():
            print(f"  seed {row['seed']:>3} {style:<8} " + "  ".join(f"{k} {v:.3f}" for k, v in scores.items())
                  + ("" if _won(scores) else "  (dancer loses)"), flush=True)
        if row["own"] is not None:
            print(f"  seed {row['seed']:>3} confusion: {row['own']} of {len(styles)} closest to their own "
                  f"demonstration (the teacher: {row['teacher_own']})", flush=True)

    result = run_bench(settings, seeds, args.jobs, progress)
    columns = (*ALGORITHMS, TEACHER)
    print(f"  {'mean':<13}" + "".join(f"{a:>16}" for a in columns))
    for style in styles:
        row = result["mean"][style]
        print(f"  {style:<13}" + "".join(f"{row[a]:>16.3f}" for a in columns) + ("  dancer best" if _won(row) else ""))
    if result["confusion_own"] is not None:
        print(f"  confusion: {result['confusion_own']} of {len(styles)} per seed; the teacher's: "
              f"{result[TEACHER]['confusion_own']}")
    a = result["actions"]
    print(f"  dancer's actions (±{ACTION_TOL_S:g} s of the situation): {a['hits']} hits of {a['generated']} sent, "
          f"{a['expected']} due; precision {a['precision']}, recall {a['recall']}")
    checked = goals(result)
    for what, met in checked:
        print(f"  goal: {what}: {'ok' if met else 'FAIL'}")
    failed = [what for what, met in checked if not met]
    print(f"sbd bench style: {'FAIL' if failed else 'done'} in {time.monotonic() - started:.1f} s", flush=True)
    if args.json:
        print(json.dumps({**result, "blend": profile.blend, "goals_failed": failed}))
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
