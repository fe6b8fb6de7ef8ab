"""Payload schemas of the wire contract (docs/WIRE.md §2) and their MessagePack encoding.

``decode(channel, data)`` drops a message for exactly the reasons docs/WIRE.md §2.2 lists — missing field,
wrong type, non-finite number, mismatched array lengths, unknown enum value, over 64 KiB — by raising one
``MessageError`` that names the field. Unknown extra fields are kept and ignored.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import msgspec
import numpy as np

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
    check.allowed = frozenset(allowed)  # type: ignore[attr-defined]  # for the compiled validators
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


# MessagePack by msgspec's codec, not msgpack's: the same bytes for every map we send, in a third of the time to
# pack and half the time to unpack (docs/WIRE.md §2.1; ``sbd bench bus``). One encoder and one decoder serve the
# process: each call keeps its state on its own stack, so the loop and Zenoh's threads may use them at once.
def _numpy_scalar(value: Any) -> Any:
    """msgspec packs exact Python types only; a NumPy scalar goes as its Python value (msgpack-python packed a
    float64, a float subclass, and refused the others)."""
    if isinstance(value, np.generic):
        return value.item()
    raise NotImplementedError(f"can not serialize {type(value).__name__!r} object")


_pack = msgspec.msgpack.Encoder(enc_hook=_numpy_scalar).encode
_unpackb = msgspec.msgpack.Decoder().decode  # any value, map keys of any type (msgpack: strict_map_key=False)


def pack(msg: dict) -> bytes:
    """MessagePack bytes of a map, without validation (for srv replies and trusted data)."""
    return _pack(msg)


def unpack(data: bytes, max_size: int = MAX_PAYLOAD) -> Any:
    """Decode MessagePack bytes; ``MessageError`` for anything that is not one whole MessagePack value or is
    larger than ``max_size``."""
    if len(data) > max_size:
        raise MessageError("<payload>", f"{len(data)} bytes is over the {size_text(max_size)} limit")
    try:
        return _unpackb(data)
    except Exception as exc:  # garbage: msgspec.DecodeError, with what was wrong and where
        raise MessageError("<payload>", f"not MessagePack ({exc})") from None


# Every message crosses a validator twice (encode, decode), on Zenoh's threads where Python runs cold: each
# schema compiles (below) into straight-line code that accepts a valid, already-normal message with one
# test per field, and hands anything else to the generic code, which normalises it or names what is wrong.
# ``{v}`` is the value; the expression is true only when the check would return the value unchanged.
_INLINE: dict[Check, str] = {
    number: "(type({v}) is float and -INF < {v} < INF)",   # also false for NaN
    positive: "(type({v}) is float and 0.0 < {v} < INF)",
    unit: "(type({v}) is float and 0.0 <= {v} <= 1.0)",
    string: "type({v}) is str",
    boolean: "type({v}) is bool",
}


def _floats_inline(n: int) -> str:
    """The inline test of a list of ``n`` finite floats (a target's rel and delta, a position, a quaternion)."""
    items = " and ".join(f"type({{v}}[{i}]) is float and -INF < {{v}}[{i}] < INF" for i in range(n))
    return f"(type({{v}}) is list and len({{v}}) == {n} and {items})"


_INLINE.update({vec3: _floats_inline(3), vec4: _floats_inline(4)})


def _inline(check: Check, v: str, env: dict) -> str | None:
    """The expression for ``check`` of value ``v``, or None when the check has none (arrays, maps)."""
    if check in _INLINE:
        return _INLINE[check].format(v=v)
    allowed = getattr(check, "allowed", None)
    if allowed is not None:
        name = f"A{len(env)}"
        env[name] = allowed
        return f"(type({v}) is str and {v} in {name})"
    return None


def _compile(name: str, source: str, env: dict) -> Callable:
    env.update(INF=math.inf, MessageError=MessageError)
    exec(compile(source, f"<validator {name}>", "exec"), env)
    return env[name]


@dataclass(frozen=True)
class Schema:
    """Required and optional fields, arrays that must have one length, and extra whole-message rules."""

    required: dict[str, Check]
    optional: dict[str, Check] = field(default_factory=dict)
    same_length: tuple[str, ...] = ()
    rules: tuple[Callable[[dict], None], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "_check", self._compile_check())
        object.__setattr__(self, "_encode", self._compile_encode())

    def validate(self, msg: Any) -> dict:
        """``msg`` with its numbers normalised (in place), or ``MessageError`` naming the first bad field."""
        return self._check(msg)  # type: ignore[attr-defined]

    def _compile_check(self) -> Callable[[Any], dict]:
        env: dict = {"slow": self._validate, "tail": self._tail, "unpack": unpack, "unpackb": _unpackb,
                     "MAX": MAX_PAYLOAD}
        fields = list(self.required)
        lines = ["    if type(msg) is not dict:", "        return slow(msg)", "    try:"]
        lines += [f"        v{i} = msg[{f!r}]" for i, f in enumerate(fields)] or ["        pass"]
        lines += ["    except KeyError:", "        return slow(msg)"]  # slow names the first missing field
        for i, (f, c) in enumerate(self.required.items()):
            env[f"c{i}"] = c
            test = _inline(c, f"v{i}", env)
            fix = f"msg[{f!r}] = c{i}({f!r}, v{i})"
            lines.append(f"    if not {test}: {fix}" if test else f"    {fix}")
        for j, (f, c) in enumerate(self.optional.items()):
            env[f"o{j}"] = c
            test = _inline(c, "v", env)
            lines += [f"    if {f!r} in msg:", f"        v = msg[{f!r}]"]
            lines.append(f"        if not {test}: msg[{f!r}] = o{j}({f!r}, v)" if test
                         else f"        msg[{f!r}] = o{j}({f!r}, v)")
        if self.same_length or self.rules:
            lines.append("    tail(msg)")
        lines.append("    return msg")
        # decode: the same check after unpacking, in one frame; unpack itself raises (and words) the errors
        unpacking = ["def decode(data):", "    if len(data) > MAX:", "        return unpack(data)", "    try:",
                     "        msg = unpackb(data)", "    except Exception:",
                     "        return unpack(data)"]
        object.__setattr__(self, "_decode", _compile("decode", "\n".join(unpacking + lines), env))
        return _compile("check", "\n".join(["def check(msg):"] + lines), env)

    def _compile_encode(self) -> Callable[[Any], bytes]:
        """Validate and pack in one frame (a publisher's per-message path): a valid, already-normal map is packed
        as it is, with one test per field; any other goes to ``_encode_copy``."""
        env: dict = {"pack": _pack, "slow": lambda msg: _encode_copy(self._check, msg), "MAX": MAX_PAYLOAD}
        tests = [_inline(c, f"v{i}", env) for i, c in enumerate(self.required.values())]
        optional = [(f, _inline(c, f"msg[{f!r}]", env)) for f, c in self.optional.items()]
        if None in tests or any(t is None for _, t in optional) or self.same_length or self.rules:
            return env["slow"]  # arrays, maps and rules: always validated as a copy
        tests += [f"({f!r} not in msg or {t})" for f, t in optional]
        lines = ["def encode(msg):", "    if type(msg) is dict:", "        try:"]
        lines += [f"            v{i} = msg[{f!r}]" for i, f in enumerate(self.required)] or ["            pass"]
        lines += ["        except KeyError:", "            return slow(msg)",
                  f"        if {' and '.join(tests) or 'True'}:", "            data = pack(msg)",
                  "            if len(data) <= MAX:", "                return data", "    return slow(msg)"]
        return _compile("encode", "\n".join(lines), env)

    def _validate(self, msg: Any) -> dict:
        """The generic path: normalises what the compiled check would not accept as it is, or names the
        first bad field."""
        if type(msg) is not dict:
            raise MessageError("<payload>", f"expected a map, got {type(msg).__name__}")
        for name, check in self.required.items():
            try:
                value = msg[name]
            except KeyError:
                raise MessageError(name, "missing") from None
            msg[name] = check(name, value)
        for name, check in self.optional.items():
            if name in msg:
                msg[name] = check(name, msg[name])
        self._tail(msg)
        return msg

    def _tail(self, msg: dict) -> None:
        if self.same_length:
            lengths = {name: len(msg[name]) for name in self.same_length if name in msg}
            first = self.same_length[0]
            for name, n in lengths.items():
                if n != lengths[first]:
                    raise MessageError(name, f"length {n} does not match {first!r} ({lengths[first]})")
        for rule in self.rules:
            rule(msg)


@dataclass(frozen=True)
class Variant:
    """A payload whose ``kind`` field selects its schema (targets, commands)."""

    kinds: dict[str, Schema]

    def __post_init__(self) -> None:
        checks = {k: s._check for k, s in self.kinds.items()}  # type: ignore[attr-defined]
        encoders = {k: s._encode for k, s in self.kinds.items()}  # type: ignore[attr-defined]

        def check(msg: Any) -> dict:
            if type(msg) is dict:
                kind = msg.get("kind")
                if type(kind) is str and kind in checks:
                    return checks[kind](msg)
            return self._validate(msg)

        def encode(msg: Any) -> bytes:
            if type(msg) is dict:
                kind = msg.get("kind")
                if type(kind) is str and kind in encoders:
                    return encoders[kind](msg)
            return _encode_copy(check, msg)

        object.__setattr__(self, "_check", check)
        object.__setattr__(self, "_encode", encode)

    def validate(self, msg: Any) -> dict:
        return self._check(msg)  # type: ignore[attr-defined]

    def _validate(self, msg: Any) -> dict:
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
    return encoder(channel)(msg)


def decoder(channel: str) -> Callable[[bytes], dict]:
    """``decode`` bound to ``channel``, with its lookups done once (a subscriber's per-message path)."""
    schema = SCHEMAS.get(channel)
    if schema is None:
        return lambda data: decode(channel, data)  # ValueError per message, as decode raises it
    if isinstance(schema, Schema):
        return schema._decode  # type: ignore[attr-defined]
    check = schema._check  # type: ignore[attr-defined]
    return lambda data: check(unpack(data))


def encoder(channel: str) -> Callable[[dict], bytes]:
    """``encode`` bound to ``channel`` (a publisher's per-message path). A valid, already-normal map is packed
    as it is; any other is validated as a copy, so that the caller's map is never changed."""
    schema = SCHEMAS.get(channel)
    if schema is None:
        def no_schema(msg: dict) -> bytes:
            raise ValueError(f"no schema for channel {channel!r}")
        return no_schema
    return schema._encode  # type: ignore[union-attr]


def _encode_copy(check: Callable[[Any], dict], msg: Any) -> bytes:
    """The generic path of an encoder: validates a copy of ``msg`` (or names what is wrong), then packs it."""
    data = _pack(check(dict(msg) if isinstance(msg, Mapping) else msg))
    if len(data) > MAX_PAYLOAD:
        raise MessageError("<payload>", f"{len(data)} bytes is over the 64 KiB limit")
    return data
