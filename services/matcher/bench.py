"""``sbd bench matcher``: per-tick time of the incremental windowed search with selection, beside the naive
``O(N·W·F)`` windowed search on the same synthetic training data in the same run.

Training data: ``minutes`` of random-walk features at ``rate`` Hz split into several datasets of different
lengths. Live input: a stretch of training data with noise, so the costs look like play. One incremental tick is
``WindowedSearch.step`` + ``PatchSelector.choose`` (dancer: weights, sticky patches, blacklist) +
``Reinforcement.note_used``, by the search's own choice of method (``incremental`` or ``pruned``, by size); one naive tick is ``naive_costs`` (direct differences, the reference the tests
compare against) + the same selection. A second baseline, ``naive_expanded``, is the same ``O(N·W·F)`` sum done
the fast way (one BLAS matrix-vector product per window term, as the incremental search does per tick): the
strongest naive implementation, so the honest lower bound of the speed-up. The naive searches are slow, so they
run fewer ticks (``naive_ticks``); the report says how many of each.

Goals (``goals``; the bench prints FAIL and exits 1 when one is not met): incremental p99 at most 1 ms per hour of
training data (never under 1 ms), and exact: at every naive tick the same best frame as the naive search, the
same dancer choice as dancer selection over the naive cost vector (same selection state), and all costs within
1e-6 relative.
"""
from __future__ import annotations

import argparse
import copy
import json
import time
from typing import Sequence

import numpy as np

from common.timing import percentiles_ms

from .search import DataIndex, SearchConfig, WindowedSearch, naive_costs
from .selection import PatchSelector, Reinforcement, SelectionConfig

MAX_REL_ERROR = 1e-6  # costs incremental vs naive, relative: the tests' tolerance


def synthetic_data(frames: int, features: int, rng: np.random.Generator, datasets: int = 8) \
        -> tuple[np.ndarray, DataIndex]:
    """Random-walk features (normalised per feature) in ``datasets`` recordings of different lengths."""
    cuts = np.sort(rng.choice(np.arange(1, frames), size=max(0, datasets - 1), replace=False))
    lengths = np.diff(np.concatenate([[0], cuts, [frames]]))
    X = np.cumsum(rng.standard_normal((frames, features)) * 0.1, axis=0)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    for s, n in zip(starts, lengths):  # each dataset is its own walk
        X[s:s + n] -= X[s]
    X = (X - X.mean(axis=0)) / X.std(axis=0)
    return X, DataIndex([f"d{k}" for k in range(len(lengths))], lengths.tolist())


def naive_expanded(X: np.ndarray, xx: np.ndarray, index: DataIndex, live: np.ndarray) -> np.ndarray:
    """``naive_costs`` computed as ``sum_w (||x||^2 - 2 x·q + ||q||^2)``, one matrix-vector product per term."""
    n, L = index.n, live.shape[0]
    acc = np.zeros(n)
    for w in range(min(L, n)):
        q = live[L - 1 - w]
        e = X[:n - w] @ (-2.0 * q)
        e += xx[:n - w]
        e += q @ q
        acc[w:] += e
    acc[index.pos < L - 1] = np.inf
    return acc


