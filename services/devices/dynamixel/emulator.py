"""A Dynamixel bus emulator on a pseudo-terminal: AX-12A (Protocol 1.0) or X-series (Protocol 2.0) servos.

The emulator owns the master side of `os.openpty()`; a driver opens `.port` (the slave path) like a real
USB-serial adapter, so the real bus code runs unchanged. A daemon thread parses instruction packets with our
own codec and answers like servos do: control tables in memory, return delay honoured, status return level
honoured, broadcast packets unanswered (except a Protocol 2.0 broadcast ping and sync read, which every addressed
servo answers in turn), torque off = limp, torque on = present position moves towards the goal at the moving
speed. Test switches: `move_by_hand`, `set_error`, `set_missing`, `corrupt_replies`, `inject_garbage`.

Per-servo position limits (`limits={id: (lowest, highest)}` in ticks: CW/CCW Angle Limit on 1.0, Min/Max Position
Limit on 2.0) make a goal outside them rejected as a real servo does: not applied, and the status (to a unicast
write) carries Protocol 1.0's Angle Limit Error bit or Protocol 2.0's Data Limit Error (result code 6, "the data
value exceeds the limit value"). A SYNC WRITE has no status: the servo just does not take that goal.

Run one by hand: `python -m services.devices.dynamixel.emulator --protocol 1 --ids 1,2,3,4` prints the pty path.
"""

from __future__ import annotations

import argparse
import os
import select
import sys
import threading
import time
import tty
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

from . import protocol1, protocol2
from .control_tables import DEFAULT_TABLE, ControlTable, RegisterError, table_for
from .packets import InstructionPacket, PacketError

_HW_ALIASES = {"voltage": "input_voltage"}  # Protocol 1.0 name accepted for the X series input voltage bit


@dataclass
class DynamixelEmulatorConfig:
    """Settings of the emulated bus."""

    return_delay_us: int = 0  # initial return delay of every servo, µs (our choice: 0 for fast tests; AX/X ship 500)
    echo: bool = False  # echo every received byte back first, as a half-duplex adapter without echo cancel does
    poll_s: float = 0.002  # how often the thread wakes to advance the motion when the bus is idle (our choice)


class _Servo:
    """One emulated servo: its control table in memory plus a float position for smooth motion."""

    def __init__(self, table: ControlTable, servo_id: int, return_delay_us: int) -> None:
        self.table = table
        self.mem = bytearray(table.memory_size())
        for name in table.registers:
            self.set(name, table.defaults.get(name, 0))
        self.set("id", servo_id)
        self.set("return_delay_time", min(255, max(0, round(return_delay_us / 2))))
        self.pos = float(self.get("present_position"))
        self.missing = False
        self.injected: set[str] = set()  # error names added to every status (not X hardware errors)
        self.pending: tuple[int, bytes] | None = None  # registered write (address, data)
        self.requests = 0  # packets that asked this servo for a reply

    @property
    def id(self) -> int:
        return self.mem[self.table.address("id")]

    def get(self, name: str) -> int:
        addr, size = self.table.register(name)
        return self.table.decode(name, self.mem[addr : addr + size])

    def set(self, name: str, value: int) -> None:
        addr, size = self.table.register(name)
        self.mem[addr : addr + size] = self.table.encode(name, value)

    def reset(self, keep: Iterable[str]) -> None:
        """Writable registers back to factory values, except those in `keep`; sensor registers untouched."""
        keep = set(keep)
        for name in self.table.registers:
            if name in keep or (name in self.table.read_only and name not in ("model_number", "firmware_version")):
                continue
            self.set(name, self.table.defaults.get(name, 0))
        self.pending = None

    def touches(self, address: int, length: int, names: Iterable[str]) -> list[str]:
        """Names of the registers among `names` that overlap `[address, address + length)`."""
        hits = []
        for name in names:
            addr, size = self.table.register(name)
            if addr < address + length and address < addr + size:
                hits.append(name)
        return hits


