"""``sbd bench scale --pairs N [--seconds 60] [--minutes-training 10] [--pack none|pair] [--loop own|shared]
[--pairs-per-pack K] [--json] [--find-max]``:
N independent robot pairs in one session on one router, and what each costs.

A pair K is a simulated walker ``personK`` (40 Hz), a matcher ``robotK`` with ``--minutes-training`` of
synthetic demonstrations pre-written into its own data directory, kinematics ``robotK`` and a simulated Create
``robotK`` — with ``--pack none`` (the default deployment) every one an ``sbd run … --mode client --connect
<router>`` process; with ``--pack pair`` the pair's four services are one ``sbd pack`` process (``pairK``: one
Zenoh session, the pair's own messages delivered in the process; docs/WIRE.md §6.7), its services all on one
thread (``--loop shared``, the default: the density deployment) or on a thread each (``--loop own``);
``--pairs-per-pack K`` puts K pairs in each pack process (one session and, shared, one thread for all of them,
their walkers' ticks spread over the period: ``common.service.serve_together``). The bench publishes
``mode play`` and, once every pair commands its robot, measures for ``--seconds``:

- per pair, from the matcher's status (differences over the run): loop ticks, missed ticks (``loop.missed``:
  ticks late by a whole period, skipped) and stale skips (``counts.skipped``: ticks with a stale input),
  ``missed %`` = (missed + skipped) / (ticks + missed); tick time p50/p99 (``loop.tick``, the loop's last
  2000 ticks); pose → command latency p50/p99 (``time.time() − cause_t`` of ``cmd/robotK`` on the bench's own
  client session), and of first answers alone (``repeats``: commands answering a pose already answered, by a
  matcher tick no new pose woke); ``answered %``: the walker's poses (its status ``steps``) that got a command;
- per process: CPU % of one core over the run (``/proc/<pid>/stat`` utime + stime), memory
  (``/proc/<pid>/status`` VmRSS, VmHWM), threads, and their wake-ups and preemptions per second (voluntary and
  involuntary context switches, ``/proc/<pid>/task/*/status``), summed up by service kind; the machine's busy
  time beside it (the machine is shared: what the others used is part of the figure).

The goal (ours): a lab's 10 pairs on one 2-core machine with under 0.1 % missed ticks and latency p99 under 10 ms
(under half a 25 ms tick), both for the worst pair; a run that misses it says FAIL and exits 1. ``--find-max`` runs a fresh graph of ``--pairs`` pairs,
doubles N while it holds (up to ``--max-pairs``), then bisects between the largest N that held and the smallest
that failed, within ``--budget`` seconds, and reports the largest N that held.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from common.bus import Bus, BusConfig
from sbd import graph as specs
from sbd.pack import LOOPS
from sbd.bench.latency import (LatencyTap, ModeOwner, bench_graph, hold, machine_line, measure_window, stats,
                               write_training)
from sbd.procs import GraphError

GOAL_MISSED_PCT = 0.1    # % of ticks (the goal above)
GOAL_P99_MS = 10.0       # pose → command latency p99, ms (the goal above)
GOAL_PAIRS = 10          # --find-max: the most pairs that hold must be at least this (a lab's 10)
SETTLE_S = 2.0           # s after every pair commands before measuring (late starters finish importing; ours)
KINDS = ("router", "walker", "matcher", "kinematics", "device", "pair", "bench")
PACKS = ("none", "pair")  # --pack: one process per service, or one per robot pair


def pair_ids(k: int) -> tuple[str, str]:
    return f"person{k}", f"robot{k}"


class TrainingCache:
    """Pre-written training data per pair index, generated once and copied into each run's data dirs."""

    def __init__(self, minutes: float, root: Path) -> None:
        self.minutes, self.root = minutes, root
        self.frames: dict[int, int] = {}

    def copy_to(self, k: int, dest: Path) -> int:
        src = self.root / f"pair{k}"
        if k not in self.frames:
            self.frames[k] = write_training(src, self.minutes, seed=k)
        shutil.copytree(src, dest)
        return self.frames[k]


