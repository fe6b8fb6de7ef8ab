import math

import msgpack
import pytest

from common import messages
from common.messages import MessageError, decode, encode

VALID = {
    "pose": {"t": 1.0, "x": 1, "y": 2.5, "theta": -0.3},
    "joints": {"t": 1.0, "name": ["a", "b"], "position": [0.1, 0.2], "velocity": [0, 0]},
    "points": {"t": 1.0, "points": {"head": [0, 0, 1.7], "wrist": [0.3, 0.1, 1.2]}},
    "pixels": {"t": 1.0, "points": {"head": [320.5, 80.0, 0.0]}},
    "mode": {"t": 1.0, "mode": "record"},
    "ui/event": {"t": 1.0, "event": "action", "action": "happy"},
    "target": {"t": 1.0, "kind": "planar", "leader": "person", "rel": [1, 0, 0], "delta": [0.01, 0, 0.0],
               "dt": 0.025, "dataset": "d1", "frame": 12, "cost": 0.5},
    "cmd": {"t": 1.0, "kind": "drive", "v": 0.2, "omega": -0.1},
    "action": {"t": 1.0, "action": "sad"},
    "state": {"t": 1.0, "ok": True, "battery": 0.9},
    "device/button": {"t": 1.0, "button": "training", "pressed": True},
    "device/led": {"t": 1.0, "led": "training", "state": "blink", "period": 0.5},
}


@pytest.mark.parametrize("channel", sorted(VALID))
def test_valid_round_trip(channel):
    data = encode(channel, VALID[channel])
    assert decode(channel, data) == decode(channel, encode(channel, decode(channel, data)))
    assert set(decode(channel, data)) == set(VALID[channel])


def test_numbers_are_normalised_to_float():
    msg = decode("pose", msgpack.packb({"t": 1, "x": 1, "y": 2, "theta": 0}))
    assert all(type(msg[k]) is float for k in "txy")


def test_unknown_fields_are_ignored():
    msg = decode("mode", msgpack.packb({"t": 1.0, "mode": "play", "future": [1, 2]}))
    assert msg["mode"] == "play"


def test_other_variants():
    decode("target", encode("target", {"t": 1.0, "kind": "joints", "name": ["a"], "position": [0.0],
                                       "delta": [0.1], "dt": 0.025, "dataset": "d", "frame": 3, "cost": 1}))
    decode("cmd", encode("cmd", {"t": 1.0, "kind": "stop"}))
    decode("cmd", encode("cmd", {"t": 1.0, "kind": "joints", "name": ["a"], "position": [0.0],
                                 "velocity": [1.0]}))
    decode("ui/event", encode("ui/event", {"t": 1.0, "event": "undo"}))


def broken(channel, **changes):
    msg = dict(VALID[channel])
    for k, v in changes.items():
        if v is KeyError:
            msg.pop(k)
        else:
            msg[k] = v
    return msgpack.packb(msg)


@pytest.mark.parametrize("channel,changes,field", [
    ("pose", {"x": KeyError}, "x"),                              # missing field
    ("pose", {"t": KeyError}, "t"),
    ("pose", {"x": "1"}, "x"),                                   # wrong type
    ("pose", {"x": True}, "x"),                                  # a bool is not a number
    ("pose", {"theta": math.nan}, "theta"),                      # non-finite
    ("pose", {"y": math.inf}, "y"),
    ("joints", {"position": [0.1]}, "position"),                 # mismatched lengths
    ("joints", {"velocity": [0.0]}, "velocity"),
    ("joints", {"name": ["a", 2]}, "name"),
    ("joints", {"position": [0.1, math.nan]}, "position"),
    ("points", {"points": {"head": [0, 0]}}, "points.head"),
    ("mode", {"mode": "dance"}, "mode"),                         # unknown enum value
    ("ui/event", {"event": "explode"}, "event"),
    ("ui/event", {"action": KeyError}, "action"),
    ("target", {"kind": "teleport"}, "kind"),
    ("target", {"rel": [1, 2]}, "rel"),
    ("target", {"dt": 0}, "dt"),
    ("cmd", {"kind": KeyError}, "kind"),
    ("cmd", {"v": None}, "v"),
    ("state", {"ok": 1}, "ok"),
    ("device/led", {"state": "dim"}, "state"),
    ("device/led", {"period": -1}, "period"),
])
def test_invalid_messages_name_the_field(channel, changes, field):
    with pytest.raises(MessageError) as info:
        decode(channel, broken(channel, **changes))
    assert info.value.field == field
    assert repr(field) in str(info.value)


