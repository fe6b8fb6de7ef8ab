"""``sbd data`` on a data directory: ls, show, export (MessagePack and CSV), import, rm, restore."""
import csv
import io
import subprocess
import sys

import numpy as np
import pytest

from services.matcher.datasets import Dataset, DatasetStore
from support import REPO

pytestmark = pytest.mark.slow  # spawns processes


def sbd(*args):
    return subprocess.run([sys.executable, "-m", "sbd", "data", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=60)


def make_store(tmp_path):
    store = DatasetStore(tmp_path / "d")
    n = 50
    t = np.arange(n) / 40.0
    ds = Dataset(name="x", kind="planar", rate=40.0, created=1.0, t=t, leader=np.c_[t, t * 0, t * 0],
                 follower=np.c_[t - 1, t * 0, t * 0], actions={10: ["happy"]})
    return store, store.save(ds, 100.0)


def test_ls_show_export_csv_import_rm_restore(tmp_path):
    store, name = make_store(tmp_path)
    d = str(tmp_path / "d")
    out = sbd("--data-dir", d, "ls")
    assert out.returncode == 0 and name in out.stdout and "50 frames" in out.stdout
    assert '"actions"' in sbd("--data-dir", d, "show", name).stdout
    out = sbd("--data-dir", d, "export", name, "--csv")
    rows = list(csv.DictReader(io.StringIO(out.stdout)))
    assert len(rows) == 50 and rows[10]["actions"] == "happy" and float(rows[3]["leader_x"]) == 3 / 40
    blob = tmp_path / "x.msgpack"
    assert sbd("--data-dir", d, "export", name, "--out", str(blob)).returncode == 0
    imported = sbd("--data-dir", d, "import", str(blob)).stdout.strip()
    assert sorted(store.list()) == sorted([name, imported])
    assert "trash" in sbd("--data-dir", d, "rm", name).stdout
    assert store.list() == [imported]
    assert name in sbd("--data-dir", d, "trash").stdout
    assert sbd("--data-dir", d, "restore", name).returncode == 0
    assert sorted(store.list()) == sorted([name, imported])


def test_errors_are_clear(tmp_path):
    make_store(tmp_path)
    out = sbd("--data-dir", str(tmp_path / "d"), "show", "nope")
    assert out.returncode == 1 and "nope" in out.stderr
