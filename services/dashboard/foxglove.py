"""A session as Foxglove shows it: what ``sbd record`` writes into its MCAP file and ``sbd run foxglove`` streams
over the Foxglove WebSocket protocol (docs/FOXGLOVE.md). Pure: no Zenoh; time is injected (the receive time).

Every key becomes a JSON channel (topic = the key, ``sbd/<session>/pose/person``) whose JSON Schema
(``sbd.pose``) is derived here from ``common.messages.SCHEMAS``, the one place the fields are defined; its
messages are the payloads as validated. A payload that breaks its schema (or a key that is not a contract key)
goes, with its bytes and the reason, to ``/sbd/invalid`` (schema ``sbd.invalid``): nothing received is lost.
Beside them, Foxglove's own schemas where they fit:

- ``/pose/<entity>``: ``foxglove.PoseInFrame`` in frame ``world``; ``/tf``: ``foxglove.FrameTransform``
  ``world`` → ``<entity>``;
- ``/joints/<entity>``: ``foxglove.JointStates``;
- ``/arena``: ``foxglove.SceneUpdate`` — the arena's walls and its metre grid, every entity as an arrow with its
  name and the trail of its last seconds, at most ``SCENE_STEP_S`` apart. The poses and trails are kept by the
  dashboard's own ``DashboardState`` (same arena size, trail length, staleness), so both views agree.
"""
from __future__ import annotations

import base64
import inspect
import json
import math
import threading
import zlib
from collections import Counter
from typing import Any, Callable

import foxglove
from foxglove.channels import FrameTransformChannel, JointStatesChannel, PoseInFrameChannel, SceneUpdateChannel
from foxglove.messages import (ArrowPrimitive, Color, FrameTransform, JointState, JointStates, LinePrimitive,
                               LinePrimitiveLineType, Point3, Pose, PoseInFrame, Quaternion, SceneEntity,
                               SceneEntityDeletion, SceneEntityDeletionType, SceneUpdate, TextPrimitive, Timestamp,
                               Vector3)

from common import messages
from common.keys import InvalidKeyError, parse_key
from services.dashboard.state import DashboardConfig, DashboardState

SCHEMA_PREFIX = "sbd."           # the JSON schema of channel c is named "sbd." + c ("/" → ".")
INVALID_TOPIC = "/sbd/invalid"   # payloads that break their schema, as received
INVALID_SCHEMA = "sbd.invalid"
WORLD = "world"                  # the arena's frame (docs/WIRE.md §2.1: x, y on the floor, theta about z)
SCENE_STEP_S = 0.2               # at most one /arena update per this many seconds (our choice: 5 Hz; the
                                 # markers move with /tf, only the trails wait for it)
GRID_STEP_M = 1.0                # the arena's grid lines, m apart: its scale (our choice)

# -- JSON schemas from common.messages ---------------------------------------------------------------------------
_NUMBER = {"type": "number"}
_FRAGMENTS: dict[Callable, dict] = {
    messages.number: _NUMBER,
    messages.positive: {"type": "number", "exclusiveMinimum": 0},
    messages.unit: {"type": "number", "minimum": 0, "maximum": 1},
    messages.string: {"type": "string"},
    messages.boolean: {"type": "boolean"},
    messages.numbers: {"type": "array", "items": _NUMBER},
    messages.strings: {"type": "array", "items": {"type": "string"}},
    messages.vec3: {"type": "array", "items": _NUMBER, "minItems": 3, "maxItems": 3},
    messages.vec4: {"type": "array", "items": _NUMBER, "minItems": 4, "maxItems": 4},
    messages.vec3s: {"type": "array", "items": {"type": "array", "items": _NUMBER, "minItems": 3, "maxItems": 3}},
    messages.point_map: {"type": "object",
                         "additionalProperties": {"type": "array", "items": _NUMBER, "minItems": 3, "maxItems": 3}},
}


def check_schema(check: Callable) -> dict:
    """The JSON Schema of one field check of ``common.messages``; ``ValueError`` for a check it does not know
    (a new kind of field there must be given its JSON form here)."""
    if check in _FRAGMENTS:
        return _FRAGMENTS[check]
    closure = inspect.getclosurevars(check).nonlocals
    if hasattr(check, "allowed"):  # messages.enum; its closure keeps the values in their declared order
        return {"type": "string", "enum": list(closure["allowed"])}
    if check.__name__ == "maybe":  # messages.nullable
        return {"anyOf": [check_schema(closure["check"]), {"type": "null"}]}
    raise ValueError(f"no JSON Schema for the field check {check.__qualname__!r}")


