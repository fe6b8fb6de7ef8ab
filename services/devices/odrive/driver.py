"""ODrive axes on a CAN bus through python-can (no Zenoh): commands out, heartbeats and encoder estimates in.

    drv = OdriveDriver(OdriveDriverConfig(interface="socketcan", channel="can0", nodes=(0, 1)))
    drv.start()                      # the reader thread
    drv.closed_loop()                # 0x07 8 to every node
    drv.set_velocity(0, 1.5)         # 0x0D, turns/s
    drv.axis(0).heartbeat            # newest Heartbeat, with its receive time
    drv.close()                      # 0x07 1 (idle) to every node, then the bus is shut down

``interface``/``channel`` go to ``can.Bus`` (docs/DEVICES.md §5.1: ``virtual`` joins buses of one process only; across
processes ``udp_multicast``, whose ``channel`` is a multicast group and ``udp_port`` its port, or a Linux
``vcan``; ``socketcan`` for real hardware). An already-open ``can.BusABC`` may be injected instead (then the
caller shuts it down).

Frames this driver sends come back to it on ``udp_multicast`` (python-can cannot filter them there): only
heartbeats and encoder answers of the configured nodes are taken; everything else is counted as ``ignored``.

Threads: one daemon reader thread; commands may be sent from any thread. A failing receive (interface gone)
ends the reader and sets ``error``; make a new driver to reconnect. A failing send raises
``OdriveConnectionError`` and counts in ``send_errors`` but does not end the driver (a bus without any node
to acknowledge fills the transmit queue: that is the heartbeat supervision's business).
"""
from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass, replace
from typing import Any, Callable, Iterable

import can

from services.devices.odrive import cansimple as cs
from services.devices.odrive.cansimple import AxisState, CanFrame, Heartbeat

log = logging.getLogger(__name__)

INTERFACES = ("socketcan", "virtual", "udp_multicast")


class OdriveConnectionError(ConnectionError):
    """The CAN interface could not be opened, was lost, or refused a frame."""


@dataclass
class OdriveDriverConfig:
    """Which bus and which axes."""

    interface: str = "socketcan"       # python-can interface (INTERFACES); socketcan: hardware (docs/DEVICES.md §5.1)
    channel: str = "can0"              # can0 / vcan0, a virtual channel name, or a multicast group
    nodes: tuple[int, ...] = (0, 1)    # CANSimple node ids of the axes (ODrive's defaults are 0 and 1)
    firmware: str = "0.6"              # heartbeat layout, "0.5" or "0.6" (docs/DEVICES.md §5.2)
    udp_port: int = 43113              # udp_multicast only: the UDP port (python-can's default)
    bitrate: int | None = None         # socketcan: None leaves the interface's bitrate (set with ip link)
    receive_timeout_s: float = 0.05    # s per blocking receive; bounds how long close() waits (our choice)

    def __post_init__(self) -> None:
        if self.interface not in INTERFACES:
            raise cs.CanSimpleError(f"interface must be one of {', '.join(INTERFACES)}, got {self.interface!r}")
        cs.check_firmware(self.firmware)
        self.nodes = tuple(self.nodes)
        if not self.nodes:
            raise cs.CanSimpleError("nodes: need at least one node id")
        for n in self.nodes:
            cs.arbitration_id(n, 0)  # node id range
        if len(set(self.nodes)) != len(self.nodes):
            raise cs.CanSimpleError(f"nodes: duplicate node id in {self.nodes}")


@dataclass(frozen=True)
class AxisStatus:
    """What one axis last reported; times are the driver clock's (monotonic by default)."""

    node: int
    heartbeat: Heartbeat | None = None   # newest heartbeat
    heartbeat_time: float | None = None
    heartbeats: int = 0
    position: float | None = None        # turns (encoder estimate)
    velocity: float | None = None        # turns/s
    estimate_time: float | None = None
    estimates: int = 0

    @property
    def state(self) -> int | None:
        return self.heartbeat.axis_state if self.heartbeat is not None else None


@dataclass
class DriverStats:
    received: int = 0       # frames read from the bus
    ignored: int = 0        # frames of other nodes, commands (our own echo on udp_multicast), remote frames
    bad_frames: int = 0     # heartbeats / estimates with a payload that does not decode
    sent: int = 0
    send_errors: int = 0


