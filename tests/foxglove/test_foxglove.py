"""What Foxglove gets from a session: JSON Schemas derived from common/messages.py, a recorded file read back
with the `mcap` reader and every message decoded by its schema (JSON Schema or Foxglove's protobuf), and the
live bridge `sbd run foxglove` streaming poses to a WebSocket client speaking the Foxglove protocol."""
import base64
import json
import math
import struct
import time

import jsonschema
import msgpack
import pytest
from mcap.reader import make_reader
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory
from websockets.sync.client import connect

from common import messages
from common.config import ConfigError, parse
from sbd.record import SessionWriter
from services.dashboard import foxglove as fx
from services.dashboard.foxglove_service import FoxgloveBridge, FoxgloveOptions
from support import peer_bus, wait_for, wait_status

# One valid message of every channel of common/messages.py (the test below fails when a channel has none).
T = {"t": 1000.0}
SAMPLES = {
    "pose": {**T, "x": 1.0, "y": -0.5, "theta": math.pi / 2},
    "joints": {**T, "name": ["a", "b"], "position": [0.1, 0.2], "velocity": [0.0, 1.0]},
    "points": {**T, "points": {"wrist": [0.1, 0.2, 1.0]}},
    "pixels": {**T, "points": {"wrist": [320.0, 240.0, 0.0]}},
    "mode": {**T, "mode": "record"},
    "ui/event": {**T, "event": "action", "action": "happy"},
    "target": {**T, "kind": "planar", "leader": "person", "rel": [1.0, 0.0, 0.0], "delta": [0.0, 0.0, 0.0],
               "dt": 0.025, "dataset": "d1", "frame": 3.0, "cost": 0.5},
    "cmd": {**T, "kind": "drive", "v": 0.2, "omega": -0.1},
    "action": {**T, "action": "happy"},
    "state": {**T, "ok": True, "battery": 0.9},
    "hand": {**T, "position": [0.1, 0.2, 0.3], "closed": False, "side": "left"},
    "touch": {**T, "sensor": "head", "pressed": True},
    "ui/command": {**T, "command": "record", "source": "typed"},
    "program": {**T, "mode": "edit", "program": None, "version": 1.0, "playing": False, "progress": 0.0},
    "device/button": {**T, "button": "training", "pressed": True},
    "device/led": {**T, "led": "training", "state": "blink", "period": 0.5},
}
IDS = {"pose": "person", "joints": "robot1", "points": "demo", "pixels": "demo", "target": "robot1",
       "cmd": "robot1", "action": "robot1", "state": "robot1", "hand": "demo", "touch": "op3", "program": "arm1",
       "device/button": "box", "device/led": "box"}


def key_of(channel, session="lab1"):
    if channel.startswith("device/"):
        return f"sbd/{session}/device/{IDS[channel]}/{channel.split('/')[1]}"
    return f"sbd/{session}/{channel}" + (f"/{IDS[channel]}" if channel in IDS else "")


# -- the JSON schemas ---------------------------------------------------------------------------------------------
def foxglove_fields(schema, path=""):
    """The fields Foxglove's JSON Schema reader (its mcap-support ``parseJsonSchema``) gives a topic, by the same
    rules: an object needs ``"type": "object"`` and ``properties``; each field a ``type`` among boolean, string
    (``contentEncoding`` only base64), number, integer, object, array of those but arrays; ``oneOf`` only of
    number constants. Anything else makes the reader refuse the topic: ``AssertionError`` here, naming the field."""
    assert schema.get("type") == "object", f"{path or 'root'}: type {schema.get('type')!r}"
    fields = []
    for name, field in schema["properties"].items():
        where = f"{path}{name}"
        if "oneOf" in field:
            assert all(isinstance(a.get("const"), (int, float)) for a in field["oneOf"]), f"{where}: oneOf"
            fields.append(where)
            continue
        kind = field.get("type")
        if kind == "string":
            assert field.get("contentEncoding") in (None, "base64"), where
        elif kind == "object":
            fields += foxglove_fields(field, where + ".")
        elif kind == "array":
            item = field["items"].get("type")
            assert item in ("boolean", "string", "number", "integer", "object"), f"{where}: items {item!r}"
            if item == "object":
                fields += foxglove_fields(field["items"], where + "[].")
        else:
            assert kind in ("boolean", "number", "integer"), f"{where}: type {kind!r}"
        fields.append(where)
    return fields


