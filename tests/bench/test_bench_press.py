"""``sbd bench press`` (seed 003) on short options: the JSON's keys are the documented ones and the RMSEs are
sane (a recorded trace near its shape, the Euclidean RMSE the per-axis ones combined)."""
from __future__ import annotations

import json
import math

import pytest

from sbd.bench import press

pytestmark = pytest.mark.slow  # runs a bench (short options)


def test_bench_press_json_shape_and_sane_rmse(tmp_path, capsys) -> None:
    speech = tmp_path / "speech.json"   # a saved `sbd bench speech --json` (its last line): not rerun here
    speech.write_text(json.dumps({"accuracy": 0.9, "phrases": 10, "right": 9, "false_commands": 1,
                                  "false_per_min": 0.5, "non_command_minutes": 2.0}) + "\n")
    code = press.main(["--shapes", "triangle", "--commands", "typed", "--speech-from", str(speech),
                       "--sign-noise-min", "0.1", "--sign-held-out", "1", "--countdown", "0.5", "--fps", "15",
                       "--json"])
    out = capsys.readouterr().out.splitlines()
    r = json.loads(out[-1])
    assert code == 1 and r["goals_failed"]   # 90 % speech recognition misses its goal
    assert any(line.startswith("  goal: ") for line in out)
    assert set(r) >= {"shapes", "noise_floor_m", "recognition", "false_per_min", "hey_to_record_s", "latency_ms"}
    assert set(r["shapes"]) == {"triangle"}
    assert set(r["recognition"]) == {"speech", "signs"} and r["recognition"]["speech"] == 0.9
    assert set(r["latency_ms"]) == {"p50", "p99"} and 0 < r["latency_ms"]["p50"] <= r["latency_ms"]["p99"]
    assert r["false_per_min"] >= 0.5 and r["hey_to_record_s"] == 0.0   # typed: decided at once
    for mode in ("fixed_depth", "estimated_depth"):
        m = r["shapes"]["triangle"][mode]
        assert set(m) >= {"rmse_m", "rmse_axis_m"} and len(m["rmse_axis_m"]) == 3
        assert 0.0005 < m["rmse_m"] < 0.03, m   # near the shape, not on it (the user's own noise)
        assert math.isclose(m["rmse_m"], math.hypot(*m["rmse_axis_m"]), rel_tol=1e-3)
        assert m["samples"] > 40   # 10 Hz over the marker's 6 s lap
    assert r["shapes"]["triangle"]["fixed_depth"]["rmse_axis_m"][0] < 1e-3   # fixed depth: the plane x holds
    assert 0 < r["noise_floor_m"] < 0.03
