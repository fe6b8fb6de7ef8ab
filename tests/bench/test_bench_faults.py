"""``sbd bench faults`` at short durations: every fault case of the table must pass on this machine."""
import json
import subprocess
import sys

import pytest

from support import REPO

pytestmark = pytest.mark.slow  # runs a bench


def test_fault_table_passes(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sbd", "bench", "faults", "--hostile", "500", "--train-s", "30",
                           "--json", "--work", str(tmp_path)], cwd=REPO, capture_output=True, text=True,
                          timeout=300)
    rows = json.loads(proc.stdout[proc.stdout.index("["):])
    cases = {r["case"] for r in rows}
    assert {"kill -9 walker in play", "kill -9 matcher in play", "kill -9 kinematics in play",
            "kill -9 robot in play", "kill -9 ui in play", "kill -9 router in play", "kill -9 matcher in record",
            "serial device vanishes and comes back"} <= cases
    failed = [r for r in rows if not r["pass"]]
    assert not failed, json.dumps(failed, indent=1) + (tmp_path / "up.log").read_text()[-3000:]
    assert proc.returncode == 0
