"""``sbd bench bus --tls`` briefly: plain and TLS figures of one run, the ratio, and an exit status that
follows the goal."""
import json
import subprocess
import sys

import pytest

from sbd.bench.bus import TLS_GOAL_RATIO
from support import REPO

pytestmark = pytest.mark.slow  # an echo process and a few hundred round trips


def test_bench_bus_tls_reports_both_paths_and_exits_by_its_goal():
    proc = subprocess.run([sys.executable, "-m", "sbd", "bench", "bus", "--tls", "--round-trips", "200", "--json"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert set(result) == {"plain", "tls", "ratio_p50", "goals_failed"}, proc.stderr
    for path in ("plain", "tls"):
        assert result[path]["n"] >= 200 and 0 < result[path]["p50_us"] <= result[path]["p99_us"]
    assert result["ratio_p50"] == pytest.approx(result["tls"]["p50_us"] / result["plain"]["p50_us"], rel=1e-2)
    assert (result["ratio_p50"] > TLS_GOAL_RATIO) == bool(result["goals_failed"])
    assert proc.returncode == (1 if result["goals_failed"] else 0), proc.stderr
