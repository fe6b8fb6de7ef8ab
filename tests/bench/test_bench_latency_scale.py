"""``sbd bench latency`` and ``sbd bench scale`` at tiny sizes: the shape and sanity of their JSON, not the
goals (timing goals are for the benchmarks themselves, on a quiet machine)."""
import json
import math
import os
import subprocess
import sys

import pytest

from sbd.bench import scale as bench_scale
from sbd.bench.latency import CpuMeter, cpu_seconds, memory_mb, write_training
from services.matcher.datasets import DatasetStore
from support import REPO

pytestmark = pytest.mark.slow  # runs a bench

LATENCY_S, SCALE_S = 2, 3  # measured seconds: enough for the figures' shape (start-up costs the rest)


def run_json(*argv: str, timeout: float = 60) -> dict:
    proc = subprocess.run([sys.executable, "-m", "sbd", "bench", *argv, "--json"], cwd=REPO, capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode in (0, 1), proc.stdout + proc.stderr
    result = json.loads(proc.stdout)
    assert proc.returncode == (0 if result.get("pass", True) else 1), "a bench exits 1 exactly when it says FAIL"
    return result


def positive(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0


def check_latency(figures: dict, seconds: float) -> None:
    assert set(figures) >= {"p50_ms", "p99_ms", "n"}
    assert positive(figures["p50_ms"]) and positive(figures["p99_ms"])
    assert figures["p50_ms"] <= figures["p99_ms"] < 1000
    assert 0.5 * seconds * 40 < figures["n"] <= 1.2 * seconds * 40  # about one command per 40 Hz pose


def test_latency_reports_the_graph_beside_the_bare_relay():
    result = run_json("latency", "--seconds", str(LATENCY_S), "--minutes-training", "0.5")
    check_latency(result["graph"], LATENCY_S)
    check_latency(result["relay"], LATENCY_S)
    check_latency(result["direct"], LATENCY_S)
    graph = result["graph"]
    assert graph["repeats"] >= 0 and graph["first"]["n"] + graph["repeats"] == graph["n"]
    assert 50 < graph["answered_pct"] <= 105
    assert positive(result["ratio_p50"])
    assert result["ratio_p50"] == pytest.approx(result["graph"]["p50_ms"] / result["relay"]["p50_ms"], rel=0.01)
    assert {"router", "walker", "matcher", "kinematics", "device", "relay1", "relay2", "bench"} <= set(result["cpu"])
    assert all(positive(p["rss_mb"]) for p in result["cpu"].values())


# a pack with a thread each: test_pack; the shared case packs both pairs in one process
@pytest.mark.parametrize("pack, loop, per_pack", [("none", "own", 1), ("pair", "shared", 2)])
def test_scale_reports_every_pair_and_every_service_kind(pack, loop, per_pack):
    result = run_json("scale", "--pairs", "2", "--seconds", str(SCALE_S), "--minutes-training", "1", "--pack", pack,
                      "--loop", loop, "--pairs-per-pack", str(per_pack))
    assert result["pairs"] == 2 and result["training_frames_per_pair"] == 2400
    assert (result["pack"], result["loop"]) == (pack, loop)
    assert result["pairs_per_pack"] == (per_pack if pack == "pair" else 0)
    assert [p["robot"] for p in result["per_pair"]] == ["robot1", "robot2"]
    for p in result["per_pair"]:
        assert p["ticks"] > SCALE_S * 40 * 0.5
        assert p["missed"] >= 0 and p["skipped"] >= 0 and 0 <= p["missed_pct"] <= 100
        assert positive(p["tick"]["p50_ms"]) and p["tick"]["p50_ms"] <= p["tick"]["p99_ms"]
        check_latency(p["latency"], SCALE_S)
        assert p["latency_first"]["n"] + p["repeats"] == p["latency"]["n"]
        assert p["poses"] > SCALE_S * 40 * 0.5 and 50 < p["answered_pct"] <= 105
    services = result["services"]
    # a pack is one process per pair (its four services' CPU together)
    kinds = {"walker", "matcher", "kinematics", "device"} if pack == "none" else {"pair"}
    assert set(services) == {"router", "bench"} | kinds
    for kind, s in services.items():
        assert s["n"] == (1 if kind in ("router", "bench") else 2 // (per_pack if kind == "pair" else 1))
        assert positive(s["cpu_pct"]["mean"]) and s["cpu_pct"]["max"] < 200, kind
        assert positive(s["rss_mb"]["mean"]), kind
        assert s["threads"]["mean"] >= 1 and positive(s["wakeups_per_s"]["mean"]), kind  # a 40 Hz loop wakes
    m = result["machine"]
    assert m["cores"] == os.cpu_count() and positive(m["busy_pct"]) and positive(m["ours_pct"])
    assert 0 <= m["stolen_pct"] <= m["busy_pct"] and m["others_pct"] >= 0
    assert isinstance(result["pass"], bool)
    assert set(result["worst"]) == {"missed_pct", "latency_p99_ms"}


def test_find_max_bisects_to_the_largest_n_that_holds(monkeypatch, tmp_path):
    tried = []

    def fake_run(n, seconds, cache, session=None, progress=print, pack="none", loop="shared", per_pack=1):
        assert (pack, loop, per_pack) == ("pair", "shared", 5)  # each trial packs as the search was asked
        tried.append(n)
        return {"pairs": n, "pass": n <= 6, "worst": {"missed_pct": 0.0, "latency_p99_ms": 1.0}, "machine": {}}

    monkeypatch.setattr(bench_scale, "run_pairs", fake_run)
    cache = bench_scale.TrainingCache(1, tmp_path)
    result = bench_scale.find_max(4, 16, 1.0, cache, budget_s=600, progress=lambda line: None, pack="pair",
                                  loop="shared", per_pack=5)
    assert result["largest_n"] == 6 and result["complete"] and result["pack"] == "pair"
    assert result["pairs_per_pack"] == 5
    assert tried == [4, 8, 6, 7]
    result = bench_scale.find_max(10, 16, 1.0, cache, budget_s=600, progress=lambda line: None, pack="pair",
                                  loop="shared", per_pack=5)
    assert result["largest_n"] == 6


def test_training_data_and_process_figures(tmp_path):
    frames = write_training(tmp_path / "data", 2.5, seed=3)
    assert frames == 6000
    datasets, reports = DatasetStore(tmp_path / "data").load_all()
    assert [len(d) for d in datasets] == [4800, 1200] and all(r.ok for r in reports)
    assert all(d.kind == "planar" and d.rate == 40.0 for d in datasets)
    assert datasets[0].t[-1] < datasets[1].t[0]  # recorded back to back
    assert positive(cpu_seconds(os.getpid())) and positive(memory_mb(os.getpid())["rss"])
    meter = CpuMeter({"me": os.getpid()})
    meter.start()
    sum(range(2_000_000))
    figures = meter.stop()
    assert positive(figures["procs"]["me"]["cpu_pct"]) and positive(figures["machine"]["busy_pct"])
    me = figures["procs"]["me"]
    assert me["threads"] >= 1 and me["wakeups_per_s"] >= 0 and me["preempted_per_s"] >= 0
