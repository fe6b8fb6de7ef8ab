"""``sbd demo --headless`` end to end, at short durations: the whole graph as processes over Zenoh."""
import json
import subprocess
import sys

import pytest

from support import REPO

pytestmark = pytest.mark.slow  # the whole demo as processes

# Seconds recorded and played: as short as the report's figures allow (start-up and the report cost the rest).
RECORD_S, PLAY_S = 8, 4
DANCE_RECORD_S, DANCE_PLAY_S = 6, 3


def test_demo_records_plays_and_reports(tmp_path):
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "sbd", "demo", "--style", "polite", "--record-s", str(RECORD_S),
                           "--play-s", str(PLAY_S), "--headless", "--out", str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads((out / "report.json").read_text())
    for key in ("style", "record_s", "play_s", "ticks", "missed_ticks", "latency_ms", "fidelity", "confusion"):
        assert key in report, key
    assert report["style"] == "polite"
    assert set(report["fidelity"]) == {"dancer", "master", "random-patches", "pursuit", "imitate"}
    actions = report["actions"]  # the polite teacher's happy presses, scored where the person stops again
    assert actions["cues"] == ["happy when the person stops"] and set(actions["scores"]) == {"dancer"}
    dancer = actions["scores"]["dancer"]
    assert dancer["hits"] <= min(dancer["generated"], dancer["expected"]) and "random" in actions
    assert report["fidelity"]["dancer"] is not None and report["fidelity"]["dancer"] >= 0
    assert report["ticks"] > PLAY_S * 40 * 0.8      # the matcher played nearly every tick
    assert 0 < report["latency_ms"]["p50"] < 50     # pose → command through matcher and kinematics
    assert len(report["datasets"]) == 1 and report["datasets"][0]["seconds"] > RECORD_S - 2
    assert (out / "report.png").stat().st_size > 10_000
    assert "fidelity" in proc.stdout and "done in" in proc.stdout


def test_dance_demo_records_plays_and_reports(tmp_path):
    out = tmp_path / "dance"
    proc = subprocess.run([sys.executable, "-m", "sbd", "demo", "--dance", "--style", "mirror",
                           "--record-s", str(DANCE_RECORD_S), "--play-s", str(DANCE_PLAY_S), "--headless",
                           "--out", str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["style"] == "mirror" and report["fidelity"]["dancer"] is not None
    assert report["ticks"] > DANCE_PLAY_S * 40 * 0.8
    assert "body_roll_rel" in report["demonstration"]
    assert (out / "report.png").stat().st_size > 10_000


def test_unknown_demo_style_is_refused():
    proc = subprocess.run([sys.executable, "-m", "sbd", "demo", "--dance", "--style", "happy"], cwd=REPO,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "mirror" in proc.stderr
