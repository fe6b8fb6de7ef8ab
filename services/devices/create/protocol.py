"""Pure codec of the iRobot Create / Create 2 Open Interface (docs/DEVICES.md §2).

Commands are built from SI values (m/s, m, rad/s, s) and converted to the robot's units (mm/s, mm, 1/64 s)
here and nowhere else. Sensor packets are decoded to SI (m, rad, V, A, Ah) or to names / booleans.
Nothing here does I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Any, Callable, Iterable, Mapping, Sequence

from common import diff_drive
from common.diff_drive import Wheels, limit_wheels

# --- opcodes -------------------------------------------------------------------------------------------------

RESET = 7            # Create 2: reboots, prints an ASCII banner
START = 128          # Start the OI -> Passive (also "back to Passive" from Safe/Full, so the robot charges)
BAUD = 129           # [129][code 0..11]
SAFE = 131
FULL = 132
DRIVE = 137          # [137][vH][vL][rH][rL]
LEDS = 139           # [139][bits][colour][intensity]
SONG = 140           # [140][song][n][note,dur]*n
PLAY = 141           # [141][song]
SENSORS = 142        # [142][id]
QUERY_LIST = 149     # [149][n][ids...]
STREAM = 148         # [148][n][ids...]
PAUSE_RESUME = 150   # [150][0|1]
DRIVE_DIRECT = 145   # [145][rightH][rightL][leftH][leftL]
STOP = 173           # Create 2: stop the OI (mode Off)

STREAM_HEADER = 19   # first byte of every stream frame

MAX_VELOCITY_MM = 500   # |velocity| of Drive and of each wheel of Drive Direct, mm/s
MAX_RADIUS_MM = 2000    # |radius| of an ordinary Drive arc, mm
MAX_STREAM_FRAME = 172  # bytes per frame at 115200 baud (86 at 57600)
ENCODER_MM_PER_COUNT = math.pi * 72.0 / 508.8
ENCODER_M_PER_COUNT = ENCODER_MM_PER_COUNT / 1000.0

BAUD_CODES: dict[int, int] = {300: 0, 600: 1, 1200: 2, 2400: 3, 4800: 4, 9600: 5, 14400: 6, 19200: 7,
                              28800: 8, 38400: 9, 57600: 10, 115200: 11}


class CreateValueError(ValueError):
    """A command argument out of the Open Interface's range; the message names the field."""


class SpecialRadius(IntEnum):
    """The radius values of Drive (137) that are not arcs. Never clamped into the ±2000 mm range."""

    STRAIGHT = 0x8000
    STRAIGHT_ALT = 0x7FFF
    SPIN_CW = 0xFFFF
    SPIN_CCW = 0x0001


# --- small helpers -------------------------------------------------------------------------------------------

def _s16(value: int, field: str) -> bytes:
    if not -32768 <= value <= 32767:
        raise CreateValueError(f"{field} {value} does not fit a signed 16-bit field")
    return (value & 0xFFFF).to_bytes(2, "big")


def _byte(value: int, field: str, lo: int = 0, hi: int = 255) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise CreateValueError(f"{field} must be an integer {lo}..{hi}, got {value!r}")
    return value


