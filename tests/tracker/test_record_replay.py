"""`sbd record` → MCAP → `sbd run tracker --source replay`: the file layout, crash safety, the replay clock, the
files of before Foxglove (version 1, msgpack) read and replayed as the new ones, and the round trip over Zenoh
reproducing every message (same keys, same payloads except t, same order, same timing)."""
import math
import re
import shutil
import signal
import time
from pathlib import Path

import msgpack
import pytest
import zenoh

from common import messages
from common.bus import ENCODING, QOS, Bus, BusConfig
from common.config import ConfigError, parse
from common.keys import parse_key
from sbd.record import SessionWriter
from services.tracker.replay import ReplayOptions, ReplayTracker
from services.tracker.session_file import ReplayClock, SessionFileError, read_metadata, read_session
from support import Collector, free_port, peer_bus, wait_for, wait_status

V1 = Path(__file__).parent / "fixtures" / "v1.mcap"  # written by the msgpack recorder of before Foxglove (version 1)

TRACKER_CHANNELS = ("pose", "joints", "points")
BAD = b"\xc1"  # not MessagePack: recorded as received, never replayed


def pack(msg):
    return msgpack.packb(msg, use_bin_type=True)


# -- the file ---------------------------------------------------------------------------------------------------
def test_writer_and_reader_round_trip(tmp_path):
    path = tmp_path / "s.mcap"
    w = SessionWriter(path, "lab1")
    sent = [("sbd/lab1/pose/person", {"t": 100.0 + k, "x": k, "y": 0.0, "theta": 0.0}) for k in range(3)]
    sent.insert(1, ("sbd/lab1/mode", {"t": 100.5, "mode": "record"}))
    sent.append(("sbd/lab1/pose/person", "not a map"))
    for k, (key, msg) in enumerate(sent):
        w.write(key, pack(msg), 200.0 + k)
    w.close()
    got = list(read_session(path))
    assert [(r.key, msgpack.unpackb(r.data)) for r in got] == sent
    assert [r.received for r in got] == pytest.approx([200.0 + k for k in range(len(sent))])
    assert [r.published for r in got][:4] == pytest.approx([100.0, 100.5, 101.0, 102.0])
    assert got[-1].published == pytest.approx(got[-1].received)  # no t: the receive time
    assert read_metadata(path)["session"] == "lab1" and read_metadata(path)["version"] == "2"
    assert dict(w.counts) == {"sbd/lab1/pose/person": 4, "sbd/lab1/mode": 1}
    # the standard reader reads it too: one JSON-schema'd channel per key, the invalid one apart, Foxglove's beside
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    channels = {c.topic: (c.message_encoding, summary.schemas[c.schema_id].name) for c in summary.channels.values()}
    assert channels["sbd/lab1/pose/person"] == ("json", "sbd.pose") and channels["sbd/lab1/mode"] == ("json", "sbd.mode")
    assert channels["/sbd/invalid"] == ("json", "sbd.invalid")
    assert channels["/pose/person"] == ("protobuf", "foxglove.PoseInFrame")
    by_topic = {c.topic: summary.statistics.channel_message_counts[i] for i, c in summary.channels.items()}
    assert by_topic["sbd/lab1/pose/person"] == 3 and by_topic["/sbd/invalid"] == 1 and by_topic["/pose/person"] == 3


