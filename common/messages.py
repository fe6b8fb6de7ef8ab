"""Payload schemas of the wire contract (docs/WIRE.md §2) and their MessagePack encoding.

``decode(channel, data)`` drops a message for exactly the reasons docs/WIRE.md §2.2 lists — missing field,
wrong type, non-finite number, mismatched array lengths, unknown enum value, over 64 KiB — by raising one
``MessageError`` that names the field. Unknown extra fields are kept and ignored.
"""
from __future__ import annotations

import math
from math import isfinite
from dataclasses import dataclass, field
from typing import Any, Callable

import msgpack

MAX_PAYLOAD = 64 * 1024          # a published message, a query's request or reply (docs/WIRE.md §2.2)
MAX_DATASET_PAYLOAD = 64 * 1024 * 1024  # the request or reply of a query that carries a whole dataset
DATASET_OPS = ("export", "import")       # those queries' ops (docs/WIRE.md §5.2)
MODES = ("idle", "record", "play", "imitate", "edit", "move")  # the last three: version 1.1 (arms)
UI_EVENTS = ("approve", "disapprove", "undo", "reset", "action")
LED_STATES = ("on", "off", "blink")
ENCODING = "application/msgpack"


class MessageError(ValueError):
    """A payload that breaks its schema; ``field`` names the offending field (or ``<payload>``)."""

    def __init__(self, field_name: str, reason: str) -> None:
        super().__init__(f"field {field_name!r}: {reason}")
        self.field = field_name
        self.reason = reason


Check = Callable[[str, Any], Any]  # (field name, value) -> normalised value, or raise MessageError


def number(name: str, value: Any) -> float:
    if isinstance(value, float):  # numpy's float64 too (a float subclass); bool is not a float
        if math.isfinite(value):
            return float(value)
        raise MessageError(name, "non-finite number")
    if type(value) is int:
        return float(value)
    raise MessageError(name, f"expected a number, got {type(value).__name__}")


def positive(name: str, value: Any) -> float:
    value = number(name, value)
    if value <= 0:
        raise MessageError(name, "must be > 0")
    return value


def string(name: str, value: Any) -> str:
    if type(value) is str:
        return value
    raise MessageError(name, f"expected a string, got {type(value).__name__}")


def boolean(name: str, value: Any) -> bool:
    if type(value) is bool:
        return value
    raise MessageError(name, f"expected a bool, got {type(value).__name__}")


def enum(*allowed: str) -> Check:
    def check(name: str, value: Any) -> str:
        if type(value) is str and value in allowed:
            return value
        raise MessageError(name, f"unknown value {value!r}; expected one of {', '.join(allowed)}")
    return check


def _array(name: str, value: Any) -> list:
    if type(value) is list or type(value) is tuple:
        return value
    raise MessageError(name, f"expected an array, got {type(value).__name__}")


def numbers(name: str, value: Any) -> list[float]:
    items = _array(name, value)
    out = [float(v) for v in items if isinstance(v, float) or type(v) is int]
    if len(out) != len(items):
        raise MessageError(name, "expected an array of numbers")
    if not all(map(math.isfinite, out)):
        raise MessageError(name, "non-finite number")
    return out


def strings(name: str, value: Any) -> list[str]:
    items = _array(name, value)
    if any(type(v) is not str for v in items):
        raise MessageError(name, "expected an array of strings")
    return list(items)


def vec3(name: str, value: Any) -> list[float]:
    out = numbers(name, value)
    if len(out) != 3:
        raise MessageError(name, f"expected 3 numbers, got {len(out)}")
    return out


def vec4(name: str, value: Any) -> list[float]:
    out = numbers(name, value)
    if len(out) != 4:
        raise MessageError(name, f"expected 4 numbers, got {len(out)}")
    return out


def vec3s(name: str, value: Any) -> list[list[float]]:
    return [vec3(f"{name}[{i}]", item) for i, item in enumerate(_array(name, value))]