def _finite(value: float, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise CreateValueError(f"{field} must be a finite number, got {value!r}")
    return float(value)


def _mm(value_m: float, field: str, limit_mm: int) -> int:
    mm = round(_finite(value_m, field) * 1000.0)
    if abs(mm) > limit_mm:
        raise CreateValueError(f"{field} {value_m} m is outside ±{limit_mm / 1000} m")
    return mm


# --- modes and simple commands -------------------------------------------------------------------------------

def start() -> bytes:
    """128 Start: Passive mode (also leaves Safe/Full so the robot charges)."""
    return bytes([START])


passive = start


def safe() -> bytes:
    return bytes([SAFE])


def full() -> bytes:
    return bytes([FULL])


def stop() -> bytes:
    """173 Stop (Create 2): the OI stops, mode Off."""
    return bytes([STOP])


def reset() -> bytes:
    """7 Reset (Create 2): reboots and prints a text banner into the serial line."""
    return bytes([RESET])


def baud(rate: int) -> bytes:
    """129 Baud for ``rate`` bits/s (one of BAUD_CODES); wait 100 ms before talking at the new rate."""
    if rate not in BAUD_CODES:
        raise CreateValueError(f"baud rate {rate} not supported; one of {sorted(BAUD_CODES)}")
    return bytes([BAUD, BAUD_CODES[rate]])


# --- driving ---------------------------------------------------------------------------------------------------

def drive(velocity: float, radius: float | SpecialRadius) -> bytes:
    """137 Drive. ``velocity`` m/s (±0.5), ``radius`` m (±2.0, positive turns left) or a ``SpecialRadius``.

    A numeric radius whose millimetres would collide with a special value (−1, 0, 1 mm) is rejected: use
    ``SpecialRadius`` to spin or go straight.
    """
    v_mm = _mm(velocity, "velocity", MAX_VELOCITY_MM)
    if isinstance(radius, SpecialRadius):
        raw = int(radius)
    else:
        r_mm = _mm(radius, "radius", MAX_RADIUS_MM)
        if r_mm in (-1, 0, 1):
            raise CreateValueError(
                f"radius {radius} m encodes to {r_mm} mm, which is not an arc; use SpecialRadius")
        raw = r_mm & 0xFFFF
    return bytes([DRIVE]) + _s16(v_mm, "velocity") + raw.to_bytes(2, "big")


def drive_direct(right: float, left: float) -> bytes:
    """145 Drive Direct: wheel speeds in m/s (each ±0.5); note the order on the wire is right, then left."""
    return (bytes([DRIVE_DIRECT]) + _s16(_mm(right, "right wheel speed", MAX_VELOCITY_MM), "right")
            + _s16(_mm(left, "left wheel speed", MAX_VELOCITY_MM), "left"))


def wheel_speeds(v: float, omega: float, wheel_base: float, max_wheel_speed: float = 0.5) -> Wheels:
    """Wheel speeds in m/s for body velocity ``v`` m/s and yaw rate ``omega`` rad/s (CCW positive). When a
    wheel would exceed ``max_wheel_speed`` both are scaled down by the same factor, which keeps the curvature
    (the path) and slows the robot down along it."""
    v = _finite(v, "v")
    omega = _finite(omega, "omega")
    if wheel_base <= 0 or max_wheel_speed <= 0:
        raise CreateValueError(f"wheel_base {wheel_base} and max_wheel_speed {max_wheel_speed} must be > 0")
    return limit_wheels(diff_drive.wheel_speeds(v, omega, wheel_base), max_wheel_speed)


def drive_direct_wheels(wheels: Wheels) -> bytes:
    """145 Drive Direct for named wheel speeds (put in the wire's right-then-left order here, and only here)."""
    return drive_direct(wheels.right, wheels.left)


def drive_direct_twist(v: float, omega: float, wheel_base: float, max_wheel_speed: float = 0.5) -> bytes:
    """145 Drive Direct for (v m/s, omega rad/s), clamped with ``wheel_speeds``."""
    return drive_direct_wheels(wheel_speeds(v, omega, wheel_base, max_wheel_speed))


@dataclass(frozen=True)
class DriveArgs:
    """Arguments of a Drive (137) command chosen for a twist."""

    velocity: float                     # m/s, within ±0.5
    radius: float | SpecialRadius       # m within ±2 (not ±0.001/0), or a special radius


_EPS = 1e-9


def choose_drive(v: float, omega: float, wheel_base: float, max_wheel_speed: float = 0.5) -> DriveArgs:
    """The Drive (137) arguments that best perform (v, omega).

    - omega ≈ 0: straight at ``v``;  v ≈ 0 (or |v/omega| under 1.5 mm): spin in place at wheel speed
      |omega|·b/2, CCW for omega > 0;
    - otherwise an arc of radius v/omega. Radii beyond ±2 m are not representable: the representable radius
      nearest in curvature is chosen (±2 m up to 4 m, straight beyond);
    - speeds are then scaled down (curvature kept) so that neither wheel exceeds ``max_wheel_speed``.
    """
    v = _finite(v, "v")
    omega = _finite(omega, "omega")
    half_base = wheel_base / 2.0
    if abs(omega) < _EPS:
        return DriveArgs(_clamp(v, max_wheel_speed), SpecialRadius.STRAIGHT)
    radius = v / omega if abs(v) >= _EPS else 0.0
    if abs(radius) < 0.0015:
        speed = min(abs(omega) * half_base, max_wheel_speed)
        return DriveArgs(speed, SpecialRadius.SPIN_CCW if omega > 0 else SpecialRadius.SPIN_CW)
    limit = MAX_RADIUS_MM / 1000.0
    if abs(radius) > 2 * limit:
        return DriveArgs(_clamp(v, max_wheel_speed), SpecialRadius.STRAIGHT)
    radius = max(-limit, min(limit, radius))
    # the faster wheel runs at |v|·(1 + b/(2|r|)) for an arc of radius r at centre speed v
    outer = abs(v) * (1.0 + half_base / abs(radius))
    if outer > max_wheel_speed:
        v = v * max_wheel_speed / outer
    return DriveArgs(v, radius)


def _clamp(v: float, limit: float) -> float:
    return max(-limit, min(limit, v))


def drive_twist(v: float, omega: float, wheel_base: float, max_wheel_speed: float = 0.5) -> bytes:
    """137 Drive for (v, omega), arguments chosen by ``choose_drive``."""
    args = choose_drive(v, omega, wheel_base, max_wheel_speed)
    return drive(args.velocity, args.radius)


# --- LEDs and songs --------------------------------------------------------------------------------------------

class LedBits:
    """Bits of the first LEDs byte. Create 2: debris, spot, dock, check robot; Create: play, advance."""

    DEBRIS = 0x01
    SPOT = 0x02
    DOCK = 0x04
    CHECK_ROBOT = 0x08
    PLAY = 0x02      # Create (1)
    ADVANCE = 0x08   # Create (1)


def leds(bits: int = 0, power_colour: int = 0, power_intensity: int = 0) -> bytes:
    """139 LEDs: ``bits`` (LedBits or'ed), power LED colour 0 green … 255 red, intensity 0 off … 255 full."""
    return bytes([LEDS, _byte(bits, "LED bits"), _byte(power_colour, "power LED colour"),
                  _byte(power_intensity, "power LED intensity")])


@dataclass(frozen=True)
class Note:
    """One note of a song: MIDI number 31..127 (67 = G4, 72 = C5) and a duration in seconds."""

    midi: int
    duration: float

    def to_units(self) -> int:
        """Duration in the OI's units of 1/64 s (1..255)."""
        units = round(_finite(self.duration, "note duration") * 64)
        if not 1 <= units <= 255:
            raise CreateValueError(f"note duration {self.duration} s is outside 1/64 .. 255/64 s")
        return units


MAX_SONG_NOTES = 16


def song(number: int, notes: Sequence[Note | tuple[int, float]], max_song_number: int = 15) -> bytes:
    """140 Song: store ``notes`` (Note or (midi, seconds)) as song ``number`` (0..max_song_number;
    Create 0..15, Create 2 0..4). ``140 0 1 72 32`` is a 0.5 s C5 as song 0."""
    _byte(number, "song number", 0, max_song_number)
    if not 1 <= len(notes) <= MAX_SONG_NOTES:
        raise CreateValueError(f"song length {len(notes)} notes is outside 1..{MAX_SONG_NOTES}")
    out = bytearray([SONG, number, len(notes)])
    for i, note in enumerate(notes):
        note = note if isinstance(note, Note) else Note(*note)
        out.append(_byte(note.midi, f"note {i} MIDI number", 31, 127))
        try:
            out.append(note.to_units())
        except CreateValueError as exc:
            raise CreateValueError(f"note {i}: {exc}") from None
    return bytes(out)


def play(number: int, max_song_number: int = 15) -> bytes:
    """141 Play song ``number`` (works in Safe/Full only)."""
    return bytes([PLAY, _byte(number, "song number", 0, max_song_number)])


# --- sensor packets --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class BumpsWheelDrops:
    """Packet 7."""

    bump_right: bool
    bump_left: bool
    wheel_drop_right: bool
    wheel_drop_left: bool

    @property
    def any_bump(self) -> bool:
        return self.bump_right or self.bump_left

    @property
    def any_wheel_drop(self) -> bool:
        return self.wheel_drop_right or self.wheel_drop_left


CHARGING_STATES = ("not_charging", "reconditioning_charging", "full_charging", "trickle_charging",
                   "waiting", "charging_fault")
OI_MODES = ("off", "passive", "safe", "full")


def _bumps(raw: int) -> BumpsWheelDrops:
    return BumpsWheelDrops(bool(raw & 1), bool(raw & 2), bool(raw & 4), bool(raw & 8))


def _name(table: tuple[str, ...]) -> Callable[[int], str]:
    def decode(raw: int) -> str:
        return table[raw] if raw < len(table) else f"unknown_{raw}"
    return decode


def _scale(factor: float) -> Callable[[int], float]:
    return lambda raw: raw * factor


def _identity(raw: int) -> int:
    return raw


def _flag(raw: int) -> bool:
    return bool(raw & 1)


@dataclass(frozen=True)
class PacketSpec:
    """One sensor packet: id, size in bytes, signedness and the decoder from raw integer to SI / name."""

    id: int
    name: str
    size: int
    signed: bool
    decode: Callable[[int], Any] = _identity
    unit: str = ""

    def raw_from(self, data: bytes) -> int:
        if len(data) != self.size:
            raise CreateValueError(f"packet {self.id} ({self.name}) needs {self.size} bytes, got {len(data)}")
        return int.from_bytes(data, "big", signed=self.signed)

    def encode(self, raw: int) -> bytes:
        """Raw integer -> bytes. Unsigned 16-bit packets also accept negative values (they wrap, like the
        encoder counts); anything else out of range is an error."""
        bits = 8 * self.size
        if self.signed:
            lo, hi = -(1 << bits - 1), (1 << bits - 1) - 1
        else:
            lo, hi = (-(1 << bits - 1) if self.size == 2 else 0), (1 << bits) - 1
        if isinstance(raw, bool) or not isinstance(raw, int) or not lo <= raw <= hi:
            raise CreateValueError(f"packet {self.id} ({self.name}) value {raw!r} outside {lo}..{hi}")
        return (raw & ((1 << bits) - 1)).to_bytes(self.size, "big")


def _specs() -> dict[int, PacketSpec]:
    s: list[PacketSpec] = [
        PacketSpec(7, "bumps_wheel_drops", 1, False, _bumps),
        PacketSpec(8, "wall", 1, False, _flag),
        PacketSpec(9, "cliff_left", 1, False, _flag),
        PacketSpec(10, "cliff_front_left", 1, False, _flag),
        PacketSpec(11, "cliff_front_right", 1, False, _flag),
        PacketSpec(12, "cliff_right", 1, False, _flag),
        PacketSpec(13, "virtual_wall", 1, False, _flag),
        PacketSpec(14, "overcurrents", 1, False),
        PacketSpec(15, "dirt_detect", 1, False),
        PacketSpec(16, "unused_16", 1, False),
        PacketSpec(17, "ir_omni", 1, False),
        PacketSpec(18, "buttons", 1, False),
        PacketSpec(19, "distance", 2, True, _scale(0.001), "m"),
        PacketSpec(20, "angle", 2, True, _scale(math.pi / 180.0), "rad"),
        PacketSpec(21, "charging_state", 1, False, _name(CHARGING_STATES)),
        PacketSpec(22, "voltage", 2, False, _scale(0.001), "V"),
        PacketSpec(23, "current", 2, True, _scale(0.001), "A"),
        PacketSpec(24, "temperature", 1, True, _identity, "degC"),
        PacketSpec(25, "battery_charge", 2, False, _scale(0.001), "Ah"),
        PacketSpec(26, "battery_capacity", 2, False, _scale(0.001), "Ah"),
        PacketSpec(27, "wall_signal", 2, False),
        PacketSpec(28, "cliff_left_signal", 2, False),
        PacketSpec(29, "cliff_front_left_signal", 2, False),
        PacketSpec(30, "cliff_front_right_signal", 2, False),
        PacketSpec(31, "cliff_right_signal", 2, False),
        PacketSpec(32, "unused_32", 1, False),
        PacketSpec(33, "unused_33", 2, False),
        PacketSpec(34, "charging_sources", 1, False),
        PacketSpec(35, "oi_mode", 1, False, _name(OI_MODES)),
        PacketSpec(36, "song_number", 1, False),
        PacketSpec(37, "song_playing", 1, False, _flag),
        PacketSpec(38, "stream_packets", 1, False),
        PacketSpec(39, "requested_velocity", 2, True, _scale(0.001), "m/s"),
        PacketSpec(40, "requested_radius", 2, True, _scale(0.001), "m"),
        PacketSpec(41, "requested_right_velocity", 2, True, _scale(0.001), "m/s"),
        PacketSpec(42, "requested_left_velocity", 2, True, _scale(0.001), "m/s"),
        PacketSpec(43, "left_encoder_counts", 2, False, _identity, "counts"),
        PacketSpec(44, "right_encoder_counts", 2, False, _identity, "counts"),
        PacketSpec(45, "light_bumper", 1, False),
        *(PacketSpec(i, f"light_bump_signal_{i}", 2, False) for i in range(46, 52)),
        PacketSpec(52, "ir_left", 1, False),
        PacketSpec(53, "ir_right", 1, False),
        PacketSpec(54, "left_motor_current", 2, True, _scale(0.001), "A"),
        PacketSpec(55, "right_motor_current", 2, True, _scale(0.001), "A"),
        PacketSpec(56, "main_brush_current", 2, True, _scale(0.001), "A"),
        PacketSpec(57, "side_brush_current", 2, True, _scale(0.001), "A"),
        PacketSpec(58, "stasis", 1, False),
    ]
    return {p.id: p for p in s}


PACKETS: dict[int, PacketSpec] = _specs()
PACKET_IDS_BY_NAME: dict[str, int] = {p.name: p.id for p in PACKETS.values()}


def packet_spec(packet_id: int) -> PacketSpec:
    try:
        return PACKETS[packet_id]
    except KeyError:
        raise CreateValueError(f"unknown sensor packet id {packet_id!r} (groups 0-6/100+ are not supported)") \
            from None


def _check_ids(ids: Iterable[int], field: str) -> list[int]:
    ids = list(ids)
    for i in ids:
        packet_spec(i)
    if not 1 <= len(ids) <= 255:
        raise CreateValueError(f"{field}: {len(ids)} packet ids, need 1..255")
    return ids


def sensors(packet_id: int) -> bytes:
    """142 Sensors: the reply is the packet's data bytes only (``reply_length([packet_id])``)."""
    packet_spec(packet_id)
    return bytes([SENSORS, packet_id])


def query_list(ids: Sequence[int]) -> bytes:
    """149 Query List: the reply is the data bytes of each packet in order, no framing."""
    ids = _check_ids(ids, "query list")
    return bytes([QUERY_LIST, len(ids), *ids])


def stream_frame_length(ids: Sequence[int]) -> int:
    """Total bytes of one stream frame for ``ids`` (header, n, ids and data, checksum)."""
    return 3 + sum(1 + packet_spec(i).size for i in ids)


def stream(ids: Sequence[int], max_frame: int = MAX_STREAM_FRAME) -> bytes:
    """148 Stream: a frame every 15 ms with ``ids``; refuses frames longer than ``max_frame`` bytes."""
    ids = _check_ids(ids, "stream")
    length = stream_frame_length(ids)
    if length > max_frame:
        raise CreateValueError(f"stream frame of {length} bytes is over the {max_frame}-byte limit")
    return bytes([STREAM, len(ids), *ids])


def pause_resume(resume: bool) -> bytes:
    """150 Pause (False) / Resume (True) the stream."""
    return bytes([PAUSE_RESUME, 1 if resume else 0])


def reply_length(ids: Sequence[int]) -> int:
    """Bytes of the reply to Sensors / Query List for ``ids``."""
    return sum(packet_spec(i).size for i in ids)


def decode_packet(packet_id: int, data: bytes) -> Any:
    """Data bytes of one packet -> its decoded value (SI, name, booleans or counts)."""
    spec = packet_spec(packet_id)
    return spec.decode(spec.raw_from(data))


def decode_reply(ids: Sequence[int], data: bytes) -> dict[int, Any]:
    """The reply of Sensors / Query List -> {packet id: decoded value}."""
    need = reply_length(ids)
    if len(data) != need:
        raise CreateValueError(f"reply for packets {list(ids)} needs {need} bytes, got {len(data)}")
    out: dict[int, Any] = {}
    pos = 0
    for i in ids:
        size = PACKETS[i].size
        out[i] = decode_packet(i, data[pos:pos + size])
        pos += size
    return out


def encode_packets(values: Iterable[tuple[int, int]] | Mapping[int, int]) -> bytes:
    """Raw values -> ``[id][data]…`` (the payload of a stream frame)."""
    items = values.items() if isinstance(values, Mapping) else values
    out = bytearray()
    for packet_id, raw in items:
        out.append(packet_id)
        out += packet_spec(packet_id).encode(raw)
    return bytes(out)


def checksum(data: bytes) -> int:
    """The byte that makes ``data`` plus itself sum to 0 mod 256."""
    return (-sum(data)) & 0xFF


def encode_stream_frame(values: Iterable[tuple[int, int]] | Mapping[int, int]) -> bytes:
    """One stream frame ``[19][n][id][data]…[checksum]`` from raw values (what the robot sends)."""
    payload = encode_packets(values)
    if len(payload) > 255:
        raise CreateValueError(f"stream payload of {len(payload)} bytes does not fit the length byte")
    body = bytes([STREAM_HEADER, len(payload)]) + payload
    return body + bytes([checksum(body)])


def split_payload(payload: bytes) -> list[tuple[int, bytes]] | None:
    """``[id][data]…`` -> [(id, data)], or None unless it splits exactly into known packets."""
    out: list[tuple[int, bytes]] = []
    pos = 0
    while pos < len(payload):
        spec = PACKETS.get(payload[pos])
        if spec is None:
            return None
        end = pos + 1 + spec.size
        if end > len(payload):
            return None
        out.append((spec.id, payload[pos + 1:end]))
        pos = end
    return out