def test_a_crashed_recording_reads_up_to_its_last_flush(tmp_path):
    path = tmp_path / "s.mcap"
    w = SessionWriter(path, "default")
    for k in range(5):
        w.write("sbd/default/pose/a", pack({"t": float(k), "x": 0.0, "y": 0.0, "theta": 0.0}), float(k))
    w.flush()
    assert w.flushed == 5
    for k in range(5, 8):
        w.write("sbd/default/pose/a", pack({"t": float(k), "x": 0.0, "y": 0.0, "theta": 0.0}), float(k))
    crashed = tmp_path / "crashed.mcap"
    shutil.copy(path, crashed)  # what the disk holds if the process dies now: no footer, no summary
    assert len(list(read_session(crashed))) == 5
    w.flush()
    before = path.stat().st_size
    w.write("sbd/default/pose/a", pack({"t": 9.0, "x": 0.0, "y": 0.0, "theta": 0.0}), 9.0)
    w.flush()
    data = path.read_bytes()
    (tmp_path / "cut.mcap").write_bytes(data[:(before + len(data)) // 2])  # the last chunk cut short
    assert [r.received for r in read_session(tmp_path / "cut.mcap")] == [float(k) for k in range(8)]
    w.close()
    assert len(list(read_session(path))) == 9
    (tmp_path / "junk.mcap").write_bytes(b"not mcap at all")
    with pytest.raises(SessionFileError, match="not an MCAP"):
        list(read_session(tmp_path / "junk.mcap"))
    with pytest.raises(SessionFileError, match="not found"):
        list(read_session(tmp_path / "missing.mcap"))


def test_replay_entity_and_entities_choose_the_ids(tmp_path):
    """``--entity E`` as every tracker source takes it; with ``--entities`` it is one more id. Channels without ids
    (mode) always pass."""
    path = tmp_path / "s.mcap"
    w = SessionWriter(path, "lab1")
    for k, key in enumerate(["sbd/lab1/pose/person", "sbd/lab1/pose/robot1", "sbd/lab1/pose/cat", "sbd/lab1/mode",
                             "sbd/lab1/pixels/demo"]):
        msg = {"t": 1.0, "mode": "play"} if key.endswith("mode") else {"t": 1.0, "x": 0, "y": 0, "theta": 0}
        w.write(key, pack(msg), 200.0 + k)
    w.close()
    base = ["--file", str(path), "--channels", "pose,mode,pixels"]
    assert ReplayTracker(parse(ReplayOptions, base + ["--entity", "person"])).keys == [("pose", ("person",)),
                                                                                         ("mode", ())]
    chosen = ReplayTracker(parse(ReplayOptions, base + ["--entity", "cat", "--entities", "person"])).keys
    assert chosen == [("pose", ("person",)), ("pose", ("cat",)), ("mode", ())]
    assert len(ReplayTracker(parse(ReplayOptions, base)).keys) == 5
    assert "pixels" in parse(ReplayOptions, ["--file", str(path)]).channels  # a trackers' channel by default
    with pytest.raises(ConfigError, match="option .entity.: invalid id"):
        parse(ReplayOptions, base + ["--entity", "Bad!"])


def v1_as_v2(path):
    """The version 1 file's messages written again by today's recorder (same keys, bytes, receive times)."""
    w = SessionWriter(path, "lab1")
    for rec in read_session(V1):
        w.write(rec.key, rec.data, rec.received)
    w.close()
    return path


def test_version_1_and_version_2_files_read_back_alike(tmp_path):
    """A file of the msgpack recorder (before Foxglove) and the same session written today give the replay the
    same messages: keys, receive times, payloads (the invalid one byte for byte)."""
    old = list(read_session(V1))
    new = list(read_session(v1_as_v2(tmp_path / "v2.mcap")))
    assert read_metadata(V1)["session"] == "lab1" and "version" in read_metadata(V1)
    assert len(old) == 77 and sum(r.data == BAD for r in old) == 1
    assert [(r.key, r.received) for r in new] == [(r.key, r.received) for r in old]
    assert [r.data if r.data == BAD else msgpack.unpackb(r.data) for r in new] == \
        [r.data if r.data == BAD else msgpack.unpackb(r.data) for r in old]
    assert [r.published for r in new] == pytest.approx([r.published for r in old])


@pytest.mark.parametrize("version", [1, 2])
def test_replay_of_either_version_over_zenoh(version, serve, tmp_path):
    """``--source replay`` on a version 1 file and on the same session in version 2: every tracker message sent,
    the invalid one skipped, in order, with its payload."""
    path = V1 if version == 1 else v1_as_v2(tmp_path / "v2.mcap")
    served = serve(ReplayTracker(parse(ReplayOptions, ["--file", str(path), "--wait", "10", "--keep-time"])))
    bus = peer_bus([served.endpoint])
    try:
        got = Collector()
        bus.subscribe("pose", got, "*")
        bus.subscribe("joints", got, "*")
        expected = [(r.key.replace("lab1", "default"), msgpack.unpackb(r.data)) for r in read_session(V1)
                    if r.key.split("/")[2] in TRACKER_CHANNELS and r.data != BAD]
        status = wait_for(lambda: (s := wait_status(bus, "tracker", "replay")) and s["done"] and s, 15, "the replay")
        assert status["sent"] == len(expected) == 74 and status["skipped"] == 1
        # pose/joints go on DROP streams, which Zenoh thins on a loaded machine (87% arrived at load 10 on 2 cores):
        # the replay's own count above says it sent them all; what arrives must be the recorded messages in order
        got.wait(2 * len(expected) // 3, 10)
        received = [(key, msg) for _, key, msg in got.items]
        assert all(item in expected for item in received)
        per_key = by_key(received)
        for key, msgs in by_key(expected).items():  # each key's messages in their recorded order
            assert per_key.get(key, []) == [m for m in msgs if (key, m) in received]
    finally:
        bus.close()


def test_replay_clock():
    c = ReplayClock(first=1000.0, start=50.0, wall_start=2000.0, speed=2.0)
    assert c.due(1000.0) == 50.0 and c.due(1004.0) == 52.0
    assert c.rewrite(999.9) == pytest.approx(1999.95)  # captured 0.1 s before it was received: still 0.05 s before
    assert ReplayClock(1000.0, 0.0, 2000.0, keep_time=True).rewrite(999.9) == 999.9


# -- over Zenoh -------------------------------------------------------------------------------------------------
@pytest.fixture
def session():
    """A bus listening on a free port (the services connect to it), closed after the test."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = Bus(BusConfig(listen=[endpoint]))
    yield bus, endpoint
    bus.close()


class Raw:
    """Every publication on ``sbd/default/**`` as (receive time, key, decoded map)."""

    def __init__(self, bus):
        self.items = []
        bus.session.declare_subscriber(bus.keys.everything(), self.on_sample)

    def on_sample(self, sample):
        self.items.append((time.time(), str(sample.key_expr), msgpack.unpackb(sample.payload.to_bytes())))


def put_block(bus, channel, ids, msg):
    """Publish a map (or raw bytes) with BLOCK at the channel's usual priority: it arrives even under load."""
    key = bus.keys.channel_key(channel, *ids)
    data = msg if isinstance(msg, bytes) else messages.encode(channel, msg)
    bus.session.put(key, data, encoding=ENCODING, congestion_control=zenoh.CongestionControl.BLOCK,
                    priority=QOS[channel]["priority"])
    return key


def play_script(bus):
    """Publish a small session, one message every 4 ms: poses, joints, points, mode and state, plus one invalid
    pose. Returns [(key, payload map or raw bytes)] in the order sent. The test publishes with BLOCK (each channel
    at its usual priority) so that every message reaches the recorder even on a loaded machine."""
    probe = bus.publisher("pose", "person")
    wait_for(lambda: probe.matched, 10, "the recorder subscribed")
    sent = []

    def put(channel, ids, msg):
        key = put_block(bus, channel, ids, msg)
        sent.append((key, msg if isinstance(msg, bytes) else messages.validate(channel, dict(msg))))
        time.sleep(0.004)  # the session's own timing, which the replay must reproduce

    for k in range(40):
        t = time.time()
        if k in (0, 20):
            put("mode", (), {"t": t, "mode": "record" if k == 0 else "play"})
        put("pose", ("person",), {"t": t - 0.03, "x": 0.1 * k, "y": -0.05 * k, "theta": 0.01 * k, "extra": "kept"})
        if k % 2 == 0:
            put("pose", ("robot1",), {"t": t - 0.02, "x": 1.0, "y": 0.02 * k, "theta": math.pi / 2})
        if k % 3 == 0:
            put("joints", ("robot1",), {"t": t, "name": ["a", "b"], "position": [0.1 * k, -0.1 * k]})
        if k % 4 == 0:
            put("points", ("demo",), {"t": t, "points": {"wrist": [float(k), 2.0 * k, 0.0], "head": [1.0, 2.0, 0.0]}})
        if k == 10:
            put("state", ("robot1",), {"t": t, "ok": True, "battery": 0.9})
        if k == 5:
            put("pose", ("person",), BAD)
    return sent


def by_key(items):
    """{key: [payload, ...]} in order: messages of one key keep their order end to end."""
    out = {}
    for key, msg in items:
        out.setdefault(key, []).append(msg)
    return out


def streams(items):
    """The pose/joints/points messages: one Zenoh priority, so their order across keys is kept too (mode and
    state travel at other priorities and may pass them)."""
    return [item for item in items if item[0].split("/")[2] in TRACKER_CHANNELS]


def align(got, expected, keep_time=False):
    """Pair each replayed message ``(receive time, key, map)`` with its recorded original ``(Recorded, map)``.
    The replayed ones must be the recorded ones in the same order (payloads equal but for t, or with t too), with
    at most a few missing: the replay publishes pose/joints/points on common/bus.py's DROP streams, which Zenoh
    may thin under load (the replay's own count, checked apart, says it sent them all)."""
    pairs, j = [], 0
    strip = (lambda m: m) if keep_time else (lambda m: {k: v for k, v in m.items() if k != "t"})
    for item in got:
        _, key, msg = item
        while j < len(expected) and (expected[j][0].key != key or strip(expected[j][1]) != strip(msg)):
            j += 1
        assert j < len(expected), f"replayed {key} {msg}: not the next recorded message"
        pairs.append((item, expected[j]))
        j += 1
    assert len(pairs) >= 0.9 * len(expected), f"{len(pairs)} of {len(expected)} replayed messages arrived"
    return pairs


def lags(pairs, speed=1.0):
    """|replayed − recorded timing| of each pair, s, sorted: each receive time against its recorded receive time
    scaled by ``speed``, less the median offset between the two clocks."""
    offsets = [g - r.received / speed for (g, _, _), (r, _) in pairs]
    middle = sorted(offsets)[len(offsets) // 2]
    return sorted(abs(o - middle) for o in offsets)


def check_timing(pairs, speed=1.0):
    """Typically within 10 ms of the recording; 0.1 s at worst (a loaded machine delays single messages)."""
    lag = lags(pairs, speed)
    assert lag[len(lag) // 2] < 0.01 and lag[-1] < 0.1, f"median {lag[len(lag) // 2]:.4f} s, worst {lag[-1]:.4f} s"
    return lag


@pytest.mark.slow
def test_record_then_replay_reproduces_every_message(spawn, session, tmp_path):
    bus, endpoint = session
    path = tmp_path / "session.mcap"
    recorder = spawn("record", "--connect", endpoint, "--out", str(path))
    wait_status(bus, "record", "record")
    sent = play_script(bus)
    wait_for(lambda: wait_status(bus, "record", "record")["messages"] == len(sent), 10, "everything recorded")
    recorder.signal(signal.SIGTERM)
    assert recorder.wait(10) == 0
    output = recorder.output()
    assert re.search(r"^sbd/default/pose/person +41$", output, re.M), output
    assert re.search(r"^sbd/default/mode +2$", output, re.M) and f"{len(sent)} messages on 6 keys" in output

    recorded = list(read_session(path))
    decoded = [(r.key, r.data if r.data == BAD else messages.decode(parse_key(r.key).channel, r.data))
               for r in recorded]
    assert by_key(decoded) == by_key(sent)
    assert streams(decoded) == streams(sent)
    assert all(b.received >= a.received for a, b in zip(recorded, recorded[1:]))

    # the trackers' channels, in real time, t shifted to now
    raw = Raw(bus)
    replay, _ = spawn.service("tracker", "--source", "replay", "--file", str(path), "--wait", "10",
                              "--connect", endpoint)
    status = wait_for(lambda: (s := wait_status(bus, "tracker", "replay")) and s["done"] and s, 15, "the replay")
    expected = [(r, msgpack.unpackb(r.data)) for r in recorded
                if r.key.split("/")[2] in TRACKER_CHANNELS and r.data != BAD]
    assert status["sent"] == len(expected) and status["skipped"] == 1 and status["recorded_session"] == "default"
    settle(raw, len(expected))
    pairs = align(raw.items, expected)
    for (received, _, msg), _ in pairs:
        assert abs(msg["t"] - received) < 0.1  # shifted to now
    # t keeps its distance from the receive time (a tracker's capture latency)
    shifts = [msg["t"] - original["t"] for (_, _, msg), (_, original) in pairs]
    assert max(shifts) - min(shifts) < 1e-6
    lag = check_timing(pairs)
    print(f"replay: {len(pairs)} of {len(expected)} messages arrived, timing off by {lag[len(lag) // 2] * 1000:.1f} ms "
          f"(median), {lag[-1] * 1000:.1f} ms (worst)")
    replay.stop()

    # keep-time, twice as fast, one entity, and a channel besides the trackers'
    raw.items.clear()
    spawn.service("tracker", "--source", "replay", "--file", str(path), "--wait", "10", "--keep-time",
                  "--speed", "2", "--entities", "person", "--channels", "pose,mode", "--id", "fast",
                  "--connect", endpoint)
    status = wait_for(lambda: (s := wait_status(bus, "tracker", "fast")) and s["done"] and s, 15, "the second replay")
    for key in ("sbd/default/pose/person", "sbd/default/mode"):
        expected = [(r, msgpack.unpackb(r.data)) for r in recorded if r.key == key and r.data != BAD]
        settle(raw, status["sent"])
        pairs = align([g for g in raw.items if g[1] == key], expected, keep_time=True)
        if key.endswith("person"):
            check_timing(pairs, speed=2.0)
    assert {k for _, k, _ in raw.items} == {"sbd/default/pose/person", "sbd/default/mode"}


def settle(raw, expected, timeout=1.0):
    """Wait (up to ``timeout``) until ``expected`` messages have arrived."""
    try:
        wait_for(lambda: len(raw.items) >= expected, timeout, f"{expected} messages")
    except AssertionError:
        pass


@pytest.mark.slow
def test_a_killed_recorder_keeps_what_it_flushed(spawn, session, tmp_path):
    bus, endpoint = session
    path = tmp_path / "crash.mcap"
    recorder = spawn("record", "--connect", endpoint, "--out", str(path), "--flush-interval", "0.2")
    wait_status(bus, "record", "record")
    probe = bus.publisher("pose", "person")
    wait_for(lambda: probe.matched, 10, "the recorder subscribed")
    for k in range(10):
        put_block(bus, "pose", ("person",), {"t": time.time(), "x": float(k), "y": 0.0, "theta": 0.0})
    wait_for(lambda: wait_status(bus, "record", "record")["flushed"] == 10, 10, "flushed to the disk")
    recorder.proc.kill()
    recorder.wait(5)
    assert [msgpack.unpackb(r.data)["x"] for r in read_session(path)] == [float(k) for k in range(10)]
