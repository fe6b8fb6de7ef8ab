"""``sbd run device --driver create --robot R --port URL [--profile create|create2]``: a real iRobot Create on
the bus (docs/WIRE.md §9.2, docs/DEVICES.md §2).

- ``cmd/R``: ``drive`` → Drive Direct (145) wheel speeds, clamped to the profile's wheel limit with the path
  kept; ``stop`` → both wheels 0 at once. No command for ``--watchdog`` s (0.25 s, docs/WIRE.md §4.2) → stop by
  itself. In ``idle`` a ``drive`` is refused (``refused_idle``) and entering ``idle`` stops the wheels at once
  (docs/SECURITY.md §6).
- ``action/R``: plays the action's song (the profile's ``happy``/``sad`` unless ``--song`` says otherwise); an
  unknown action is counted (``unknown_actions`` in status and state) and logged at most once a second.
- ``state/R`` at ``--state-rate`` (20 Hz): battery, bumps, wheel drops, cliffs, OI mode, stream errors,
  odometry; the fields are listed in docs/WIRE.md §9.2.
- The robot drops from Safe to Passive by itself on a cliff or a wheel drop: the service reports
  ``fault: "passive"`` (``ok: false``) and refuses drive commands until the condition has been clear for
  ``--fault-clear`` s *and* a new drive command arrives; only then does it send 131 Safe again.
- A lost port (unplugged adapter, vanished pty) or a robot that stops streaming: ``ok: false``, and a
  connector thread reopens the port with backoff (0.2 s doubling to 5 s). A port given as a symlink is
  resolved again on every attempt, so re-pointing the link moves the service to a new device.
- On the way out: wheels 0, stream paused, 128 Start (Passive, so the robot charges).

Threads: Zenoh's callbacks only store the newest command and queue actions, then wake the loop; the loop
(``--rate``, 40 Hz) is the only writer of motion commands; the base's link thread only opens and closes drivers.
The driver's own reader thread parses the sensor stream. Watchdog, reconnection and the connection counters
are ``services.devices.base.DeviceService``'s.
"""
from __future__ import annotations

import collections
import dataclasses
import threading
import time
from dataclasses import dataclass
from typing import Any

from common.config import ConfigError, option
from services.devices.create import protocol as oi
from services.devices.create.driver import CreateConnectionError, CreateDriver, CreateDriverConfig
from services.devices.create.odometry import Pose
from services.devices.create.profiles import PROFILES, CreateProfile, UnknownSongError, get_profile
from services.devices.base import DeviceOptions, DeviceService

CLIFF_PACKETS: tuple[int, ...] = (9, 10, 11, 12)  # cliff left, front left, front right, right (OI spec)
CLIFF_NAMES = ("left", "front_left", "front_right", "right")
CHARGING = ("reconditioning_charging", "full_charging", "trickle_charging")  # packet 21 states that charge


# --- pure helpers --------------------------------------------------------------------------------------------

class PassiveGuard:
    """When may a Create be driven? It enters Safe on connection; it drops to Passive by itself on a cliff or a
    wheel drop (docs/DEVICES.md §2.1). Then it stays faulted until the condition has been clear for ``clear_s``
    *and* a new drive command arrives: ``on_drive`` answers ``"rearm"`` once (send 131 Safe, then drive).

    ``observe(oi_mode, hazard, now)`` with each newest sensor state; pure, time passed in.
    """

    def __init__(self, clear_s: float = 0.3, settle_s: float = 0.5) -> None:
        self.clear_s = clear_s        # s the condition must stay clear before a command may re-enter Safe
        self.settle_s = settle_s      # s after 131 Safe for the robot to report Safe before it counts as refused
        self.fault: str | None = None          # "passive" while latched
        self.reason: str | None = None         # "wheel_drop", "cliff", "refused" or "unknown"
        self.faults = 0                        # faults seen
        self.rearms = 0                        # times Safe was re-entered after a fault
        self._clear_since: float | None = None
        self._entering: float | None = None    # deadline for the robot to report Safe after 131

    def connected(self, oi_mode: str | None, hazard: str | None, now: float) -> None:
        """A new connection whose ``start()`` reported ``oi_mode`` (``passive``: Safe refused). A fault latched
        before the connection was lost stays latched: reconnecting is not a new command."""
        self._entering = None
        self._clear_since = None if hazard else now
        if oi_mode not in ("safe", "full"):
            self._latch(hazard or "refused")

    def _latch(self, reason: str) -> None:
        if self.fault is None:
            self.faults += 1
        self.fault, self.reason = "passive", reason

    def observe(self, oi_mode: str | None, hazard: str | None, now: float) -> None:
        if hazard:
            self._clear_since = None
            if self.reason in ("refused", "unknown"):
                self.reason = hazard
        elif self._clear_since is None:
            self._clear_since = now
        if self._entering is not None:
            if oi_mode in ("safe", "full"):
                self._entering = None
                self.fault = self.reason = None
            elif now >= self._entering:
                self._entering = None
                self._latch(hazard or "refused")
            return
        if self.fault is None and oi_mode in ("passive", "off"):
            self._latch(hazard or "unknown")

    @property
    def cleared(self) -> bool:
        """The condition that caused the fault is gone (a drive command may re-enter Safe once clear_s passed)."""
        return self._clear_since is not None

    def on_drive(self, now: float) -> str:
        """``"drive"``, ``"rearm"`` (send Safe first) or ``"refuse"`` for a new drive command at ``now``."""
        if self.fault is None or self._entering is not None:
            return "drive"
        if self._clear_since is not None and now - self._clear_since >= self.clear_s:
            self._entering = now + self.settle_s
            self.rearms += 1
            return "rearm"
        return "refuse"


