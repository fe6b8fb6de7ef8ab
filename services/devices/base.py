"""The one contract every device service shares: ``DeviceService`` over a small ``Driver``.

The base owns what makes a device fail safe and recover, so that a device keeps only its protocol:

- the command watchdog (``self.watchdog``, a ``safety.CommandWatchdog`` of ``--watchdog`` s): the device feeds
  it on a motion command, disarms it on a stop, and asks ``self.watchdog.expired(mono)`` where it acts on it;
  the base wakes the loop at the deadline itself (``safety.DeadlineWake``), not up to a tick late;
- supervision: a thread of its own ("<driver>-link") opens the driver with ``open_driver()`` (which may block:
  a Create waits for its first frame, an Uno for its HELLO), then polls ``problem(driver)`` (or the device's
  ``exchange``) until the connection is lost, closes it and tries again with backoff (``backoff()``: first delay
  doubling to a limit, reset by a success). An I/O error on the loop's thread is handed over with
  ``report_lost(driver, reason)``. Nothing here ever exits the process for a lost device;
- the loop's side of it: each tick, a driver the link thread opened or lost is announced once with
  ``connected(driver, mono)`` / ``disconnected(driver, mono)``, then ``control(now, mono, driver)`` runs
  (``driver`` is None while there is none);
- a wheeled base's mode gate (docs/SECURITY.md §6): ``drive_allowed(msg)`` refuses a ``drive`` while the
  session's mode is ``idle`` (counted in ``refused_idle``), and ``enter_idle()`` runs when the mode becomes
  ``idle`` (the base stops at once);
- the standard status fields: ``driver``, ``port``, ``connected``, ``connects``, ``connect_failures``,
  ``losses``, ``last_error``, ``retry_s``, ``watchdog_trips``, ``refused_idle``, then the device's
  ``device_status()``;
- the contract options of ``DeviceOptions``: ``--driver`` (the name ``sbd run`` chose the class by, its key in
  ``sbd/registry.py``: the one place a driver is named), ``--robot R`` (the service's default id) and
  ``--port URL``.

Adding a device (the recipe; a new file ``services/devices/<name>/service.py``)::

    @dataclass
    class ArmOptions(DeviceOptions):
        port: str | None = option("/dev/ttyUSB0", "serial device path or pyserial URL", metavar="URL")
        rate: float = option(40.0, "loop rate, Hz", gt=0)

    class ArmService(DeviceService):
        Options = ArmOptions

        def declare(self) -> None:                 # publishers and subscriptions
            self.bus.subscribe("cmd", self._on_cmd, self.options.robot)
        def open_driver(self) -> ArmDriver:         # link thread: an opened driver, or raise
            return ArmDriver(self.options.port)
        def control(self, now, mono, driver) -> None:   # loop thread: commands, watchdog, telemetry
            if driver is not None and self.watchdog.expired(mono):
                driver.stop()

A device without a connection (a simulation) sets ``supervised = False``: no link thread, ``control`` always
gets ``driver=None``. Registering the class in ``sbd/registry.py`` makes it ``sbd run device --driver arm``.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from collections.abc import Collection
from typing import Any, ClassVar, Generic, Protocol, TypeVar

from common.config import CommonOptions, ConfigError, option
from common.log import RateLimitedLog
from common.service import Service
from services.devices.safety import Backoff, CommandWatchdog, DeadlineWake, Link

POLL_S = 0.02  # how often the link thread looks at a working connection (our choice: a Create frame is 15 ms)


class Driver(Protocol):
    """What the base needs of a device's driver: it is opened by the service's ``open_driver()`` (an opened
    driver or an exception) and closed here. Whether it still works is the service's ``problem(driver)``,
    which by default reads an ``error`` attribute (set by a driver's reader thread when its port fails)."""

    def close(self) -> None: ...


D = TypeVar("D")


@dataclass
class DeviceOptions(CommonOptions):
    """The options every device takes: ``sbd run device --driver D --robot R [--port URL]``."""

    driver: str = option("", "device driver (sbd run fills it with the name --driver chose the class by)")
    robot: str = option("robot1", "robot id: the keys it serves (cmd/<robot>, state/<robot>, ...)", id=True)
    port: str | None = option(None, "device path or URL", metavar="URL")
    watchdog: float = option(0.25, "s without a motion command before the device stops the robot (servos go limp; "
                                   "docs/WIRE.md §4.2)", gt=0)
    reconnect_min: float = option(0.2, "s before the first attempt to reopen a lost device, doubling after each "
                                       "failed one (hardware devices; our choice)", gt=0)
    reconnect_max: float = option(5.0, "longest s between attempts to reopen it (our choice)", gt=0)

    def validate(self) -> None:
        super().validate()
        if self.reconnect_max < self.reconnect_min:
            raise ConfigError("option 'reconnect_max': must be >= reconnect_min")


class DeviceService(Service, Generic[D]):
    """Base of every device service: watchdog, deadline wake-up, supervised connection, standard status."""

    name = "device"
    Options: ClassVar[type[CommonOptions]] = DeviceOptions
    supervised: ClassVar[bool] = True        # there is a connection to open and watch

    def __init__(self, options: Any) -> None:
        self.rate_hz = getattr(options, "rate", self.rate_hz)
        super().__init__(options)
        self.watchdog = CommandWatchdog(options.watchdog)
        self.deadline_wake = DeadlineWake(self.wake)
        self.link = Link(self.backoff())
        self._warn = RateLimitedLog(self.log)
        self._link_lock = threading.Lock()  # guards _driver and _reported between the link thread and the loop
        self._driver: D | None = None       # set by the link thread while a connection works
        self._reported: tuple[Any, str] | None = None  # (driver, reason) handed over by report_lost
        self._lost = threading.Event()
        self._quit = threading.Event()
        self._link_thread: threading.Thread | None = None
        self.active_driver: D | None = None  # loop-owned: the driver the loop works with
        self.rejected_joints = 0  # joints commands rejected for naming a joint the device lacks
        self.refused_idle = 0     # drive commands refused because the session's mode is idle

    def default_id(self) -> str:
        return self.options.robot

    @property
    def driver_name(self) -> str:
        """The device's name in status and logs: the ``--driver`` it was chosen by (a class built without
        ``sbd run`` and without a ``driver`` option goes by its class name)."""
        return self.options.driver or type(self).__name__

    # -- to override -------------------------------------------------------------------------------------
    def declare(self) -> None:
        """Publishers and subscriptions (``self.bus`` is open)."""

    def backoff(self) -> Backoff:
        """Delays between reconnection attempts."""
        return Backoff(self.options.reconnect_min, self.options.reconnect_max)

    def describe(self) -> str:
        """The device in a log line."""
        return f"{self.driver_name} on {getattr(self.options, 'port', None)}"

    def open_driver(self) -> D:
        """Link thread: an opened, working driver, or raise (any exception is a failed try, retried)."""
        raise NotImplementedError

    def problem(self, driver: D) -> str | None:
        """Link thread: None while the connection works, else why it is lost."""
        error = getattr(driver, "error", None)
        return None if error is None else str(error)

    def exchange(self, driver: D) -> str | None:
        """Link thread, while connected: one slice of work (by default wait ``POLL_S``), then ``problem``."""
        self._lost.wait(POLL_S)
        return self.problem(driver)

    def close_driver(self, driver: D, lost: bool) -> None:
        """Link thread: close a driver (``lost``: it failed; else the service is stopping)."""
        driver.close()  # type: ignore[attr-defined]

    def connected(self, driver: D, mono: float) -> None:
        """Loop thread: a new connection is in use from this tick on (the watchdog was disarmed)."""

    def disconnected(self, driver: D, mono: float) -> None:
        """Loop thread: the connection in use is gone (the driver is closed or being closed)."""

    def control(self, now: float, mono: float, driver: D | None) -> None:
        """Loop thread, every tick: commands, watchdog, telemetry. ``now`` wall time, ``mono`` monotonic."""

    def device_status(self) -> dict:
        """The device's own status fields."""
        return {}

    def teardown_device(self) -> None:
        """After the link thread closed its driver, on the way out."""

    # -- provided ----------------------------------------------------------------------------------------
    def setup(self) -> None:
        self.declare()
        if self.supervised:
            self._link_thread = threading.Thread(target=self._link_main, name=f"{self.driver_name}-link",
                                                 daemon=True)
            self._link_thread.start()

    def tick(self, now: float) -> None:
        self.tick_at(now, time.monotonic())

    def tick_at(self, now: float, mono: float) -> None:
        """One tick at wall time ``now`` and monotonic ``mono`` (``tick`` with the clock passed in: a test
        runs the watchdog and its deadline wake-up on a controlled clock)."""
        with self._link_lock:
            driver = self._driver
        if driver is not self.active_driver:
            old, self.active_driver = self.active_driver, driver
            self.watchdog.disarm()  # a command given to the old connection is not in force on the new one
            if old is not None:
                self.disconnected(old, mono)
            if driver is not None:
                self.connected(driver, mono)
        self.control(now, mono, driver)
        self.deadline_wake.before(self.watchdog.deadline, mono, self.loop.period)

    def unknown_joints(self, names: list[str], known: Collection[str]) -> list[str]:
        """The names of a ``joints`` command that are not among the device's joints. When there are any, the
        caller rejects the whole command (a mis-addressed command is a configuration error, and half of it must
        not move the robot): it is counted in ``rejected_joints`` and logged at most once a second."""
        unknown = [n for n in names if n not in known]
        if unknown:
            self.rejected_joints += 1
            self._warn.warning("unknown_joints", f"joints command rejected: {', '.join(map(repr, unknown))} not "
                                                 f"among this device's joints ({', '.join(known)})")
        return unknown

    def report_lost(self, driver: D, reason: str) -> None:
        """From any thread: ``driver`` failed (an I/O error). The loop stops using it from the next tick on;
        the link thread closes it and reconnects."""
        with self._link_lock:
            if self._driver is not driver:
                return  # already lost and closed by the link thread
            self._driver = None
            self._reported = (driver, reason)
        self._lost.set()

    def drive_allowed(self, msg: dict) -> bool:
        """Defence in depth for a wheeled base (docs/SECURITY.md §6): a ``drive`` command moves it only outside
        ``idle``, whoever sent it; ``stop`` is always obeyed. A refused drive is counted (``refused_idle``).
        Ask it under the lock that ``enter_idle``'s stop takes, so that a drive let through just before the mode
        changed is overridden by that stop rather than landing after it."""
        if msg["kind"] == "drive" and self.mode == "idle":
            self.refused_idle += 1
            return False
        return True

    def on_mode(self, old: str, new: str) -> None:
        if new == "idle" and old != "idle":
            self.enter_idle()

    def enter_idle(self) -> None:
        """The session went idle: a wheeled base stops here rather than wait for its watchdog (a servo chain
        overrides ``on_mode`` to go limp)."""

    def status(self) -> dict:
        link = self.link.status() if self.supervised else {}  # a simulation has no connection to report
        return {"driver": self.driver_name, "port": getattr(self.options, "port", None), **link,
                "watchdog_trips": self.watchdog.trips, "refused_idle": self.refused_idle, **self.device_status()}

    def teardown(self) -> None:
        self._quit.set()
        self._lost.set()
        if self._link_thread is not None:
            self._link_thread.join(self.join_s())
        self.teardown_device()

    def join_s(self) -> float:
        """How long teardown waits for the link thread (an open in progress finishes first)."""
        return 5.0

    # -- the link thread ---------------------------------------------------------------------------------
    def _link_main(self) -> None:
        while not self._quit.is_set():
            if self._quit.wait(max(0.0, self.link.next_try - time.monotonic())):
                return
            try:
                driver = self.open_driver()
            except Exception as exc:  # noqa: BLE001 - any failure to connect is retried, never fatal
                delay = self.link.failed(str(exc), time.monotonic())
                self._warn.warning("connect", f"{self.describe()}: {exc}; next try in {delay:.2f} s")
                self.wake.set()
                continue
            self._lost.clear()
            with self._link_lock:
                self._driver, self._reported = driver, None
                self.link.opened(time.monotonic())
            self.log.info("connected: %s", self.describe())
            self.wake.set()
            reason = self._watch(driver)
            with self._link_lock:
                if self._driver is driver:
                    self._driver = None
                if reason is not None:  # the status says lost, and why, before the (maybe slow) close
                    delay = self.link.lost(reason, time.monotonic())
            self.close_driver(driver, lost=reason is not None)
            if reason is None:
                return
            self._warn.warning("lost", f"{self.describe()}: {reason}; reconnecting in {delay:.2f} s")
            self.wake.set()

    def _watch(self, driver: D) -> str | None:
        """Work the connection until it is lost (the reason) or the service stops (None)."""
        while not self._quit.is_set():
            with self._link_lock:
                reported = self._reported
            if reported is not None and reported[0] is driver:
                return reported[1]
            try:
                reason = self.exchange(driver)
            except Exception as exc:  # noqa: BLE001 - a bug in serving must not leave the device unserved
                if self.bus is not None:
                    self.bus.error(f"{self.driver_name}-link", exc)
                return repr(exc)
            if reason is not None and not self._quit.is_set():
                return reason
        return None