def unit(name: str, value: Any) -> float:
    value = number(name, value)
    if not 0.0 <= value <= 1.0:
        raise MessageError(name, "must be within 0..1")
    return value


def nullable(check: Check) -> Check:
    def maybe(name: str, value: Any) -> Any:
        return None if value is None else check(name, value)
    return maybe


def point_map(name: str, value: Any) -> dict[str, list[float]]:
    if type(value) is not dict:
        raise MessageError(name, f"expected a map, got {type(value).__name__}")
    out = {}
    for key, item in value.items():
        if type(key) is not str:
            raise MessageError(name, "point names must be strings")
        out[key] = vec3(f"{name}.{key}", item)
    return out


@dataclass(frozen=True)
class Schema:
    """Required and optional fields, arrays that must have one length, and extra whole-message rules."""

    required: dict[str, Check]
    optional: dict[str, Check] = field(default_factory=dict)
    same_length: tuple[str, ...] = ()
    rules: tuple[Callable[[dict], None], ...] = ()

    def __post_init__(self) -> None:
        # every message of the bus passes here twice (encode, decode): iterate tuples, not dict views
        object.__setattr__(self, "_required", tuple(self.required.items()))
        object.__setattr__(self, "_optional", tuple(self.optional.items()))

    def validate(self, msg: Any) -> dict:
        if type(msg) is not dict:
            raise MessageError("<payload>", f"expected a map, got {type(msg).__name__}")
        for name, check in self._required:
            try:
                value = msg[name]
            except KeyError:
                raise MessageError(name, "missing") from None
            if check is number and type(value) is float and isfinite(value):
                continue  # the common case, already normalised
            msg[name] = check(name, value)
        for name, check in self._optional:
            if name in msg:
                msg[name] = check(name, msg[name])
        if self.same_length:
            lengths = {name: len(msg[name]) for name in self.same_length if name in msg}
            first = self.same_length[0]
            for name, n in lengths.items():
                if n != lengths[first]:
                    raise MessageError(name, f"length {n} does not match {first!r} ({lengths[first]})")
        for rule in self.rules:
            rule(msg)
        return msg


@dataclass(frozen=True)
class Variant:
    """A payload whose ``kind`` field selects its schema (targets, commands)."""

    kinds: dict[str, Schema]

    def validate(self, msg: Any) -> dict:
        if type(msg) is not dict:
            raise MessageError("<payload>", f"expected a map, got {type(msg).__name__}")
        if "kind" not in msg:
            raise MessageError("kind", "missing")
        kind = enum(*self.kinds)("kind", msg["kind"])
        return self.kinds[kind].validate(msg)


def _action_needs_name(msg: dict) -> None:
    if msg["event"] == "action":
        if "action" not in msg:
            raise MessageError("action", "missing (required when event is 'action')")
        msg["action"] = string("action", msg["action"])


T = {"t": number}

