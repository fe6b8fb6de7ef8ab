from __future__ import annotations

import os

import msgpack
import numpy as np
import pytest

from matcher_synth import FOLLOWER_JOINTS, LEADER_JOINTS, joints_demo, joints_state, planar_demo
from services.matcher.datasets import (MAGIC, MIRROR_SUFFIX, Dataset, DatasetError, DatasetStore, encode_record,
                                       export_dataset, mirrored, parse_export)

NOW = 1_700_000_000.0


def _record(store: DatasetStore, n: int = 100, seed: int = 0, commit: bool = True, now: float = NOW):
    t, lead, fol = planar_demo(n, seed=seed, t0=now)
    w = store.create(now, "planar", 40.0, {"robot": "create1"})
    for k in range(n):
        w.append(t[k], tuple(lead[k]), list(fol[k]), ["happy"] if k in (10, 50) else [])
        w.maybe_flush(t[k])
    name = w.commit(t[-1]) if commit else (w.close() or w.name)
    return name, t, lead, fol


def test_write_load_round_trip(tmp_path):
    store = DatasetStore(tmp_path)
    name, t, lead, fol = _record(store)
    assert store.list() == [name] and store.partials() == []
    ds = store.load(name)
    assert ds.report.ok and ds.complete and len(ds) == 100
    np.testing.assert_array_equal(ds.t, t)
    np.testing.assert_array_equal(ds.leader, lead)
    np.testing.assert_array_equal(ds.follower, fol)
    assert ds.actions == {10: ["happy"], 50: ["happy"]}
    assert ds.kind == "planar" and ds.rate == 40.0 and ds.created == NOW and ds.meta == {"robot": "create1"}
    assert ds.weights is None


def test_joints_recording_reorders_to_first_frame_names(tmp_path):
    store = DatasetStore(tmp_path)
    t, lead, fol = joints_demo(20)
    w = store.create(NOW, "joints", 40.0)
    for k in range(20):
        lstate = joints_state(LEADER_JOINTS, lead[k])
        if k % 2:
            lstate = {"name": LEADER_JOINTS[::-1], "position": list(lead[k][::-1])}
        w.append(t[k], lstate, joints_state(FOLLOWER_JOINTS, fol[k]))
    with pytest.raises(DatasetError, match="leader.name"):
        w.append(9.0, joints_state(["a", "b", "c", "d"], lead[0]), joints_state(FOLLOWER_JOINTS, fol[0]))
    name = w.commit(NOW + 1)
    ds = store.load(name)
    assert ds.leader_names == LEADER_JOINTS and ds.follower_names == FOLLOWER_JOINTS
    np.testing.assert_array_equal(ds.leader, lead)