@pytest.mark.parametrize("data", [b"", b"\xc1", b"\x93\x01\x02", b"\x81\xa1t", msgpack.packb([1, 2]),
                                  msgpack.packb("str"), bytes(range(256))])
def test_garbage_is_one_typed_error(data):
    with pytest.raises(MessageError) as info:
        decode("pose", data)
    assert info.value.field == "<payload>"


def test_over_64_kib_is_rejected_before_decoding():
    big = msgpack.packb({"t": 1.0, "x": 0, "y": 0, "theta": 0, "pad": "x" * 70000})
    with pytest.raises(MessageError, match="64 KiB"):
        decode("pose", big)
    with pytest.raises(MessageError, match="64 KiB"):
        encode("pose", {"t": 1.0, "x": 0, "y": 0, "theta": 0, "pad": "x" * 70000})


def test_encode_refuses_what_decode_would_drop():
    with pytest.raises(MessageError):
        encode("cmd", {"t": 1.0, "kind": "drive", "v": math.nan, "omega": 0})


def test_every_channel_with_a_payload_has_a_schema():
    from common.keys import CHANNEL_IDS
    assert set(CHANNEL_IDS) - {"srv", "alive"} == set(messages.SCHEMAS)


def test_a_target_may_leave_its_cost_out_but_a_given_cost_is_a_number():
    target = dict(VALID["target"])
    del target["cost"]
    assert "cost" not in decode("target", encode("target", target))
    with pytest.raises(MessageError) as info:
        decode("target", msgpack.packb({**target, "cost": None}))
    assert info.value.field == "cost"


# -- version 1.1 (arms, humanoids, hands, touch, commands, programs) --------------------------------------------

V11_VALID = {
    "target": {"t": 1.0, "kind": "effector", "position": [0.2, 0.0, 0.1], "orientation": [1, 0, 0, 0],
               "gripper": 0.5},
    "cmd": {"t": 1.0, "kind": "limp", "name": ["gripper"]},
    "state": {"t": 1.0, "ok": True, "effector": [0.1, 0.2, 0.3], "orientation": [0, 0, 0.5],
              "cog_velocity": [0, 0, 0]},
    "hand": {"t": 1.0, "position": [0.0, 0.1, 0.5], "closed": False, "landmarks": [[0, 0, 0]] * 21,
             "side": "left", "confidence": 0.9},
    "touch": {"t": 1.0, "sensor": "l_knee/front", "pressed": True},
    "ui/command": {"t": 1.0, "command": "bigger", "source": "speech", "robot": "arm1", "args": ["2"]},
    "program": {"t": 1.0, "mode": "edit", "program": None, "version": 0, "playing": False, "progress": 0.0},
    "mode": {"t": 1.0, "mode": "imitate"},
}


@pytest.mark.parametrize("channel", sorted(V11_VALID))
def test_version_1_1_messages_round_trip(channel):
    msg = V11_VALID[channel]
    assert messages.decode(channel, messages.encode(channel, msg)) == messages.validate(channel, dict(msg))


@pytest.mark.parametrize("channel, changes, field", [
    ("target", {"orientation": [1, 0, 0]}, "orientation"),   # a quaternion has four numbers
    ("target", {"gripper": 1.5}, "gripper"),                 # 0..1
    ("target", {"position": [0, 0]}, "position"),
    ("hand", {"landmarks": [[0, 0]]}, "landmarks[0]"),
    ("hand", {"side": "middle"}, "side"),
    ("touch", {"pressed": 1}, "pressed"),
    ("ui/command", {"source": "telepathy"}, "source"),
    ("program", {"program": 3}, "program"),
    ("mode", {"mode": "dance"}, "mode"),
])
def test_version_1_1_invalid_messages_name_the_field(channel, changes, field):
    with pytest.raises(messages.MessageError) as exc:
        messages.validate(channel, {**V11_VALID[channel], **changes})
    assert exc.value.field == field


# -- the compiled validators (a fast path for valid, already-normal maps) give what the generic path gives -------

