"""``sbd bench motions [--json]``: the motion programs' figures against their goals (docs/MOTIONS.md §8).

- edit exactness: translate / scale / rotate keep the centroid and the shape (pairwise distances, scaled) to
  1e-9 over random programs; undo after a chain of edits restores bit-exactly (through the store, reloaded);
- player timing: lateness of each point against the schedule, p50 / p99 (goal p99 ≤ 2 ms), a 100 Hz program,
  the player as the service runs it (at a real-time priority where the system allows it); beside it, to read a
  FAIL: the player at the normal priority, the machine's own timer (plain timed waits on the same schedule, no
  player), the player while another thread of the process works flat out (the service answering a large
  ``get``), and the player on a simulator's time (``SimClock`` fed at 10 Hz by a simulation at 0.8× real time,
  lateness against the simulation's true time);
- stop latency: ``stop()`` to the player's end (goal ≤ one 50 ms tick of the service loop);
- loading 1 000 stored programs (goal ≤ 1 s); matching against a library of 1 000 movements (goal ≤ 5 ms).
"""
from __future__ import annotations

import argparse
import json
import tempfile
import threading
import time

import numpy as np

from services.motions.library import Library, Movement, resample_path
from services.motions.player import REALTIME_PRIORITY, Player, SimClock, percentiles, schedule
from services.motions.program import apply_edit, parse_program
from services.motions.store import ProgramStore

GOALS = {"jitter_p99_ms": 2.0, "stop_latency_ms": 50.0, "load_1000_s": 1.0, "library_match_ms": 5.0}


def _program(rng: np.random.Generator, n: int, name: str = "p"):
    t = np.cumsum(rng.uniform(0.005, 0.02, n))
    return parse_program({"name": name, "kind": "effector", "t": (t - t[0]).tolist(),
                          "points": rng.normal(0.2, 0.1, (n, 3)).tolist(), "created": 1.0})


def edits_exact(rng: np.random.Generator, trials: int = 100) -> bool:
    worst = 0.0
    for _ in range(trials):
        p = _program(rng, 40)
        d0 = np.linalg.norm(p.points[:, None] - p.points[None], axis=-1)
        for edit, factor, shift in (("forward", 1.0, (0.05, 0, 0)), ("bigger", 1.1, 0), ("smaller", 0.9, 0),
                                    ("roll", 1.0, 0), ("pitch", 1.0, 0), ("yaw", 1.0, 0)):
            q = apply_edit(p, edit)
            d1 = np.linalg.norm(q.points[:, None] - q.points[None], axis=-1)
            worst = max(worst, float(np.max(np.abs(q.centroid() - p.centroid() - np.array(shift)))),
                        float(np.max(np.abs(d1 - factor * d0))))
    return worst <= 1e-9


def undo_exact(rng: np.random.Generator, root: str) -> bool:
    store = ProgramStore(f"{root}/undo")
    p = _program(rng, 200, "u")
    store.put(p.as_dict(), 1.0)
    edits = ["up", "bigger", "yaw", "faster", "smooth", "resample", "left", "roll", "slower", "smaller"] * 3
    for e in edits:
        store.commit_edit("u", apply_edit(store.get("u").program, e), 2.0)
    for _ in edits:
        store.undo("u", 3.0)
    again = ProgramStore(f"{root}/undo")
    again.load_all()
    return store.get("u").program.same(p) and again.get("u").program.same(p)


def jitter(seconds: float = 3.0, hz: float = 100.0, realtime: int = REALTIME_PRIORITY) -> dict:
    """The player as the service runs it (at a real-time priority where the system allows it: ``realtime``)."""
    t = np.arange(0, seconds, 1 / hz)
    p = parse_program({"name": "j", "kind": "effector", "t": t.tolist(), "points": np.zeros((len(t), 3)).tolist()})
    times, points = schedule(p)
    player = Player(times, points, lambda k, pt, dt: None, realtime=realtime).start()
    player.thread.join(seconds + 5)
    return {**player.result.jitter_ms(), "realtime": player.result.realtime}


def timer(seconds: float = 3.0, hz: float = 100.0) -> dict:
    """The machine's wake-up lateness alone: timed waits on the player's schedule, nothing sent."""
    wake, late = threading.Event(), []
    start = time.monotonic()
    for t in np.arange(0, seconds, 1 / hz):
        due = start + t
        left = due - time.monotonic()
        if left > 0:
            wake.wait(left)
        late.append(time.monotonic() - due)
    return percentiles(late)


def jitter_busy(seconds: float = 3.0) -> dict:
    """The player while another thread of the process runs Python flat out (it holds the GIL)."""
    stop = threading.Event()

    def work() -> None:
        rows = np.zeros((20_000, 3)).tolist()
        while not stop.is_set():
            [float(v) for row in rows for v in row]   # what serialising a large program costs

    worker = threading.Thread(target=work, daemon=True)
    worker.start()
    try:
        return jitter(seconds)
    finally:
        stop.set()
        worker.join(2)


