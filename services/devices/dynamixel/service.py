"""``sbd run device --driver dynamixel``: a chain of Dynamixel servos (Protocol 1.0 or 2.0) on the bus.

- Publishes ``joints/<robot>`` at ``--rate`` (40 Hz) in radians: ``joint = direction · (servo − offset)`` from the
  profile, clamped to the profile's limits. Servos that do not answer are left out of the message.
- ``--role leader`` (a puppet moved by hand): torque off always, only read; commands are ignored.
- ``--role follower``: limp (torque off) in ``idle`` and ``record``. In ``play`` and ``imitate`` a ``cmd/<robot>``
  joints command engages it (goal = present position first, then torque on: torque on drives to the stored goal)
  and its positions, clamped to the limits, go out in one SYNC WRITE (optional ``velocity`` → moving speed, capped
  by the profile's ``max_speed``); between commands it holds its last goal; ``stop`` holds where it is; after
  ``--watchdog`` (0.25 s) without a joints command it goes limp again (docs/WIRE.md §4.2;
  ``safety.CommandWatchdog``, the loop woken at the deadline itself). Each goal is also clamped to the servo's
  own limits (CW/CCW Angle Limit, Min/Max Position Limit), read when the servo first answers and again after it
  was missing: a servo rejects a goal outside them, so a joint commanded past one would not move at all. A
  command naming a joint the chain does not have is rejected whole and counted (``rejected_joints``).
- ``state/<robot>`` at 10 Hz: ``ok``, ``connected``, ``limp``, ``missing`` ids and per-servo temperature, load,
  voltage and errors (docs/WIRE.md §9.4). Telemetry is read for one servo per tick (Protocol 1.0 has no
  sync read), so the whole chain is refreshed every N ticks.
- A servo that stops answering is marked missing by the bus and re-probed once per ``--reprobe`` s with one
  ``--timeout`` (fits in one tick: the loop keeps its rate). A lost port (unplugged adapter) → ``ok: false``,
  the port is reopened with backoff (0.25 s doubling to 2 s); the service never exits for it.

Every bus transaction happens on the loop's thread, except opening (limp first) and closing, which the base's
link thread does; the Zenoh callbacks only store the newest command. Watchdog, deadline wake-up, reopening and
the connection counters are ``services.devices.base.DeviceService``'s.
"""
from __future__ import annotations

import dataclasses
import termios
import threading
import time
from dataclasses import dataclass

from common.config import ConfigError, option
from services.devices.base import DeviceOptions, DeviceService
from services.devices.dynamixel.bus import BusStats, DynamixelBus, DynamixelBusConfig, DynamixelError, Telemetry
from services.devices.dynamixel.control_tables import DEFAULT_TABLE, ControlTable, table_for
from services.devices.dynamixel.profile import DxlJoint, DxlProfile, ProfileError, default_profile, load_profile

FOLLOW_MODES = ("play", "imitate")  # a follower takes commands in these (imitate: puppeted live, docs/WIRE.md §10)
STATE_EVERY = 4  # ticks between state/<robot> messages: 10 Hz at 40 Hz (our choice; docs/WIRE.md §9.4)
PORT_ERRORS = (OSError, termios.error)  # what a vanished port raises (serial.SerialException is an OSError)