def test_encode_never_changes_the_callers_map_and_normalises_its_copy():
    msg = {"t": 1, "x": 2, "y": 0.5, "theta": 0.0}
    data = encode("pose", msg)
    assert msg == {"t": 1, "x": 2, "y": 0.5, "theta": 0.0} and type(msg["t"]) is int
    assert data == messages.pack({"t": 1.0, "x": 2.0, "y": 0.5, "theta": 0.0})  # floats on the wire


def test_encode_of_a_normal_map_packs_it_as_it_is():
    msg = {"t": 1.0, "x": 2.0, "y": 0.5, "theta": 0.0, "extra": [1]}
    assert encode("pose", msg) == messages.pack(msg)
    not_normal = {**msg, "x": 2}  # an int is valid but not normal: a copy is normalised, the caller's map kept
    assert encode("pose", not_normal) == messages.pack(msg)
    assert type(not_normal["x"]) is int


def test_numpy_floats_and_mappings_are_normalised_as_before():
    import numpy as np
    from collections import OrderedDict
    msg = decode("pose", encode("pose", OrderedDict(t=np.float64(1.0), x=1.0, y=2.0, theta=3.0)))
    assert type(msg["t"]) is float and msg["t"] == 1.0


@pytest.mark.parametrize("channel,changes,field", [
    ("pose", {"x": 1.0, "y": math.inf}, "y"), ("pose", {"x": "a", "y": KeyError}, "x"),
    ("pose", {"t": KeyError, "x": KeyError}, "t"), ("device/led", {"period": 0.0}, "period"),
    ("target", {"kind": ["planar"]}, "kind"), ("target", {"cost": math.nan}, "cost"),
    ("state", {"ok": 1.0}, "ok"), ("mode", {"mode": ["play"]}, "mode"),
])
def test_the_compiled_check_names_the_field_the_generic_path_names(channel, changes, field):
    schema = messages.SCHEMAS[channel]
    for check in (schema.validate, schema._validate):  # compiled, generic
        with pytest.raises(MessageError) as info:
            check(msgpack.unpackb(broken(channel, **changes)))
        assert info.value.field == field
    with pytest.raises(MessageError) as info:
        encode(channel, msgpack.unpackb(broken(channel, **changes)))
    assert info.value.field == field


def test_a_channel_without_a_schema_is_refused_per_message():
    with pytest.raises(ValueError, match="no schema"):
        messages.decoder("srv")(msgpack.packb({"t": 1.0}))
    with pytest.raises(ValueError, match="no schema"):
        messages.encoder("srv")({"t": 1.0})


# -- the codec (msgspec) writes what msgpack writes -----------------------------------------------------------
from hypothesis import given, settings, strategies as st  # noqa: E402

_scalars = st.one_of(st.none(), st.booleans(), st.integers(-2**63, 2**64 - 1), st.floats(allow_nan=False),
                     st.text(max_size=40), st.binary(max_size=40))
_values = st.one_of(_scalars, st.lists(_scalars, max_size=4), st.dictionaries(st.text(max_size=6), _scalars, max_size=3))


@settings(max_examples=60, deadline=None)  # 150 took 0.9 s alone but 5.8 s inside the whole suite
@given(msg=st.dictionaries(st.text(max_size=12), _values, max_size=6))
def test_the_codec_writes_msgpacks_bytes_and_reads_them_back(msg):
    """Tools outside this repo speak msgpack-python's MessagePack: our bytes must be its bytes."""
    data = messages.pack(msg)
    assert data == msgpack.packb(msg)
    assert messages.unpack(data) == msgpack.unpackb(data, raw=False, strict_map_key=False) == msg


def test_numpy_scalars_go_as_their_python_values_and_other_objects_are_refused():
    import numpy as np
    assert messages.pack({"a": np.float64(1.5), "b": np.int64(-3), "c": np.bool_(True), "d": np.float32(0.5)}) \
        == msgpack.packb({"a": 1.5, "b": -3, "c": True, "d": 0.5})
    with pytest.raises(NotImplementedError, match="object"):
        messages.pack({"a": object()})


def test_trailing_bytes_and_int_keys():
    with pytest.raises(MessageError, match="trailing"):
        messages.unpack(msgpack.packb({"t": 1.0}) + b"\x01")
    assert messages.unpack(msgpack.packb({1: "a", "b": [1, 2]}, use_bin_type=True)) == {1: "a", "b": [1, 2]}
