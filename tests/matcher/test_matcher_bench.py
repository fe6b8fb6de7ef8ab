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
    assert result["max_rel_error"] < 1e-6  # the incremental costs are the naive ones
    assert result["ratio_p50"] > 1.0
    text = format_report(result)
    assert "incremental" in text and "naive" in text and "5 ticks only" in text
    assert main(["--minutes", "0.5", "--ticks", "100", "--naive-ticks", "3"]) == 0
    assert "speed-up" in capsys.readouterr().out