def _object(schema: messages.Schema) -> dict:
    props = {name: check_schema(c) for name, c in {**schema.required, **schema.optional}.items()}
    out: dict[str, Any] = {"type": "object", "properties": props, "required": list(schema.required)}
    if schema.same_length:
        out["description"] = "arrays " + ", ".join(schema.same_length) + " have one length"
    return out


SCALARS = ("boolean", "string", "number", "integer")


def foxglove_view(fragment: dict) -> dict | None:
    """``fragment`` as Foxglove's JSON Schema reader takes it, or None when it cannot: that reader gives a
    topic's fields their types from ``properties`` alone, and refuses the whole topic for a field whose ``type``
    is not one word of SCALARS, ``object`` (with ``properties``) or ``array`` (of those) — no ``anyOf``, no
    ``null``, no arrays of arrays. What it cannot read is left to the exact schema beside it (``json_schema``)."""
    kind = fragment.get("type")
    if kind in SCALARS:
        return fragment
    if kind == "object":
        props = {k: v for k, v in ((k, foxglove_view(f)) for k, f in fragment.get("properties", {}).items()) if v}
        return {**fragment, "properties": props}
    if kind == "array":
        items = foxglove_view(fragment.get("items", {}))
        return {**fragment, "items": items} if items and items["type"] != "array" else None
    return None


def _bare(view: dict) -> dict:
    """A view's type alone (its items' too): what Foxglove reads of it."""
    out = {"type": view["type"]}
    if "items" in view:
        out["items"] = _bare(view["items"])
    if "properties" in view:
        out["properties"] = {k: _bare(v) for k, v in view["properties"].items()}
    return out


def _common(views: list[dict | None]) -> dict | None:
    """One view of a field that several kinds have: theirs if they agree, else the type they share (looser
    than each: the exact kinds still apply), else None."""
    if None in views:
        return None
    if all(v == views[0] for v in views):
        return views[0]
    bare = [_bare(v) for v in views]  # type: ignore[arg-type]  # no None left
    return bare[0] if all(b == bare[0] for b in bare) else None


def schema_name(channel: str) -> str:
    return SCHEMA_PREFIX + channel.replace("/", ".")


def json_schema(channel: str) -> dict:
    """The JSON Schema of ``channel``'s payload (docs/WIRE.md §2), named ``schema_name(channel)``, in two layers:
    ``properties`` lists the fields as Foxglove reads them (``foxglove_view``; a field it cannot read is left
    out, and still shown in its messages), and ``allOf`` (``oneOf`` the kinds, for a payload whose ``kind``
    selects its fields: targets, commands) holds the exact fields, which validators apply and Foxglove ignores."""
    schema = messages.SCHEMAS[channel]
    kinds = {"": schema} if isinstance(schema, messages.Schema) else schema.kinds
    exact = []
    views: dict[str, list[dict | None]] = {}
    for kind, sub in kinds.items():
        obj = _object(sub)
        if kind:
            obj["properties"]["kind"] = {"const": kind}
        exact.append(obj)
        for name, fragment in obj["properties"].items():
            views.setdefault(name, []).append(foxglove_view(fragment))
    props = {name: view for name, found in views.items() if (view := _common(found))}
    out: dict[str, Any] = {"title": schema_name(channel), "type": "object", "properties": props}
    if isinstance(schema, messages.Schema):
        out.update(required=exact[0]["required"], allOf=exact)
        if "description" in exact[0]:
            out["description"] = exact[0]["description"]
    else:
        props["kind"] = {"type": "string", "enum": list(kinds)}
        out.update(required=["t", "kind"], oneOf=exact)
    return out


INVALID_JSON_SCHEMA = {
    "title": INVALID_SCHEMA, "type": "object", "required": ["key", "reason", "payload"],
    "properties": {"key": {"type": "string", "description": "the key it was published on"},
                   "reason": {"type": "string", "description": "why a receiver drops it (docs/WIRE.md §2.2)"},
                   "payload": {"type": "string", "contentEncoding": "base64",
                               "description": "the payload bytes as received"}}}


# -- Foxglove's schemas ------------------------------------------------------------------------------------------
def stamp(t: float) -> Timestamp:
    """A message's ``t`` as a Foxglove timestamp (0 for a time before the epoch, which it cannot hold)."""
    try:
        return Timestamp.from_epoch_secs(t)
    except OverflowError:
        return Timestamp(sec=0, nsec=0)


