"""``sbd programs``: a program moves between labs as JSON or CSV, offline on a data directory and online through
a running motions service (served in this process); rm goes to the trash, restore brings it back."""
from __future__ import annotations

import json

import numpy as np

from common.config import parse
from sbd.cli import main as sbd
from services.motions.program import apply_edit, parse_program
from services.motions.service import MotionsOptions, MotionsService
from services.motions.store import ProgramStore
from support import wait_status
from test_program import effector


def lab(tmp_path, name="lab1") -> ProgramStore:
    store = ProgramStore(tmp_path / name)
    p = effector()
    store.put(p.as_dict(), 1.0)
    store.commit_edit("wave", apply_edit(p, "yaw"), 2.0)
    store.put({"name": "bow", "kind": "keyframes", "names": ["a", "b"], "t": [0.0, 0.5],
               "points": [[0.0, 0.1], [1.0, -1.0]]}, 3.0)
    return store


def test_export_import_between_labs_json_and_csv(tmp_path, capsys):
    src = lab(tmp_path)
    d1, d2 = str(tmp_path / "lab1"), str(tmp_path / "lab2")
    (tmp_path / "lab2").mkdir()
    assert sbd(["programs", "--data-dir", d1, "ls"]) == 0
    out = capsys.readouterr().out
    assert "wave  effector  v2/2" in out and "bow  keyframes" in out

    assert sbd(["programs", "--data-dir", d1, "export", "wave", "--out", str(tmp_path / "wave.json")]) == 0
    assert sbd(["programs", "--data-dir", d1, "export", "bow", "--csv", "--out", str(tmp_path / "bow.csv")]) == 0
    assert sbd(["programs", "--data-dir", d1, "export", "wave", "--version", "1"]) == 0
    first = json.loads(capsys.readouterr().out)
    assert np.array(first["points"]).tobytes() == src.get("wave").versions[1].points.tobytes()

    for f in ("wave.json", "bow.csv"):
        assert sbd(["programs", "--data-dir", d2, "import", str(tmp_path / f)]) == 0
    assert capsys.readouterr().out.split() == ["wave", "bow"]
    dst = ProgramStore(d2)
    dst.load_all()
    for name in ("wave", "bow"):   # exact: times and points as repr / JSON floats
        a, b = src.get(name).program, dst.get(name).program
        assert (a.kind, a.names) == (b.kind, b.names)
        assert a.t.tobytes() == b.t.tobytes() and a.points.tobytes() == b.points.tobytes()
    assert sbd(["programs", "--data-dir", d2, "import", str(tmp_path / "wave.json")]) == 0
    assert capsys.readouterr().out.strip() == "wave-2"          # a taken name is never overwritten

    assert sbd(["programs", "--data-dir", d2, "rm", "wave"]) == 0
    assert "moved to the trash" in capsys.readouterr().out
    assert sbd(["programs", "--data-dir", d2, "trash"]) == 0
    assert "wave" in capsys.readouterr().out
    assert sbd(["programs", "--data-dir", d2, "restore", "wave"]) == 0
    assert capsys.readouterr().out.strip() == "restored wave"
    assert sbd(["programs", "--data-dir", d2, "show", "wave"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert shown["points"] == 50 and shown["versions"] == [1]


def test_errors_name_what_is_wrong_and_store_nothing(tmp_path, capsys):
    lab(tmp_path)
    d1 = str(tmp_path / "lab1")
    assert sbd(["programs", "--data-dir", d1, "show", "nope"]) == 1
    assert "no program 'nope'" in capsys.readouterr().err
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({**effector().as_dict(), "t": [0.0, -1.0] + [1.0] * 48}))
    assert sbd(["programs", "--data-dir", d1, "import", str(bad)]) == 1
    assert "t[1]" in capsys.readouterr().err
    bad.write_text("t,x,y,z\n0,1,2,oops\n")
    assert sbd(["programs", "--data-dir", d1, "import", str(bad), "--csv"]) == 1
    assert "csv rows" in capsys.readouterr().err
    again = ProgramStore(d1)
    again.load_all()
    assert again.names() == ["bow", "wave"]
    assert sbd(["programs", "--data-dir", str(tmp_path / "missing"), "ls"]) == 1
    assert "not a directory" in capsys.readouterr().err


def test_online_through_the_running_service(serve, tmp_path, capsys):
    lab(tmp_path)
    svc = MotionsService(parse(MotionsOptions, ["--robot", "arm", "--data-dir", str(tmp_path / "lab1")]))
    served = serve(svc)
    wait_status(served.bus, "motions", "arm")
    online = ["programs", "--robot", "arm", "--connect", served.endpoint]
    assert sbd([*online, "export", "wave", "--csv", "--out", str(tmp_path / "w.csv")]) == 0
    assert sbd([*online, "import", str(tmp_path / "w.csv"), "--name", "wave-copy"]) == 0
    assert capsys.readouterr().out.strip() == "wave-copy"
    copy = svc.store.get("wave-copy").program               # the service's own store is in step
    assert copy.points.tobytes() == svc.store.get("wave").program.points.tobytes()
    assert parse_program(copy.as_dict()).kind == "effector"
    assert sbd([*online, "rm", "wave-copy"]) == 0
    assert "wave-copy" not in svc.store.programs
    assert sbd([*online, "restore", "wave-copy"]) == 0 and "wave-copy" in svc.store.programs
    assert sbd([*online, "ls"]) == 0
    assert "wave-copy  effector  v1/1" in capsys.readouterr().out