def test_crash_torn_record_and_garbage_tail_drop_only_the_torn_record(tmp_path):
    store = DatasetStore(tmp_path)
    name, t, lead, fol = _record(store, commit=False)  # a crash while recording: no footer, still .partial
    path = tmp_path / (name + ".sbd.partial")
    data = path.read_bytes()
    frame = encode_record({"type": "frame", "t": 1.0, "leader": [0, 0, 0], "follower": [0, 0, 0],
                           "actions": []})
    # the last record is torn in the middle, then the disk returned garbage after it
    path.write_bytes(data[:-len(frame) // 2] + os.urandom(300) + b"\xa5\x5a" + os.urandom(50))
    ds = store.load(name)
    assert len(ds) == 99  # only the torn 100th frame is lost
    np.testing.assert_array_equal(ds.t, t[:99])
    assert not ds.complete and ds.report.dropped_records == 1 and ds.report.dropped_bytes > 300
    assert "torn or corrupted tail" in ds.report.problems[0]
    # recover() commits it: cut after the last intact record, footer, rename
    reports = store.recover(NOW + 10)
    assert [r.name for r in reports] == [name] and store.list() == [name] and store.partials() == []
    again = store.load(name)
    assert len(again) == 99 and again.complete and again.report.ok


def test_corrupted_middle_record_is_skipped_and_the_rest_kept(tmp_path):
    store = DatasetStore(tmp_path)
    name, t, _, _ = _record(store)
    path = tmp_path / (name + ".sbd")
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # a bit flip inside one frame record
    path.write_bytes(bytes(data))
    ds = store.load(name)
    assert len(ds) == 99 and ds.complete and ds.report.dropped_records == 1
    assert set(ds.t.tolist()) < set(t.tolist())


def test_damaged_files_never_crash_the_load(tmp_path):
    store = DatasetStore(tmp_path)
    name, *_ = _record(store, n=30)
    path = tmp_path / (name + ".sbd")
    for cut in (0, 3, len(MAGIC), len(MAGIC) + 5):
        path.write_bytes(path.read_bytes()[:cut] if cut else b"")
        with pytest.raises(DatasetError, match="unreadable"):
            store.load(name)
    datasets, reports = store.load_all()
    assert datasets == [] and reports[0].problems
    with pytest.raises(DatasetError, match="unknown"):
        store.load("nope")


def test_empty_recording_leaves_nothing(tmp_path):
    store = DatasetStore(tmp_path)
    w = store.create(NOW, "planar", 40.0)
    assert w.commit(NOW) is None
    assert list(tmp_path.iterdir()) == []


def test_flush_by_the_callers_clock(tmp_path):
    store = DatasetStore(tmp_path)
    w = store.create(NOW, "planar", 40.0)
    w.append(NOW, (0, 0, 0), (1, 0, 0))
    assert not w.maybe_flush(NOW + 0.5)
    assert w.maybe_flush(NOW + 1.0)
    size = (tmp_path / (w.name + ".sbd.partial")).stat().st_size
    assert size > len(MAGIC)  # on disk, not in a buffer
    w.close()


def test_weights_saved_atomically_and_validated(tmp_path):
    store = DatasetStore(tmp_path)
    name, *_ = _record(store)
    w = np.linspace(0.5, 2.0, 100)
    store.save_weights(name, w)
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temp file left
    np.testing.assert_array_equal(store.load(name).weights, w)
    (tmp_path / (name + ".weights")).write_bytes(b"\x00garbage")
    ds = store.load(name)
    assert ds.weights is None and any("weights" in p for p in ds.report.problems)
    with pytest.raises(DatasetError, match="weights"):
        store.save_weights(name, np.zeros(100))


def test_reset_moves_aside_and_restore_brings_back(tmp_path):
    store = DatasetStore(tmp_path)
    a, *_ = _record(store, seed=1, now=NOW)
    b, *_ = _record(store, seed=2, now=NOW + 100)
    store.save_weights(a, np.full(100, 1.3))
    folder = store.reset(NOW + 200)
    assert store.list() == [] and folder is not None
    assert store.trash() == [{"folder": folder, "names": [a, b]}]
    assert store.restore(a) == a
    assert store.list() == [a]
    np.testing.assert_array_equal(store.load(a).weights, np.full(100, 1.3))
    with pytest.raises(DatasetError, match="exists"):
        store.restore(a)
    gone = store.remove(a, NOW + 300)
    assert store.list() == [] and {"folder": gone, "names": [a]} in store.trash()
    assert store.restore(b, folder) == b and store.list() == [b]
    with pytest.raises(DatasetError, match="not in the trash"):
        store.restore("20000101-000000-000")
    assert store.reset(NOW + 400) is not None and store.reset(NOW + 401) is None  # nothing left to move


def test_export_import_round_trip(tmp_path):
    store = DatasetStore(tmp_path)
    name, *_ = _record(store)
    store.save_weights(name, np.linspace(1, 2, 100))
    exported = store.export(name)
    wire = msgpack.unpackb(msgpack.packb(exported, use_bin_type=True), raw=False)
    other = DatasetStore(tmp_path / "other")
    new = other.import_(wire, NOW + 5)
    assert new != name or other.dir != store.dir
    a, b = store.load(name), other.load(new)
    for field in ("t", "leader", "follower", "weights"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert a.actions == b.actions and b.meta["imported_from"] == name
    again = store.import_(wire, NOW)  # importing into the same store gives a new name
    assert again != name and len(store.list()) == 2


@pytest.mark.parametrize("path,value,field", [
    (("format",), "zip", "format"),
    (("features",), "wheels", "features"),
    (("rate",), -1.0, "rate"),
    (("frames", "t"), [0.0, float("nan")], "frames.t"),
    (("frames", "leader"), [[0, 0, 0]], "frames.leader"),
    (("frames", "actions"), [[999, ["x"]]], "frames.actions"),
    (("weights",), [1.0] * 3, "weights"),
])
def test_import_rejects_bad_data_naming_the_field(tmp_path, path, value, field):
    store = DatasetStore(tmp_path)
    name, *_ = _record(store, n=5)
    data = store.export(name)
    target = data
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    with pytest.raises(DatasetError, match=field.replace(".", r"\.")):
        parse_export(data)
    assert store.list() == [name]
    with pytest.raises(DatasetError):
        store.import_(data, NOW)
    assert store.list() == [name]


def test_export_dataset_is_plain_msgpack():
    from services.matcher.datasets import Dataset
    ds = Dataset("x", "planar", 40.0, NOW, np.array([0.0, 0.025]), np.zeros((2, 3)), np.ones((2, 3)),
                 {1: ["sad"]})
    out = export_dataset(ds)
    assert parse_export(msgpack.unpackb(msgpack.packb(out), raw=False)).actions == {1: ["sad"]}


def test_the_mirror_image_of_a_planar_recording_and_none_of_joints():
    poses = np.array([[1.0, 2.0, 0.5], [1.5, 2.5, -3.0]])
    ds = Dataset(name="d", kind="planar", rate=40.0, created=1.0, t=np.array([0.0, 0.025]), leader=poses,
                 follower=poses + 1.0, actions={1: ["wave"]}, weights=np.array([1.0, 1.3]))
    im = mirrored(ds)
    assert im.name == "d" + MIRROR_SUFFIX and im.kind == "planar" and im.actions == {1: ["wave"]}
    np.testing.assert_array_equal(im.leader, [[1.0, -2.0, -0.5], [1.5, -2.5, 3.0]])
    np.testing.assert_array_equal(im.follower[:, 1:], -(poses[:, 1:] + 1.0))
    np.testing.assert_array_equal(im.weights, ds.weights)
    im.weights[0] = 5.0
    im.actions[1].append("x")
    assert ds.weights[0] == 1.0 and ds.actions == {1: ["wave"]}  # copies: the recording is untouched
    joints = Dataset(name="j", kind="joints", rate=40.0, created=1.0, t=np.zeros(1), leader=np.zeros((1, 2)),
                     follower=np.zeros((1, 2)))
    with pytest.raises(DatasetError, match="dataset j: only planar"):
        mirrored(joints)