def pair_status(bus: Bus, k: int) -> dict:
    """The status replies of pair ``k``'s matcher and walker."""
    person, robot = pair_ids(k)
    return {"matcher": bus.call(bus.keys.srv("matcher", robot, "status"), timeout=5.0),
            "walker": bus.call(bus.keys.srv("tracker", person, "status"), timeout=5.0)}


def run_pairs(n: int, seconds: float, cache: TrainingCache, session: str | None = None, progress=print,
              pack: str = "none", loop: str = "shared", per_pack: int = 1) -> dict:
    """One fresh graph of ``n`` pairs (``pack``: one of ``PACKS``; ``per_pack`` pairs in each pack process),
    measured for ``seconds``; returns the figures (see the module doc)."""
    session = session or f"bench-scale-{os.getpid()}-{n}"
    started = time.monotonic()
    with bench_graph("sbd-bench-scale-", session) as (tmp, graph, held):
        frames = [cache.copy_to(k, tmp / "data" / f"robot{k}") for k in range(1, n + 1)]
        progress(f"  {n} pairs: {frames[0]} training frames per pair ({cache.minutes:g} min); "
                 f"starting {4 * n + 1 if pack == 'none' else -(-n // per_pack) + 1} processes")
        graph.start(specs.router())
        bus = Bus(BusConfig(session=session, mode="client", connect=[graph.router]))
        held.append(bus)
        tap = LatencyTap(bus.session)
        held.append(tap)
        tap.tap(bus.keys.channel_key("cmd", "*", wildcards=True), "cause_t", lambda key: key.rsplit("/", 1)[1])
        group: list = []
        for k in range(1, n + 1):
            person, robot = pair_ids(k)
            pair = specs.robot_pair(robot, person, data_dir=tmp / "data" / robot, seed=k, suffix=str(k))
            if pack == "none":
                graph.start_all(pair)
                continue
            group += pair
            if k % per_pack == 0 or k == n:  # named by its last pair
                graph.start_all([specs.pack(f"pair{k}", group, loop)])
                group = []
        mode = ModeOwner(bus, "play")
        robots = [pair_ids(k)[1] for k in range(1, n + 1)]
        graph.wait_for(lambda: all(tap.seen[r] > 0 for r in robots), 60 + 6 * n, "commands from every pair", mode)
        progress(f"  every pair commands its robot ({time.monotonic() - started:.0f} s after the start)")
        hold(SETTLE_S, "the settling time", graph, mode)
        before = {k: pair_status(bus, k) for k in range(1, n + 1)}
        mode()
        load = measure_window(tap, graph, mode, seconds, progress)
        after = {k: pair_status(bus, k) for k in range(1, n + 1)}
        graph.check()
    per_pair = [pair_figures(k, before[k], after[k], tap) for k in range(1, n + 1)]
    return {**summarise(n, seconds, per_pair, load, frames), "pack": pack, "loop": loop,
            "pairs_per_pack": per_pack if pack == "pair" else 0}


def pair_figures(k: int, before_all: dict, after_all: dict, tap: LatencyTap) -> dict:
    robot = pair_ids(k)[1]
    before, after = before_all["matcher"], after_all["matcher"]
    poses = after_all["walker"]["steps"] - before_all["walker"]["steps"]
    ticks = after["loop"]["ticks"] - before["loop"]["ticks"]
    missed = after["loop"]["missed"] - before["loop"]["missed"]
    skipped = after["counts"]["skipped"] - before["counts"]["skipped"]
    reasons = {why: n - before["skip_reasons"].get(why, 0) for why, n in after["skip_reasons"].items()
               if n - before["skip_reasons"].get(why, 0)}
    due = ticks + missed
    return {"pair": k, "robot": robot, "ticks": ticks, "play_ticks": after["counts"]["ticks"] -
            before["counts"]["ticks"], "missed": missed, "skipped": skipped, "skip_reasons": reasons,
            "missed_pct": round(100.0 * (missed + skipped) / due, 4) if due else float("nan"),
            "tick": dict(after["loop"]["tick"]), "latency": stats(tap.samples[robot]),
            "latency_first": stats(tap.first[robot]), "repeats": tap.repeats[robot], "poses": poses,
            "answered_pct": round(100.0 * tap.causes[robot] / poses, 2) if poses else float("nan")}