def run_bench(minutes: float = 60.0, features: int = 8, rate: float = 40.0, ticks: int = 2000,
              seed: int = 0, window: int | None = None, naive_ticks: int = 40, datasets: int = 8,
              recompute_s: float = 5.0) -> dict:
    """Measure; returns ``{frames, features, window, datasets, rate, incremental: {p50_ms, p99_ms, ticks},
    incremental_cpu: {p50_ms, p99_ms}, naive: {...}, naive_expanded: {...}, ratio_p50, ratio_p50_expanded,
    max_rel_error, refreshes, dtype}``."""
    rng = np.random.default_rng(seed)
    W = window if window is not None else max(1, int(round(rate)))
    N = int(round(minutes * 60 * rate))
    X, index = synthetic_data(N, features, rng, datasets)
    search = WindowedSearch(SearchConfig(window=W, recompute_s=recompute_s))
    search.set_data(X, index)
    selector = PatchSelector(SelectionConfig(region_frames=W))
    selector.set_data(index)
    reinforcement = Reinforcement()
    reinforcement.set_data(index)
    # live input: a training stretch with noise, jumping elsewhere every 10 s
    total = W + ticks
    src = np.empty(total, dtype=np.int64)
    for k in range(0, total, int(10 * rate)):
        src[k:k + int(10 * rate)] = rng.integers(0, max(1, N - int(10 * rate))) + np.arange(
            min(int(10 * rate), total - k))
    live = X[np.clip(src, 0, N - 1)] + rng.standard_normal((total, features)) * 0.05

    dt = 1.0 / rate
    times, cpu_times = [], []
    for k in range(total):
        now = k * dt
        t0, c0 = time.perf_counter(), time.thread_time()
        costs = search.step(live[k], now)
        i = selector.choose(now, costs, reinforcement.inv_weights)
        if i is not None:
            reinforcement.note_used(now, i)
        t1, c1 = time.perf_counter(), time.thread_time()
        if k >= W:  # the first W ticks (growing window) are warm-up
            times.append(t1 - t0)
            cpu_times.append(c1 - c0)

    # naive, on the same data: the last naive_ticks windows of the same live input
    naive_sel = PatchSelector(SelectionConfig(region_frames=W))
    naive_sel.set_data(index)
    naive_times, expanded_times = [], []
    xx = np.einsum("ij,ij->i", X, X)
    errs, same_best, same_choice = [], 0, 0
    check = WindowedSearch(SearchConfig(window=W, recompute_s=recompute_s))
    check.set_data(X, index)
    check_sel = PatchSelector(SelectionConfig(region_frames=W))
    check_sel.set_data(index)
    check_rein = Reinforcement()
    check_rein.set_data(index)
    start = total - naive_ticks
    for k in range(total):
        costs = check.step(live[k], k * dt)
        before = copy.deepcopy(check_sel) if k >= start else None
        i = check_sel.choose(k * dt, costs, check_rein.inv_weights)
        if i is not None:
            check_rein.note_used(k * dt, i)
        if k < start:
            continue
        c_inc = costs.vector()
        window_live = live[max(0, k - W + 1):k + 1]
        t0 = time.perf_counter()
        c_naive = naive_costs(X, index, window_live, W)
        naive_sel.choose(k * dt, c_naive, reinforcement.inv_weights)
        naive_times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        c_exp = naive_expanded(X, xx, index, window_live)
        naive_sel.choose(k * dt, c_exp, reinforcement.inv_weights)
        expanded_times.append(time.perf_counter() - t0)
        fin = np.isfinite(c_naive)
        same_best += costs.best()[0] == int(np.argmin(c_naive))
        same_choice += before.choose(k * dt, c_naive, check_rein.inv_weights) == i
        errs.append(float(np.max(np.abs(c_inc[fin] - c_naive[fin]) / np.maximum(np.abs(c_naive[fin]), 1e-300))))
    inc = {**percentiles_ms(times), "ticks": len(times)}
    # the same ticks in CPU time: what a tick costs without the waits for a CPU of a busy machine
    inc_cpu = percentiles_ms(cpu_times)
    nai = {**percentiles_ms(naive_times), "ticks": len(naive_times)}
    exp = {**percentiles_ms(expanded_times), "ticks": len(expanded_times)}

    def ratio(base: dict) -> float:
        return round(base["p50_ms"] / inc["p50_ms"], 1) if inc["p50_ms"] > 0 else float("inf")

    return {"frames": N, "features": features, "window": W, "datasets": len(index.names), "rate": rate,
            "incremental": inc, "incremental_cpu": inc_cpu, "naive": nai, "naive_expanded": exp,
            "ratio_p50": ratio(nai), "ratio_p50_expanded": ratio(exp),
            "max_rel_error": max(errs) if errs else float("nan"), "same_best": same_best,
            "same_choice": same_choice, "refreshes": search.refreshes, "dtype": "float64",
            "method": search.method, "block": search.config.block}


