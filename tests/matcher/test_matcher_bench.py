from __future__ import annotations

import pytest

from services.matcher.bench import format_report, main, run_bench

pytestmark = pytest.mark.slow  # runs a bench


def test_bench_reports_both_searches_on_the_same_data(capsys):
    result = run_bench(minutes=2, features=8, rate=40, ticks=300, naive_ticks=5, seed=1)
    assert result["frames"] == 4800
    for key in ("incremental", "naive"):
        assert result[key]["p50_ms"] > 0 and result[key]["p99_ms"] >= result[key]["p50_ms"]
    assert result["incremental"]["ticks"] == 300 and result["naive"]["ticks"] == 5
    assert 0 < result["incremental_cpu"]["p50_ms"] <= result["incremental_cpu"]["p99_ms"]
    assert result["max_rel_error"] < 1e-6  # the incremental costs are the naive ones
    assert result["ratio_p50"] > 1.0
    text = format_report(result)
    assert "incremental" in text and "naive" in text and "5 ticks only" in text
    rc = main(["--minutes", "0.5", "--ticks", "100", "--naive-ticks", "3"])
    out = capsys.readouterr().out
    assert "speed-up" in out and "goal: exact" in out
    assert rc == (1 if "FAIL" in out else 0)  # the timing goal can miss on a loaded machine; the exit code says so


def test_bench_json_and_fail_exit(capsys):
    import json
    from services.matcher.bench import goals
    rc = main(["--minutes", "0.5", "--ticks", "100", "--naive-ticks", "3", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == (1 if out["goals_failed"] else 0)
    assert out["frames"] == 1200 and not [g for g in out["goals_failed"] if g.startswith("exact")]
    assert {"p50_ms", "p99_ms"} <= set(out["incremental"]) and {"p50_ms", "p99_ms"} <= set(out["naive"])
    assert out["ratio_p50"] > 0
    out = {**out, "incremental": {**out["incremental"], "p99_ms": 0.5}}
    slow = {**out, "incremental": {**out["incremental"], "p99_ms": 5.0}}  # 20 min of data: the goal is 1 ms
    assert [met for _, met in goals(slow)] == [False, True]
    wrong = {**out, "same_best": out["naive"]["ticks"] - 1}
    assert [met for _, met in goals(wrong)] == [True, False]
    assert "FAIL" in format_report(slow)
