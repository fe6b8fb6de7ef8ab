"""``sbd demo --touch --headless`` end to end: a scripted user develops a crouch on the simulated humanoid by touch,
with teachings, and the report says what each touch was read as (docs/TOUCH.md §8)."""
import json
import subprocess
import sys

import numpy as np
import pytest

from support import REPO


@pytest.mark.slow
def test_touch_demo_develops_a_crouch(tmp_path):
    out = tmp_path / "touch"
    proc = subprocess.run([sys.executable, "-m", "sbd", "demo", "--touch", "--headless", "--out", str(out)],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    r = json.loads((out / "report.json").read_text())
    assert r["reached"] and r["max_error_rad"] <= 0.05
    assert np.allclose(r["result"], r["target"], atol=0.05)
    touches = [e for e in r["log"] if e["action"] == "touch"]
    teachings = [e for e in r["log"] if e["action"] == "teach"]
    # the first press of a face is unknown and taught; a later press of it is read from what was taught, kept
    assert teachings and len(teachings) == r["teachings"] == r["examples_stored"]
    reused = [e for e in touches if e["kept"] and e["examples_used"] >= 1]
    assert reused and all(e["known"] for e in reused)
    assert (out / "examples" / "demo.touch").stat().st_size > 0
    assert "touch l_ank_roll/back" in proc.stdout and "within 0.05 rad" in proc.stdout
