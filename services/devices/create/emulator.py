"""An emulated iRobot Create 2 on a pseudo-terminal, for tests and for running the graph without a robot.

``Create2Model`` is the robot (pure: bytes in, bytes out, time passed in as ``now``); ``CreateEmulator`` plays
it on the master side of a pty in a daemon thread, so the real driver runs unchanged against ``.port``.

    emu = CreateEmulator()            # starts at once; emu.port is e.g. "/dev/pts/7"
    ...                               # CreateDriver(emu.port, "create2")
    emu.close()

From a shell: ``python -m services.devices.create.emulator [--link /tmp/create2]`` prints the pty path (and
makes the symlink) and runs until Ctrl-C.
"""
from __future__ import annotations

import argparse
import math
import os
import queue
import select
import signal
import sys
import threading
import time
import tty
from dataclasses import dataclass, field
from typing import Any, Callable

from bodies import load_body
from services.devices.create import protocol as oi
from services.devices.create.odometry import Odometry, Pose

MODE_NUMBERS = {name: i for i, name in enumerate(oi.OI_MODES)}

# Roughly what a Create 2 prints after 7 Reset (text varies with firmware); our choice of wording.
RESET_BANNER = (b"bl-start\r\nSTR730\r\nbootloader id: #x47186549 82ECCFFF\r\nbootloader info rev: #xF000\r\n"
                b"bootloader rev: #x0001\r\n2007-05-14-1715-L   \r\nRoomba by iRobot!\r\nstr730\r\n"
                b"2015-08-24-1648-L   \r\nbattery-current-zero 252\r\n")

FAULT_REASONS = ("cliff", "wheel_drop")
_MAX_STEP = 0.005  # s: longest integration step of the wheels and the pose (our choice)
_CREATE2 = load_body("create2")  # the body emulated: its wheel base and acceleration


@dataclass
class EmulatorConfig:
    """The emulated robot."""

    wheel_base: float = _CREATE2.wheel_base     # m (bodies/create2.toml; docs/DEVICES.md §2.1)
    accel_limit: float = _CREATE2.max_accel     # m/s² per wheel towards the commanded speed (bodies/create2.toml)
    frame_period: float = 0.015                 # s between stream frames (docs/DEVICES.md §2.4)
    initial_mode: str = "off"                   # mode at power-up: Off until 128 Start (OI spec)
    initial_encoders: tuple[int, int] = (0, 0)  # (left, right) counts at power-up (our choice; near 65535 tests wrap)
    voltage: float = 15.6                       # V reported in packet 22 (our choice)
    idle_current: float = -0.18                 # A in packet 23 standing still (our choice; negative = discharging)
    charge: float = 2.5                         # Ah in packet 25 (our choice)
    capacity: float = 2.7                       # Ah in packet 26 (our choice)
    charging_state: int = 0                     # packet 21 value (0 not charging)
    temperature: int = 25                       # degC in packet 24 (our choice)
    banner: bytes = RESET_BANNER                # text printed after 7 Reset


@dataclass
class Fault:
    reason: str  # "cliff" or "wheel_drop"


@dataclass
class EmulatorLog:
    """What the robot received and did, for assertions."""

    commands: list[bytes] = field(default_factory=list)           # every complete command, byte-exact
    songs: dict[int, tuple[tuple[int, int], ...]] = field(default_factory=dict)  # slot -> ((midi, 1/64 s),...)
    stored_songs: list[tuple[int, tuple[tuple[int, int], ...]]] = field(default_factory=list)  # each 140, in order
    played_songs: list[int] = field(default_factory=list)        # slots played with 141 (Safe/Full only)
    leds: list[tuple[int, int, int]] = field(default_factory=list)  # each accepted 139 (bits, colour, intensity)
    frames_sent: int = 0
    corrupted_frames: int = 0