def heading(theta: float) -> Quaternion:
    """A rotation of ``theta`` counter-clockwise about z (docs/WIRE.md §2.1)."""
    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def planar(x: float, y: float, theta: float, z: float = 0.0) -> Pose:
    """A planar pose on the floor, ``z`` above it."""
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=heading(theta))


def pose_in_frame(msg: dict) -> PoseInFrame:
    return PoseInFrame(timestamp=stamp(msg["t"]), frame_id=WORLD, pose=planar(msg["x"], msg["y"], msg["theta"]))


def frame_transform(entity: str, msg: dict) -> FrameTransform:
    return FrameTransform(timestamp=stamp(msg["t"]), parent_frame_id=WORLD, child_frame_id=entity,
                          translation=Vector3(x=msg["x"], y=msg["y"], z=0.0), rotation=heading(msg["theta"]))


def joint_states(msg: dict) -> JointStates:
    velocity, effort = msg.get("velocity"), msg.get("effort")
    return JointStates(timestamp=stamp(msg["t"]), joints=[
        JointState(name=name, position=msg["position"][i], velocity=velocity[i] if velocity else None,
                   effort=effort[i] if effort else None) for i, name in enumerate(msg["name"])])


PALETTE = [(0.12, 0.47, 0.71), (0.84, 0.15, 0.16), (0.17, 0.63, 0.17), (1.0, 0.5, 0.05), (0.58, 0.4, 0.74),
           (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.09, 0.75, 0.81)]  # Matplotlib's tab10, less its greys


def colour(entity: str, alpha: float = 1.0) -> Color:
    """One fixed colour per entity name, whatever the order entities appear in."""
    r, g, b = PALETTE[zlib.crc32(entity.encode()) % len(PALETTE)]
    return Color(r=r, g=g, b=b, a=alpha)


def arena_entity(side: float, now: float) -> SceneEntity:
    """The arena's walls (a square of ``side`` m centred on the origin) and its grid every ``GRID_STEP_M``."""
    half = side / 2
    walls = [Point3(x=x, y=y, z=0.0) for x, y in ((-half, -half), (half, -half), (half, half), (-half, half))]
    grid = []
    k = math.floor(half / GRID_STEP_M)
    for i in range(-k, k + 1):
        g = i * GRID_STEP_M
        grid += [Point3(x=g, y=-half, z=0.0), Point3(x=g, y=half, z=0.0),
                 Point3(x=-half, y=g, z=0.0), Point3(x=half, y=g, z=0.0)]
    return SceneEntity(timestamp=stamp(now), frame_id=WORLD, id="arena", lines=[
        LinePrimitive(type=LinePrimitiveLineType.LineLoop, thickness=0.03, points=walls,
                      color=Color(r=0.2, g=0.2, b=0.2, a=1.0)),
        LinePrimitive(type=LinePrimitiveLineType.LineList, thickness=0.005, points=grid,
                      color=Color(r=0.5, g=0.5, b=0.5, a=0.5))],
        texts=[TextPrimitive(pose=planar(half, -half, 0.0, 0.05), billboard=True, font_size=14,
                             scale_invariant=True, color=Color(r=0.2, g=0.2, b=0.2, a=1.0),
                             text=f"{side:g} m × {side:g} m, grid {GRID_STEP_M:g} m")])


def entity_scene(entity: str, pose: dict, trail: list[list[float]], now: float) -> dict[str, SceneEntity]:
    """One entity: an arrow and its name, locked to its frame (so they move with ``/tf`` at the pose rate,
    whatever the scene's rate), and its trail; faded when its pose is stale."""
    alpha = 0.3 if pose["stale"] else 1.0
    out = {f"entity/{entity}": SceneEntity(
        timestamp=stamp(now), frame_id=entity, id=f"entity/{entity}", frame_locked=True,
        arrows=[ArrowPrimitive(pose=planar(0.0, 0.0, 0.0, 0.02), shaft_length=0.25, shaft_diameter=0.06,
                               head_length=0.12, head_diameter=0.14, color=colour(entity, alpha))],
        texts=[TextPrimitive(pose=planar(0.0, 0.0, 0.0, 0.3), billboard=True, font_size=14, scale_invariant=True,
                             color=colour(entity, alpha), text=entity)])}
    if len(trail) > 1:
        out[f"trail/{entity}"] = SceneEntity(timestamp=stamp(now), frame_id=WORLD, id=f"trail/{entity}", lines=[
            LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.02, color=colour(entity, 0.6 * alpha),
                          points=[Point3(x=x, y=y, z=0.01) for _, x, y in trail])])
    return out