@dataclass
class DynamixelOptions(DeviceOptions):
    robot: str = option("robot1", "robot id: publishes joints/<robot> and state/<robot>, subscribes cmd/<robot>", id=True)
    port: str | None = option(None, "serial device path or pyserial URL (required)", metavar="URL")
    protocol: int = option(1, "Dynamixel protocol: 1 (AX-12A, seed 001) or 2 (X series)", ge=1, le=2)
    baud: int = option(1_000_000, "bit/s (AX-12A factory default; X series ship at 57600)", gt=0)
    ids: list[int] = option([], "servo ids in joint order (default: the profile's)", ge=0, le=252)
    joints: list[str] = option([], "joint names, one per id (default: the profile's)")
    role: str = option("leader", "leader: always limp, only read; follower: actuated in play",
                       choices=("leader", "follower"))
    profile: str | None = option(None, "joint profile TOML (offset, direction, limits; sbd calibrate dynamixel)",
                                 metavar="FILE")
    rate: float = option(40.0, "joints rate, Hz (seed 001)", gt=0)
    reconnect_min: float = option(0.25, "s before the first attempt to reopen a lost port, doubling (our choice)",
                                  gt=0)
    reconnect_max: float = option(2.0, "longest s between attempts (our choice: an adapter plugged back is found "
                                       "within 2 s)", gt=0)
    timeout: float = option(0.01, "s of silence that ends a wait for a reply (our choice: a re-probe of a missing "
                                  "servo fits in one 25 ms tick; needs the adapter's latency timer at 1 ms)", gt=0)
    retries: int = option(1, "extra attempts after a failed transaction (our choice)", ge=0)
    reprobe: float = option(1.0, "s between re-probes of a missing servo (our choice)", gt=0)

    def validate(self) -> None:
        super().validate()
        if not self.port:
            raise ConfigError("option 'port': required (a device path such as /dev/ttyUSB0, or a pyserial URL)")
        if self.ids and self.joints and len(self.ids) != len(self.joints):
            raise ConfigError(f"option 'joints': {len(self.joints)} names for {len(self.ids)} ids")
        if self.profile is None and not (self.ids and self.joints):
            raise ConfigError("options 'ids' and 'joints': both needed without --profile")
        for key, values in (("ids", self.ids), ("joints", self.joints)):
            if len(set(values)) != len(values):
                raise ConfigError(f"option {key!r}: duplicates in {values}")


def chain_profile(options: DynamixelOptions) -> tuple[DxlProfile, ControlTable]:
    """The joints this service drives and their control table, from ``--profile`` / ``--ids`` / ``--joints``."""
    try:
        if options.profile is None:
            table = DEFAULT_TABLE[options.protocol]
            return default_profile(options.ids, options.joints, table), table
        profile = load_profile(options.profile)
        if options.joints:
            profile = profile.select(options.joints)
        if options.ids and list(options.ids) != profile.ids:
            raise ConfigError(f"option 'ids': {options.ids} but the profile has ids {profile.ids} "
                              f"for joints {profile.names}")
        table = table_for(profile.model) if profile.model else DEFAULT_TABLE[options.protocol]
    except ProfileError as exc:
        raise ConfigError(f"option 'profile': {exc}") from None
    if table.protocol != options.protocol:
        raise ConfigError(f"option 'protocol': {options.protocol}, but the profile's {table.model} speaks "
                          f"Protocol {table.protocol}")
    return profile, table