def parse_song(spec: str) -> tuple[str, tuple[oi.Note, ...]]:
    """``"happy=72:0.125,76:0.125"`` → ("happy", notes); ``ConfigError`` names the option and the part at fault."""
    name, sep, notes_text = spec.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ConfigError(f"option 'song': {spec!r} is not ACTION=MIDI:SECONDS,...")
    notes = []
    for i, part in enumerate(p for p in notes_text.replace(" ", ",").split(",") if p):
        midi, colon, seconds = part.partition(":")
        try:
            note = oi.Note(int(midi), float(seconds))
            oi.song(0, [note])  # range checks: MIDI 31..127, 1/64..255/64 s
        except (ValueError, oi.CreateValueError) as exc:
            raise ConfigError(f"option 'song': {name} note {i} {part!r}: "
                              f"{exc if colon else 'expected MIDI:SECONDS'}") from None
        notes.append(note)
    if not 1 <= len(notes) <= oi.MAX_SONG_NOTES:
        raise ConfigError(f"option 'song': {name} has {len(notes)} notes, expected 1..{oi.MAX_SONG_NOTES}")
    return name, tuple(notes)


def hazard_of(state: Any) -> str | None:
    """``"wheel_drop"``, ``"cliff"`` or None from a driver ``SensorState``."""
    bumps = state.bumps
    if bumps is not None and bumps.any_wheel_drop:
        return "wheel_drop"
    if any(state.packets.get(i) for i in CLIFF_PACKETS):
        return "cliff"
    return None


# --- the service ---------------------------------------------------------------------------------------------

@dataclass
class CreateOptions(DeviceOptions):
    robot: str = option("robot1", "robot id: subscribes cmd/<robot> and action/<robot>, publishes state/<robot>",
                        id=True)
    port: str = option("/dev/ttyUSB0", "serial device path or pyserial URL (the Create 2 cable is an FTDI "
                                       "adapter: /dev/ttyUSB0 is our choice)", metavar="URL")
    profile: str = option("create2", "robot model", choices=tuple(PROFILES))
    rate: float = option(40.0, "control loop rate, Hz (our choice: a tick is 25 ms)", gt=0)
    state_rate: float = option(20.0, "state/<robot> rate, Hz (at least 10: docs/WIRE.md §9.2)", gt=0)
    max_wheel_speed: float = option(0.5, "m/s per wheel, at most the OI's 0.5 (docs/DEVICES.md §2.2)", gt=0,
                                    le=oi.MAX_VELOCITY_MM / 1000.0)
    fault_clear: float = option(0.3, "s a cliff/wheel drop must stay clear before a command re-enters Safe "
                                     "(our choice: wheels bounce when the robot is put down)", ge=0)
    stale: float = option(0.5, "s without a stream frame before the connection counts as lost (our choice; "
                               "frames come every 15 ms)", gt=0)
    song: list[str] = option([], "ACTION=MIDI:SECONDS,... song for an action, repeatable (default: the "
                                 "profile's happy and sad)", repeat=True, metavar="SPEC")

    def validate(self) -> None:
        super().validate()
        if self.reconnect_max < self.reconnect_min:
            raise ConfigError("option 'reconnect_max': must be >= reconnect_min")
        if not self.port:
            raise ConfigError("option 'port': needs a device path or URL")
        self.songs()

    def songs(self) -> dict[str, tuple[oi.Note, ...]]:
        return dict(parse_song(spec) for spec in self.song)

    def robot_profile(self) -> CreateProfile:
        base = get_profile(self.profile)
        return dataclasses.replace(base, max_wheel_speed=self.max_wheel_speed,
                                   songs={**base.songs, **self.songs()})