def jitter_sim(seconds: float = 3.0, hz: float = 100.0, rate: float = 0.8, warm_s: float = 1.0) -> dict:
    """The player on a simulator's time: lateness against the simulation's true time (sim s, in ms)."""
    clock, w0, stop = SimClock(), time.time(), threading.Event()

    def sim_time(wall: float) -> float:
        return (wall - w0) * rate

    def report() -> None:
        while True:
            now = time.time()
            # as the body service reports: stepped to the wall just before, in whole 2 ms MuJoCo steps
            clock.observe(np.floor(sim_time(now) / 0.002) * 0.002, now)
            if stop.wait(0.1):
                return

    reporter = threading.Thread(target=report, daemon=True)
    reporter.start()
    time.sleep(warm_s)   # reports: the rate is measured before the play starts
    times = np.arange(0, seconds, 1 / hz)
    sent: list[float] = []
    player = Player(times, np.zeros((len(times), 3)), lambda k, pt, dt: sent.append(sim_time(time.time())),
                    clock=clock.now, rate=clock.rate, realtime=REALTIME_PRIORITY).start()
    player.thread.join(seconds / rate + 5)
    stop.set()
    reporter.join(2)
    late = np.array(sent) - sent[0] - times[:len(sent)]
    return percentiles(late.tolist())


def stop_latency(trials: int = 20) -> float:
    t = np.arange(0, 60, 0.01)
    worst = 0.0
    for _ in range(trials):
        player = Player(t, np.zeros((len(t), 3)), lambda k, pt, dt: None, realtime=REALTIME_PRIORITY).start()
        time.sleep(0.037)   # stop at some point between two sends
        worst = max(worst, player.stop(2.0).stopped_after_s * 1000.0)
    return worst


def load_1000(rng: np.random.Generator, root: str) -> tuple[float, float]:
    store = ProgramStore(f"{root}/many")
    for k in range(1000):
        p = _program(rng, 200, f"p{k:04d}")
        store.put(p.as_dict(), 1.0)
        store.commit_edit(p.name, apply_edit(p, "up"), 2.0)
    fresh = ProgramStore(f"{root}/many")
    t0, c0 = time.perf_counter(), time.process_time()
    fresh.load_all()
    elapsed, cpu = time.perf_counter() - t0, time.process_time() - c0
    assert len(fresh.programs) == 1000
    return elapsed, cpu   # wall and CPU s: on a shared machine the wall waits for a core


def library_match(rng: np.random.Generator) -> float:
    lib = Library([Movement(f"m{k}", resample_path(np.cumsum(rng.normal(0, 0.01, (100, 3)), axis=0)))
                   for k in range(1000)])
    probe = np.cumsum(rng.normal(0, 0.01, (300, 3)), axis=0)
    lib.match(probe)
    runs = []
    for _ in range(50):
        t0 = time.perf_counter()
        lib.match(probe)
        runs.append(time.perf_counter() - t0)
    return float(np.median(runs) * 1000.0)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd bench motions", description=__doc__)
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON line last")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory(prefix="sbd-bench-motions-") as root:
        out = {"edits_exact": edits_exact(rng), "undo_exact": undo_exact(rng, root), "timer_ms": timer(),
               "jitter_ms": jitter(), "jitter_normal_ms": jitter(realtime=0), "jitter_busy_ms": jitter_busy(),
               "jitter_sim_ms": jitter_sim(),
               "stop_latency_ms": stop_latency()}
        out["load_1000_s"], out["load_1000_cpu_s"] = load_1000(rng, root)
        out["library_match_ms"] = library_match(rng)
    checks = [
        ("edit exactness (centroid, shape ≤ 1e-9)", out["edits_exact"], "exact", "exact"),
        ("undo restores bit-exactly", out["undo_exact"], "exact", "exact"),
        ("player jitter p99" + ("" if out["jitter_ms"]["realtime"] else " (no real-time priority)"),
         out["jitter_ms"]["p99"] <= GOALS["jitter_p99_ms"],
         f"{out['jitter_ms']['p99']:.3f} ms (p50 {out['jitter_ms']['p50']:.3f})", "≤ 2 ms"),
        ("  at the normal priority, p99", True,
         f"{out['jitter_normal_ms']['p99']:.3f} ms (p50 {out['jitter_normal_ms']['p50']:.3f})", "(reference)"),
        ("  the machine's timer alone, p99", True, f"{out['timer_ms']['p99']:.3f} ms (p50 {out['timer_ms']['p50']:.3f})",
         "(reference)"),
        ("  with a busy thread beside it, p99", True,
         f"{out['jitter_busy_ms']['p99']:.3f} ms (p50 {out['jitter_busy_ms']['p50']:.3f})", "(reference)"),
        ("  on simulated time (0.8x), p99", True,
         f"{out['jitter_sim_ms']['p99']:.3f} ms (p50 {out['jitter_sim_ms']['p50']:.3f})", "(reference)"),
        ("stop latency (worst of 20)", out["stop_latency_ms"] <= GOALS["stop_latency_ms"],
         f"{out['stop_latency_ms']:.3f} ms", "≤ one 50 ms tick"),
        ("load 1 000 programs", out["load_1000_s"] <= GOALS["load_1000_s"],
         f"{out['load_1000_s']:.3f} s (CPU {out['load_1000_cpu_s']:.3f})", "≤ 1 s"),
        ("library match, 1 000 movements", out["library_match_ms"] <= GOALS["library_match_ms"],
         f"{out['library_match_ms']:.3f} ms", "≤ 5 ms"),
    ]
    failed = False
    for label, ok, figure, goal in checks:
        failed |= not ok
        print(f"{label:42} {figure:28} goal {goal:18} {'ok' if ok else 'FAIL'}" if goal != "(reference)"
              else f"{label:42} {figure:28} {goal}")
    if args.json:
        print(json.dumps(out))
    return 1 if failed else 0