class DynamixelService(DeviceService[DynamixelBus]):
    """A Dynamixel servo chain: a leader puppet read by hand, or a follower driven by cmd/<robot>."""

    Options = DynamixelOptions

    def __init__(self, options: DynamixelOptions) -> None:
        super().__init__(options)
        self.profile, self.table = chain_profile(options)
        self.joints: list[DxlJoint] = list(self.profile.joints)
        self.ids = self.profile.ids
        self.by_name = {j.name: j for j in self.joints}
        self.follower = options.role == "follower"
        self.bus_config = DynamixelBusConfig(baud=options.baud, timeout_s=options.timeout, retries=options.retries,
                                             reprobe_s=options.reprobe)
        self.dxl: DynamixelBus | None = None  # the bus this tick works with (None while the port is down)
        self._lock = threading.Lock()  # guards what the cmd callback and the status query share with the loop
        self._pending: dict | None = None  # newest command not yet applied
        self._pending_at = 0.0  # its arrival (monotonic)
        self._force_limp = False  # set by on_mode: go limp at the next tick
        self.active = False  # follower: torque on (engaged) rather than limp
        self._engaged: set[int] = set()  # servos that acknowledged torque on
        self._goals: dict[int, int] = {}  # last goal written per servo, ticks
        self._speeds: dict[int, int] = {}  # last moving speed written per servo, raw
        self._positions: dict[int, int] = {}  # last positions read, ticks (this tick's answering servos)
        self._limits: dict[int, tuple[int, int]] = {}  # each servo's own goal range, ticks (read when it answers)
        self._telemetry: dict[int, Telemetry] = {}
        self._missing: frozenset[int] = frozenset()
        self._tele_next = 0  # round-robin index of the next servo whose telemetry is read
        self._stats_closed = BusStats()  # counters of the buses closed after a lost port
        self.commands = 0
        self.stops = 0
        self.ignored = 0
        self.clamped = 0
        self._view: dict = {"connected": False, "limp": True, "engaged": [], "missing": [],
                            "servo_limits": [None] * len(self.ids)}

    # -- set-up ------------------------------------------------------------------------------------------
    def declare(self) -> None:
        robot = self.options.robot
        self.joints_pub = self.publisher("joints", robot)
        self.state_pub = self.publisher("state", robot)
        self.bus.subscribe("cmd", self._on_cmd, robot)
        self.log.info("%s on %s (Protocol %d, %s): %s", self.options.role, self.options.port, self.options.protocol,
                      self.table.model, ", ".join(f"{j.name}={j.id}" for j in self.joints))

    # -- the link thread -----------------------------------------------------------------------------------
    def open_driver(self) -> DynamixelBus:
        dxl = DynamixelBus(self.options.port, self.options.protocol, config=self.bus_config, table=self.table)
        try:
            dxl.set_torque(self.ids, False)  # start limp: a leader always is, a follower until play and commands
        except BaseException:
            _close_quietly(dxl)
            raise
        return dxl

    def close_driver(self, driver: DynamixelBus, lost: bool) -> None:
        try:
            if self.follower and not lost:
                driver.set_torque(self.ids, False)  # limp on the way out: nobody will command it any more
        except PORT_ERRORS:
            pass
        finally:
            _close_quietly(driver)

    # -- the loop's side of the connection -----------------------------------------------------------------
    def connected(self, driver: DynamixelBus, mono: float) -> None:
        self._missing = frozenset()

    def disconnected(self, driver: DynamixelBus, mono: float) -> None:
        _add_stats(self._stats_closed, driver.stats)
        self._forget()

    def _forget(self) -> None:
        """The port is gone: the servos' state is unknown, and a follower is limp until commanded again."""
        self.dxl = None
        self._positions = {}
        self._telemetry = {}
        self._limits = {}  # another adapter, maybe other servos: read them again
        self._disengaged()

    # -- inputs (Zenoh's threads) ------------------------------------------------------------------------
    def _on_cmd(self, key: str, msg: dict) -> None:
        kind = msg["kind"]
        if kind not in ("joints", "stop"):
            return  # a drive command means nothing to a servo chain
        with self._lock:
            if not self.follower or self.mode not in FOLLOW_MODES:
                self.ignored += 1
                return
            if kind == "joints" and self.unknown_joints(msg["name"], self.by_name):
                return  # half of a mis-addressed command must not move the robot
            self._pending, self._pending_at = msg, time.monotonic()
            if kind == "joints":
                self.commands += 1
            else:
                self.stops += 1

    def on_mode(self, old: str, new: str) -> None:
        with self._lock:
            self._pending = None
            self._force_limp = True

    # -- the loop ------------------------------------------------------------------------------------------
    def control(self, now: float, mono: float, driver: DynamixelBus | None) -> None:
        self.dxl = driver
        if driver is not None:
            try:
                self._cycle(mono)
            except PORT_ERRORS as exc:  # the link thread closes it and reopens the port
                self.report_lost(driver, repr(exc))
                self._forget()
        if self.dxl is not None and self._positions:
            names, positions = [], []
            for j in self.joints:
                if j.id in self._positions:
                    names.append(j.name)
                    positions.append(j.clamp(j.to_rad(self.table, self._positions[j.id])))
            self.joints_pub.put({"t": now, "name": names, "position": positions})
        if self.loop.ticks % STATE_EVERY == 0:
            self.state_pub.put(self._state(now))
        with self._lock:  # what the status query reports, taken here so that it never reads a set being changed
            self._view = {"connected": self.dxl is not None, "limp": not self.active,
                          "engaged": sorted(self._engaged), "missing": sorted(self._missing),
                          "servo_limits": [list(self._limits[i]) if i in self._limits else None for i in self.ids]}

    def _cycle(self, mono: float) -> None:
        dxl = self.dxl
        assert dxl is not None
        self._positions = dxl.read_positions(self.ids)
        missing = dxl.missing
        returned = self._missing - missing
        self._missing = missing
        self._engaged -= missing
        for sid in missing:
            self._limits.pop(sid, None)  # it may come back power-cycled or replaced: read its limits again
        for sid in self._positions.keys() - self._limits.keys():
            self._read_limits(sid)
        if returned and not self.active:
            dxl.set_torque(sorted(returned), False)  # it may have kept its torque through a flaky link
        if self.follower:
            self._follow(mono)
        self._read_telemetry()

    def _follow(self, mono: float) -> None:
        dxl = self.dxl
        assert dxl is not None
        with self._lock:
            cmd, cmd_at, self._pending = self._pending, self._pending_at, None
            force_limp, self._force_limp = self._force_limp, False
        if self.mode not in FOLLOW_MODES or force_limp:
            if self.active or force_limp:
                self._go_limp()
            if self.mode not in FOLLOW_MODES:
                return
        if cmd is not None and cmd["kind"] == "joints" and mono - cmd_at < self.watchdog.timeout_s:
            self.watchdog.feed(cmd_at)
            self._engage()
            self._command(cmd)
        elif cmd is not None and cmd["kind"] == "stop" and self.active:
            hold = {i: self._within_servo(i, t) for i, t in self._positions.items() if i in self._engaged}
            dxl.write_goal_positions(hold)
            self._goals.update(hold)
        elif self.active:
            self._engage()  # servos that came back since the last command
        if self.active and self.watchdog.expired(mono):
            self.log.info("no command for %.2f s: limp", self.watchdog.timeout_s)
            self._go_limp()

    def _engage(self) -> None:
        """Torque on for the answering servos not yet engaged, each first told to hold where it is."""
        dxl = self.dxl
        assert dxl is not None
        self.active = True
        todo = {i: self._within_servo(i, t) for i, t in self._positions.items() if i not in self._engaged}
        if not todo:
            return
        dxl.write_goal_positions(todo)  # torque on drives to the stored goal: make it the present position
        self._goals.update(todo)
        for i in todo:
            self._speeds.pop(i, None)  # a servo back from missing may have been power-cycled: write its speed again
        self._write_speeds({i: self._speed_raw(self._joint(i), None) for i in todo})
        self._engaged |= dxl.set_torque(sorted(todo), True)

    def _command(self, cmd: dict) -> None:
        dxl = self.dxl
        assert dxl is not None
        velocity = cmd.get("velocity")
        goals: dict[int, int] = {}
        speeds: dict[int, int] = {}
        for k, (name, rad) in enumerate(zip(cmd["name"], cmd["position"])):
            joint = self.by_name[name]  # every name is the chain's: _on_cmd rejected the others
            if joint.id not in self._engaged:
                continue
            ticks = joint.to_ticks(self.table, rad)
            goals[joint.id] = self._within_servo(joint.id, ticks)
            if joint.clamp(rad) != rad or goals[joint.id] != ticks:
                self.clamped += 1
            speeds[joint.id] = self._speed_raw(joint, None if velocity is None else abs(velocity[k]))
        self._write_speeds(speeds)
        changed = {i: t for i, t in goals.items() if self._goals.get(i) != t}
        dxl.write_goal_positions(changed)
        self._goals.update(changed)

    def _read_limits(self, servo_id: int) -> None:
        """Read one servo's own limits; one that fails is read again next tick (the profile's clamp still holds)."""
        assert self.dxl is not None
        try:
            self._limits[servo_id] = lo, hi = self.dxl.read_position_limits(servo_id)
        except DynamixelError as exc:
            self._warn.warning(f"limits:{servo_id}", f"servo {servo_id}: its position limits unread: {exc}")
            return
        joint = self._joint(servo_id)
        rad = sorted(joint.to_rad(self.table, t) for t in (lo, hi))
        if rad[0] > joint.lower or rad[1] < joint.upper:
            self.log.info("servo %d (%s): its own limits %d..%d ticks (%.3f..%.3f rad) are tighter than the "
                          "profile's %.3f..%.3f rad: goals are clamped to them", servo_id, joint.name, lo, hi,
                          rad[0], rad[1], joint.lower, joint.upper)

    def _within_servo(self, servo_id: int, ticks: int) -> int:
        """A goal clamped to the servo's own limits (unchanged while they are unknown)."""
        lo, hi = self._limits.get(servo_id, (ticks, ticks))
        return min(max(ticks, lo), hi)

    def _speed_raw(self, joint: DxlJoint, rad_s: float | None) -> int:
        """Moving speed register value: the command's limit capped by the profile's; 0 = the servo's maximum."""
        limits = [v for v in (rad_s, joint.max_speed) if v is not None]
        return self.table.rad_s_to_moving_speed(min(limits)) if limits else 0

    def _write_speeds(self, speeds: dict[int, int]) -> None:
        changed = {i: raw for i, raw in speeds.items() if self._speeds.get(i) != raw}
        if not changed:
            return
        reg = self.table.speed_register
        address, size = self.table.register(reg)
        assert self.dxl is not None
        self.dxl.sync_write(address, size, {i: self.table.encode(reg, raw) for i, raw in changed.items()})
        self._speeds.update(changed)

    def _go_limp(self) -> None:
        assert self.dxl is not None
        self._disengaged()
        self.dxl.set_torque(self.ids, False)

    def _disengaged(self) -> None:
        self.watchdog.disarm()
        self.active = False
        self._engaged.clear()
        self._goals.clear()
        self._speeds.clear()

    def _read_telemetry(self) -> None:
        """One servo per tick (Protocol 1.0 reads servo by servo): the chain is refreshed every len(ids) ticks."""
        assert self.dxl is not None
        sid = self.ids[self._tele_next % len(self.ids)]
        self._tele_next += 1
        got = self.dxl.read_telemetry([sid])
        if sid in got:
            self._telemetry[sid] = got[sid]
        elif sid in self.dxl.missing:
            self._telemetry.pop(sid, None)

    def _joint(self, servo_id: int) -> DxlJoint:
        return next(j for j in self.joints if j.id == servo_id)

    # -- outputs -------------------------------------------------------------------------------------------
    def _state(self, now: float) -> dict:
        connected = self.dxl is not None
        missing = sorted(self._missing) if connected else list(self.ids)
        servos = []
        for j in self.joints:
            entry: dict = {"id": j.id, "name": j.name}
            tele = self._telemetry.get(j.id) if connected and j.id not in missing else None
            if tele is not None:
                entry.update(temperature=tele.temperature_c, load=round(tele.load, 4), voltage=tele.voltage_v)
            entry["errors"] = ["missing"] if j.id in missing else (list(tele.errors) if tele else [])
            entry["ok"] = not entry["errors"]
            servos.append(entry)
        ok = connected and all(s["ok"] for s in servos)
        return {"t": now, "ok": ok, "connected": connected, "role": self.options.role,
                "limp": not self.active, "missing": missing, "servos": servos}

    def device_status(self) -> dict:
        total = BusStats(**vars(self._stats_closed))
        dxl = self.active_driver
        if dxl is not None:
            _add_stats(total, dxl.stats)
        with self._lock:
            counters = {"commands": self.commands, "stops": self.stops, "ignored": self.ignored,
                        "rejected_joints": self.rejected_joints, **self._view}
        return {"role": self.options.role, "protocol": self.options.protocol, "model": self.table.model,
                "joints": [j.name for j in self.joints], "ids": list(self.ids), **counters,
                "clamped": self.clamped, "bus": dataclasses.asdict(total)}


def _close_quietly(dxl: DynamixelBus) -> None:
    try:
        dxl.close()
    except PORT_ERRORS:
        pass


def _add_stats(total: BusStats, more: BusStats) -> None:
    for f in dataclasses.fields(BusStats):
        setattr(total, f.name, getattr(total, f.name) + getattr(more, f.name))