def test_every_channel_has_a_json_schema_that_agrees_with_its_validator():
    assert set(SAMPLES) == set(messages.SCHEMAS), "a channel of common/messages.py without a sample here"
    for channel, sample in SAMPLES.items():
        schema = fx.json_schema(channel)
        jsonschema.Draft202012Validator.check_schema(schema)
        assert schema["title"] == fx.schema_name(channel)
        shown = foxglove_fields(schema)  # Foxglove reads it (a refused schema hides the whole topic)
        assert "t" in shown and len(shown) >= len(sample) - 2, (channel, shown)
        check = jsonschema.Draft202012Validator(schema)
        assert check.is_valid(messages.validate(channel, dict(sample))), channel
        for field in (messages.SCHEMAS[channel].kinds[sample["kind"]] if "kind" in sample
                      else messages.SCHEMAS[channel]).required:
            missing = {k: v for k, v in sample.items() if k != field}  # what the validator drops, the schema refuses
            with pytest.raises(messages.MessageError):
                messages.validate(channel, dict(missing))
            assert not check.is_valid(missing), f"{channel} without {field}"
    pose = jsonschema.Draft202012Validator(fx.json_schema("pose"))
    assert not pose.is_valid({**SAMPLES["pose"], "x": "1"})
    mode = jsonschema.Draft202012Validator(fx.json_schema("mode"))
    assert not mode.is_valid({**SAMPLES["mode"], "mode": "dance"})
    assert fx.json_schema("mode")["properties"]["mode"]["enum"] == list(messages.MODES)
    assert set(foxglove_fields(fx.json_schema("pose"))) == {"t", "x", "y", "theta"}
    assert "points" in foxglove_fields(fx.json_schema("points"))  # a map of named points: an object to Foxglove
    assert foxglove_fields(fx.INVALID_JSON_SCHEMA) == ["key", "reason", "payload"]
    program = jsonschema.Draft202012Validator(fx.json_schema("program"))  # nullable: exact in allOf only
    assert program.is_valid(SAMPLES["program"]) and program.is_valid({**SAMPLES["program"], "program": "wave"})
    assert not program.is_valid({**SAMPLES["program"], "program": 3})
    hand = jsonschema.Draft202012Validator(fx.json_schema("hand"))  # landmarks: arrays of arrays, exact in allOf
    assert hand.is_valid({**SAMPLES["hand"], "landmarks": [[0.0, 0.0, 0.0]]})
    assert not hand.is_valid({**SAMPLES["hand"], "landmarks": [[0.0, 0.0]]})
    target = jsonschema.Draft202012Validator(fx.json_schema("target"))
    assert not target.is_valid({**T, "kind": "effector", "position": [0.0, 0.0]})  # an effector's is 3 numbers
    assert target.is_valid({**T, "kind": "effector", "position": [0.0, 0.0, 0.1]})
    cmd = jsonschema.Draft202012Validator(fx.json_schema("cmd"))
    assert not cmd.is_valid({**T, "kind": "drive", "v": 0.2})  # a kind's own required fields
    assert cmd.is_valid({**T, "kind": "stop"})
    with pytest.raises(ValueError, match="no JSON Schema for the field check"):
        fx.check_schema(lambda name, value: value)


# -- the recorded file --------------------------------------------------------------------------------------------
class JsonSchemaDecoder:
    """An `mcap` decoder factory for JSON channels that validates each message against its JSON Schema."""

    def decoder_for(self, message_encoding, schema):
        if message_encoding != "json" or schema is None or schema.encoding != "jsonschema":
            return None
        check = jsonschema.Draft202012Validator(json.loads(schema.data))

        def decode(data):
            msg = json.loads(data)
            check.validate(msg)
            return msg
        return decode