def kind_of(name: str) -> str:
    return name.rstrip("0123456789")


def summarise(n: int, seconds: float, per_pair: list[dict], load: dict, frames: list[int]) -> dict:
    services: dict[str, dict] = {}
    for kind in KINDS:
        procs = [v for name, v in load["procs"].items() if kind_of(name) == kind]
        if not procs:
            continue
        cpu = [p["cpu_pct"] for p in procs if math.isfinite(p["cpu_pct"])]
        rss = [p["rss_mb"] for p in procs if math.isfinite(p["rss_mb"])]
        hwm = [p["hwm_mb"] for p in procs if math.isfinite(p["hwm_mb"])]
        figures = {k: [p[k] for p in procs if math.isfinite(p.get(k, float("nan")))]
                   for k in ("threads", "wakeups_per_s", "preempted_per_s")}
        services[kind] = {
            "n": len(procs),
            "cpu_pct": {"mean": _round(sum(cpu) / len(cpu)) if cpu else float("nan"),
                        "max": _round(max(cpu)) if cpu else float("nan"), "total": _round(sum(cpu))},
            "rss_mb": {"mean": _round(sum(rss) / len(rss)) if rss else float("nan"),
                       "max": _round(max(rss)) if rss else float("nan"), "total": _round(sum(rss))},
            "hwm_mb": {"max": _round(max(hwm)) if hwm else float("nan")},
            # where the CPU goes besides the work: threads, wake-ups (each a context switch) and preemptions
            **{k: {"mean": _round(sum(v) / len(v)) if v else float("nan")} for k, v in figures.items()}}
    worst_missed = max((p["missed_pct"] for p in per_pair), default=float("nan"))
    worst_p99 = max((p["latency"]["p99_ms"] for p in per_pair), default=float("nan"))
    holds = (all(math.isfinite(p["missed_pct"]) and p["missed_pct"] < GOAL_MISSED_PCT for p in per_pair)
             and all(p["latency"]["n"] > 0 and p["latency"]["p99_ms"] < GOAL_P99_MS for p in per_pair))
    return {"pairs": n, "seconds": seconds, "training_frames_per_pair": frames[0] if frames else 0,
            "per_pair": per_pair, "services": services, "machine": load["machine"],
            "worst": {"missed_pct": worst_missed, "latency_p99_ms": worst_p99},
            "goal": {"missed_pct_below": GOAL_MISSED_PCT, "latency_p99_ms_below": GOAL_P99_MS}, "pass": holds}


def _round(v: float) -> float:
    return round(v, 1)