def _arg_length(buf: bytes | bytearray) -> int | None:
    """Bytes of the whole command starting at buf[0] (opcode included), None while not knowable yet,
    0 for an unknown opcode."""
    op = buf[0]
    fixed = {oi.START: 1, oi.BAUD: 2, 130: 1, oi.SAFE: 1, oi.FULL: 1, 133: 1, 134: 1, 135: 1, 136: 1,
             oi.DRIVE: 5, 138: 2, oi.LEDS: 4, oi.PLAY: 2, oi.SENSORS: 2, 143: 1, 144: 4, oi.DRIVE_DIRECT: 5,
             146: 5, 147: 2, oi.PAUSE_RESUME: 2, oi.STOP: 1, oi.RESET: 1}
    if op in fixed:
        return fixed[op]
    if op == oi.SONG:
        return None if len(buf) < 3 else 3 + 2 * buf[2]
    if op in (oi.STREAM, oi.QUERY_LIST):
        return None if len(buf) < 2 else 2 + buf[1]
    return 0


class Create2Model:
    """The robot: OI modes, wheels with an acceleration limit, encoders, pose, sensors, stream, songs, LEDs.

    ``receive(data, now)`` takes bytes from the host and returns bytes to send back (replies to 142/149, the
    banner); ``advance(now)`` moves time on and returns the stream frames that fell due. Not thread-safe:
    ``CreateEmulator`` calls it from one thread.
    """

    def __init__(self, config: EmulatorConfig | None = None, now: float = 0.0) -> None:
        self.config = config or EmulatorConfig()
        if self.config.initial_mode not in MODE_NUMBERS:
            raise ValueError(f"initial_mode {self.config.initial_mode!r} not one of {oi.OI_MODES}")
        if self.config.accel_limit <= 0 or self.config.frame_period <= 0:
            raise ValueError(f"accel_limit {self.config.accel_limit} and frame_period "
                             f"{self.config.frame_period} must be > 0")
        self.mode = self.config.initial_mode
        self.log = EmulatorLog()
        self._buf = bytearray()
        self._now = now
        self.target = (0.0, 0.0)     # (right, left) commanded wheel speeds, m/s
        self.speed = (0.0, 0.0)      # (right, left) actual wheel speeds, m/s
        self.requested = (0, 0, 0, 0)  # packets 39..42: velocity, radius, right, left (mm/s, mm)
        self._truth = Odometry(self.config.wheel_base)
        left, right = self.config.initial_encoders
        self._counts = [float(left), float(right)]  # unbounded; reported mod 65536
        self._dist_mm = 0.0          # since last report of packet 19
        self._angle_deg = 0.0        # since last report of packet 20
        self.stream_ids: tuple[int, ...] = ()
        self.streaming = False       # 148 received and not paused
        self._next_frame = now
        self._corrupt = 0
        self.fault: Fault | None = None
        self.bumps = (False, False)  # (right, left), settable by tests

    # --- state ----------------------------------------------------------------------------------------------

    @property
    def pose(self) -> Pose:
        return self._truth.pose

    @property
    def encoders(self) -> tuple[int, int]:
        """(left, right) raw encoder counts as the robot reports them (wrapping u16)."""
        return (math.floor(self._counts[0]) & 0xFFFF, math.floor(self._counts[1]) & 0xFFFF)

    def set_pose(self, pose: Pose) -> None:
        self._truth.reset(pose)

    # --- time -----------------------------------------------------------------------------------------------

    def advance(self, now: float) -> list[bytes]:
        """Integrate the wheels up to ``now``; returns the frames due (corrupted ones included)."""
        self._physics(now)
        frames: list[bytes] = []
        if self.streaming and self.stream_ids and self.mode != "off":
            if now - self._next_frame > 2 * self.config.frame_period:
                self._next_frame = now       # we were stalled: no burst of stale frames
            while now >= self._next_frame:
                frames.append(self._frame())
                self._next_frame += self.config.frame_period
        return frames

    def next_due(self) -> float | None:
        return self._next_frame if self.streaming and self.stream_ids and self.mode != "off" else None

    def _physics(self, now: float) -> None:
        dt = now - self._now
        self._now = now
        if dt <= 0:
            return
        steps = max(1, math.ceil(dt / _MAX_STEP))
        for _ in range(steps):
            self._step(dt / steps)

    def _step(self, dt: float) -> None:
        travel = []
        new = []
        for s, t in zip(self.speed, self.target):
            ramp = abs(t - s) / self.config.accel_limit   # time to reach the target speed
            if ramp >= dt:
                end = s + math.copysign(self.config.accel_limit * dt, t - s)
                travel.append((s + end) / 2.0 * dt)
                new.append(end)
            else:
                travel.append((s + t) / 2.0 * ramp + t * (dt - ramp))
                new.append(t)
        self.speed = (new[0], new[1])
        d_right, d_left = travel
        if d_right == 0.0 and d_left == 0.0:
            return
        self._truth.update_wheels(d_left, d_right)
        self._counts[0] += d_left / oi.ENCODER_M_PER_COUNT
        self._counts[1] += d_right / oi.ENCODER_M_PER_COUNT
        self._dist_mm += (d_left + d_right) / 2.0 * 1000.0
        self._angle_deg += math.degrees((d_right - d_left) / self.config.wheel_base)

    # --- sensors --------------------------------------------------------------------------------------------

    def _take(self, attr: str) -> int:
        value = getattr(self, attr)
        report = max(-32768, min(32767, int(value)))  # toward zero; the rest carries over
        setattr(self, attr, value - report)
        return report

    def raw_value(self, packet_id: int) -> int:
        """The raw value the robot reports for ``packet_id`` now (reading 19/20 resets them)."""
        c = self.config
        drop = self.fault is not None and self.fault.reason == "wheel_drop"
        cliff = self.fault is not None and self.fault.reason == "cliff"
        moving = abs(self.speed[0]) + abs(self.speed[1])
        values: dict[int, Callable[[], int]] = {
            7: lambda: int(self.bumps[0]) | int(self.bumps[1]) << 1 | (0b1100 if drop else 0),
            9: lambda: int(cliff), 10: lambda: int(cliff), 11: lambda: int(cliff), 12: lambda: int(cliff),
            19: lambda: self._take("_dist_mm"),
            20: lambda: self._take("_angle_deg"),
            21: lambda: c.charging_state,
            22: lambda: round(c.voltage * 1000),
            23: lambda: round((c.idle_current - 1.0 * moving) * 1000),
            24: lambda: c.temperature,
            25: lambda: round(c.charge * 1000),
            26: lambda: round(c.capacity * 1000),
            28: lambda: 0 if cliff else 2500, 29: lambda: 0 if cliff else 2500,
            30: lambda: 0 if cliff else 2500, 31: lambda: 0 if cliff else 2500,
            35: lambda: MODE_NUMBERS[self.mode],
            36: lambda: self.log.played_songs[-1] if self.log.played_songs else 0,
            38: lambda: len(self.stream_ids),
            39: lambda: self.requested[0], 40: lambda: self.requested[1],
            41: lambda: self.requested[2], 42: lambda: self.requested[3],
            43: lambda: self.encoders[0],
            44: lambda: self.encoders[1],
        }
        getter = values.get(packet_id)
        return getter() if getter else 0

    def _data(self, ids: tuple[int, ...] | list[int]) -> bytes:
        out = bytearray()
        for i in ids:
            if i in oi.PACKETS:
                out += oi.PACKETS[i].encode(self.raw_value(i))
        return bytes(out)

    def _frame(self) -> bytes:
        frame = bytearray(oi.encode_stream_frame([(i, self.raw_value(i)) for i in self.stream_ids]))
        self.log.frames_sent += 1
        if self._corrupt > 0:
            self._corrupt -= 1
            frame[-1] = (frame[-1] + 1) & 0xFF
            self.log.corrupted_frames += 1
        return bytes(frame)

    # --- test switches --------------------------------------------------------------------------------------

    def corrupt_next_checksums(self, n: int) -> None:
        self._corrupt += n

    def drop_to_passive(self, reason: str = "wheel_drop") -> None:
        if reason not in FAULT_REASONS:
            raise ValueError(f"reason {reason!r} not one of {FAULT_REASONS}")
        self.fault = Fault(reason)
        if self.mode in ("safe", "full"):
            self.mode = "passive"
        self._halt()

    def clear_fault(self) -> None:
        self.fault = None

    # --- commands -------------------------------------------------------------------------------------------

    def receive(self, data: bytes, now: float) -> bytes:
        """Bytes from the host; returns what the robot sends back at once."""
        self._physics(now)
        self._buf += data
        out = bytearray()
        while self._buf:
            length = _arg_length(self._buf)
            if length is None or len(self._buf) < max(length, 1):
                break
            if length == 0:  # unknown opcode: logged, ignored
                length = 1
            command = bytes(self._buf[:length])
            del self._buf[:length]
            self.log.commands.append(command)
            out += self._execute(command, now)
        return bytes(out)

    def _halt(self) -> None:
        self.target = (0.0, 0.0)
        self.speed = (0.0, 0.0)
        self.requested = (0, 0, 0, 0)

    def _execute(self, cmd: bytes, now: float) -> bytes:
        op = cmd[0]
        if op == oi.RESET:
            self.mode = "off"
            self.streaming = False
            self.stream_ids = ()
            self._halt()
            return self.config.banner
        if self.mode == "off" and op != oi.START:
            return b""                       # the OI ignores everything until Start
        if op == oi.START:
            if self.mode != "passive":
                self._halt()
            self.mode = "passive"
        elif op == oi.STOP:
            self.mode = "off"
            self.streaming = False
            self._halt()
        elif op == oi.SAFE:
            self.mode = "passive" if self.fault is not None else "safe"
        elif op == oi.FULL:
            self.mode = "full"
        elif op in (oi.DRIVE, oi.DRIVE_DIRECT):
            if self.mode in ("safe", "full"):
                self._drive(cmd)
        elif op == oi.LEDS:
            if self.mode in ("safe", "full"):
                self.log.leds.append((cmd[1], cmd[2], cmd[3]))
        elif op == oi.SONG:
            notes = tuple((cmd[3 + 2 * k], cmd[4 + 2 * k]) for k in range(cmd[2]))
            self.log.songs[cmd[1]] = notes
            self.log.stored_songs.append((cmd[1], notes))
        elif op == oi.PLAY:
            if self.mode in ("safe", "full") and cmd[1] in self.log.songs:
                self.log.played_songs.append(cmd[1])
        elif op == oi.SENSORS:
            return self._data([cmd[1]])
        elif op == oi.QUERY_LIST:
            return self._data(list(cmd[2:]))
        elif op == oi.STREAM:
            self.stream_ids = tuple(i for i in cmd[2:] if i in oi.PACKETS)
            self.streaming = True
            self._next_frame = now
        elif op == oi.PAUSE_RESUME:
            self.streaming = bool(cmd[1])
            self._next_frame = now
        return b""

    def _drive(self, cmd: bytes) -> None:
        a = int.from_bytes(cmd[1:3], "big", signed=True)
        b_raw = int.from_bytes(cmd[3:5], "big")
        if cmd[0] == oi.DRIVE_DIRECT:
            right = max(-500, min(500, a))
            left = max(-500, min(500, int.from_bytes(cmd[3:5], "big", signed=True)))
            self.requested = (0, 0, right, left)
            self.target = (right / 1000.0, left / 1000.0)
            return
        v = max(-500, min(500, a))
        b = self.config.wheel_base * 1000.0
        if b_raw in (oi.SpecialRadius.STRAIGHT, oi.SpecialRadius.STRAIGHT_ALT):
            right = left = float(v)
        elif b_raw == oi.SpecialRadius.SPIN_CCW:
            right, left = float(v), float(-v)
        elif b_raw == oi.SpecialRadius.SPIN_CW:
            right, left = float(-v), float(v)
        else:
            r = max(-2000, min(2000, int.from_bytes(cmd[3:5], "big", signed=True)))
            right, left = v * (r + b / 2) / r, v * (r - b / 2) / r
            biggest = max(abs(right), abs(left))
            if biggest > 500:
                right, left = right * 500 / biggest, left * 500 / biggest
        self.requested = (v, int.from_bytes(cmd[3:5], "big", signed=True), round(right), round(left))
        self.target = (right / 1000.0, left / 1000.0)


