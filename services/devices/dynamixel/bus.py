"""`DynamixelBus`: a Dynamixel Protocol 1.0 / 2.0 bus master over a serial port (no middleware).

Every transaction flushes the input, writes one instruction packet and collects the status packets it asks for
with the resynchronising parser; echoed request bytes (half-duplex adapters without echo cancelling) are
discarded. A reply that does not come is retried `retries` times. A servo that fails `missing_after`
transactions in a row is marked missing: requests to it are refused at once (no bus traffic, no timeout) and it
is re-probed with a single attempt every `reprobe_s` seconds of the injected clock, which unmarks it on success.

Errors: single-servo calls (`read`, `write`, …) raise `DynamixelTimeoutError`, `DynamixelMissingError` or
`DynamixelStatusError` (carrying the error bit names). Group calls (`sync_read`, `read_positions`,
`read_telemetry`, `set_torque`) return what succeeded and leave the per-servo exceptions in `last_errors`.
Alarm bits (1.0: voltage, overheating, overload; 2.0: alert) report hardware state, not a failed instruction:
the data is returned and the names are kept in `alarms` (raised only with `raise_on_alarm`).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import serial

from . import protocol1, protocol2
from .control_tables import DEFAULT_TABLE, ControlTable
from .packets import PacketParser, StatusPacket


class DynamixelError(Exception):
    """Base of the bus errors."""

    def __init__(self, servo_id: int, message: str) -> None:
        super().__init__(f"servo {servo_id}: {message}")
        self.servo_id = servo_id


class DynamixelCommError(DynamixelError):
    """No valid status packet came back (after the retries)."""


class DynamixelTimeoutError(DynamixelCommError):
    """Nothing at all came back within the timeout."""


class DynamixelMissingError(DynamixelCommError):
    """Not sent: the servo is marked missing and its re-probe is not due yet."""


class DynamixelStatusError(DynamixelError):
    """The servo answered with error bits set; `names` lists them (e.g. ("overheating",) or ("range",))."""

    def __init__(self, servo_id: int, names: Sequence[str], error: int, params: bytes = b"") -> None:
        super().__init__(servo_id, f"status error {error:#04x}: {', '.join(names)}")
        self.names = tuple(names)
        self.error = error
        self.params = params  # reply data, valid when only alarm bits are set


@dataclass
class DynamixelBusConfig:
    """Bus settings."""

    baud: int = 1_000_000  # bit/s; AX-12A factory default (X series ships at 57600)
    timeout_s: float = 0.05  # silence that ends a wait for a reply (our choice: > 2× FTDI's 16 ms latency timer)
    retries: int = 1  # extra attempts after a timeout or a corrupt reply (our choice)
    missing_after: int = 3  # consecutive failed transactions before a servo is marked missing (our choice)
    reprobe_s: float = 1.0  # interval between single re-probes of a missing servo, clock seconds (our choice)
    echo: bool | None = None  # adapter echoes our bytes: True / False / None = learn it from the first replies
    status_return_level: int = 2  # what servos answer: 2 all (factory), 1 ping+read, 0 ping only
    raise_on_alarm: bool = False  # also raise DynamixelStatusError on alarm bits (our choice: report, keep data)
    low_latency: bool = True  # ask the serial driver for low latency (FTDI: latency timer 1 ms) where supported


@dataclass
class BusStats:
    """Counters since the bus was opened."""

    transactions: int = 0  # instruction packets written
    replies: int = 0  # status packets accepted
    timeouts: int = 0  # attempts that got no byte back
    corrupt: int = 0  # attempts that got bytes but not the expected valid status
    retries: int = 0  # attempts repeated
    skipped_missing: int = 0  # requests refused without traffic because the servo is marked missing
    echo_bytes: int = 0  # echoed request bytes discarded
    stray: int = 0  # valid status packets from a servo we did not ask


@dataclass(frozen=True)
class Telemetry:
    """Health of one servo in SI-ish units."""

    temperature_c: float  # °C
    load: float  # signed fraction of full load (−1 … 1)
    voltage_v: float  # V
    errors: tuple[str, ...]  # status error names plus, on X series, hardware error status names


@dataclass
class _Health:
    failures: int = 0  # consecutive failed transactions
    missing: bool = False
    next_probe: float = 0.0  # clock time of the next re-probe while missing


@dataclass
class _Exchange:
    got: dict[int, StatusPacket] = field(default_factory=dict)
    received: int = 0  # bytes read (echo excluded)
    bad_frames: int = 0  # headers that did not start a valid packet


class DynamixelBus:
    """A Dynamixel bus on a serial port; see the module docstring.

    `port` is a device path or pyserial URL, or an open serial-like object (read/write/reset_input_buffer,
    in_waiting, timeout). `baud` and `timeout_s`, when given, override `config`. `clock` (default
    `time.monotonic`) paces the re-probing of missing servos. `table` is the control table the helpers use
    (default AX-12A on Protocol 1.0, XL430-W250 on 2.0; all X series share the addresses).
    """

    def __init__(
        self,
        port: str | Any,
        protocol: int,
        baud: int | None = None,
        timeout_s: float | None = None,
        *,
        config: DynamixelBusConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
        table: ControlTable | None = None,
    ) -> None:
        if protocol not in (1, 2):
            raise ValueError(f"protocol {protocol!r} is not 1 or 2")
        cfg = DynamixelBusConfig(**vars(config)) if config is not None else DynamixelBusConfig()
        if baud is not None:
            cfg.baud = baud
        if timeout_s is not None:
            cfg.timeout_s = timeout_s
        if cfg.timeout_s <= 0:
            raise ValueError(f"timeout_s {cfg.timeout_s} must be > 0")
        if cfg.retries < 0 or cfg.missing_after < 1:
            raise ValueError(f"retries {cfg.retries} must be ≥ 0 and missing_after {cfg.missing_after} ≥ 1")
        self.config = cfg
        self.protocol = protocol
        self.table = table or DEFAULT_TABLE[protocol]
        if self.table.protocol != protocol:
            raise ValueError(f"table {self.table.model} is for Protocol {self.table.protocol}, not {protocol}")
        self._codec = protocol1 if protocol == 1 else protocol2
        self._clock = clock
        self._lock = threading.RLock()
        self._parser: PacketParser = self._codec.parser("status")
        self._health: dict[int, _Health] = {}
        self._echo: bool | None = cfg.echo  # what we know of the adapter's echo (None: not yet known)
        self.stats = BusStats()
        self.alarms: dict[int, tuple[str, ...]] = {}  # latest alarm names per servo (absent = none)
        self.last_errors: dict[int, DynamixelError] = {}  # per-servo failures of the last group call
        if isinstance(port, str):
            self._ser = serial.serial_for_url(port, baudrate=cfg.baud, timeout=cfg.timeout_s)
            self._owns = True
        else:
            self._ser = port
            self._ser.timeout = cfg.timeout_s
            self._owns = False
        if cfg.low_latency and hasattr(self._ser, "set_low_latency_mode"):
            try:
                self._ser.set_low_latency_mode(True)
            except (OSError, ValueError, NotImplementedError, AttributeError):
                pass  # not a driver that has it (pty, socket, …)

    # --- lifecycle ---------------------------------------------------------------------------------------------

    def close(self) -> None:
        """Close the port if this bus opened it."""
        if self._owns:
            self._ser.close()

    def __enter__(self) -> DynamixelBus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- health ------------------------------------------------------------------------------------------------

    @property
    def missing(self) -> frozenset[int]:
        """Ids currently marked missing."""
        with self._lock:
            return frozenset(i for i, h in self._health.items() if h.missing)

    def forget(self, servo_id: int) -> None:
        """Drop what the bus knows about a servo's health (it is no longer missing)."""
        with self._lock:
            self._health.pop(servo_id, None)

    def _gate(self, servo_id: int) -> str:
        h = self._health.get(servo_id)
        if h is None or not h.missing:
            return "ok"
        return "probe" if self._clock() >= h.next_probe else "skip"

    def _record_ok(self, servo_id: int) -> None:
        h = self._health.setdefault(servo_id, _Health())
        h.failures = 0
        h.missing = False

    def _record_fail(self, servo_id: int) -> None:
        h = self._health.setdefault(servo_id, _Health())
        h.failures += 1
        if h.missing or h.failures >= self.config.missing_after:
            h.missing = True
            h.next_probe = self._clock() + self.config.reprobe_s

    def _refuse(self, servo_id: int) -> DynamixelMissingError:
        self.stats.skipped_missing += 1
        return DynamixelMissingError(servo_id, "marked missing; next re-probe not due")

    # --- wire --------------------------------------------------------------------------------------------------

    def _read_chunk(self) -> bytes:
        waiting = getattr(self._ser, "in_waiting", 0) or 1
        return bytes(self._ser.read(waiting))

    def _exchange(self, tx: bytes, reply_ids: Sequence[int]) -> _Exchange:
        """One attempt: flush, write `tx`, collect the status packets of `reply_ids` until all came or silence."""
        ser = self._ser
        ser.reset_input_buffer()
        self._parser.clear()
        bad_before = self._parser.stats.bad_frames
        ser.write(tx)
        self.stats.transactions += 1
        result = _Exchange()
        echo = self._echo
        if not reply_ids:
            if echo:
                echoed = bytes(ser.read(len(tx)))  # consume our echo so it cannot precede the next reply
                self.stats.echo_bytes += len(echoed)
            return result
        wanted = set(reply_ids)
        pending: bytearray | None = bytearray() if echo is not False else None  # bytes that may be our echo
        stripped = False
        byte_s = 10.0 / self.config.baud  # 8N1: 10 bits a byte
        deadline = time.monotonic() + len(tx) * byte_s + self.config.timeout_s * (1 + len(reply_ids))

        def accept(packets: Iterable[Any]) -> None:
            for p in packets:
                if isinstance(p, StatusPacket) and p.id in wanted and p.id not in result.got:
                    result.got[p.id] = p
                else:
                    self.stats.stray += 1

        while len(result.got) < len(wanted):
            chunk = self._read_chunk()
            if not chunk:
                break  # silence for timeout_s
            result.received += len(chunk)
            if pending is None:
                accept(self._parser.feed(chunk))
            else:
                pending += chunk
                if len(pending) < len(tx) and tx.startswith(pending):
                    pass  # could still be our echo: wait for the rest
                elif pending.startswith(tx):
                    stripped = True
                    self.stats.echo_bytes += len(tx)
                    result.received -= len(tx)
                    rest, pending = bytes(pending[len(tx) :]), None
                    accept(self._parser.feed(rest))
                else:
                    data, pending = bytes(pending), None
                    accept(self._parser.feed(data))
            if time.monotonic() > deadline:
                break
        if len(result.got) < len(wanted):
            if pending:
                accept(self._parser.feed(bytes(pending)))
            accept(self._parser.drain())
        if echo is None and result.got:
            self._echo = stripped  # a reply came: now we know whether this adapter echoes
        elif stripped and echo is None and len(result.got) < len(wanted):
            # Echo not known yet: what looked like our echo may have been the reply (a Protocol 1.0 status can
            # equal its request byte for byte, e.g. a ping answered with the voltage bit). Read it as one.
            accept(self._codec.parser("status").feed(tx))
        result.bad_frames = self._parser.stats.bad_frames - bad_before
        return result

    def _unicast(
        self, servo_id: int, tx: bytes, expect_params: int | None, gated: bool = True, retries: int | None = None
    ) -> StatusPacket:
        """Send to one servo with retries and health tracking; return its status (error bits not yet checked)."""
        mode = self._gate(servo_id) if gated else "ok"
        if mode == "skip":
            raise self._refuse(servo_id)
        attempts = 1 if mode == "probe" else 1 + (self.config.retries if retries is None else retries)
        failure: DynamixelCommError = DynamixelTimeoutError(servo_id, f"no reply within {self.config.timeout_s} s")
        for attempt in range(attempts):
            if attempt:
                self.stats.retries += 1
            ex = self._exchange(tx, [servo_id])
            status = ex.got.get(servo_id)
            if status is None:
                if ex.received:
                    self.stats.corrupt += 1
                    failure = DynamixelCommError(servo_id, f"no valid status in {ex.received} bytes received")
                else:
                    self.stats.timeouts += 1
                    failure = DynamixelTimeoutError(servo_id, f"no reply within {self.config.timeout_s} s")
                continue
            self.stats.replies += 1
            if {"checksum", "crc"} & set(status.errors) and attempt + 1 < attempts:
                continue  # the servo received a corrupted packet: send it again
            failed = set(status.errors) & self._codec.FAILURE_ERRORS
            if expect_params is not None and not failed and len(status.params) != expect_params:
                self.stats.corrupt += 1
                failure = DynamixelCommError(
                    servo_id, f"status has {len(status.params)} data bytes, expected {expect_params}"
                )
                continue
            self._record_ok(servo_id)
            return status
        if gated:
            self._record_fail(servo_id)
        raise failure

    def _check(self, status: StatusPacket) -> StatusPacket:
        """Record alarms; raise `DynamixelStatusError` for failure bits (and alarms if configured)."""
        names = set(status.errors)
        alarms = tuple(n for n in status.errors if n in self._codec.ALARM_ERRORS)
        if alarms:
            self.alarms[status.id] = alarms
        else:
            self.alarms.pop(status.id, None)
        if names & self._codec.FAILURE_ERRORS or (alarms and self.config.raise_on_alarm):
            raise DynamixelStatusError(status.id, status.errors, status.error, status.params)
        return status

    def _needs_status(self, instruction: int) -> bool:
        level = self.config.status_return_level
        if instruction == self._codec.Instruction.PING:
            return True
        if instruction == self._codec.Instruction.READ:
            return level >= 1
        return level >= 2

    # --- instructions ------------------------------------------------------------------------------------------

    def ping(self, servo_id: int) -> bool:
        """Ping one servo (always sent, even when marked missing; a reply unmarks it). True if it answered."""
        with self._lock:
            try:
                status = self._unicast(servo_id, self._codec.ping(servo_id), None, gated=False)
            except DynamixelCommError:
                return False
            self._check_alarms_only(status)
            return True

    def _check_alarms_only(self, status: StatusPacket) -> None:
        try:
            self._check(status)
        except DynamixelStatusError:
            pass

    def scan(self, ids: Iterable[int] | None = None, retries: int = 0) -> dict[int, int]:
        """Ping each id (default every id) with `retries` retries; return {id: model number} of those found."""
        found: dict[int, int] = {}
        id_list = list(range(self._codec.MAX_ID + 1)) if ids is None else list(ids)
        with self._lock:
            for servo_id in id_list:
                ping = self._codec.ping(servo_id)
                try:
                    status = self._unicast(servo_id, ping, None, gated=False, retries=retries)
                except DynamixelCommError:
                    continue
                self._check_alarms_only(status)
                if self.protocol == 2 and len(status.params) >= 2:
                    found[servo_id] = int.from_bytes(status.params[:2], "little")
                    continue
                read = protocol1.read(servo_id, 0, 2)
                try:
                    model = self._check(self._unicast(servo_id, read, 2, gated=False, retries=retries)).params
                    found[servo_id] = int.from_bytes(model, "little")
                except DynamixelError:
                    found[servo_id] = -1  # answered the ping, not the read: model unknown
        return found

    def read(self, servo_id: int, address: int, length: int) -> bytes:
        """Read `length` bytes at `address` of one servo."""
        with self._lock:
            status = self._unicast(servo_id, self._codec.read(servo_id, address, length), length)
            return self._check(status).params

    def write(self, servo_id: int, address: int, data: bytes | bytearray) -> None:
        """Write `data` at `address` of one servo; waits for its status unless status_return_level < 2."""
        self._send_write(servo_id, self._codec.write(servo_id, address, data), self._codec.Instruction.WRITE)

    def reg_write(self, servo_id: int, address: int, data: bytes | bytearray) -> None:
        """Register a write, applied by `action()`."""
        self._send_write(servo_id, self._codec.reg_write(servo_id, address, data), self._codec.Instruction.REG_WRITE)

    def action(self, servo_id: int | None = None) -> None:
        """Apply registered writes (default: broadcast, no reply)."""
        sid = self._codec.BROADCAST_ID if servo_id is None else servo_id
        self._send_write(sid, self._codec.action(sid), self._codec.Instruction.ACTION)

    def reboot(self, servo_id: int) -> None:
        """Protocol 2.0 REBOOT (clears hardware errors; torque comes back off)."""
        if self.protocol != 2:
            raise ValueError("reboot: Protocol 1.0 has no REBOOT instruction")
        self._send_write(servo_id, protocol2.reboot(servo_id), protocol2.Instruction.REBOOT)

    def _send_write(self, servo_id: int, tx: bytes, instruction: int) -> None:
        with self._lock:
            if servo_id == self._codec.BROADCAST_ID or not self._needs_status(instruction):
                self._exchange(tx, [])
                return
            self._check(self._unicast(servo_id, tx, None))

    def sync_write(self, address: int, size: int, data: Mapping[int, bytes | bytearray]) -> None:
        """SYNC WRITE `size` bytes at `address` to every id of `data` in one broadcast packet (no reply)."""
        with self._lock:
            self._exchange(self._codec.sync_write(address, size, data), [])

    def sync_read(self, address: int, size: int, ids: Iterable[int]) -> dict[int, bytes]:
        """Read `size` bytes at `address` of every servo: one SYNC READ on 2.0, one READ per servo on 1.0.

        Returns {id: data} for the servos that answered cleanly; the others' exceptions are in `last_errors`.
        On 2.0 a servo missing from the SYNC READ replies is retried with single READs; servos marked missing
        are left out of the group and re-probed alone.
        """
        return {sid: st.params for sid, st in self._group_read(address, size, ids).items()}

    def _group_read(self, address: int, size: int, ids: Iterable[int]) -> dict[int, StatusPacket]:
        with self._lock:
            self.last_errors = {}
            id_list = list(dict.fromkeys(ids))
            out: dict[int, StatusPacket] = {}
            if self.protocol == 1:
                for sid in id_list:
                    try:
                        out[sid] = self._check(self._unicast(sid, protocol1.read(sid, address, size), size))
                    except DynamixelError as exc:
                        self.last_errors[sid] = exc
                return out
            active: list[int] = []
            probes: list[int] = []
            for sid in id_list:
                mode = self._gate(sid)
                if mode == "ok":
                    active.append(sid)
                elif mode == "probe":
                    probes.append(sid)
                else:
                    self.last_errors[sid] = self._refuse(sid)
            got: dict[int, StatusPacket] = {}
            if active:
                ex = self._exchange(protocol2.sync_read(address, size, active), active)
                for sid, status in ex.got.items():
                    self.stats.replies += 1
                    if set(status.errors) & protocol2.FAILURE_ERRORS or len(status.params) == size:
                        got[sid] = status
                    else:
                        self.stats.corrupt += 1
                if len(got) < len(active):
                    if ex.bad_frames:
                        self.stats.corrupt += 1
                    else:
                        self.stats.timeouts += 1
            for sid in active:
                if sid in got:
                    self._record_ok(sid)
                    try:
                        out[sid] = self._check(got[sid])
                    except DynamixelStatusError as exc:
                        self.last_errors[sid] = exc
                elif self.config.retries:
                    # Retry alone: a servo that stalls a sync read must not cost its neighbours their replies.
                    self.stats.retries += 1
                    read = protocol2.read(sid, address, size)
                    try:
                        out[sid] = self._check(self._unicast(sid, read, size, retries=self.config.retries - 1))
                    except DynamixelError as exc:
                        self.last_errors[sid] = exc
                else:
                    self._record_fail(sid)
                    self.last_errors[sid] = DynamixelTimeoutError(sid, "no valid reply to SYNC READ")
            for sid in probes:
                try:
                    out[sid] = self._check(self._unicast(sid, protocol2.read(sid, address, size), size))
                except DynamixelError as exc:
                    self.last_errors[sid] = exc
            return {sid: out[sid] for sid in id_list if sid in out}

    # --- registers by name -------------------------------------------------------------------------------------

    def read_register(self, servo_id: int, name: str) -> int:
        """Read one register of `self.table` by name."""
        address, size = self.table.register(name)
        return self.table.decode(name, self.read(servo_id, address, size))

    def write_register(self, servo_id: int, name: str, value: int) -> None:
        """Write one register of `self.table` by name."""
        self.write(servo_id, self.table.address(name), self.table.encode(name, value))

    # --- helpers -----------------------------------------------------------------------------------------------

    def set_torque(self, servo_ids: Iterable[int], on: bool) -> set[int]:
        """Torque on (hold / follow goals) or off (limp); return the ids that acknowledged (`last_errors` the rest)."""
        with self._lock:
            errors: dict[int, DynamixelError] = {}
            acked: set[int] = set()
            address = self.table.address("torque_enable")
            for sid in dict.fromkeys(servo_ids):
                try:
                    self.write(sid, address, b"\x01" if on else b"\x00")
                    acked.add(sid)
                except DynamixelError as exc:
                    errors[sid] = exc
            self.last_errors = errors
            return acked

    def read_positions(self, servo_ids: Iterable[int]) -> dict[int, int]:
        """Present positions in ticks of the servos that answered (`last_errors` for the others)."""
        address, size = self.table.register("present_position")
        data = self.sync_read(address, size, servo_ids)
        return {sid: self.table.decode("present_position", raw) for sid, raw in data.items()}

    def read_position_limits(self, servo_id: int) -> tuple[int, int]:
        """The servo's own goal range in ticks, (lowest, highest): CW/CCW Angle Limit on Protocol 1.0, Min/Max
        Position Limit on 2.0, in one read. A servo rejects a goal outside it (an AX with both limits 0 is in
        wheel mode and has none: the whole range)."""
        t = self.table
        low, high = ("cw_angle_limit", "ccw_angle_limit") if self.protocol == 1 else ("min_position_limit",
                                                                                       "max_position_limit")
        start = min(t.address(low), t.address(high))
        end = max(t.address(n) + t.size(n) for n in (low, high))
        data = self.read(servo_id, start, end - start)
        lo, hi = _field(t, data, start, low), _field(t, data, start, high)
        if self.protocol == 1 and lo == hi == 0:
            return 0, t.ticks_max
        return lo, hi

    def write_goal_positions(self, goals: Mapping[int, int]) -> None:
        """Goal positions in ticks, in one SYNC WRITE (servos with torque off store them and do not move)."""
        if not goals:
            return
        address, size = self.table.register("goal_position")
        data = {
            sid: self.table.encode("goal_position", self.table.check_ticks(ticks, f"goal position of id {sid}"))
            for sid, ticks in goals.items()
        }
        self.sync_write(address, size, data)

    def read_telemetry(self, servo_ids: Iterable[int]) -> dict[int, Telemetry]:
        """Temperature, load, voltage and error names of the servos that answered (`last_errors` the others)."""
        t = self.table
        names = (t.load_register, t.voltage_register, "present_temperature")
        start = min(t.address(n) for n in names)
        end = max(t.address(n) + t.size(n) for n in names)
        with self._lock:
            statuses = self._group_read(start, end - start, servo_ids)
            errors = dict(self.last_errors)
            out: dict[int, Telemetry] = {}
            for sid, status in statuses.items():
                error_names = status.errors
                if "alert" in error_names and "hardware_error_status" in t.registers:
                    try:
                        hw = self.read_register(sid, "hardware_error_status")
                        error_names = error_names + t.hardware_errors(hw)
                    except DynamixelError as exc:
                        errors[sid] = exc
                raw = status.params
                out[sid] = Telemetry(
                    temperature_c=t.temperature_to_c(_field(t, raw, start, "present_temperature")),
                    load=t.load_to_fraction(_field(t, raw, start, t.load_register)),
                    voltage_v=t.voltage_to_v(_field(t, raw, start, t.voltage_register)),
                    errors=error_names,
                )
            self.last_errors = errors
            return out


def _field(table: ControlTable, data: bytes, start: int, name: str) -> int:
    """Decode register `name` out of `data` read from address `start`."""
    offset = table.address(name) - start
    return table.decode(name, data[offset : offset + table.size(name)])