def goals(result: dict) -> list[tuple[str, bool]]:
    """``(what, met)`` for each goal of a ``run_bench`` result."""
    hours = result["frames"] / result["rate"] / 3600
    limit = max(1.0, hours)
    p99 = result["incremental"]["p99_ms"]
    err, same, ticks = result["max_rel_error"], result["same_best"], result["naive"]["ticks"]
    chose = result.get("same_choice", ticks)
    return [(f"incremental p99 {p99:.3f} ms <= {limit:g} ms (1 ms per hour of training data)", p99 <= limit),
            (f"exact: same best frame as naive at {same} of {ticks} ticks, same dancer choice at {chose}, max "
             f"relative cost difference {err:.2e} <= {MAX_REL_ERROR:g}",
             same == ticks and chose == ticks and err <= MAX_REL_ERROR)]


def format_report(result: dict) -> str:
    """Human-readable lines of a ``run_bench`` result."""
    r = result
    inc, nai = r["incremental"], r["naive"]
    minutes = r["frames"] / r["rate"] / 60
    return "\n".join([
        f"matcher search: {r['frames']} frames ({minutes:.1f} min at {r['rate']:g} Hz, {r['datasets']} datasets), "
        f"{r['features']} features, window {r['window']}, {r['dtype']}, {r.get('method', 'incremental')} search"
        + (f" (blocks of {r['block']})" if r.get("method") == "pruned" else ""),
        f"  incremental + dancer selection: p50 {inc['p50_ms']:.3f} ms  p99 {inc['p99_ms']:.3f} ms  "
        f"({inc['ticks']} ticks, {r['refreshes']} exact refreshes)",
        *([f"    in CPU time: p50 {r['incremental_cpu']['p50_ms']:.3f} ms  p99 {r['incremental_cpu']['p99_ms']:.3f} ms"]
          if "incremental_cpu" in r else []),
        f"  naive windowed search + selection: p50 {nai['p50_ms']:.3f} ms  p99 {nai['p99_ms']:.3f} ms  "
        f"({nai['ticks']} ticks only: it is slow)",
        f"  naive, expanded (one BLAS product per window term): p50 {r['naive_expanded']['p50_ms']:.3f} ms  "
        f"p99 {r['naive_expanded']['p99_ms']:.3f} ms  ({r['naive_expanded']['ticks']} ticks)",
        f"  speed-up at p50: {r['ratio_p50']}x over naive, {r['ratio_p50_expanded']}x over naive expanded; "
        f"max relative cost difference incremental vs naive: {r['max_rel_error']:.2e}",
        *(f"  goal: {what}: {'ok' if met else 'FAIL'}" for what, met in goals(r)),
    ])


def main(argv: Sequence[str] = ()) -> int:
    p = argparse.ArgumentParser(prog="sbd bench matcher", description=__doc__.split("\n\n")[0])
    p.add_argument("--minutes", type=float, default=60.0, help="minutes of training data (default 60)")
    p.add_argument("--features", type=int, default=8, help="features per frame (default 8)")
    p.add_argument("--rate", type=float, default=40.0, help="tick rate, Hz (default 40)")
    p.add_argument("--ticks", type=int, default=2000, help="incremental ticks timed (default 2000)")
    p.add_argument("--naive-ticks", type=int, default=40, help="naive ticks timed (default 40)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the figures as one JSON object instead")
    a = p.parse_args(list(argv))
    result = run_bench(a.minutes, a.features, a.rate, a.ticks, a.seed, naive_ticks=a.naive_ticks)
    failed = [what for what, met in goals(result) if not met]
    if a.json:
        print(json.dumps({**result, "goals_failed": failed}))
    else:
        print(format_report(result))
        if failed:
            print("sbd bench matcher: FAIL")
    return 1 if failed else 0


if __name__ == "__main__":
    import sys
    raise SystemExit(main(sys.argv[1:]))