def test_a_recorded_file_decodes_message_by_message_by_its_schemas(tmp_path):
    path = tmp_path / "s.mcap"
    w = SessionWriter(path, "lab1")
    sent = []
    for k in range(30):  # 30 poses of two entities 25 ms apart, and one message of every other channel
        received = 2000.0 + 0.025 * k
        for entity, y in (("person", 0.0), ("robot1", 1.0)):
            msg = {"t": 1000.0 + 0.025 * k, "x": 0.1 * k, "y": y, "theta": 0.05 * k}
            w.write(f"sbd/lab1/pose/{entity}", msgpack.packb(msg), received)
            sent.append((f"sbd/lab1/pose/{entity}", msg))
    for channel, sample in SAMPLES.items():
        if channel != "pose":
            w.write(key_of(channel), msgpack.packb(sample), 2001.0)
            sent.append((key_of(channel), sample))
    w.write("sbd/lab1/pose/person", b"\xc1", 2001.5)  # not MessagePack
    w.write("sbd/lab1/pose/person", msgpack.packb({"t": 1.0, "x": "left"}), 2001.6)  # breaks its schema
    w.close()

    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[JsonSchemaDecoder(), DecoderFactory()])
        decoded = [(channel.topic, schema.name, msg.log_time, value)
                   for schema, channel, msg, value in reader.iter_decoded_messages()]
    with open(path, "rb") as fh:
        stats = make_reader(fh).get_summary().statistics
    assert len(decoded) == stats.message_count  # every message had a schema that decoded it (else: an error)
    topics = {topic: name for topic, name, _, _ in decoded}
    for channel in SAMPLES:
        assert topics[key_of(channel)] == fx.schema_name(channel)
    assert {t: topics[t] for t in ("/pose/person", "/tf", "/joints/robot1", "/arena", "/sbd/invalid")} == {
        "/pose/person": "foxglove.PoseInFrame", "/tf": "foxglove.FrameTransform",
        "/joints/robot1": "foxglove.JointStates", "/arena": "foxglove.SceneUpdate", "/sbd/invalid": "sbd.invalid"}

    # the session's channels: the payloads as sent, in order
    assert [(topic, value) for topic, name, _, value in decoded if topic.startswith("sbd/")] == sent
    # the poses as PoseInFrame and FrameTransform: position, heading, the message's t
    poses = [v for topic, _, _, v in decoded if topic == "/pose/person"]
    assert len(poses) == 30 and poses[7].frame_id == "world"
    assert poses[7].pose.position.x == pytest.approx(0.7) and poses[7].pose.position.y == 0.0
    assert poses[7].pose.orientation.z == pytest.approx(math.sin(0.35 / 2))
    assert poses[7].pose.orientation.w == pytest.approx(math.cos(0.35 / 2))
    assert poses[7].timestamp.seconds + poses[7].timestamp.nanos / 1e9 == pytest.approx(1000.175)
    tf = [v for topic, _, _, v in decoded if topic == "/tf"]
    assert {v.child_frame_id for v in tf} == {"person", "robot1"} and {v.parent_frame_id for v in tf} == {"world"}
    assert [v.translation.y for v in tf if v.child_frame_id == "robot1"] == [1.0] * 30
    joints = next(v for topic, _, _, v in decoded if topic == "/joints/robot1")
    assert [(j.name, j.position, j.velocity) for j in joints.joints] == [("a", 0.1, 0.0), ("b", 0.2, 1.0)]
    # the arena: walls and grid, every entity's marker (in its own frame) and trail (in the world's)
    scenes = [(t, v) for topic, _, t, v in decoded if topic == "/arena"]
    assert 3 <= len(scenes) <= 0.75 / fx.SCENE_STEP_S + 2  # 0.75 s of poses, at most one per SCENE_STEP_S
    assert all(b - a >= fx.SCENE_STEP_S * 1e9 for (a, _), (b, _) in zip(scenes, scenes[1:]))
    last = {e.id: e for e in scenes[-1][1].entities}
    assert set(last) == {"arena", "entity/person", "entity/robot1", "trail/person", "trail/robot1"}
    assert last["entity/robot1"].frame_id == "robot1" and last["entity/robot1"].frame_locked
    trail = last["trail/person"].lines[0].points
    assert len(trail) > 10 and trail[-1].x > trail[0].x  # the person walked along x
    walls = last["arena"].lines[0].points
    assert max(p.x for p in walls) == 3.0 and min(p.y for p in walls) == -3.0  # the 6 m arena
    assert last["entity/person"].arrows[0].color != last["entity/robot1"].arrows[0].color
    # what broke its schema: kept byte for byte, with the reason
    invalid = [v for topic, _, _, v in decoded if topic == "/sbd/invalid"]
    assert [base64.b64decode(v["payload"]) for v in invalid] == [b"\xc1", msgpack.packb({"t": 1.0, "x": "left"})]
    assert "not MessagePack" in invalid[0]["reason"] and "'x'" in invalid[1]["reason"]
    assert {v["key"] for v in invalid} == {"sbd/lab1/pose/person"}