# -- one session into a Foxglove context --------------------------------------------------------------------------
class SessionLog:
    """Logs a session's messages into a Foxglove ``Context``: whatever sinks it has (an MCAP file, the WebSocket
    server) get every channel above. Thread-safe (Zenoh calls ``write`` from several threads)."""

    def __init__(self, context: foxglove.Context, config: DashboardConfig | None = None) -> None:
        self.context = context
        self.scene = DashboardState(config)
        self.counts: Counter[str] = Counter()  # messages per key (the session's, not the derived ones)
        self.total = 0
        self.invalid = 0
        self._lock = threading.Lock()
        self._json: dict[str, foxglove.Channel] = {}
        self._poses: dict[str, PoseInFrameChannel] = {}
        self._joints: dict[str, JointStatesChannel] = {}
        self._invalid = foxglove.Channel(INVALID_TOPIC, schema=INVALID_JSON_SCHEMA, context=context)
        self._tf = FrameTransformChannel("/tf", context=context)
        self._arena = SceneUpdateChannel("/arena", context=context)
        self._drawn: set[str] = set()     # scene entity ids shown now
        self._next_scene = -math.inf
        self._walls: SceneEntity | None = None  # the arena never changes: built once

    def write(self, key: str, data: bytes, received: float) -> None:
        """One message as received: ``key``, its payload bytes, its receive time (``time.time()`` s)."""
        log_ns = int(received * 1e9)
        with self._lock:
            self.counts[key] += 1
            self.total += 1
            try:
                parsed = parse_key(key)
                msg = messages.decode(parsed.channel, data)
                text = json.dumps(msg, allow_nan=False, separators=(",", ":")).encode()
            except (InvalidKeyError, ValueError, TypeError) as exc:  # ValueError: MessageError, NaN in an extra
                self.invalid += 1
                self._invalid.log(json.dumps({"key": key, "reason": str(exc),
                                              "payload": base64.b64encode(data).decode()}).encode(), log_time=log_ns)
                return
            channel = self._json.get(key)
            if channel is None:
                channel = self._json[key] = foxglove.Channel(key, schema=json_schema(parsed.channel),
                                                             context=self.context)
            channel.log(text, log_time=log_ns)
            if parsed.channel == "pose":
                entity = parsed.ids[0]
                if entity not in self._poses:
                    self._poses[entity] = PoseInFrameChannel(f"/pose/{entity}", context=self.context)
                self._poses[entity].log(pose_in_frame(msg), log_time=log_ns)
                self._tf.log(frame_transform(entity, msg), log_time=log_ns)
                self.scene.on_pose(entity, msg, received)
            elif parsed.channel == "joints":
                entity = parsed.ids[0]
                if entity not in self._joints:
                    self._joints[entity] = JointStatesChannel(f"/joints/{entity}", context=self.context)
                self._joints[entity].log(joint_states(msg), log_time=log_ns)
            self._update_scene(received)

    def update_scene(self, now: float) -> None:
        """Send ``/arena`` if ``SCENE_STEP_S`` has passed since the last one (the bridge calls it every tick, so
        entities fade and leave while nothing is heard)."""
        with self._lock:
            self._update_scene(now)

    def _update_scene(self, now: float) -> None:
        if now < self._next_scene:
            return
        self._next_scene = now + SCENE_STEP_S
        snap = self.scene.snapshot(now, "idle")
        poses, trails = snap["live"]["poses"], snap["trails"]
        if self._walls is None:
            self._walls = arena_entity(self.scene.config.arena_m, now)
        drawn: dict[str, SceneEntity] = {}
        for e, pose in sorted(poses.items()):
            drawn.update(entity_scene(e, pose, trails.get(e, []), now))
        gone = sorted(self._drawn - set(drawn))  # forgotten by the state (silent for forget_s)
        self._drawn = set(drawn)
        entities = [self._walls, *drawn.values()]
        self._arena.log(SceneUpdate(
            deletions=[SceneEntityDeletion(timestamp=stamp(now), type=SceneEntityDeletionType.MatchingId, id=i)
                       for i in gone], entities=entities), log_time=int(now * 1e9))

    def close(self) -> None:
        """Close every channel (a WebSocket client is told they are gone)."""
        with self._lock:
            for ch in [*self._json.values(), *self._poses.values(), *self._joints.values(), self._invalid,
                       self._tf, self._arena]:
                ch.close()
