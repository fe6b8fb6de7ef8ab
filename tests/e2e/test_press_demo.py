"""``sbd demo --press`` (seed 003) as a process: the scripted user's hand and words drive the whole PRESS flow
(imitate → record → stop → edit → bigger → undo → stop → play → stop) through the real services, each step
confirmed on ``program/arm1`` and the stored versions; the report and the picture land in ``--out``. Typed words
and the quick user keep it short (the spoken path is the same flow with the recogniser's words:
tests/ui_buttons/test_speech.py covers the recogniser)."""
import json
import subprocess
import sys

import pytest

from support import REPO

pytestmark = pytest.mark.slow  # the demo's process and its in-process graph

def test_press_demo_runs_the_whole_flow(tmp_path):
    out = tmp_path / "press"
    proc = subprocess.run([sys.executable, "-m", "sbd", "demo", "--press", "--headless", "--quick", "--commands",
                           "typed", "--out", str(out)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    report = json.loads((out / "report.json").read_text())
    assert report["ok"] and report["problems"] == []
    assert [s["command"] for s in report["steps"]] == ["record", "stop", "edit", "bigger", "undo", "stop", "play",
                                                       "stop"]
    assert [s["mode"] for s in report["steps"]] == ["record", "imitate", "edit", "edit", "edit", "imitate", "play",
                                                    "imitate"]
    versions = [s.get("versions") for s in report["steps"]]
    assert len(versions[1]) == 1 and len(versions[3]) == 2 and versions[4] == versions[3]  # undo keeps both
    assert abs(report["bigger_scale"] - 1.1) < 1e-9 and report["undo_exact"]
    # the arm followed the hand in record: the circle (r 5 cm) recorded within a few millimetres
    assert report["traced_points"] >= 15 and report["recorded_rmse_m"] < 0.005
    assert report["played"]["complete"] and report["performed_points"] > 10 and report["imitate_points"] > 5
    assert (out / "press.png").stat().st_size > 1000 and (out / "report.txt").read_text().startswith("program ")
