"""Key expressions of the wire contract (docs/WIRE.md §1): builders and a parser.

Every key is ``sbd/<session>/<channel>[/<id>...]``; the session and every id match ``ID_PATTERN``.
"""
from __future__ import annotations

import re
from dataclasses import dataclass

ID_PATTERN = re.compile(r"[a-z0-9][a-z0-9_-]{0,62}")
ROOT = "sbd"
DEFAULT_SESSION = "default"

# channel -> number of ids that follow it in the key (srv: service/id/op, alive: service/id).
CHANNEL_IDS: dict[str, int] = {
    "pose": 1,
    "joints": 1,
    "points": 1,
    "pixels": 1,         # body markers in image pixels, before a calibration (docs/WIRE.md §3.3)
    "mode": 0,
    "ui/event": 0,
    "target": 1,
    "cmd": 1,
    "action": 1,
    "state": 1,
    "device/button": 1,  # sbd/<s>/device/<dev>/button
    "device/led": 1,     # sbd/<s>/device/<dev>/led
    "hand": 1,           # version 1.1: a tracked hand
    "touch": 1,          # version 1.1: touch sensor edges of a robot
    "ui/command": 0,     # version 1.1: recognised spoken, signed or typed commands
    "program": 1,        # version 1.1: a robot's motion-programming session (latched)
    "srv": 3,
    "alive": 2,
}
# channels that also take one optional robot id: the key scoped to one robot (version 1.1, docs/WIRE.md §10.1)
SCOPED = frozenset({"mode", "ui/event"})


class InvalidIdError(ValueError):
    """An id or session that does not match ``[a-z0-9][a-z0-9_-]{0,62}``."""


class InvalidKeyError(ValueError):
    """A key that is not one of the contract's keys (docs/WIRE.md §1)."""


def check_id(value: object, what: str = "id") -> str:
    """Return ``value`` if it is a valid id, else raise ``InvalidIdError`` naming ``what``."""
    if not isinstance(value, str) or ID_PATTERN.fullmatch(value) is None:
        raise InvalidIdError(
            f"invalid {what} {value!r}: must match [a-z0-9][a-z0-9_-]{{0,62}} "
            "(lower-case letters, digits, '_' and '-', starting with a letter or digit)")
    return value


def check_ids(values: list[str] | tuple[str, ...], what: str) -> list[str]:
    return [check_id(v, what) for v in values]


@dataclass(frozen=True)
class ParsedKey:
    session: str
    channel: str          # a key of CHANNEL_IDS
    ids: tuple[str, ...]  # the ids in key order (for device/*: the device id)


class Keys:
    """Builds the keys of one session. ``Keys("lab1").pose("person") == "sbd/lab1/pose/person"``."""

    def __init__(self, session: str = DEFAULT_SESSION) -> None:
        self.session = check_id(session, "session")
        self.prefix = f"{ROOT}/{self.session}"

    def _k(self, *parts: str) -> str:
        return "/".join((self.prefix, *parts))

    def pose(self, entity: str) -> str:
        return self._k("pose", check_id(entity, "entity"))

    def joints(self, entity: str) -> str:
        return self._k("joints", check_id(entity, "entity"))

    def points(self, entity: str) -> str:
        return self._k("points", check_id(entity, "entity"))

    def mode(self, robot: str | None = None) -> str:
        """The session-wide ``mode`` key, or with ``robot`` the key scoped to that robot (docs/WIRE.md §10.1)."""
        return self._k("mode") if robot is None else self._k("mode", check_id(robot, "robot"))

    def ui_event(self, robot: str | None = None) -> str:
        """The session-wide ``ui/event`` key, or with ``robot`` the key scoped to that robot."""
        return self._k("ui", "event") if robot is None else self._k("ui", "event", check_id(robot, "robot"))

    def target(self, robot: str) -> str:
        return self._k("target", check_id(robot, "robot"))

    def cmd(self, robot: str) -> str:
        return self._k("cmd", check_id(robot, "robot"))

    def action(self, robot: str) -> str:
        return self._k("action", check_id(robot, "robot"))

    def state(self, robot: str) -> str:
        return self._k("state", check_id(robot, "robot"))

    def button(self, device: str) -> str:
        return self._k("device", check_id(device, "device"), "button")

    def led(self, device: str) -> str:
        return self._k("device", check_id(device, "device"), "led")

    def srv(self, service: str, instance: str, op: str) -> str:
        return self._k("srv", check_id(service, "service"), check_id(instance, "id"), check_id(op, "op"))

    def alive(self, service: str, instance: str) -> str:
        return self._k("alive", check_id(service, "service"), check_id(instance, "id"))

    def channel_key(self, channel: str, *ids: str, wildcards: bool = False) -> str:
        """The key of ``channel`` (a key of CHANNEL_IDS) with its ids, validated; with ``wildcards`` an id
        may be ``*`` (a key expression matching any id there)."""
        if channel not in CHANNEL_IDS:
            raise InvalidKeyError(f"unknown channel {channel!r}; known: {', '.join(CHANNEL_IDS)}")
        if len(ids) not in _id_counts(channel):
            raise InvalidKeyError(f"channel {channel!r} takes {_counts_text(channel)} id(s), got {len(ids)}")
        for value in ids:
            if not (wildcards and value == "*"):
                check_id(value, "id")
        if channel.startswith("device/"):
            return self._k("device", ids[0], channel.split("/")[1])
        return self._k(channel, *ids)

    def all_alive(self) -> str:
        return self._k("alive", "**")

    def everything(self) -> str:
        return self._k("**")


def parse_key(key: str) -> ParsedKey:
    """Split a concrete key into session, channel and ids; ``InvalidKeyError`` if it is not a contract key."""
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        raise InvalidKeyError(f"not an sbd key: {key!r}")
    session, rest = parts[1], parts[2:]
    try:
        check_id(session, "session")
    except InvalidIdError as exc:
        raise InvalidKeyError(str(exc)) from None
    if rest[0] == "ui" and len(rest) >= 2 and rest[1] in ("event", "command"):
        channel, ids = f"ui/{rest[1]}", tuple(rest[2:])
    elif rest[0] == "device" and len(rest) == 3 and rest[2] in ("button", "led"):
        channel, ids = f"device/{rest[2]}", (rest[1],)
    elif rest[0] in CHANNEL_IDS and "/" not in rest[0]:
        channel, ids = rest[0], tuple(rest[1:])
    else:
        raise InvalidKeyError(f"unknown channel in {key!r}")
    if len(ids) not in _id_counts(channel):
        raise InvalidKeyError(f"channel {channel!r} takes {_counts_text(channel)} id(s) in {key!r}")
    for value in ids:
        if ID_PATTERN.fullmatch(value) is None:
            raise InvalidKeyError(f"invalid id {value!r} in {key!r}")
    return ParsedKey(session, channel, ids)


def _id_counts(channel: str) -> tuple[int, ...]:
    n = CHANNEL_IDS[channel]
    return (n, n + 1) if channel in SCOPED else (n,)


def _counts_text(channel: str) -> str:
    return " or ".join(str(n) for n in _id_counts(channel))