class CreateService(DeviceService[CreateDriver]):
    """An iRobot Create / Create 2 on a serial port: drive, songs, telemetry, faults, reconnection."""

    Options = CreateOptions

    def __init__(self, options: CreateOptions) -> None:
        self.opts = options
        super().__init__(options)
        self.profile = options.robot_profile()
        self.driver_config = CreateDriverConfig(
            stream_packets=tuple(self.profile.stream_packets) + CLIFF_PACKETS)
        self._lock = threading.Lock()   # what the callbacks and the link thread hand over to the loop
        self._cmd: dict | None = None   # newest command not yet applied
        self._cmd_at = 0.0              # its arrival (monotonic)
        self._actions: collections.deque[str] = collections.deque(maxlen=8)
        self._connected_mode: str | None = None      # what start() reported for the newest driver
        # loop-owned
        self.guard = PassiveGuard(options.fault_clear)
        self._wheels = (0.0, 0.0)       # (left, right) m/s last sent
        self._last_state = -float("inf")
        self._pose = Pose(0.0, 0.0, 0.0)
        self._stream_base = {"bad_frames": 0, "bad_checksums": 0, "junk_bytes": 0, "good_frames": 0}
        # counters (status)
        self.commands = 0
        self.drives = 0
        self.stops = 0
        self.refused = 0
        self.actions = 0
        self.songs_played = 0
        self.unknown_actions = 0
        self.dropped_actions = 0

    def describe(self) -> str:
        return f"Create on {self.opts.port}"

    # --- Zenoh side ----------------------------------------------------------------------------------------

    def declare(self) -> None:
        robot = self.opts.robot
        self.state_pub = self.publisher("state", robot)
        self.bus.subscribe("cmd", self._on_cmd, robot)
        self.bus.subscribe("action", self._on_action, robot)

    def _on_cmd(self, key: str, msg: dict) -> None:
        if msg["kind"] not in ("drive", "stop"):
            return  # a joints command means nothing to a wheeled base
        with self._lock:  # decided under the lock enter_idle's stop takes: a drive cannot land after that stop
            if not self.drive_allowed(msg):
                return
            self._cmd, self._cmd_at = msg, time.monotonic()
        self.wake.set()

    def enter_idle(self) -> None:
        self._on_cmd("", {"t": time.time(), "kind": "stop"})

    def _on_action(self, key: str, msg: dict) -> None:
        with self._lock:
            self._actions.append(msg["action"])
        self.wake.set()

    # --- link thread ---------------------------------------------------------------------------------------

    def open_driver(self) -> CreateDriver:
        driver = CreateDriver(self.opts.port, self.profile, self.driver_config)
        try:
            with self._lock:
                driver.reset_odometry(self._pose)   # odometry goes on across reconnections
            mode = driver.start()
        except BaseException:
            driver.close()
            raise
        self.log.info("Create on %s in OI mode %s", self.opts.port, mode)
        with self._lock:
            self._connected_mode = mode
        return driver

    def problem(self, driver: CreateDriver) -> str | None:
        if driver.error is not None:
            return str(driver.error)
        last = driver.state.time
        if last is not None and time.monotonic() - last > self.opts.stale:
            return f"no stream frame for {self.opts.stale} s"
        return None

    def close_driver(self, driver: CreateDriver, lost: bool) -> None:
        with self._lock:
            self._pose = driver.pose
            stats = driver.stats
            for name in self._stream_base:
                self._stream_base[name] += getattr(stats, name)
        driver.close()  # wheels 0, stream paused, 128 Start: Passive, so that the robot charges

    # --- the loop ------------------------------------------------------------------------------------------

    def connected(self, driver: CreateDriver, mono: float) -> None:
        with self._lock:
            mode = self._connected_mode
        self._wheels = (0.0, 0.0)  # start() sent 128 Start: the robot stands still in a fresh Safe mode
        self.guard.connected(mode, hazard_of(driver.state), mono)

    def disconnected(self, driver: CreateDriver, mono: float) -> None:
        self._wheels = (0.0, 0.0)

    def control(self, now: float, mono: float, driver: CreateDriver | None) -> None:
        with self._lock:
            cmd, cmd_at = self._cmd, self._cmd_at
            self._cmd = None
            actions = list(self._actions)
            self._actions.clear()
        if cmd is not None:
            self.commands += 1
        state = driver.state if driver is not None else None
        usable = driver is not None and driver.error is None
        try:
            if usable:
                self.guard.observe(state.oi_mode, hazard_of(state), mono)
                self._control(driver, cmd, cmd_at, mono)
                self._play(driver, actions)
            else:
                self._refuse(cmd, actions)
        except CreateConnectionError as exc:  # the link thread sees driver.error and reconnects
            self._warn.warning("write", f"Create on {self.opts.port}: {exc}")
        if mono - self._last_state >= 1.0 / self.opts.state_rate - 0.002:
            self._last_state = mono
            self.state_pub.put(self._state_message(now, driver, mono))

    def _refuse(self, cmd: dict | None, actions: list[str]) -> None:
        if cmd is not None and cmd["kind"] == "drive":
            self.refused += 1
        self.watchdog.disarm()
        self.dropped_actions += len(actions)
        self.actions += len(actions)

    def _control(self, driver: CreateDriver, cmd: dict | None, cmd_at: float, mono: float) -> None:
        if cmd is not None and cmd["kind"] == "stop":
            self.stops += 1
            self.watchdog.disarm()
            self._send_stop(driver)
        elif cmd is not None:  # drive
            decision = self.guard.on_drive(mono)
            if decision == "refuse":
                self.refused += 1
                return
            if decision == "rearm":
                self.log.info("fault cleared (%s): re-entering Safe on a new command", self.guard.reason)
                driver.send(oi.full() if self.driver_config.full_mode else oi.safe())
                time.sleep(self.driver_config.mode_pause_s)  # a short pause after a mode change (docs/DEVICES.md §2.1)
            self._wheels = tuple(driver.drive(cmd["v"], cmd["omega"]))  # (left, right)
            self.drives += 1
            self.watchdog.feed(cmd_at)
        if self.guard.fault is not None:
            self.watchdog.disarm()  # the robot halted itself when it dropped to Passive
            self._wheels = (0.0, 0.0)
        elif self.watchdog.expired(mono):
            self._send_stop(driver)

    def _send_stop(self, driver: CreateDriver) -> None:
        driver.stop()
        self._wheels = (0.0, 0.0)

    def _play(self, driver: CreateDriver, actions: list[str]) -> None:
        for action in actions:
            self.actions += 1
            try:
                driver.play_song(action)
            except UnknownSongError as exc:
                self.unknown_actions += 1
                self._warn.warning(f"action:{action}", str(exc))
                continue
            self.songs_played += 1

    # --- telemetry -----------------------------------------------------------------------------------------

    def _stream_counts(self, driver: CreateDriver | None) -> dict[str, int]:
        counts = dict(self._stream_base)
        if driver is not None:
            stats = driver.stats
            for name in counts:
                counts[name] += getattr(stats, name)
        return counts

    def _state_message(self, now: float, driver: CreateDriver | None, mono: float) -> dict:
        counts = self._stream_counts(driver)
        msg: dict[str, Any] = {"t": now, "ok": False, "connected": driver is not None and driver.error is None,
                               "bad_frames": counts["bad_frames"], "junk_bytes": counts["junk_bytes"],
                               "watchdog": self.watchdog.tripped, "command": list(self._wheels),
                               "unknown_actions": self.unknown_actions}
        if not msg["connected"]:
            with self._lock:
                pose = self._pose
            msg.update(odometry=[pose.x, pose.y, pose.theta], error=self.link.last_error or "not connected")
            return msg
        s = driver.state
        fresh = s.time is not None and mono - s.time <= self.opts.stale
        pose = s.pose
        msg["odometry"] = [pose.x, pose.y, pose.theta]
        if s.charge is not None and s.capacity:
            msg["battery"] = max(0.0, min(1.0, s.charge / s.capacity))
        if s.voltage is not None:
            msg["voltage"] = s.voltage
        if s.current is not None:
            msg["current"] = s.current
        if s.charging_state is not None:
            msg["charging"] = s.charging_state in CHARGING
            msg["charging_state"] = s.charging_state
        if s.bumps is not None:
            msg["bumps"] = {"left": s.bumps.bump_left, "right": s.bumps.bump_right}
            msg["wheel_drops"] = {"left": s.bumps.wheel_drop_left, "right": s.bumps.wheel_drop_right}
        if all(i in s.packets for i in CLIFF_PACKETS):
            msg["cliffs"] = {name: bool(s.packets[i]) for name, i in zip(CLIFF_NAMES, CLIFF_PACKETS)}
        if s.oi_mode is not None:
            msg["oi_mode"] = s.oi_mode
        if self.guard.fault is not None:
            msg.update(fault=self.guard.fault, fault_reason=self.guard.reason, fault_cleared=self.guard.cleared)
        msg["ok"] = fresh and self.guard.fault is None
        if not fresh:
            msg["error"] = "no stream frames"
        return msg

    def device_status(self) -> dict:
        driver = self.active_driver
        return {"profile": self.profile.name, "connected": driver is not None and driver.error is None,
                "commands": self.commands, "drives": self.drives, "stops": self.stops, "refused": self.refused,
                "actions": self.actions, "songs": self.songs_played,
                "unknown_actions": self.unknown_actions, "dropped_actions": self.dropped_actions,
                "fault": self.guard.fault, "fault_reason": self.guard.reason, "faults": self.guard.faults,
                "rearms": self.guard.rearms, **self._stream_counts(driver)}