SCHEMAS: dict[str, Schema | Variant] = {
    "pose": Schema({**T, "x": number, "y": number, "theta": number}),
    "joints": Schema({**T, "name": strings, "position": numbers},
                     {"velocity": numbers, "effort": numbers},
                     same_length=("name", "position", "velocity", "effort")),
    "points": Schema({**T, "points": point_map}),
    "pixels": Schema({**T, "points": point_map}),
    "mode": Schema({**T, "mode": enum(*MODES)}),
    "ui/event": Schema({**T, "event": enum(*UI_EVENTS)}, rules=(_action_needs_name,)),
    "target": Variant({
        # cost is absent when the algorithm has none (docs/WIRE.md §4.1): never a number that reads as a match
        "planar": Schema({**T, "kind": string, "leader": string, "rel": vec3, "delta": vec3, "dt": positive,
                          "dataset": string, "frame": number}, {"cost": number}),
        "joints": Schema({**T, "kind": string, "name": strings, "position": numbers, "delta": numbers,
                          "dt": positive, "dataset": string, "frame": number}, {"cost": number},
                         same_length=("name", "position", "delta")),
        "effector": Schema({**T, "kind": string, "position": vec3},
                           {"orientation": vec4, "gripper": unit, "dt": positive}),
    }),
    "cmd": Variant({
        "drive": Schema({**T, "kind": string, "v": number, "omega": number}),
        "joints": Schema({**T, "kind": string, "name": strings, "position": numbers}, {"velocity": numbers},
                         same_length=("name", "position", "velocity")),
        "stop": Schema({**T, "kind": string}),
        "limp": Schema({**T, "kind": string}, {"name": strings}),
    }),
    "action": Schema({**T, "action": string}),
    "state": Schema({**T, "ok": boolean}, {"effector": vec3, "orientation": vec3, "cog_velocity": vec3}),
    "hand": Schema({**T, "position": vec3, "closed": boolean},
                   {"landmarks": vec3s, "side": enum("left", "right"), "confidence": unit, "frame": string}),
    "touch": Schema({**T, "sensor": string, "pressed": boolean}),
    "ui/command": Schema({**T, "command": string, "source": enum("speech", "sign", "typed", "button")},
                         {"robot": string, "args": strings, "confidence": unit}),
    "program": Schema({**T, "mode": enum(*MODES), "program": nullable(string), "version": number,
                       "playing": boolean, "progress": unit}),
    "device/button": Schema({**T, "button": string, "pressed": boolean}),
    "device/led": Schema({**T, "led": string, "state": enum(*LED_STATES)}, {"period": positive}),
}

_packer = msgpack.Packer(use_bin_type=True)


def pack(msg: dict) -> bytes:
    """MessagePack bytes of a map, without validation (for srv replies and trusted data)."""
    return _packer.pack(msg)


def unpack(data: bytes, max_size: int = MAX_PAYLOAD) -> Any:
    """Decode MessagePack bytes; ``MessageError`` for anything that is not one whole MessagePack value or is
    larger than ``max_size``."""
    if len(data) > max_size:
        raise MessageError("<payload>", f"{len(data)} bytes is over the {size_text(max_size)} limit")
    try:
        return msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception as exc:  # msgpack raises several unrelated types for garbage
        raise MessageError("<payload>", f"not MessagePack ({type(exc).__name__})") from None


def query_limit(key: str) -> int:
    """The largest request or reply, in bytes, of the queryable ``key`` (``sbd/<s>/srv/<service>/<id>/<op>``,
    wildcards allowed): ``MAX_PAYLOAD``, or ``MAX_DATASET_PAYLOAD`` for the ops that carry a dataset."""
    return MAX_DATASET_PAYLOAD if key.rsplit("/", 1)[-1] in DATASET_OPS else MAX_PAYLOAD


def size_text(size: int) -> str:
    """``65536`` → ``"64 KiB"``, ``67108864`` → ``"64 MiB"`` (for the messages that name a limit)."""
    return f"{size // (1024 * 1024)} MiB" if size >= 1024 * 1024 else f"{size // 1024} KiB"


def validate(channel: str, msg: Any) -> dict:
    """Validate (and normalise numbers of) a decoded payload of ``channel``."""
    try:
        schema = SCHEMAS[channel]
    except KeyError:
        raise ValueError(f"no schema for channel {channel!r}") from None
    return schema.validate(msg)


def decode(channel: str, data: bytes) -> dict:
    """Bytes of ``channel`` → a validated map, or ``MessageError``."""
    return validate(channel, unpack(data))


def encode(channel: str, msg: dict) -> bytes:
    """A map of ``channel`` → MessagePack bytes; validates first so that we never send what we would drop."""
    data = pack(validate(channel, dict(msg)))
    if len(data) > MAX_PAYLOAD:
        raise MessageError("<payload>", f"{len(data)} bytes is over the 64 KiB limit")
    return data