class CreateEmulator:
    """``Create2Model`` served on a pty by a daemon thread. ``.port`` is the slave device path.

    Every accessor and switch is thread-safe. ``vanish()`` closes the pty (the driver's port disappears; the
    robot keeps its state and keeps moving); ``reappear()`` opens a new pty and returns its path, which may or
    may not equal the old one (the kernel reuses free pty numbers): read ``.port`` again.
    """

    def __init__(self, config: EmulatorConfig | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self.model = Create2Model(config, now=clock())
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._calls: queue.SimpleQueue[tuple[Callable[[], Any], threading.Event, list]] = queue.SimpleQueue()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        self._master: int | None = None
        self._slave: int | None = None
        self.port = ""
        self.dropped_bytes = 0   # output nobody read (pty buffer full), dropped like a UART with no listener
        self._open_pty()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="create-emulator", daemon=True)
        self._thread.start()

    # --- pty ------------------------------------------------------------------------------------------------

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)          # no echo, no line editing: byte-transparent before the driver opens it
        os.set_blocking(master, False)
        self._master, self._slave = master, slave
        self.port = os.ttyname(slave)

    def _close_pty(self) -> None:
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None

    def _send(self, data: bytes) -> None:
        if not data or self._master is None:
            return
        try:
            written = os.write(self._master, data)
        except (BlockingIOError, OSError):
            written = 0
        self.dropped_bytes += len(data) - written

    # --- the thread -----------------------------------------------------------------------------------------

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                due = self.model.next_due()
                master = self._master
            now = self._clock()
            timeout = 0.05 if due is None else max(0.0, min(0.05, due - now))
            fds = [self._wake_r] + ([master] if master is not None else [])
            try:
                readable, _, _ = select.select(fds, [], [], timeout)
            except (OSError, ValueError):
                readable = []
            if self._wake_r in readable:
                try:
                    os.read(self._wake_r, 4096)
                except BlockingIOError:
                    pass
            while True:
                try:
                    fn, done, result = self._calls.get_nowait()
                except queue.Empty:
                    break
                try:
                    result.append(fn())
                except BaseException as exc:  # handed back to the caller
                    result.append(exc)
                done.set()
            data = b""
            if master is not None and master in readable and master == self._master:
                try:
                    data = os.read(master, 4096)
                except (BlockingIOError, OSError):
                    data = b""
            with self._lock:
                now = self._clock()
                if data:
                    self._send(self.model.receive(data, now))
                for frame in self.model.advance(now):
                    self._send(frame)
                self._changed.notify_all()
        with self._lock:
            self._close_pty()

    def _in_thread(self, fn: Callable[[], Any]) -> Any:
        """Run ``fn`` in the emulator thread (between reads and frames) and return its result."""
        if threading.current_thread() is self._thread or not self._thread.is_alive():
            with self._lock:
                return fn()
        done = threading.Event()
        result: list = []

        def locked() -> Any:
            with self._lock:
                return fn()
        self._calls.put((locked, done, result))
        os.write(self._wake_w, b"x")
        if not done.wait(5.0):
            raise TimeoutError("emulator thread did not answer")
        if isinstance(result[0], BaseException):
            raise result[0]
        return result[0]

    # --- accessors ------------------------------------------------------------------------------------------

    @property
    def mode(self) -> str:
        with self._lock:
            return self.model.mode

    @property
    def pose(self) -> Pose:
        """True pose (x, y, theta) of the emulated robot."""
        with self._lock:
            return self.model.pose

    @property
    def encoders(self) -> tuple[int, int]:
        with self._lock:
            return self.model.encoders

    @property
    def wheel_speeds(self) -> tuple[float, float]:
        """(right, left) actual wheel speeds, m/s."""
        with self._lock:
            return self.model.speed

    @property
    def stream_ids(self) -> tuple[int, ...]:
        with self._lock:
            return self.model.stream_ids if self.model.streaming else ()

    def commands(self) -> list[bytes]:
        """Copy of every command received, byte-exact, in order."""
        with self._lock:
            return list(self.model.log.commands)

    def log(self) -> EmulatorLog:
        """Copy of the log (commands, songs stored/played, LEDs, frame counts)."""
        with self._lock:
            lg = self.model.log
            return EmulatorLog(list(lg.commands), dict(lg.songs), list(lg.stored_songs), list(lg.played_songs),
                               list(lg.leds), lg.frames_sent, lg.corrupted_frames)

    def wait_until(self, predicate: Callable[[Create2Model], bool], timeout: float = 2.0) -> bool:
        """Wait (on the emulator's condition, re-checked after every loop) until ``predicate(model)``."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not predicate(self.model):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._changed.wait(left)
            return True

    def wait_for_command(self, match: int | bytes | Callable[[bytes], bool], timeout: float = 2.0,
                         since: int = 0) -> bytes | None:
        """The first command at index ≥ ``since`` that matches (an opcode, exact bytes, or a predicate)."""
        if isinstance(match, int):
            op = match
            match = lambda c: c[0] == op  # noqa: E731
        elif isinstance(match, (bytes, bytearray)):
            want = bytes(match)
            match = lambda c: c == want  # noqa: E731
        found: list[bytes] = []

        def check(model: Create2Model) -> bool:
            for c in model.log.commands[since:]:
                if match(c):
                    found.append(c)
                    return True
            return False
        return found[0] if self.wait_until(check, timeout) else None

    # --- switches -------------------------------------------------------------------------------------------

    def inject_text(self, text: bytes) -> None:
        """Write ``text`` into the serial line between two frames (like the firmware's ASCII prints)."""
        self._in_thread(lambda: self._send(bytes(text)))

    def corrupt_next_checksums(self, n: int = 1) -> None:
        self._in_thread(lambda: self.model.corrupt_next_checksums(n))

    def drop_to_passive(self, reason: str = "wheel_drop") -> None:
        """Fault: mode Passive, wheels stopped, wheel-drop bits (packet 7) or cliff flags (9–12) set until
        ``clear_fault()``; 131 Safe is refused (stays Passive) while the fault lasts."""
        if reason not in FAULT_REASONS:
            raise ValueError(f"reason {reason!r} not one of {FAULT_REASONS}")
        self._in_thread(lambda: self.model.drop_to_passive(reason))

    def clear_fault(self) -> None:
        self._in_thread(self.model.clear_fault)

    def set_bumps(self, right: bool, left: bool) -> None:
        def set_() -> None:
            self.model.bumps = (right, left)
        self._in_thread(set_)

    def set_encoders(self, left: int, right: int) -> None:
        def set_() -> None:
            self.model._counts = [float(left), float(right)]
        self._in_thread(set_)

    def vanish(self) -> None:
        """Close the pty: the port disappears and the driver's reads and writes fail."""
        self._in_thread(self._close_pty)

    def reappear(self) -> str:
        """Open a new pty (after ``vanish``) and return its path (also ``.port``)."""
        def reopen() -> str:
            if self._master is None:
                self._open_pty()
            return self.port
        return self._in_thread(reopen)

    def close(self) -> None:
        """Stop the thread and close the pty."""
        if self._stop.is_set():
            return
        self._stop.set()
        try:
            os.write(self._wake_w, b"x")
        except OSError:
            pass
        self._thread.join(2.0)
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> CreateEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.devices.create.emulator",
                                     description="An emulated iRobot Create 2 on a pseudo-terminal.")
    parser.add_argument("--link", metavar="PATH", help="also make a symlink PATH -> the pty (a stable name)")
    parser.add_argument("--encoders", metavar="L,R", default="0,0", help="initial encoder counts")
    parser.add_argument("--verbose", action="store_true", help="print every command received")
    args = parser.parse_args(argv)
    left, right = (int(v, 0) for v in args.encoders.split(","))
    emu = CreateEmulator(EmulatorConfig(initial_encoders=(left, right)))
    if args.link:
        if os.path.islink(args.link):
            os.unlink(args.link)
        os.symlink(emu.port, args.link)
    print(emu.port, flush=True)
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    seen = 0
    try:
        while not stop.wait(0.2):
            if args.verbose:
                commands = emu.commands()
                for c in commands[seen:]:
                    print(" ".join(str(b) for b in c), file=sys.stderr, flush=True)
                seen = len(commands)
    finally:
        emu.close()
        if args.link and os.path.islink(args.link):
            os.unlink(args.link)
    return 0


if __name__ == "__main__":
    sys.exit(main())
