"""The device contract itself: the pure watchdog, backoff and link bookkeeping on a controlled clock, and
``DeviceService`` supervising a tiny real driver (opens that fail, a connection that is lost, the counters)."""
from __future__ import annotations

import threading
import time

from services.devices.base import DeviceOptions, DeviceService
from services.devices.safety import Backoff, CommandWatchdog, DeadlineWake, Link
from support import run_device_loop


def test_watchdog_trips_once_at_its_deadline_on_a_controlled_clock():
    w = CommandWatchdog(0.25)
    w.feed(10.0)
    assert w.deadline == 10.25
    assert not w.expired(10.248)  # 2 ms early: not yet
    assert w.expired(10.2495)     # within the timer tolerance: now
    assert not w.expired(10.5)    # once
    assert (w.trips, w.tripped) == (1, True)
    w.feed(11.0)
    assert not w.tripped and w.deadline == 11.25
    w.disarm()                    # a stop: no deadline
    assert w.deadline is None and not w.expired(20.0) and w.trips == 1


def test_deadline_wake_starts_one_timer_for_a_deadline_before_the_next_tick():
    wake = threading.Event()
    dw = DeadlineWake(wake)
    assert not dw.before(None, 10.0, 0.025)          # nothing armed
    assert not dw.before(10.03, 10.0, 0.025)         # the next tick comes first
    now = time.monotonic()
    assert dw.before(now + 0.01, now, 0.025)         # falls between two ticks: a timer for it
    assert not dw.before(now + 0.01, now, 0.025)     # one timer per deadline
    assert wake.wait(1.0) and time.monotonic() - now >= 0.01 - CommandWatchdog.TOLERANCE_S


class StillService(DeviceService[None]):
    """No connection: ``control`` only acts on the watchdog, and notes when."""

    supervised = False

    def __init__(self, rate: float) -> None:
        super().__init__(DeviceOptions(robot="r1"))
        self.loop.period = 1.0 / rate
        self.stopped_at: list[float] = []

    def control(self, now: float, mono: float, driver: None) -> None:
        if self.watchdog.expired(mono):
            self.stopped_at.append(mono)


def test_the_watchdog_acts_at_its_deadline_not_a_tick_later():
    # 0.25 s after the last command, to the timer's tolerance, whatever the loop's phase (10 Hz: ticks at .2, .3)
    for rate in (40.0, 10.0, 3.0):
        svc = StillService(rate)
        svc.watchdog.feed(0.0)
        times = run_device_loop(svc, 1.0)
        assert svc.stopped_at == [0.25], (rate, svc.stopped_at)
        assert svc.status()["watchdog_trips"] == 1
        assert svc.status()["driver"] == "StillService"  # no sbd run, no --driver: its class name
        if rate < 40.0:
            assert 0.25 in times  # a tick of its own, woken by the base's timer


def test_link_backs_off_doubling_and_resets_after_a_success():
    link = Link(Backoff(0.2, 1.0))
    assert link.due(0.0)
    assert [link.failed("no port", t) for t in (0.0, 0.2, 0.6, 1.4)] == [0.2, 0.4, 0.8, 1.0]
    assert not link.due(2.3) and link.due(2.4)
    link.opened(2.4)
    assert not link.due(100.0) and link.retry_s == 0.0
    assert link.lost("unplugged", 3.0) == 0.2 and link.due(3.2)
    st = link.status()
    assert (st["connects"], st["connect_failures"], st["losses"], st["last_error"]) == (1, 4, 1, "unplugged")


class FlakyDriver:
    """A driver whose opens fail ``failures`` times; ``error`` set means the connection is lost."""

    def __init__(self) -> None:
        self.error: str | None = None
        self.closed = threading.Event()
        self.stops = 0

    def stop(self) -> None:
        self.stops += 1

    def close(self) -> None:
        self.closed.set()


class FlakyService(DeviceService[FlakyDriver]):
    def __init__(self, failures: int) -> None:
        super().__init__(DeviceOptions(robot="r1", driver="flaky"))  # sbd run would fill the driver
        self.failures = failures
        self.opened: list[FlakyDriver] = []
        self.seen: list[str] = []

    def backoff(self) -> Backoff:
        return Backoff(0.01, 0.04)

    def open_driver(self) -> FlakyDriver:
        if self.failures > 0:
            self.failures -= 1
            raise OSError("no such port")
        self.opened.append(FlakyDriver())
        return self.opened[-1]

    def connected(self, driver: FlakyDriver, mono: float) -> None:
        self.seen.append("connected")

    def disconnected(self, driver: FlakyDriver, mono: float) -> None:
        self.seen.append("disconnected")

    def control(self, now: float, mono: float, driver: FlakyDriver | None) -> None:
        if driver is not None and self.watchdog.expired(mono):
            driver.stop()


def wait_for(predicate, timeout: float = 5.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if value := predicate():
            return value
        time.sleep(0.005)
    raise AssertionError("condition not met in time")


def test_service_reconnects_with_backoff_counts_and_stops_on_the_watchdog():
    svc = FlakyService(failures=3)
    svc.setup()
    try:
        first = wait_for(lambda: svc.opened and svc.opened[0])
        st = svc.status()
        assert (st["driver"], st["connected"], st["connects"], st["connect_failures"]) == ("flaky", True, 1, 3)
        svc.tick(time.time())
        assert svc.active_driver is first and svc.seen == ["connected"]
        # a command in force, then none: the watchdog stops the driver at its deadline
        svc.watchdog.feed(time.monotonic() - 0.3)
        svc.tick(time.time())
        assert first.stops == 1 and svc.status()["watchdog_trips"] == 1
        # the connection is lost: closed, reported, reopened after the backoff
        first.error = "unplugged"
        wait_for(first.closed.is_set)
        second = wait_for(lambda: len(svc.opened) == 2 and svc.opened[1])
        svc.tick(time.time())
        assert svc.active_driver is second and svc.seen == ["connected", "disconnected", "connected"]
        st = svc.status()
        assert (st["connects"], st["losses"], st["last_error"]) == (2, 1, "unplugged")
        # an I/O error seen by the loop is handed over the same way
        svc.report_lost(second, "write failed")
        wait_for(second.closed.is_set)
        wait_for(lambda: len(svc.opened) == 3)
        assert svc.status()["losses"] == 2 and svc.status()["last_error"] == "write failed"
    finally:
        svc.teardown()
    assert svc.opened[-1].closed.is_set()  # the way out closes the driver in use
