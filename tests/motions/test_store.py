from __future__ import annotations

import json
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.motions.program import ProgramError, apply_edit
from services.motions.store import MAGIC, ProgramStore
from support import REPO
from test_program import effector


def test_versions_undo_redo_select_survive_a_restart(tmp_path):
    s = ProgramStore(tmp_path)
    p = effector()
    s.put(p.as_dict(), 1.0)
    s.commit_edit("wave", apply_edit(p, "up"), 2.0)
    s.commit_edit("wave", apply_edit(s.get("wave").program, "yaw"), 3.0)
    assert s.get("wave").current == 3
    s.undo("wave", 4.0)
    s.undo("wave", 4.0)
    assert s.get("wave").program.same(p)          # bit-exact
    with pytest.raises(ProgramError, match="first version"):
        s.undo("wave", 4.0)
    s.redo("wave", 5.0)
    assert s.get("wave").current == 2
    s2 = ProgramStore(tmp_path)                     # PRESS: saved with no way to load it
    s2.load_all()
    assert s2.get("wave").current == 2 and len(s2.get("wave").versions) == 3
    assert s2.get("wave").versions[1].same(p)
    s2.select("wave", 3, 6.0)
    assert s2.get("wave").program.same(s.get("wave").versions[3])


def test_an_edit_after_undo_branches_and_keeps_every_version(tmp_path):
    s = ProgramStore(tmp_path)
    p = effector()
    s.put(p.as_dict(), 1.0)
    s.commit_edit("wave", apply_edit(p, "up"), 2.0)
    s.undo("wave", 3.0)
    s.commit_edit("wave", apply_edit(p, "down"), 4.0)
    h = s.get("wave")
    assert h.current == 3 and h.parents[3] == 1 and len(h.versions) == 3
    s.undo("wave", 5.0)
    s.redo("wave", 5.0)
    assert h.current == 3      # the newest branch


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 1000), edits=st.lists(st.sampled_from(["up", "bigger", "roll", "faster", "smooth",
                                                                   "resample"]), min_size=1, max_size=5))
def test_undo_restores_bit_exactly_after_any_edits(tmp_path_factory, seed, edits):
    s = ProgramStore(tmp_path_factory.mktemp("undo"))
    p = effector(20, seed)
    s.put(p.as_dict(), 1.0)
    for e in edits:
        s.commit_edit("wave", apply_edit(s.get("wave").program, e), 2.0)
    for _ in edits:
        s.undo("wave", 3.0)
    assert s.get("wave").program.same(p)
    fresh = ProgramStore(s.dir)
    fresh.load_all()
    assert fresh.get("wave").program.same(p)


def test_many_programs_and_records_never_overwrite(tmp_path):   # PRESS: one trajectory, overwritten
    s = ProgramStore(tmp_path)
    names = []
    for k in range(3):
        rec = s.start_recording("effector", "base", None, 100.0 + k)
        for i in range(10):
            rec.append(5.0 + i * 0.1, [k, i, 0], 100.0 + k)
        names.append(rec.finish(101.0 + k).name)
    assert len(set(names)) == 3 and s.names() == sorted(names)
    assert s.get(names[1]).program.points[3].tolist() == [1, 3, 0]
    assert s.get(names[1]).program.t[0] == 0.0 and s.get(names[1]).program.duration == pytest.approx(0.9)


def test_delete_to_trash_and_restore(tmp_path):
    s = ProgramStore(tmp_path)
    s.put(effector().as_dict(), 1.0)
    folder = s.delete("wave", 2.0)
    assert s.names() == [] and s.trash() == [{"folder": folder, "names": ["wave"]}]
    with pytest.raises(ProgramError, match="no program"):
        s.get("wave")
    s.restore("wave")
    assert s.names() == ["wave"]
    with pytest.raises(ProgramError, match="not in the trash"):
        s.restore("other")