# -- the live bridge ----------------------------------------------------------------------------------------------
class FoxgloveClient:
    """A client of the Foxglove WebSocket protocol: channels as advertised, subscriptions, message data."""

    def __init__(self, ws):
        self.ws = ws
        self.channels = {}   # topic -> advertised channel
        self.server = None
        self.subs = {}       # subscription id -> (topic, decode)

    def receive(self, timeout):
        """One message: a JSON op (kept) or a message data frame, returned as (topic, decoded, log_time)."""
        frame = self.ws.recv(timeout=timeout)
        if isinstance(frame, str):
            op = json.loads(frame)
            if op["op"] == "serverInfo":
                self.server = op
            elif op["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in op["channels"]})
            return None
        opcode, sub, log_time = struct.unpack_from("<BIQ", frame)
        assert opcode == 1, f"binary opcode {opcode}"  # 1: message data
        topic, decode = self.subs[sub]
        return topic, decode(frame[13:]), log_time

    def drain(self, got, seconds):
        """Append what arrives within ``seconds`` to ``got[topic]``."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                item = self.receive(left)
            except TimeoutError:
                return
            if item is not None:
                got[item[0]].append(item[1])

    def wait_channels(self, topics, timeout=10.0):
        deadline = time.monotonic() + timeout
        while not set(topics) <= set(self.channels):
            assert time.monotonic() < deadline, f"advertised: {sorted(self.channels)}"
            self.receive(deadline - time.monotonic())

    def subscribe(self, *topics):
        subs = []
        for topic in topics:
            c = self.channels[topic]
            sub = len(self.subs) + 1
            if c["encoding"] == "protobuf":
                schema = Schema(id=c["id"], name=c["schemaName"], encoding="protobuf",
                                data=base64.b64decode(c["schema"]))
                decode = DecoderFactory().decoder_for("protobuf", schema)
            else:
                assert c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema"
                check = jsonschema.Draft202012Validator(json.loads(c["schema"]))
                decode = lambda data, check=check: (check.validate(msg := json.loads(data)), msg)[1]
            self.subs[sub] = (topic, decode)
            subs.append({"id": sub, "channelId": c["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))


def test_the_bridge_streams_live_poses_to_a_foxglove_client(serve):
    served = serve(FoxgloveBridge(parse(FoxgloveOptions, ["--ws", "127.0.0.1:0"])))
    bus = peer_bus([served.endpoint])
    try:
        status = wait_status(bus, "foxglove", "foxglove")
        assert status["ws"].startswith("ws://127.0.0.1:") and "foxglove-websocket" in status["url"]
        pub = bus.publisher("pose", "person")
        wait_for(lambda: pub.matched, 10, "the bridge subscribed")
        pub.put({"t": time.time(), "x": 0.0, "y": 0.0, "theta": 0.0})  # the first one advertises its channels
        # the SDK's server speaks the protocol under the name foxglove.sdk.v1 (foxglove.websocket.v1's successor)
        with connect(status["ws"], subprotocols=["foxglove.sdk.v1"], proxy=None, open_timeout=5) as ws:
            live_poses(pub, FoxgloveClient(ws))
        assert wait_status(bus, "foxglove", "foxglove")["messages"] >= 6
    finally:
        bus.close()


def live_poses(pub, client):
    """Subscribe to the person's poses, as Foxglove's and as the session's JSON, and get them live."""
    client.wait_channels(["/pose/person", "sbd/default/pose/person", "/tf"])
    assert client.server["name"] == "sbd default"
    client.subscribe("/pose/person", "sbd/default/pose/person")
    got = {"/pose/person": [], "sbd/default/pose/person": []}
    deadline = time.monotonic() + 10
    k = 0
    while min(len(v) for v in got.values()) < 5:  # live: poses published while the client listens
        assert time.monotonic() < deadline, {t: len(v) for t, v in got.items()}
        k += 1
        pub.put({"t": time.time(), "x": 0.1 * k, "y": 1.0, "theta": 0.5})
        client.drain(got, 0.05)
    sent = {round(0.1 * i, 6) for i in range(1, k + 1)}
    assert {round(m.pose.position.x, 6) for m in got["/pose/person"]} <= sent
    assert all(m.pose.position.y == 1.0 and m.frame_id == "world" for m in got["/pose/person"])
    assert all(m.pose.orientation.z == pytest.approx(math.sin(0.25)) for m in got["/pose/person"])
    assert {round(m["x"], 6) for m in got["sbd/default/pose/person"]} <= sent


def test_the_bridge_option_ws_is_checked():
    with pytest.raises(ConfigError, match="option 'ws'"):
        parse(FoxgloveOptions, ["--ws", "8765"])
