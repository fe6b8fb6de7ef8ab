"""A fake ODrive on a CAN bus, answering like ODrive axes do over CANSimple, for tests and for running the graph
without hardware.

``FakeAxis`` is one axis (pure: frames in, frames out, time passed in as ``now``): cyclic heartbeats and encoder
estimates, axis state requests (closed loop is refused while an error is latched), velocity setpoints
integrated into the position estimate, position setpoints, clear errors, estop, and test switches (inject an
error, stop/resume heartbeats). ``FakeOdrive`` serves several axes on one python-can bus from a daemon thread.

    with FakeOdrive(interface="virtual", channel="t1", nodes=(0, 1)) as fake:
        ...                                   # OdriveDriver(OdriveDriverConfig("virtual", "t1", (0, 1)))
        fake.inject_error(1, 0x800)           # node 1: watchdog-expired error, axis idles

From a shell: ``python -m services.devices.odrive.fake_node --interface udp_multicast --channel 239.74.163.2
--nodes 0,1`` runs until Ctrl-C.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import can

from services.devices.odrive import cansimple as cs
from services.devices.odrive.cansimple import AxisState, CanFrame, Heartbeat
from services.devices.odrive.driver import OdriveDriverConfig, from_message, open_bus, to_message

ERROR_ESTOP_REQUESTED = 0x4000   # axis error bit of firmware 0.5 (used for 0x02 Estop; our choice in 0.6 too)
ERROR_INVALID_STATE = 0x01       # axis error bit 0: a state request that cannot be honoured (firmware 0.5)


@dataclass
class FakeAxisConfig:
    """One emulated axis."""

    firmware: str = "0.6"              # heartbeat layout
    heartbeat_period: float = 0.1      # s between heartbeats (ODrive default heartbeat_rate_ms = 100)
    encoder_period: float = 0.01       # s between encoder estimates (ODrive default encoder_rate_ms = 10); 0: none
    initial_position: float = 0.0      # turns
    vel_limit: float = 50.0            # turns/s; setpoints beyond are clamped (our choice)


@dataclass
class Received:
    """One command frame the fake took, for assertions."""

    time: float
    node: int
    cmd: int
    data: bytes
    remote: bool = False

    @property
    def name(self) -> str:
        return cs.CMD_NAMES.get(self.cmd, f"0x{self.cmd:02X}")


class FakeAxis:
    """One ODrive axis. ``handle(frame, now)`` returns the frames it answers with; ``advance(now)`` the cyclic
    ones that fell due. Not thread-safe: ``FakeOdrive`` holds a lock around it."""

    def __init__(self, node: int, config: FakeAxisConfig | None = None, now: float = 0.0) -> None:
        cs.arbitration_id(node, 0)
        self.node = node
        self.config = config or FakeAxisConfig()
        cs.check_firmware(self.config.firmware)
        self.state = AxisState.IDLE
        self.error = 0
        self.input_vel = 0.0       # turns/s setpoint
        self.input_pos: float | None = None
        self.position = self.config.initial_position
        self.velocity = 0.0
        self.heartbeats_on = True
        self.procedure_result = 0
        self._now = now
        self._next_heartbeat = now
        self._next_encoder = now

    # --- physics ------------------------------------------------------------------------------------------

    def _physics(self, now: float) -> None:
        dt = now - self._now
        self._now = now
        if dt <= 0:
            return
        if self.state == AxisState.CLOSED_LOOP_CONTROL:
            if self.input_pos is not None:            # position mode: jump there at the velocity limit
                step = self.config.vel_limit * dt
                delta = max(-step, min(step, self.input_pos - self.position))
                self.velocity = delta / dt
                self.position += delta
            else:
                self.velocity = self.input_vel
                self.position += self.velocity * dt
        else:
            self.velocity = 0.0

    def _disarm(self, error: int = 0) -> None:
        self.error |= error
        self.state = AxisState.IDLE
        self.velocity = 0.0
        self.input_vel = 0.0

    # --- frames -------------------------------------------------------------------------------------------

    def heartbeat(self) -> Heartbeat:
        return Heartbeat(axis_error=self.error, axis_state=int(self.state),
                         procedure_result=self.procedure_result if self.config.firmware == "0.6" else 0)

    def _estimates(self) -> CanFrame:
        return cs.encoder_estimates(self.node, self.position, self.velocity)

    def handle(self, frame: CanFrame, now: float) -> list[CanFrame]:
        """A frame from the bus (any node's: others are ignored); returns the answers."""
        self._physics(now)
        if frame.node != self.node:
            return []
        cmd = frame.cmd
        if frame.is_remote:
            return [self._estimates()] if cmd == cs.GET_ENCODER_ESTIMATES else []
        if cmd == cs.SET_AXIS_STATE:
            requested = cs.decode_set_axis_state(frame.data)
            if requested == AxisState.CLOSED_LOOP_CONTROL:
                if self.error:
                    self.procedure_result = 1   # refused; the error stays latched
                else:
                    self.state = AxisState.CLOSED_LOOP_CONTROL
                    self.procedure_result = 0
            elif requested == AxisState.IDLE:
                self._disarm()
            else:
                self._disarm(ERROR_INVALID_STATE)  # calibrations and the rest are not emulated
        elif cmd == cs.SET_INPUT_VEL:
            vel, _torque = cs.decode_set_input_vel(frame.data)
            self.input_vel = max(-self.config.vel_limit, min(self.config.vel_limit, vel))
            self.input_pos = None
        elif cmd == cs.SET_INPUT_POS:
            self.input_pos = cs.decode_set_input_pos(frame.data)[0]
        elif cmd == cs.CLEAR_ERRORS:
            self.error = 0
            self.procedure_result = 0
        elif cmd == cs.ESTOP:
            self._disarm(ERROR_ESTOP_REQUESTED)
        return []

    def advance(self, now: float) -> list[CanFrame]:
        """Integrate up to ``now``; the heartbeats / estimates due."""
        self._physics(now)
        out: list[CanFrame] = []
        c = self.config
        if now - self._next_heartbeat > 2 * c.heartbeat_period:
            self._next_heartbeat = now          # stalled: no burst
        while now >= self._next_heartbeat:
            if self.heartbeats_on:
                out.append(cs.heartbeat(self.node, self.heartbeat(), c.firmware))
            self._next_heartbeat += c.heartbeat_period
        if c.encoder_period > 0:
            if now - self._next_encoder > 2 * c.encoder_period:
                self._next_encoder = now
            while now >= self._next_encoder:
                if self.heartbeats_on:          # a silent node is silent altogether
                    out.append(self._estimates())
                self._next_encoder += c.encoder_period
        return out

    def next_due(self) -> float:
        due = self._next_heartbeat
        if self.config.encoder_period > 0:
            due = min(due, self._next_encoder)
        return due

    # --- switches -----------------------------------------------------------------------------------------

    def inject_error(self, error: int) -> None:
        """An axis error: the axis disarms (idle) and reports ``error`` until clear errors."""
        if not error:
            raise ValueError("inject_error needs a non-zero error code")
        self._disarm(error)


class FakeOdrive:
    """Fake ODrive axes ``nodes`` on one python-can bus, served by a daemon thread. Thread-safe."""

    def __init__(self, interface: str = "virtual", channel: str = "fake-odrive", nodes: tuple[int, ...] = (0, 1),
                 config: FakeAxisConfig | None = None, bus: can.BusABC | None = None, udp_port: int = 43113,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self._clock = clock
        self.config = config or FakeAxisConfig()
        self._owns_bus = bus is None
        self.bus = bus if bus is not None else open_bus(
            OdriveDriverConfig(interface=interface, channel=channel, nodes=tuple(nodes), udp_port=udp_port,
                               firmware=self.config.firmware))
        now = clock()
        self.axes = {n: FakeAxis(n, FakeAxisConfig(**vars(self.config)), now) for n in nodes}
        self.received: list[Received] = []
        self.sent = 0
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"fake-odrive {channel}", daemon=True)
        self._thread.start()

    def _send(self, frames: list[CanFrame]) -> None:
        for frame in frames:
            try:
                self.bus.send(to_message(frame))
                self.sent += 1
            except (can.CanError, OSError):
                pass  # like a node on a bus nobody acknowledges: the frame is lost

    def _run(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                due = min(a.next_due() for a in self.axes.values())
            timeout = max(0.0, min(0.02, due - self._clock()))
            try:
                msg = self.bus.recv(timeout)
            except Exception:  # noqa: BLE001 - the bus is gone: the node falls silent
                if self._stop.is_set():
                    return
                self._stop.wait(0.05)
                continue
            out: list[CanFrame] = []
            with self._changed:
                now = self._clock()
                frame = from_message(msg) if msg is not None else None
                if frame is not None and frame.node in self.axes and frame.cmd != cs.HEARTBEAT \
                        and not (frame.cmd == cs.GET_ENCODER_ESTIMATES and not frame.is_remote):
                    # commands (and our own cyclic frames, echoed back on udp_multicast, are not)
                    self.received.append(Received(now, frame.node, frame.cmd, frame.data, frame.is_remote))
                    out += self.axes[frame.node].handle(frame, now)
                for axis in self.axes.values():
                    out += axis.advance(now)
                self._changed.notify_all()
            self._send(out)

    # --- accessors and switches (any thread) ----------------------------------------------------------------

    def axis(self, node: int) -> dict[str, Any]:
        """A snapshot of one axis: state, error, input_vel, position, velocity, heartbeats_on."""
        with self._lock:
            a = self.axes[node]
            a._physics(self._clock())
            return {"state": a.state, "error": a.error, "input_vel": a.input_vel, "position": a.position,
                    "velocity": a.velocity, "heartbeats_on": a.heartbeats_on}

    def commands(self, node: int | None = None, cmd: int | None = None) -> list[Received]:
        with self._lock:
            return [r for r in self.received if (node is None or r.node == node) and (cmd is None or r.cmd == cmd)]

    def wait_until(self, predicate: Callable[[FakeOdrive], bool], timeout: float = 2.0) -> bool:
        """Wait (re-checked after every frame and cyclic send) until ``predicate(self)``."""
        deadline = time.monotonic() + timeout
        while True:
            if predicate(self):
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            with self._changed:
                self._changed.wait(min(left, 0.02))

    def inject_error(self, node: int, error: int = 0x800) -> None:
        """Axis error on ``node`` (default 0x800, watchdog timer expired in 0.5): it idles and reports it."""
        with self._lock:
            self.axes[node].inject_error(error)

    def stop_heartbeats(self, node: int | None = None) -> None:
        """``node`` (default: all) falls silent: no heartbeat, no estimate (a cut cable, a brown-out)."""
        with self._lock:
            for a in self.axes.values():
                if node is None or a.node == node:
                    a.heartbeats_on = False

    def resume_heartbeats(self, node: int | None = None) -> None:
        with self._lock:
            for a in self.axes.values():
                if node is None or a.node == node:
                    a.heartbeats_on = True

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(2.0)
        if self._owns_bus:
            try:
                self.bus.shutdown()
            except Exception:  # noqa: BLE001
                pass

    def __enter__(self) -> FakeOdrive:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m services.devices.odrive.fake_node",
                                     description="Fake ODrive axes on a CAN bus (CANSimple).")
    parser.add_argument("--interface", default="udp_multicast", help="python-can interface")
    parser.add_argument("--channel", default="239.74.163.2", help="channel (a multicast group for udp_multicast)")
    parser.add_argument("--udp-port", type=int, default=43113, help="udp_multicast port")
    parser.add_argument("--nodes", default="0,1", help="node ids, comma-separated")
    parser.add_argument("--firmware", default="0.6", choices=cs.FIRMWARES, help="heartbeat layout")
    args = parser.parse_args(argv)
    nodes = tuple(int(n, 0) for n in args.nodes.split(","))
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with FakeOdrive(args.interface, args.channel, nodes, FakeAxisConfig(firmware=args.firmware),
                    udp_port=args.udp_port):
        print(f"fake ODrive nodes {nodes} on {args.interface} {args.channel}", flush=True)
        stop.wait()
    return 0


if __name__ == "__main__":
    sys.exit(main())