def find_max(first: int, max_pairs: int, seconds: float, cache: TrainingCache, budget_s: float,
             progress=print, pack: str = "none", loop: str = "shared", per_pack: int = 1) -> dict:
    """The largest N ≤ ``max_pairs`` that holds the goal: ``first``, then doubling while it holds, then
    bisection between the largest that held and the smallest that failed; stops when the next trial would
    likely overrun ``budget_s`` (a trial's cost is estimated from the last one's start-up time per pair)."""
    start = time.monotonic()
    trials: dict[int, dict] = {}
    good, bad = 0, max_pairs + 1
    n = max(1, min(first, max_pairs))
    last_cost_per_pair = None
    complete = True
    while True:
        if n in trials or not good < n < bad:
            break
        if last_cost_per_pair is not None:
            estimate = last_cost_per_pair * n + seconds
            if time.monotonic() - start + estimate > budget_s:
                complete = False
                progress(f"  stopping: a {n}-pair trial (~{estimate:.0f} s) would overrun the {budget_s:g} s budget")
                break
        t0 = time.monotonic()
        progress(f"find-max: trying {n} pairs")
        try:
            result = run_pairs(n, seconds, cache, progress=progress, pack=pack, loop=loop, per_pack=per_pack)
        except GraphError as exc:
            result = {"pairs": n, "pass": False, "error": str(exc)}
        trials[n] = result
        last_cost_per_pair = max(1.0, (time.monotonic() - t0 - seconds) / n)
        progress(f"  {n} pairs: {'holds' if result['pass'] else 'fails'}" +
                 (f" (worst missed {result['worst']['missed_pct']:.3f}%, worst p99 "
                  f"{result['worst']['latency_p99_ms']:.2f} ms)" if "worst" in result else ""))
        if result["pass"]:
            good = n
            n = min(max_pairs, n * 2) if bad > max_pairs else (good + bad) // 2
        else:
            bad = n
            n = (good + bad) // 2
    return {"largest_n": good, "pack": pack, "loop": loop, "pairs_per_pack": per_pack if pack == "pair" else 0,
            "max_pairs": max_pairs, "complete": complete,
            "seconds_per_trial": seconds,
            "elapsed_s": round(time.monotonic() - start, 1),
            "trials": [{"pairs": k, "pass": v["pass"], **({"worst": v["worst"], "machine": v["machine"]}
                                                          if "worst" in v else {"error": v.get("error")})}
                       for k, v in sorted(trials.items())],
            "results": {str(k): v for k, v in sorted(trials.items())}}


