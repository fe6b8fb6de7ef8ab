"""``sbd bench ik`` run briefly: the JSON's shape, the tracking figures (simulated time: deterministic), the
goal lines and an exit status that agrees with them."""
import json

import pytest

from sbd.bench import BENCHES
from sbd.bench.ik import main, shapes


def test_the_paths_are_the_sizes_asked_for():
    import numpy as np
    circle, square, triangle = (shapes()[n][0] for n in ("circle", "square", "triangle"))
    ring = np.array([circle(s / 100) for s in range(100)])
    assert np.linalg.norm(ring, axis=1) == pytest.approx(0.05)
    box = np.array([square(s / 100) for s in range(100)])
    assert np.ptp(box, axis=0) == pytest.approx([0.08, 0.08])
    tri = np.array([triangle(s / 3) for s in range(3)])
    assert [np.linalg.norm(tri[i] - tri[(i + 1) % 3]) for i in range(3)] == pytest.approx([0.1] * 3)
    assert shapes()["square"][1] == pytest.approx(0.32)


@pytest.mark.slow
def test_bench_ik_json(capsys):
    assert BENCHES["ik"] == "sbd.bench.ik:main"
    rc = main(["--laps", "0.25", "--humanoid-s", "1", "--json"])
    out = capsys.readouterr().out.strip().splitlines()
    result = json.loads(out[-1])
    assert set(result["rmse_m"]) == set(result["reference_rmse_m"]) == {"circle", "square", "triangle"}
    assert set(result["solve_ms"]) == {"p50", "p99"}
    assert 0 < result["solve_ms"]["p50"] <= result["solve_ms"]["p99"]
    assert result["humanoid_realtime_factor"] > 0
    # simulated time: the tracking figures do not depend on the machine
    assert all(0 < v <= 0.002 for v in result["rmse_m"].values())
    assert all(0 < v <= 0.002 for v in result["reference_rmse_m"].values())
    goal_lines = [line for line in out if line.strip().startswith("goal: ")]
    assert len(goal_lines) == 5 and all(line.endswith((": ok", ": FAIL")) for line in goal_lines)
    failed = [line for line in goal_lines if line.endswith("FAIL")]
    assert len(failed) == len(result["goals_failed"]) and rc == (1 if failed else 0)
