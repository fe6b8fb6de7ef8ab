"""Serial driver of an iRobot Create / Create 2 (no Zenoh): modes, driving, songs, LEDs, the sensor stream
and odometry.

Threads: by default ``start()`` launches one daemon reader thread that feeds the stream parser and updates the
newest ``SensorState``; listeners added with ``add_listener`` are called from that thread. With
``CreateDriverConfig(reader_thread=False)`` nothing runs in the background and the owner calls ``poll()``
regularly (at least every 15 ms frame period, or the OS buffer holds the backlog). Commands (``drive``,
``stop``, ...) may be called from any thread; writes are serialised by a lock.

A lost port (unplugged adapter, closed pty) makes every later call raise ``CreateConnectionError``; the
reader thread stores the error, wakes ``wait_for`` and stops. Reconnect by closing this driver and making a
new one (with backoff) — the robot keeps its last drive command meanwhile, so a service should treat a lost
connection as an emergency (the Create only stops itself in Safe mode on cliffs/wheel drops).
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Protocol

import serial

from common.diff_drive import Wheels
from services.devices.create import protocol as oi
from services.devices.create.odometry import Odometry, Pose
from services.devices.create.profiles import CREATE2, CreateProfile, get_profile
from services.devices.create.stream import Frame, StreamParser, StreamParserConfig, StreamStats

log = logging.getLogger(__name__)


class CreateConnectionError(ConnectionError):
    """The serial port could not be opened, was lost, or the robot does not answer. Reconnect with backoff."""


class SerialLike(Protocol):
    """What the driver needs of an injected serial object (a ``serial.Serial`` has it all)."""

    timeout: float | None

    def read(self, size: int = 1) -> bytes: ...
    def write(self, data: bytes) -> int | None: ...
    def close(self) -> None: ...


@dataclass
class CreateDriverConfig:
    """How the driver talks to the robot."""

    full_mode: bool = False           # enter Full (no cliff/wheel-drop safety) instead of Safe (our choice)
    mode_pause_s: float = 0.05        # s after Start and Safe/Full (a short pause, docs/DEVICES.md §2.1; 50 ms ours)
    read_timeout_s: float = 0.05      # s serial read timeout; bounds how long close() waits for the reader (our choice)
    first_frame_timeout_s: float = 1.0  # s start() waits for a frame, else CreateConnectionError; 0: none (our choice)
    reader_thread: bool = True        # True: a daemon thread reads; False: the owner calls poll() (our choice)
    stream_packets: tuple[int, ...] | None = None  # stream packet ids; None: the profile's (docs/DEVICES.md §2.5)


@dataclass(frozen=True)
class SensorState:
    """The newest sensor readings (None until a frame carried them) and the odometry pose."""

    time: float | None = None                   # clock() when the last frame arrived (monotonic by default)
    frames: int = 0                             # frames received since start()
    bumps: oi.BumpsWheelDrops | None = None     # packet 7
    distance: float | None = None               # m since the previous frame (packet 19)
    angle: float | None = None                  # rad since the previous frame (packet 20)
    charging_state: str | None = None           # packet 21 name
    voltage: float | None = None                # V (22)
    current: float | None = None                # A, negative when discharging (23)
    charge: float | None = None                 # Ah (25)
    capacity: float | None = None               # Ah (26)
    oi_mode: str | None = None                  # "off" | "passive" | "safe" | "full" (35)
    left_encoder: int | None = None             # raw counts (43, Create 2)
    right_encoder: int | None = None            # raw counts (44, Create 2)
    pose: Pose = Pose(0.0, 0.0, 0.0)            # odometry since start() / reset_odometry()
    packets: dict[int, Any] = field(default_factory=dict)  # every packet's newest decoded value by id


_FIELDS = {7: "bumps", 19: "distance", 20: "angle", 21: "charging_state", 22: "voltage", 23: "current",
           25: "charge", 26: "capacity", 35: "oi_mode", 43: "left_encoder", 44: "right_encoder"}


class CreateDriver:
    """One robot on one serial port. ``port``: a device path or pyserial URL (opened at the profile's baud
    rate), or an already-open serial object. ``profile``: a ``CreateProfile`` or its name."""

    def __init__(self, port: str | SerialLike, profile: CreateProfile | str = CREATE2,
                 config: CreateDriverConfig | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.profile = get_profile(profile) if isinstance(profile, str) else profile
        self.config = config or CreateDriverConfig()
        self._clock = clock
        self.stream_ids = tuple(self.config.stream_packets or self.profile.stream_packets)
        oi.stream(self.stream_ids, self.profile.max_stream_frame)  # validates ids and frame length
        if isinstance(port, str):
            self.port_name = port
            try:
                self._ser: Any = serial.serial_for_url(port, baudrate=self.profile.baud,
                                                       timeout=self.config.read_timeout_s, write_timeout=1.0)
            except (serial.SerialException, OSError, ValueError) as exc:
                raise CreateConnectionError(f"cannot open Create port {port!r}: {exc}") from exc
        else:
            self.port_name = getattr(port, "port", None) or repr(port)
            self._ser = port
            if getattr(port, "timeout", 0) is None:
                port.timeout = self.config.read_timeout_s  # a blocking read would never let close() finish
        self._parser = StreamParser(StreamParserConfig(expected_ids=self.stream_ids,
                                                       max_frame=self.profile.max_stream_frame))
        self.odometry = Odometry(self.profile.wheel_base)
        self._state = SensorState()
        self._lock = threading.Lock()              # parser, odometry, state
        self._changed = threading.Condition(self._lock)
        self._write_lock = threading.Lock()
        self._listeners: list[Callable[[SensorState, Frame], None]] = []
        self._error: CreateConnectionError | None = None
        self._closed = False
        self._stop_reader = threading.Event()
        self._reader: threading.Thread | None = None

    # --- connection state ---------------------------------------------------------------------------------

    @property
    def error(self) -> CreateConnectionError | None:
        """The connection error that ended this driver, if any."""
        return self._error

    def _lost(self, exc: BaseException, doing: str) -> CreateConnectionError:
        with self._changed:
            if self._error is None:
                self._error = CreateConnectionError(f"Create port {self.port_name!r} lost while {doing}: {exc}")
                self._error.__cause__ = exc
            self._changed.notify_all()
            return self._error

    def _check_usable(self) -> None:
        if self._error is not None:
            raise self._error
        if self._closed:
            raise CreateConnectionError(f"Create driver on {self.port_name!r} is closed")

    def _write(self, data: bytes, doing: str) -> None:
        self._check_usable()
        with self._write_lock:
            try:
                self._ser.write(data)
            except (serial.SerialException, OSError) as exc:
                raise self._lost(exc, doing) from exc

    # --- life cycle -----------------------------------------------------------------------------------------

    def start(self) -> str | None:
        """Start (128) with any old stream paused (150 0), then Safe (131) or Full (132), each followed by
        ``mode_pause_s``; then drop the input so far, start the stream (148) and the reader thread. Waits up to
        ``first_frame_timeout_s`` for the first frame and returns the OI mode it reports (``"passive"`` means the
        robot refused Safe, e.g. wheels dropped)."""
        self._check_usable()
        try:
            reset_input = getattr(self._ser, "reset_input_buffer", None)
            if reset_input is not None:
                reset_input()
        except (serial.SerialException, OSError) as exc:
            raise self._lost(exc, "flushing input") from exc
        # A robot keeps streaming when its host goes away (a lost port, a crashed driver): frames of that old
        # stream sent between Start (Passive) and Safe would read as "Safe refused". Pause it with Start, in one
        # write, and drop what it sent before the pause took effect; only our own stream's frames count.
        self._write(oi.start() + oi.pause_resume(False), "sending Start")
        time.sleep(self.config.mode_pause_s)
        self._write(oi.full() if self.config.full_mode else oi.safe(), "sending Safe/Full")
        time.sleep(self.config.mode_pause_s)
        try:
            if reset_input is not None:
                reset_input()
        except (serial.SerialException, OSError) as exc:
            raise self._lost(exc, "flushing input") from exc
        with self._lock:
            self._parser.reset()
            self.odometry.forget_encoders()
            self._state = SensorState(pose=self.odometry.pose)
        self._write(oi.stream(self.stream_ids, self.profile.max_stream_frame), "starting the stream")
        if self.config.reader_thread and self._reader is None:
            self._reader = threading.Thread(target=self._read_loop, name=f"create-reader {self.port_name}",
                                            daemon=True)
            self._reader.start()
        if self.config.first_frame_timeout_s <= 0:
            return None
        state = self.wait_for(lambda s: s.frames > 0, self.config.first_frame_timeout_s)
        if state is None:
            raise CreateConnectionError(
                f"no stream frames from the Create on {self.port_name!r} within "
                f"{self.config.first_frame_timeout_s} s (powered off? wrong baud rate or profile?)")
        return state.oi_mode

    def close(self) -> None:
        """Stop the wheels, pause the stream, go back to Passive (128) so the robot charges, close the port.
        Never raises for a port that is already gone."""
        if self._closed:
            return
        if self._error is None:
            try:
                self._write(oi.drive_direct(0.0, 0.0) + oi.pause_resume(False) + oi.start(), "closing")
                flush = getattr(self._ser, "flush", None)
                if flush is not None:
                    flush()
            except (CreateConnectionError, serial.SerialException, OSError) as exc:
                log.debug("Create port %s: could not stop the robot on close: %s", self.port_name, exc)
        self._closed = True
        self._stop_reader.set()
        cancel = getattr(self._ser, "cancel_read", None)
        if cancel is not None:
            try:
                cancel()
            except Exception:  # noqa: BLE001 - best effort on a dying port
                pass
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(max(1.0, 4 * self.config.read_timeout_s))
        try:
            self._ser.close()
        except Exception:  # noqa: BLE001 - the port may already be gone
            pass
        with self._changed:
            self._changed.notify_all()

    def __enter__(self) -> CreateDriver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- commands -------------------------------------------------------------------------------------------

    def drive(self, v: float, omega: float) -> Wheels:
        """Drive Direct (145) for body speed ``v`` m/s and yaw rate ``omega`` rad/s (CCW positive). Wheel
        speeds over ``max_wheel_speed`` are scaled down together (path kept). Returns the wheel speeds, m/s."""
        wheels = oi.wheel_speeds(v, omega, self.profile.wheel_base, self.profile.max_wheel_speed)
        self._write(oi.drive_direct_wheels(wheels), "driving")
        return wheels

    def drive_wheels(self, right: float, left: float) -> None:
        """Drive Direct (145) with explicit wheel speeds in m/s (each ±0.5)."""
        self._write(oi.drive_direct(right, left), "driving")

    def drive_arc(self, v: float, omega: float) -> oi.DriveArgs:
        """Drive (137) for (v, omega), radius chosen by ``protocol.choose_drive`` (for robots/firmware where
        Drive Direct is unwanted). Returns the arguments sent."""
        args = oi.choose_drive(v, omega, self.profile.wheel_base, self.profile.max_wheel_speed)
        self._write(oi.drive(args.velocity, args.radius), "driving")
        return args

    def stop(self) -> None:
        """Both wheels to 0 (Drive Direct 0 0); the OI mode is unchanged."""
        self._write(oi.drive_direct(0.0, 0.0), "stopping")

    def play_song(self, name: str) -> None:
        """Store the profile's song for action ``name`` in ``profile.song_slot`` and play it (Safe/Full only).
        ``UnknownSongError`` for an action without a song."""
        slot = self.profile.song_slot
        notes = self.profile.song(name)
        data = oi.song(slot, notes, self.profile.max_song_number) + oi.play(slot, self.profile.max_song_number)
        self._write(data, "playing a song")

    def set_leds(self, bits: int = 0, power_colour: int = 0, power_intensity: int = 0) -> None:
        """LEDs (139): ``bits`` from ``protocol.LedBits``; power LED colour 0 green..255 red, intensity 0..255."""
        self._write(oi.leds(bits, power_colour, power_intensity), "setting LEDs")

    def send(self, data: bytes) -> None:
        """Raw OI bytes (built with ``protocol``), for commands without a method here."""
        self._write(bytes(data), "sending")

    def reset_odometry(self, pose: Pose | None = None) -> None:
        with self._lock:
            self.odometry.reset(pose)
            self._state = replace(self._state, pose=self.odometry.pose)

    # --- sensors --------------------------------------------------------------------------------------------

    @property
    def state(self) -> SensorState:
        """The newest sensor state (an immutable snapshot)."""
        with self._lock:
            return self._state

    @property
    def pose(self) -> Pose:
        with self._lock:
            return self._state.pose

    @property
    def oi_mode(self) -> str | None:
        """The mode the robot last reported (packet 35), None before the first frame."""
        with self._lock:
            return self._state.oi_mode

    @property
    def stats(self) -> StreamStats:
        """Stream parser counters (good/bad frames, junk bytes)."""
        with self._lock:
            return StreamStats(**vars(self._parser.stats))

    def add_listener(self, callback: Callable[[SensorState, Frame], None]) -> None:
        """Call ``callback(state, frame)`` after each frame (from the reader thread, or from ``poll``)."""
        self._listeners.append(callback)

    def wait_for(self, predicate: Callable[[SensorState], bool], timeout: float) -> SensorState | None:
        """Wait until ``predicate(state)`` holds; the state, or None after ``timeout`` s. Raises
        ``CreateConnectionError`` if the port is lost meanwhile. Without a reader thread it polls itself."""
        deadline = time.monotonic() + timeout
        if self._reader is None:
            while True:
                state = self.state
                if predicate(state):
                    return state
                if time.monotonic() >= deadline:
                    return None
                self.poll()
        with self._changed:
            while True:
                if self._error is not None:
                    raise self._error
                if predicate(self._state):
                    return self._state
                left = deadline - time.monotonic()
                if left <= 0 or self._closed:
                    return None
                self._changed.wait(left)

    def poll(self) -> list[Frame]:
        """Read what has arrived (waiting at most ``read_timeout_s`` for a first byte), parse it and update
        the state. Only without a reader thread."""
        if self._reader is not None and threading.current_thread() is not self._reader:
            raise RuntimeError("poll() is for drivers without a reader thread (CreateDriverConfig.reader_thread)")
        self._check_usable()
        try:
            data = self._ser.read(1)
            waiting = getattr(self._ser, "in_waiting", 0)
            if data and waiting:
                data += self._ser.read(waiting)
        except (serial.SerialException, OSError) as exc:
            if self._closed:
                return []
            raise self._lost(exc, "reading") from exc
        if not data:
            return []
        return self._feed(data)

    def _feed(self, data: bytes) -> list[Frame]:
        now = self._clock()
        notify: list[tuple[SensorState, Frame]] = []
        with self._changed:
            frames = self._parser.feed(data)
            for frame in frames:
                self._state = self._apply(self._state, frame, now)
                notify.append((self._state, frame))
            if frames:
                self._changed.notify_all()
        for state, frame in notify:
            for callback in list(self._listeners):
                try:
                    callback(state, frame)
                except Exception:  # a listener must not kill the reader
                    log.exception("Create listener failed")
        return frames

    def _apply(self, state: SensorState, frame: Frame, now: float) -> SensorState:
        if self.profile.has_encoders and 43 in frame and 44 in frame:
            pose = self.odometry.update_encoders(frame[43], frame[44])
        elif 19 in frame and 20 in frame:
            pose = self.odometry.update_distance_angle(frame[19], frame[20])
        else:
            pose = self.odometry.pose
        changes: dict[str, Any] = {_FIELDS[i]: v for i, v in frame.items() if i in _FIELDS}
        packets = dict(state.packets)
        packets.update(frame)
        return replace(state, time=now, frames=state.frames + 1, pose=pose, packets=packets, **changes)

    def _read_loop(self) -> None:
        while not self._stop_reader.is_set():
            try:
                self.poll()
            except CreateConnectionError as exc:
                if not self._closed:
                    log.warning("%s", exc)
                return
            except Exception as exc:  # noqa: BLE001 - never die silently: record it as a lost connection
                if self._closed:
                    return
                self._lost(exc, "reading")
                log.exception("Create reader failed")
                return
