"""``sbd bench bus`` end to end, briefly: its JSON and its exit status agree with its goal."""
import json
import subprocess
import sys

import pytest

from support import REPO

pytestmark = pytest.mark.slow  # two processes and a few hundred round trips


def test_bench_bus_reports_its_goal_and_exits_by_it():
    proc = subprocess.run([sys.executable, "-m", "sbd", "bench", "bus", "--round-trips", "200", "--json"],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["common"]["n"] >= 200 and result["raw"]["n"] >= 200
    assert result["ratio_p50"] == pytest.approx(result["common"]["p50_us"] / result["raw"]["p50_us"], rel=1e-2)
    assert (result["ratio_p50"] > 1.1) == bool(result["goals_failed"])
    assert result["msgpack"]["n"] >= 200  # the encoding alone, the floor under the common layer's figure
    assert result["msgpack_ratio_p50"] == pytest.approx(result["msgpack"]["p50_us"] / result["raw"]["p50_us"], rel=1e-2)
    assert proc.returncode == (1 if result["goals_failed"] else 0), proc.stderr