class DynamixelEmulator:
    """Emulated Dynamixel servos answering on a pseudo-terminal; see the module docstring."""

    def __init__(
        self,
        protocol: int,
        servos: Mapping[int, str | ControlTable],
        config: DynamixelEmulatorConfig | None = None,
        clock: Callable[[], float] = time.monotonic,
        start: bool = True,
        limits: Mapping[int, tuple[int, int]] | None = None,
    ) -> None:
        if protocol not in (1, 2):
            raise ValueError(f"protocol {protocol!r} is not 1 or 2")
        self.protocol = protocol
        self.config = config or DynamixelEmulatorConfig()
        self._codec = protocol1 if protocol == 1 else protocol2
        self._clock = clock
        self._servos: list[_Servo] = []
        for servo_id, model in servos.items():
            table = table_for(model)
            if table.protocol != protocol:
                raise ValueError(f"servo {servo_id}: {table.model} speaks Protocol {table.protocol}, not {protocol}")
            if not 0 <= servo_id <= self._codec.MAX_ID:
                raise ValueError(f"servo id {servo_id} out of range 0..{self._codec.MAX_ID}")
            self._servos.append(_Servo(table, servo_id, self.config.return_delay_us))
        self._lock = threading.RLock()
        for servo_id, (lowest, highest) in (limits or {}).items():
            self.set_limits(servo_id, lowest, highest)
        self._bad_ids: list[int] = []
        self._parser = self._codec.parser("instruction", on_bad=self._on_bad)
        self._corrupt = 0
        self._garbage = b""
        self._last = clock()
        self.packets_received = 0  # valid instruction packets parsed
        self.faults: list[str] = []  # exceptions raised while handling packets (tests assert it stays empty)
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # byte-transparent even for clients that do not configure the tty
        os.set_blocking(self._master, False)  # a client that never reads must not block the thread
        self._port = os.ttyname(self._slave)
        self._wake_r, self._wake_w = os.pipe()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="dynamixel-emulator", daemon=True)
        self._closed = False
        if start:
            self._thread.start()

    # --- test / user API ---------------------------------------------------------------------------------------

    @property
    def port(self) -> str:
        """Path of the pty slave: open it as the serial port."""
        return self._port

    @property
    def ids(self) -> list[int]:
        """Current ids of the emulated servos (a write to `id` changes them)."""
        with self._lock:
            return sorted(s.id for s in self._servos)

    def table(self, servo_id: int) -> ControlTable:
        """Control table of a servo."""
        return self._servo(servo_id).table

    def register(self, servo_id: int, name: str) -> int:
        """Current value of a register (motion brought up to date first)."""
        with self._lock:
            self._advance(self._clock())
            return self._servo(servo_id).get(name)

    def set_register(self, servo_id: int, name: str, value: int) -> None:
        """Set a register as the hardware would (e.g. present_temperature); bypasses the read-only check."""
        with self._lock:
            self._advance(self._clock())
            servo = self._servo(servo_id)
            servo.set(name, value)
            if name == "present_position":
                servo.pos = float(value)

    def set_limits(self, servo_id: int, lowest: int, highest: int) -> None:
        """Set a servo's own position limits in ticks (its EEPROM: CW/CCW Angle Limit or Min/Max Position Limit)."""
        with self._lock:
            servo = self._servo(servo_id)
            servo.table.check_ticks(lowest, "lowest limit")
            servo.table.check_ticks(highest, "highest limit")
            if not lowest <= highest:
                raise ValueError(f"servo {servo_id}: lowest limit {lowest} above highest {highest}")
            low, high = ("cw_angle_limit", "ccw_angle_limit") if self.protocol == 1 else ("min_position_limit",
                                                                                           "max_position_limit")
            servo.set(low, lowest)
            servo.set(high, highest)

    def move_by_hand(self, servo_id: int, ticks: int) -> None:
        """Turn the horn to `ticks`. A limp servo stays there; a servo with torque on drives back to its goal."""
        with self._lock:
            self._advance(self._clock())
            servo = self._servo(servo_id)
            servo.table.check_ticks(ticks, "hand position")
            servo.pos = float(ticks)
            servo.set("present_position", ticks)

    def set_error(self, servo_id: int, name: str, on: bool = True) -> None:
        """Raise (or clear) an error in every status packet of the servo.

        Protocol 1.0: any error bit name (voltage, angle_limit, overheating, range, checksum, overload,
        instruction). Protocol 2.0: "alert", a result code name (result_fail, instruction, crc, range, length,
        limit, access) or a hardware error name (input_voltage, overheating, motor_encoder, electrical_shock,
        overload), which sets that bit of hardware_error_status and so the alert bit.
        """
        with self._lock:
            servo = self._servo(servo_id)
            if self.protocol == 1:
                protocol1.error_byte([name])  # validates the name
                target = name
            else:
                hw = _HW_ALIASES.get(name, name)
                bits = {n: b for b, n in servo.table.hardware_error_bits.items()}
                if hw in bits:
                    value = servo.get("hardware_error_status")
                    value = value | (1 << bits[hw]) if on else value & ~(1 << bits[hw])
                    servo.set("hardware_error_status", value)
                    return
                protocol2.error_byte([name])  # validates the name
                target = name
                if on and target in protocol2.FAILURE_ERRORS:
                    servo.injected -= protocol2.FAILURE_ERRORS  # one result code at a time
            if on:
                servo.injected.add(target)
            else:
                servo.injected.discard(target)

    def clear_errors(self, servo_id: int) -> None:
        """Remove every injected error (and, Protocol 2.0, the hardware error status)."""
        with self._lock:
            servo = self._servo(servo_id)
            servo.injected.clear()
            if self.protocol == 2:
                servo.set("hardware_error_status", 0)

    def set_missing(self, servo_id: int, missing: bool = True) -> None:
        """Unplug (True) or plug back (False) a servo: a missing servo ignores everything."""
        with self._lock:
            self._servo(servo_id).missing = missing

    def corrupt_replies(self, n: int) -> None:
        """Corrupt the checksum/CRC of the next `n` status packets."""
        with self._lock:
            self._corrupt = n

    def inject_garbage(self, data: bytes) -> None:
        """Send `data` just before the next status packet (noise, a reset banner, a false header)."""
        with self._lock:
            self._garbage += data

    def requests(self, servo_id: int) -> int:
        """Packets that asked this servo for a reply (unicast to it, or a sync read listing it), even while missing."""
        with self._lock:
            return self._servo(servo_id).requests

    def close(self) -> None:
        """Stop the thread and close the pty."""
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        os.write(self._wake_w, b"x")
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        for fd in (self._master, self._slave, self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> DynamixelEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- internals ---------------------------------------------------------------------------------------------

    def _servo(self, servo_id: int) -> _Servo:
        for servo in self._servos:
            if servo.id == servo_id:
                return servo
        raise ValueError(f"no emulated servo with id {servo_id}")

    def _find(self, servo_id: int) -> _Servo | None:
        for servo in self._servos:
            if servo.id == servo_id:
                return servo
        return None

    def _on_bad(self, reason: str, bad_id: int | None) -> None:
        if bad_id is not None:
            self._bad_ids.append(bad_id)

    def _advance(self, now: float) -> None:
        dt = max(0.0, now - self._last)
        self._last = now
        for s in self._servos:
            t = s.table
            speed = 0.0
            moving = 0
            if s.get("torque_enable"):
                goal = s.get("goal_position")
                ticks_per_s = t.moving_speed_to_rad_s(s.get(t.speed_register)) / t.rad_per_tick
                diff = goal - s.pos
                step = ticks_per_s * dt
                if abs(diff) <= step:
                    s.pos = float(goal)
                else:
                    s.pos += step if diff > 0 else -step
                    moving = 1
                    speed = (ticks_per_s if diff > 0 else -ticks_per_s) * t.rad_per_tick
            s.set("present_position", min(max(round(s.pos), 0), t.ticks_max))
            s.set(t.present_speed_register, t.encode_present_speed(speed))
            s.set("moving", moving)

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([self._master, self._wake_r], [], [], self.config.poll_s)
            except (OSError, ValueError):
                return
            data = b""
            if self._master in ready:
                try:
                    data = os.read(self._master, 4096)
                except BlockingIOError:
                    continue
                except OSError:
                    time.sleep(self.config.poll_s)
                    continue
            out: list[tuple[float, bytes]] = []
            with self._lock:
                self._advance(self._clock())
                if data:
                    if self.config.echo:
                        out.append((0.0, data))
                    self._bad_ids.clear()
                    packets = self._parser.feed(data)
                    for bad_id in self._bad_ids:
                        out += self._checksum_error(bad_id)
                    for pkt in packets:
                        self.packets_received += 1
                        try:
                            out += self._handle(pkt)  # type: ignore[arg-type]  # instruction parser
                        except Exception as exc:  # noqa: BLE001  # a bug must not kill the bus: record it
                            self.faults.append(f"{pkt!r}: {exc!r}")
            for delay, raw in out:
                if delay > 0:
                    time.sleep(delay)
                self._write(raw)

    def _write(self, raw: bytes) -> None:
        view = memoryview(raw)
        while view and not self._stop.is_set():
            try:
                n = os.write(self._master, view)
            except BlockingIOError:
                return  # nobody is reading and the pty is full: the bytes are lost, as on a real bus
            except OSError:
                return
            view = view[n:]

    # --- packet handling (called with the lock held) -------------------------------------------------------------

    def _status(
        self, servo: _Servo, result: str | None, params: bytes = b"", reply_id: int | None = None
    ) -> tuple[float, bytes]:
        """Frame a status packet, with the servo's return delay, injected errors and test corruption.

        `reply_id` is the id the instruction was sent to (a servo whose id was just written answers as before).
        """
        sid = servo.id if reply_id is None else reply_id
        if self.protocol == 1:
            names = set(servo.injected)
            if result:
                names.add(result)
            raw = protocol1.encode_status(sid, protocol1.error_byte(names), params)
        else:
            names = set(servo.injected)
            injected_result = names & protocol2.FAILURE_ERRORS
            if result and not injected_result:
                names.add(result)
            if servo.get("hardware_error_status"):
                names.add("alert")
            raw = protocol2.encode_status(sid, protocol2.error_byte(names), params)
        if self._corrupt > 0:
            self._corrupt -= 1
            raw = raw[:-1] + bytes([raw[-1] ^ 0xFF])
        if self._garbage:
            raw = self._garbage + raw
            self._garbage = b""
        delay = servo.get("return_delay_time") * 2e-6
        return delay, raw

    def _replies_to(self, servo: _Servo, instruction: int) -> bool:
        level = servo.get("status_return_level")
        if instruction == self._codec.Instruction.PING:
            return True
        if instruction in (self._codec.Instruction.READ, getattr(self._codec.Instruction, "SYNC_READ", -1)):
            return level >= 1
        return level >= 2

    def _checksum_error(self, bad_id: int) -> list[tuple[float, bytes]]:
        servo = self._find(bad_id)
        if servo is None or servo.missing:
            return []
        servo.requests += 1
        return [self._status(servo, "checksum" if self.protocol == 1 else "crc")]

    def _handle(self, pkt: InstructionPacket) -> list[tuple[float, bytes]]:
        inst = pkt.instruction
        codec = self._codec
        if pkt.id == codec.BROADCAST_ID:
            return self._broadcast(pkt)
        servo = self._find(pkt.id)
        if servo is None:
            return []
        servo.requests += 1
        if servo.missing:
            return []
        replies = self._replies_to(servo, inst)  # the level in force when the packet arrived
        result, data = self._execute(servo, inst, pkt.params)
        if not replies:
            return []
        return [self._status(servo, result, data, reply_id=pkt.id)]

    def _broadcast(self, pkt: InstructionPacket) -> list[tuple[float, bytes]]:
        codec = self._codec
        inst = pkt.instruction
        present = [s for s in self._servos if not s.missing]
        if inst == codec.Instruction.SYNC_WRITE:
            self._sync_write(pkt.params, present)
            return []
        if self.protocol == 2 and inst == protocol2.Instruction.SYNC_READ:
            return self._sync_read(pkt.params)
        if self.protocol == 2 and inst == protocol2.Instruction.PING:
            out = []
            for servo in sorted(self._servos, key=lambda s: s.id):
                servo.requests += 1
                if not servo.missing:
                    out.append(self._status(servo, *self._execute(servo, inst, pkt.params)))
            return out
        for servo in present:  # broadcast write, reg write, action, …: everyone obeys, nobody answers
            self._execute(servo, inst, pkt.params)
        return []

    def _sync_write(self, params: bytes, servos: list[_Servo]) -> None:
        if self.protocol == 1:
            if len(params) < 2:
                return
            address, size, body = params[0], params[1], params[2:]
        else:
            if len(params) < 4:
                return
            address = int.from_bytes(params[0:2], "little")
            size = int.from_bytes(params[2:4], "little")
            body = params[4:]
        step = size + 1
        if size == 0 or len(body) % step:
            return  # malformed: a servo ignores it
        by_id = {s.id: s for s in servos}
        for k in range(0, len(body), step):
            servo = by_id.get(body[k])
            if servo is not None:
                self._write_mem(servo, address, body[k + 1 : k + step], apply=True)

    def _sync_read(self, params: bytes) -> list[tuple[float, bytes]]:
        if len(params) < 5:
            return []
        address = int.from_bytes(params[0:2], "little")
        size = int.from_bytes(params[2:4], "little")
        out = []
        for servo_id in params[4:]:
            servo = self._find(servo_id)
            if servo is None:
                continue
            servo.requests += 1
            if servo.missing or not self._replies_to(servo, protocol2.Instruction.SYNC_READ):
                continue
            result, data = self._read_mem(servo, address, size)
            out.append(self._status(servo, result, data))
        return out

    def _fail(self, kind: str) -> str:
        """Error name for a failure kind in this protocol."""
        p1 = {"length": "instruction", "access": "range", "limit": "angle_limit", "instruction": "instruction",
              "range": "range"}
        return p1[kind] if self.protocol == 1 else kind

    def _read_mem(self, servo: _Servo, address: int, length: int) -> tuple[str | None, bytes]:
        if length == 0 or address + length > len(servo.mem):
            return self._fail("access"), b""
        return None, bytes(servo.mem[address : address + length])

    def _check_write(self, servo: _Servo, address: int, data: bytes) -> str | None:
        t = servo.table
        if not data or address + len(data) > len(servo.mem):
            return self._fail("access")
        if servo.touches(address, len(data), t.read_only):
            return self._fail("access")
        if self.protocol == 2 and address < t.eeprom_end and servo.get("torque_enable"):
            return "access"  # X series: EEPROM is locked while torque is on
        goal_addr, goal_size = t.register("goal_position")
        if servo.touches(address, len(data), ["goal_position"]):
            image = bytearray(servo.mem[goal_addr : goal_addr + goal_size])
            for k, byte in enumerate(data):
                if goal_addr <= address + k < goal_addr + goal_size:
                    image[address + k - goal_addr] = byte
            goal = t.decode("goal_position", bytes(image))
            if self.protocol == 1:
                lo, hi = servo.get("cw_angle_limit"), servo.get("ccw_angle_limit")
                if not 0 <= goal <= t.ticks_max:
                    return "range"
                if (lo or hi) and not lo <= goal <= hi:
                    return "angle_limit"
            elif not servo.get("min_position_limit") <= goal <= servo.get("max_position_limit"):
                return "limit"
        return None

    def _write_mem(self, servo: _Servo, address: int, data: bytes, apply: bool) -> str | None:
        error = self._check_write(servo, address, data)
        if error is None and apply:
            servo.mem[address : address + len(data)] = data
        return error

    def _execute(self, servo: _Servo, inst: int, params: bytes) -> tuple[str | None, bytes]:
        """Run one instruction on one servo; return (error name or None, reply data)."""
        i = self._codec.Instruction
        p2 = self.protocol == 2
        t = servo.table
        if inst == i.PING:
            if p2:
                return None, t.encode("model_number", servo.get("model_number")) + bytes(
                    [servo.get("firmware_version")]
                )
            return None, b""
        if inst == i.READ:
            if len(params) != (4 if p2 else 2):
                return self._fail("length"), b""
            if p2:
                address = int.from_bytes(params[0:2], "little")
                length = int.from_bytes(params[2:4], "little")
            else:
                address, length = params[0], params[1]
            return self._read_mem(servo, address, length)
        if inst in (i.WRITE, i.REG_WRITE):
            head = 2 if p2 else 1
            if len(params) <= head:
                return self._fail("length"), b""
            address = int.from_bytes(params[:head], "little")
            data = bytes(params[head:])
            if inst == i.WRITE:
                return self._write_mem(servo, address, data, apply=True), b""
            error = self._write_mem(servo, address, data, apply=False)
            if error is None:
                servo.pending = (address, data)
                servo.set("registered_instruction" if p2 else "registered", 1)
            return error, b""
        if inst == i.ACTION:
            if servo.pending is not None:
                address, data = servo.pending
                servo.pending = None
                servo.set("registered_instruction" if p2 else "registered", 0)
                return self._write_mem(servo, address, data, apply=True), b""
            return None, b""
        if inst == (i.FACTORY_RESET if p2 else i.RESET):
            option = params[0] if (p2 and params) else protocol2.RESET_ALL
            keep = {protocol2.RESET_ALL: (), protocol2.RESET_EXCEPT_ID: ("id",),
                    protocol2.RESET_EXCEPT_ID_BAUD: ("id", "baud_rate")}.get(option)
            if keep is None:
                return self._fail("range"), b""
            servo.reset(keep)
            servo.set("goal_position", round(servo.pos))
            return None, b""
        if p2 and inst == protocol2.Instruction.REBOOT:
            ram = [n for n, (a, _) in t.registers.items() if a >= t.eeprom_end]
            servo.reset(keep=[n for n in t.registers if n not in ram])
            servo.set("hardware_error_status", 0)
            servo.set("goal_position", round(servo.pos))
            return None, b""
        if p2 and inst == protocol2.Instruction.CLEAR:
            return None, b""
        return "instruction", b""


def main(argv: list[str] | None = None) -> int:
    """Command line: run an emulated bus until Ctrl-C."""
    ap = argparse.ArgumentParser(description="Emulated Dynamixel bus on a pseudo-terminal.")
    ap.add_argument("--protocol", type=int, choices=(1, 2), default=1)
    ap.add_argument("--ids", default="1,2,3,4", help="comma-separated servo ids")
    ap.add_argument("--model", default=None, help="servo model (default AX-12A for 1, XL430-W250 for 2)")
    ap.add_argument("--return-delay-us", type=int, default=0)
    ap.add_argument("--echo", action="store_true", help="echo the host's bytes like a half-duplex adapter")
    args = ap.parse_args(argv)
    try:
        ids = [int(x) for x in args.ids.split(",") if x.strip()]
        model = table_for(args.model) if args.model else DEFAULT_TABLE[args.protocol]
        config = DynamixelEmulatorConfig(return_delay_us=args.return_delay_us, echo=args.echo)
        emu = DynamixelEmulator(args.protocol, {i: model for i in ids}, config)
    except (ValueError, RegisterError, PacketError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(emu.port, flush=True)
    print(
        f"Protocol {args.protocol}, {model.model} ids {ids}: open {emu.port} at any baud; Ctrl-C to stop.",
        file=sys.stderr,
        flush=True,
    )
    try:
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        emu.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