def report(result: dict) -> str:
    n = result["pairs"]
    packing = "one process per service"
    if result.get("pack") == "pair":
        threads = "one thread" if result.get("loop") == "shared" else "a thread per service"
        per = result.get("pairs_per_pack", 1)
        packing = f"one process per pair, {threads}" if per == 1 else f"one process per {per} pairs, {threads}"
    lines = [f"{n} robot pairs (walker, matcher with {result['training_frames_per_pair']} training frames, "
             f"kinematics, sim-create; {packing}) on one router, {result['seconds']:g} s",
             f"  {'pair':<8}{'ticks':>7}{'missed':>8}{'stale':>7}{'missed %':>10}{'tick p50':>10}{'tick p99':>10}"
             f"{'lat p50':>9}{'lat p99':>9}{'cmds':>7}{'repeats':>9}{'1st p99':>9}{'answered %':>12}",
             f"  {'':<8}{'':>7}{'':>8}{'':>7}{'':>10}{'ms':>10}{'ms':>10}{'ms':>9}{'ms':>9}{'':>7}{'':>9}{'ms':>9}"]
    for p in result["per_pair"]:
        lines.append(f"  {p['robot']:<8}{p['ticks']:>7}{p['missed']:>8}{p['skipped']:>7}{p['missed_pct']:>10.3f}"
                     f"{p['tick']['p50_ms']:>10.3f}{p['tick']['p99_ms']:>10.3f}{p['latency']['p50_ms']:>9.2f}"
                     f"{p['latency']['p99_ms']:>9.2f}{p['latency']['n']:>7}{p['repeats']:>9}"
                     f"{p['latency_first']['p99_ms']:>9.2f}{p['answered_pct']:>12.1f}")
    lines.append("  (repeats: commands answering a pose already answered, by a tick no pose woke; 1st: the first "
                 "answer to each pose only; answered: poses of the walker that got a command)")
    lines.append(f"  {'service':<12}{'n':>4}{'CPU % mean':>12}{'max':>8}{'total':>8}{'RSS MB mean':>13}{'max':>8}"
                 f"{'total':>8}{'threads':>9}{'wakeups/s':>11}{'preempted/s':>13}")
    nan = {"mean": float("nan")}
    for kind, s in result["services"].items():
        c, r = s["cpu_pct"], s["rss_mb"]
        lines.append(f"  {kind:<12}{s['n']:>4}{c['mean']:>12.1f}{c['max']:>8.1f}{c['total']:>8.1f}{r['mean']:>13.1f}"
                     f"{r['max']:>8.1f}{r['total']:>8.1f}{s.get('threads', nan)['mean']:>9.0f}"
                     f"{s.get('wakeups_per_s', nan)['mean']:>11.0f}{s.get('preempted_per_s', nan)['mean']:>13.0f}")
    lines.append("  (CPU % of one core over the run; threads, wake-ups and preemptions per process, mean)")
    lines.append("  " + machine_line(result["machine"]))
    w, g = result["worst"], result["goal"]
    lines.append(f"{n} pairs: worst pair missed {w['missed_pct']:.3f}% (goal < {g['missed_pct_below']}%), worst "
                 f"pair latency p99 {w['latency_p99_ms']:.2f} ms (goal < {g['latency_p99_ms_below']:g} ms): "
                 f"{'PASS' if result['pass'] else 'FAIL'}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd bench scale", description=__doc__.split("\n\n")[0])
    parser.add_argument("--pairs", type=int, default=10, help="robot pairs (default 10)")
    parser.add_argument("--seconds", type=float, default=60.0, help="measured seconds per run (default 60)")
    parser.add_argument("--minutes-training", type=float, default=10.0,
                        help="minutes of training data per matcher (default 10)")
    parser.add_argument("--pack", choices=PACKS, default="none",
                        help="none: one process per service (default); pair: one sbd pack process per pair")
    parser.add_argument("--loop", choices=LOOPS, default="shared",
                        help="with --pack pair: the pack's --loop (shared: one thread for the pair, the default; "
                             "own: a thread per service)")
    parser.add_argument("--pairs-per-pack", type=int, default=1, metavar="K",
                        help="with --pack pair: K pairs in each pack process (default 1); with --loop shared their "
                             "walkers' ticks are spread over the period")
    parser.add_argument("--find-max", action="store_true", help="search the largest number of pairs that holds")
    parser.add_argument("--max-pairs", type=int, default=16, help="--find-max: the most pairs tried (default 16)")
    parser.add_argument("--budget", type=float, default=900.0,
                        help="--find-max: seconds the whole search may take (default 900)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.pairs < 1 or args.max_pairs < 1 or args.pairs_per_pack < 1 or not args.seconds > 0 \
            or not args.minutes_training > 0:
        print("sbd bench scale: --pairs, --max-pairs, --pairs-per-pack, --seconds and --minutes-training must be > 0",
              file=sys.stderr)
        return 2
    progress = (lambda line: print(line, file=sys.stderr, flush=True)) if args.json else \
        (lambda line: print(line, flush=True))
    root = Path(tempfile.mkdtemp(prefix="sbd-bench-training-"))
    try:
        cache = TrainingCache(args.minutes_training, root)
        if args.find_max:
            result = find_max(args.pairs, args.max_pairs, args.seconds, cache, args.budget, progress, args.pack,
                              args.loop, args.pairs_per_pack)
        else:
            result = run_pairs(args.pairs, args.seconds, cache, progress=progress, pack=args.pack, loop=args.loop,
                               per_pack=args.pairs_per_pack)
    except GraphError:
        return 1
    finally:
        shutil.rmtree(root, ignore_errors=True)
    if args.json:
        print(json.dumps(result))
    elif args.find_max:
        for k, r in result["results"].items():
            print(report(r) if "worst" in r else f"{k} pairs: failed to run: {r.get('error')}")
        print(f"largest N that held: {result['largest_n']} (of at most {result['max_pairs']}; "
              f"{'complete' if result['complete'] else 'stopped by the time budget'}, {result['elapsed_s']:.0f} s; "
              f"goal ≥ {GOAL_PAIRS}): {'PASS' if result['largest_n'] >= GOAL_PAIRS else 'FAIL'}")
    else:
        print(report(result))
    held = result["largest_n"] >= GOAL_PAIRS if args.find_max else result["pass"]
    return 0 if held else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