def test_export_import_json_and_csv(tmp_path):
    a, b = ProgramStore(tmp_path / "a"), ProgramStore(tmp_path / "b")
    a.put(effector().as_dict(), 1.0)
    text = a.export("wave")
    assert json.loads(text)["kind"] == "effector"
    assert b.import_(text, 2.0).program.same(a.get("wave").program)
    assert b.import_(a.export("wave", "csv"), 2.0, "csv").name == "wave-2"
    assert np.array_equal(b.get("wave-2").program.points, a.get("wave").program.points)
    with pytest.raises(ProgramError, match="points"):
        b.import_(json.dumps({**effector().as_dict(), "points": [[0, 0]]}), 3.0)
    assert b.names() == ["wave", "wave-2"]   # a rejected import stores nothing


def test_a_rejected_put_changes_nothing(tmp_path):
    s = ProgramStore(tmp_path)
    s.put(effector().as_dict(), 1.0)
    before = s.path("wave").read_bytes()
    with pytest.raises(ProgramError, match=r"t\[1\]"):
        s.put({**effector().as_dict(), "t": [0.0, -1.0] + [1.0] * 48}, 2.0)
    assert s.path("wave").read_bytes() == before and s.get("wave").current == 1


def test_a_torn_file_loads_up_to_the_tear(tmp_path):
    s = ProgramStore(tmp_path)
    p = effector()
    s.put(p.as_dict(), 1.0)
    s.commit_edit("wave", apply_edit(p, "up"), 2.0)
    path = s.path("wave")
    data = path.read_bytes()
    path.write_bytes(data[:-7])               # the second version torn mid-record
    t = ProgramStore(tmp_path)
    reports = t.load_all()
    assert t.get("wave").current == 1 and t.get("wave").program.same(p)
    assert reports[0].dropped_records == 1 and "torn" in reports[0].problems[0]
    path.write_bytes(b"garbage!")
    assert ProgramStore(tmp_path).load_all()[0].problems[0].startswith("not a program file")
    assert data.startswith(MAGIC)


WRITER = textwrap.dedent("""
    import sys, time
    from services.motions.store import ProgramStore
    s = ProgramStore(sys.argv[1])
    rec = s.start_recording("effector", "base", None, time.time(), name="crash")
    k = 0
    while True:
        now = time.time()
        rec.append(now, [k * 0.001, 0.0, 0.0], now)
        print(now, flush=True)
        k += 1
        time.sleep(0.005)
""")


@pytest.mark.slow
def test_sigkill_during_record_loses_at_most_a_second(tmp_path):
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path)], cwd=REPO, stdout=subprocess.PIPE,
                            text=True)
    try:
        first = float(proc.stdout.readline())
        last = first
        while last - first < 2.5:
            last = float(proc.stdout.readline())
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(5)
    s = ProgramStore(tmp_path)
    report = s.load_all()[0]
    h = s.get("crash")
    assert report.recovered and h.program.edits[0].get("recovered")
    assert h.program.duration >= (last - first) - 1.0
    # the recovered version is written down: an edit after it is kept on the next load
    s.commit_edit("crash", apply_edit(h.program, "up"), 1.0)
    again = ProgramStore(tmp_path)
    again.load_all()
    assert len(again.get("crash").versions) == 2 and again.get("crash").parents[2] == 1


def test_a_recording_ends_full_at_what_a_version_holds_and_loads_again(tmp_path):
    from services.motions.program import max_points

    names = [f"j{k}" for k in range(200)]   # many values a point: the record's size is the limit
    most = max_points(200)
    assert most == 120_000 // 201
    s = ProgramStore(tmp_path)
    rec = s.start_recording("joints", "base", names, 1.0)
    for k in range(most + 5):
        accepted = rec.append(0.01 * k, [0.001 * k] * 200, 1.0)
        assert accepted == (k < most)
    assert rec.full
    h = rec.finish(2.0)
    assert len(h.program) == most
    again = ProgramStore(tmp_path)
    again.load_all()                           # PRESS: saved with no way to load it
    assert len(again.get(h.name).program) == most
    with pytest.raises(ProgramError, match=rf"t: {most + 1} points is over the limit of {most}"):
        s.put({"name": "big", "kind": "joints", "names": names, "t": [0.01 * k for k in range(most + 1)],
               "points": [[0.0] * 200] * (most + 1)}, 3.0)
    assert "big" not in s.programs and not (tmp_path / "big.motion").exists()