def to_message(frame: CanFrame) -> can.Message:
    return can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False,
                       is_remote_frame=frame.is_remote,
                       dlc=frame.dlc if frame.dlc is not None else len(frame.data), is_fd=False)


def from_message(msg: can.Message) -> CanFrame | None:
    """A ``CanFrame``, or None for what CANSimple never uses (extended ids, error frames, CAN FD)."""
    if msg.is_extended_id or msg.is_error_frame or msg.is_fd or msg.arbitration_id > 0x7FF:
        return None
    return CanFrame(msg.arbitration_id, bytes(msg.data), bool(msg.is_remote_frame),
                    msg.dlc if msg.is_remote_frame else None)


def open_bus(config: OdriveDriverConfig) -> can.BusABC:
    kwargs: dict[str, Any] = {"interface": config.interface, "channel": config.channel}
    if config.interface == "udp_multicast":
        kwargs.update(port=config.udp_port, fd=False)
    if config.interface == "virtual":
        kwargs.update(receive_own_messages=False)
    if config.interface == "socketcan" and config.bitrate is not None:
        kwargs.update(bitrate=config.bitrate)
    try:
        return can.Bus(**kwargs)
    except (can.CanError, OSError, ValueError, ImportError) as exc:
        raise OdriveConnectionError(f"cannot open CAN {config.interface} {config.channel!r}: {exc}") from exc


