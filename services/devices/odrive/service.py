"""``sbd run device --driver odrive --robot R --interface socketcan|virtual|udp_multicast --port CH
--nodes LEFT,RIGHT``: a differential-drive base on two ODrive axes over CAN (CANSimple, docs/DEVICES.md §5.2).

- On start: closed loop (0x07 8) requested on both axes. ``cmd/R`` ``drive`` → wheel speeds from
  ``--wheel-base`` (clamped to ``--max-wheel-speed``, path kept) → motor turns/s from ``--wheel-radius``,
  ``--gear-ratio`` and ``--directions`` → 0x0D to each axis, repeated every tick (``--rate``, 40 Hz) so a lost
  frame is repaired within a tick. ``stop`` → velocity 0 at once, held in closed loop (stop and hold:
  docs/WIRE.md §4.2).
  No command for ``--watchdog`` s (0.25 s, docs/WIRE.md §4.2) → velocity 0 by itself. In ``idle`` a ``drive`` is
  refused (``refused_idle``) and entering ``idle`` sets velocity 0 at once (docs/SECURITY.md §6).
- Heartbeat supervision: a heartbeat missing for over ``--heartbeat-timeout`` s (0.5), an axis error, or an
  axis that is not in closed loop ``--arm-timeout`` s after the request → velocity 0 and idle on both axes,
  ``ok: false``, ``fault`` in state. Driving resumes only when the condition is gone and a new drive command
  arrives (closed loop is requested again). Axis errors are latched by the ODrive: clear them with
  ``srv/device/<id>/clear_errors`` (0x18 to every axis).
- ``state/R`` at ``--state-rate`` (20 Hz): odometry from the encoder estimates, measured wheel speeds, per-axis
  state and error, heartbeat ages (docs/WIRE.md §9.3).
- A CAN interface that cannot be opened or is lost: ``ok: false``, reopened with backoff (0.2 s doubling to
  5 s), never a crash. On the way out: velocity 0 and idle on every axis.

``virtual`` joins buses of one process only (tests that run this service in-process with the fake node);
across processes use ``udp_multicast`` (``--port`` a multicast group, ``--udp-port`` its port) or ``vcan``.
``--port`` is the CAN channel (every device takes ``--port``); ``--channel`` is the same option under its CAN
name, and ``--port`` wins when both are given. Watchdog, reopening and the connection counters are
``services.devices.base.DeviceService``'s.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

from common.config import ConfigError, option
from services.devices.create.odometry import Odometry
from services.devices.base import DeviceOptions, DeviceService
from services.devices.odrive import cansimple as cs
from services.devices.odrive.driver import INTERFACES, OdriveConnectionError, OdriveDriver, OdriveDriverConfig
from services.devices.odrive.supervisor import AxisSupervisor, GeometryError, WheelGeometry


@dataclass
class OdriveOptions(DeviceOptions):
    robot: str = option("robot1", "robot id: subscribes cmd/<robot>, publishes state/<robot>", id=True)
    port: str | None = option(None, "CAN channel, as --channel (which it overrides)", metavar="URL")
    interface: str = option("socketcan", "python-can interface (docs/DEVICES.md §5.1)", choices=INTERFACES)
    channel: str = option("can0", "CAN channel: can0/vcan0, a virtual channel name, or a multicast group")
    udp_port: int = option(43113, "udp_multicast port (python-can's default)", gt=0, lt=65536)
    bitrate: int = option(0, "socketcan bitrate, bit/s; 0 leaves the interface's (set with ip link)", ge=0)
    nodes: list[int] = option([0, 1], "CANSimple node ids of the left and right axes (ODrive defaults 0, 1)")
    firmware: str = option("0.6", "ODrive firmware: heartbeat layout (docs/DEVICES.md §5.2)", choices=cs.FIRMWARES)
    wheel_radius: float = option(0.0825, "m (a 6.5\" hub motor wheel; our choice)")
    wheel_base: float = option(0.40, "m between the wheels (our choice)")
    gear_ratio: float = option(1.0, "motor turns per wheel turn (hub motors: 1)")
    directions: list[int] = option([1, -1], "sign of motor turns for forward travel, left,right (mirrored "
                                            "motors: 1,-1; our choice; write --directions=-1,1 to flip)")
    max_wheel_speed: float = option(1.0, "m/s per wheel (our choice)")
    rate: float = option(40.0, "control loop rate, Hz (our choice: a tick is 25 ms)", gt=0)
    state_rate: float = option(20.0, "state/<robot> rate, Hz (at least 10)", gt=0)
    heartbeat_timeout: float = option(0.5, "s without a heartbeat before an axis counts as lost (ODrive sends "
                                           "one every 0.1 s by default)", gt=0)
    arm_timeout: float = option(0.5, "s for an axis to report closed loop after the request (our choice)", gt=0)

    def validate(self) -> None:
        super().validate()
        if self.port:
            self.channel = self.port
        self.port = self.channel
        if len(self.nodes) != 2 or self.nodes[0] == self.nodes[1] or any(not 0 <= n <= cs.MAX_NODE_ID
                                                                        for n in self.nodes):
            raise ConfigError(f"option 'nodes': two different node ids 0..{cs.MAX_NODE_ID} (left,right), "
                              f"got {self.nodes}")
        if self.reconnect_max < self.reconnect_min:
            raise ConfigError("option 'reconnect_max': must be >= reconnect_min")
        try:
            self.geometry()
        except GeometryError as exc:
            raise ConfigError(f"option {str(exc).split()[0]!r}: {exc}") from None

    def geometry(self) -> WheelGeometry:
        return WheelGeometry(wheel_radius=self.wheel_radius, wheel_base=self.wheel_base,
                             max_wheel_speed=self.max_wheel_speed, gear_ratio=self.gear_ratio,
                             directions=tuple(self.directions))  # type: ignore[arg-type]

    def driver_config(self) -> OdriveDriverConfig:
        return OdriveDriverConfig(interface=self.interface, channel=self.channel, nodes=tuple(self.nodes),
                                  firmware=self.firmware, udp_port=self.udp_port, bitrate=self.bitrate or None)


class OdriveService(DeviceService[OdriveDriver]):
    """Two ODrive axes as a differential-drive base: drive, watchdog, heartbeat supervision, odometry."""

    Options = OdriveOptions

    def __init__(self, options: OdriveOptions) -> None:
        self.opts = options
        super().__init__(options)
        self.geometry = options.geometry()
        self.left, self.right = options.nodes
        self.supervisor = AxisSupervisor(options.nodes, options.heartbeat_timeout, options.arm_timeout,
                                         time.monotonic())
        self.odometry = Odometry(self.geometry.wheel_base)
        self._lock = threading.Lock()
        self._cmd: dict | None = None
        self._cmd_at = 0.0
        self._target = (0.0, 0.0)           # (left, right) wheel m/s in force
        self._last_pos: dict[int, float] = {}
        self._last_estimate: dict[int, float] = {}
        self._last_state = -float("inf")
        self.commands = 0
        self.drives = 0
        self.stops = 0
        self.refused = 0
        self.send_failures = 0

    def describe(self) -> str:
        return f"CAN {self.opts.interface} {self.opts.channel}"

    # --- Zenoh side ----------------------------------------------------------------------------------------

    def declare(self) -> None:
        self.state_pub = self.publisher("state", self.opts.robot)
        self.bus.subscribe("cmd", self._on_cmd, self.opts.robot)
        self.bus.queryable(self.bus.keys.srv(self.name, self.id, "clear_errors"), self._on_clear_errors)

    def _on_cmd(self, key: str, msg: dict) -> None:
        if msg["kind"] not in ("drive", "stop"):
            return
        with self._lock:  # decided under the lock enter_idle's stop takes: a drive cannot land after that stop
            if not self.drive_allowed(msg):
                return
            self._cmd, self._cmd_at = msg, time.monotonic()
        self.wake.set()

    def enter_idle(self) -> None:
        self._on_cmd("", {"t": time.time(), "kind": "stop"})

    def _on_clear_errors(self, request: dict) -> dict:
        driver = self.active_driver
        if driver is None or driver.error is not None:
            raise ValueError("not connected to the CAN bus")
        driver.clear_errors()
        return {"nodes": list(self.opts.nodes)}

    # --- connection ----------------------------------------------------------------------------------------

    def open_driver(self) -> OdriveDriver:
        driver = OdriveDriver(self.opts.driver_config())
        driver.start()
        return driver

    def close_driver(self, driver: OdriveDriver, lost: bool) -> None:
        driver.close(idle=not lost)   # on the way out: velocity 0 and idle (0x07 1) on every axis

    def connected(self, driver: OdriveDriver, mono: float) -> None:
        self._last_pos.clear()
        self._last_estimate.clear()
        self.supervisor.restart(mono)
        self.log.info("CAN %s %s open; requesting closed loop on nodes %s", self.opts.interface,
                      self.opts.channel, self.opts.nodes)
        if self.supervisor.fault is None:   # closed loop on start; after a fault only on a new command
            self._try(driver.closed_loop)
            self.supervisor.arm(mono)

    def _try(self, fn: Any, *args: Any) -> bool:
        try:
            fn(*args)
            return True
        except OdriveConnectionError as exc:
            self.send_failures += 1
            self._warn.warning("send", str(exc))
            return False

    # --- the loop ------------------------------------------------------------------------------------------

    def control(self, now: float, mono: float, driver: OdriveDriver | None) -> None:
        with self._lock:
            cmd, cmd_at = self._cmd, self._cmd_at
            self._cmd = None
        if cmd is not None:
            self.commands += 1
        if driver is not None and driver.error is not None:
            self.report_lost(driver, str(driver.error))
            driver = None
        if driver is None:
            if cmd is not None and cmd["kind"] == "drive":
                self.refused += 1
            self.watchdog.disarm()
            self._target = (0.0, 0.0)
        else:
            self._control(driver, cmd, cmd_at, mono)
            self._integrate(driver)
        if mono - self._last_state >= 1.0 / self.opts.state_rate - 0.002:
            self._last_state = mono
            self.state_pub.put(self._state_message(now, driver, mono))

    def _control(self, driver: OdriveDriver, cmd: dict | None, cmd_at: float, mono: float) -> None:
        sup = self.supervisor
        if sup.update(driver.axes(), mono):
            self.log.warning("fault %s (%s): stopping and idling the axes", sup.fault, sup.reason)
            self.watchdog.disarm()
            self._target = (0.0, 0.0)
            self._try(driver.set_velocities, {self.left: 0.0, self.right: 0.0})
            self._try(driver.idle)
        if cmd is not None and cmd["kind"] == "stop":
            self.stops += 1
            self.watchdog.disarm()
            self._target = (0.0, 0.0)
        elif cmd is not None:
            decision = sup.on_drive(mono)
            if decision == "refuse":
                self.refused += 1
            else:
                if decision == "arm":
                    self.log.info("requesting closed loop again on a new command")
                    self._try(driver.closed_loop)
                self._target = self.geometry.wheel_speeds(cmd["v"], cmd["omega"])
                self.drives += 1
                self.watchdog.feed(cmd_at)
        if self.watchdog.expired(mono):
            self._target = (0.0, 0.0)
        if sup.armed and sup.fault is None:
            left, right = self.geometry.to_motor(self._target)
            self._try(driver.set_velocities, {self.left: left, self.right: right})

    def _integrate(self, driver: OdriveDriver) -> None:
        """Odometry from the encoder estimates: one step per new reading of *both* axes (a step with only one
        wheel's travel would be a spurious turn), so a silent axis pauses it and its travel is caught up later."""
        axes = [driver.axis(self.left), driver.axis(self.right)]
        if any(a.position is None or a.estimate_time == self._last_estimate.get(a.node) for a in axes):
            return
        moved = []
        for a in axes:
            self._last_estimate[a.node] = a.estimate_time
            last = self._last_pos.get(a.node)
            self._last_pos[a.node] = a.position
            moved.append(None if last is None else a.position - last)
        if None not in moved:
            left, right = self.geometry.to_wheel(moved)
            self.odometry.update_wheels(left, right)

    # --- telemetry -----------------------------------------------------------------------------------------

    def _state_message(self, now: float, driver: OdriveDriver | None, mono: float) -> dict:
        pose = self.odometry.pose
        sup = self.supervisor
        msg: dict[str, Any] = {"t": now, "ok": False, "connected": driver is not None,
                               "armed": sup.armed and sup.fault is None, "watchdog": self.watchdog.tripped,
                               "command": list(self._target), "odometry": [pose.x, pose.y, pose.theta]}
        if driver is None:
            msg["error"] = self.link.last_error or "not connected"
            return msg
        axes = driver.axes()
        velocities = []
        out = []
        for node in (self.left, self.right):
            a = axes[node]
            hb = a.heartbeat
            out.append({"node": node, "state": hb.state_name if hb else None,
                        "error": hb.axis_error if hb else None,
                        "heartbeat_age": round(mono - a.heartbeat_time, 4) if a.heartbeat_time is not None else None})
            velocities.append(a.velocity if a.velocity is not None else 0.0)
        msg["axes"] = out
        msg["wheels"] = list(self.geometry.to_wheel(velocities))
        if sup.fault is not None:
            msg.update(fault=sup.fault, fault_reason=sup.reason, fault_cleared=sup.cleared)
        msg["ok"] = sup.fault is None and sup.active is None and not sup.waiting
        if sup.waiting and sup.fault is None:
            msg["error"] = "waiting for heartbeats"
        return msg

    def device_status(self) -> dict:
        sup = self.supervisor
        driver = self.active_driver
        stats = vars(driver.stats) if driver is not None else {}
        return {"interface": self.opts.interface, "channel": self.opts.channel,
                "nodes": list(self.opts.nodes), "firmware": self.opts.firmware, "connected": driver is not None,
                "send_failures": self.send_failures, "commands": self.commands,
                "drives": self.drives, "stops": self.stops, "refused": self.refused,
                "fault": sup.fault, "fault_reason": sup.reason, "faults": sup.faults, "arms": sup.arms,
                "can": dict(stats)}