class OdriveDriver:
    """The ODrive axes ``config.nodes`` on one CAN bus."""

    def __init__(self, config: OdriveDriverConfig | None = None, bus: can.BusABC | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config or OdriveDriverConfig()
        self._clock = clock
        self._owns_bus = bus is None
        self.bus = open_bus(self.config) if bus is None else bus
        self._axes = {n: AxisStatus(n) for n in self.config.nodes}
        self.stats = DriverStats()
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._send_lock = threading.Lock()
        self._listeners: list[Callable[[CanFrame], None]] = []
        self._error: OdriveConnectionError | None = None
        self._closed = False
        self._stop = threading.Event()
        self._reader: threading.Thread | None = None

    # --- life cycle ---------------------------------------------------------------------------------------

    def start(self) -> None:
        """Start the reader thread (idempotent)."""
        self._check()
        if self._reader is None:
            self._reader = threading.Thread(target=self._read_loop, daemon=True,
                                            name=f"odrive-reader {self.config.interface}:{self.config.channel}")
            self._reader.start()

    def close(self, idle: bool = True) -> None:
        """Velocity 0 and idle (0x07 1) to every node unless ``idle`` is False, then stop and shut the bus down.
        Never raises."""
        if self._closed:
            return
        if idle and self._error is None:
            for node in self.config.nodes:
                for frame in (cs.set_input_vel(node, 0.0), cs.set_axis_state(node, AxisState.IDLE)):
                    try:
                        self.send(frame)
                    except OdriveConnectionError as exc:
                        log.debug("ODrive node %d: could not idle it on close: %s", node, exc)
        self._closed = True
        self._stop.set()
        if self._reader is not None and self._reader is not threading.current_thread():
            self._reader.join(max(1.0, 4 * self.config.receive_timeout_s))
        if self._owns_bus:
            try:
                self.bus.shutdown()
            except Exception:  # noqa: BLE001 - best effort on a dying interface
                pass
        with self._changed:
            self._changed.notify_all()

    def __enter__(self) -> OdriveDriver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def error(self) -> OdriveConnectionError | None:
        """The receive error that ended this driver, if any."""
        return self._error

    def _check(self) -> None:
        if self._error is not None:
            raise self._error
        if self._closed:
            raise OdriveConnectionError("ODrive driver is closed")

    # --- commands -----------------------------------------------------------------------------------------

    def send(self, frame: CanFrame) -> None:
        self._check()
        with self._send_lock:
            try:
                self.bus.send(to_message(frame), timeout=0.05)
            except (can.CanError, OSError, ValueError) as exc:
                self.stats.send_errors += 1
                raise OdriveConnectionError(f"CAN send of id 0x{frame.arbitration_id:03X} failed: {exc}") from exc
            self.stats.sent += 1

    def _nodes(self, nodes: Iterable[int] | None) -> tuple[int, ...]:
        return self.config.nodes if nodes is None else tuple(nodes)

    def set_state(self, node: int, state: int) -> None:
        self.send(cs.set_axis_state(node, state))

    def closed_loop(self, nodes: Iterable[int] | None = None) -> None:
        """Request closed-loop control (0x07 8) on ``nodes`` (default: all)."""
        for node in self._nodes(nodes):
            self.set_state(node, AxisState.CLOSED_LOOP_CONTROL)

    def idle(self, nodes: Iterable[int] | None = None) -> None:
        """Request idle (0x07 1): the motors are unpowered."""
        for node in self._nodes(nodes):
            self.set_state(node, AxisState.IDLE)

    def set_velocity(self, node: int, turns_per_s: float, torque_ff: float = 0.0) -> None:
        self.send(cs.set_input_vel(node, turns_per_s, torque_ff))

    def set_velocities(self, velocities: dict[int, float]) -> None:
        for node, vel in velocities.items():
            self.set_velocity(node, vel)

    def set_position(self, node: int, turns: float, vel_ff: float = 0.0, torque_ff: float = 0.0) -> None:
        self.send(cs.set_input_pos(node, turns, vel_ff, torque_ff))

    def clear_errors(self, nodes: Iterable[int] | None = None) -> None:
        for node in self._nodes(nodes):
            self.send(cs.clear_errors(node, self.config.firmware))

    def request_estimates(self, nodes: Iterable[int] | None = None) -> None:
        """Ask for encoder estimates now (remote frames); the answers update ``axis()``."""
        for node in self._nodes(nodes):
            self.send(cs.request_encoder_estimates(node))

    # --- feedback -----------------------------------------------------------------------------------------

    def axis(self, node: int) -> AxisStatus:
        with self._lock:
            return self._axes[node]

    def axes(self) -> dict[int, AxisStatus]:
        """Snapshot of every axis by node id."""
        with self._lock:
            return dict(self._axes)

    def add_listener(self, callback: Callable[[CanFrame], None]) -> None:
        """``callback(frame)`` for every accepted heartbeat / estimate (from the reader thread)."""
        self._listeners.append(callback)

    def wait_for(self, predicate: Callable[[dict[int, AxisStatus]], bool], timeout: float) -> dict | None:
        """Wait until ``predicate(axes)``; the axes, or None after ``timeout`` s. Raises on a lost bus."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                if self._error is not None:
                    raise self._error
                if predicate(dict(self._axes)):
                    return dict(self._axes)
                left = deadline - time.monotonic()
                if left <= 0 or self._closed:
                    return None
                self._changed.wait(left)

    def handle(self, frame: CanFrame) -> bool:
        """Take one received frame; True if it updated an axis. (The reader calls it; tests may too.)"""
        self.stats.received += 1
        node, cmd = frame.node, frame.cmd
        if node not in self._axes or frame.is_remote or cmd not in (cs.HEARTBEAT, cs.GET_ENCODER_ESTIMATES):
            self.stats.ignored += 1
            return False
        now = self._clock()
        try:
            if cmd == cs.HEARTBEAT:
                hb = cs.decode_heartbeat(frame.data, self.config.firmware)
            else:
                pos, vel = cs.decode_encoder_estimates(frame.data)
        except cs.CanSimpleError as exc:
            self.stats.bad_frames += 1
            log.debug("ODrive node %d: %s", node, exc)
            return False
        with self._changed:
            a = self._axes[node]
            if cmd == cs.HEARTBEAT:
                self._axes[node] = replace(a, heartbeat=hb, heartbeat_time=now, heartbeats=a.heartbeats + 1)
            else:
                self._axes[node] = replace(a, position=pos, velocity=vel, estimate_time=now,
                                           estimates=a.estimates + 1)
            self._changed.notify_all()
        for callback in list(self._listeners):
            try:
                callback(frame)
            except Exception:  # noqa: BLE001 - a listener must not kill the reader
                log.exception("ODrive listener failed")
        return True

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(self.config.receive_timeout_s)
            except Exception as exc:  # noqa: BLE001 - any receive failure ends this driver
                if self._closed:
                    return
                with self._changed:
                    self._error = OdriveConnectionError(
                        f"CAN {self.config.interface} {self.config.channel!r} lost: {exc}")
                    self._changed.notify_all()
                log.warning("%s", self._error)
                return
            if msg is None:
                continue
            frame = from_message(msg)
            if frame is None:
                self.stats.received += 1
                self.stats.ignored += 1
                continue
            self.handle(frame)
