"""The life cycle every service shares: open the bus, declare ``alive/<service>/<id>``, answer
``srv/<service>/<id>/status``, follow ``mode``, run a fixed-rate loop with tick statistics, and shut down
cleanly on SIGINT/SIGTERM (sessions closed in ``finally``: a session left open can hang the exit).

A service subclasses ``Service``, sets ``name`` and ``Options``, and fills in ``setup`` / ``tick`` /
``on_mode`` / ``status`` / ``teardown``; everything it needs from Zenoh goes through ``self.bus``.
A service that serves one robot (its options have ``robot``, or it sets ``self.robot``) follows both the
session-wide ``mode`` and ``mode/<robot>`` (docs/WIRE.md §10.1), and ``follow_events`` gives it both
``ui/event`` and ``ui/event/<robot>``.
``run()`` is the process (logging, signals, its own bus); ``serve(bus, stop)`` is the same life cycle on a bus
the caller opened, for running a service inside another program or a test.
"""
from __future__ import annotations

import os
import signal
import threading
import time
from collections import deque
from typing import Any, Callable, ClassVar, Sequence

from common.bus import Bus, BusConfig, Publisher
from common.config import CommonOptions
from common.log import get_logger, setup_logging
from common.timing import RateLoop

VERSION = "0.1.0"


class Stop(Exception):
    """Raised by a signal handler to leave the loop."""


def install_signal_handlers() -> None:
    """SIGTERM and SIGINT raise SystemExit(0) in the main thread so that ``finally`` blocks run."""

    def handler(signum: int, frame: Any) -> None:
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def bus_config(options: CommonOptions) -> BusConfig:
    return BusConfig(session=options.session, mode=options.mode, connect=list(options.connect),
                     listen=list(options.listen))


class Wake(threading.Event):
    """A service's wake event. A thread that runs several services (``serve_together``) waits on one event for
    all of them: ``also``, set with this one from any other thread (that thread itself is not waiting)."""

    also: threading.Event | None = None
    loop_thread: int | None = None

    def set(self) -> None:
        super().set()
        if self.also is not None and threading.get_ident() != self.loop_thread:
            self.also.set()


JOIN_S = 1.0  # s: a joining service has heard every latched mode key within one republish period (docs/WIRE.md §7)


class ModeKeys:
    """Which mode a robot's service is in when it hears both the session-wide ``mode`` and ``mode/<robot>``
    (docs/WIRE.md §10.1): the newest *change* wins. Each key is latched state its owner republishes every
    second, so a republish of a key's value is no news; a message is news when its key's value changed, or it
    is the first heard on that key. While the service joins (its first ``join_s``) the first session-wide
    message heard after a scoped one is not news: when both keys are latched, the more specific one is taken.
    Pure (time is passed in); ``heard`` may be called from several Zenoh threads."""

    def __init__(self, session_key: str, scoped_key: str | None = None, started: float = 0.0,
                 join_s: float = JOIN_S) -> None:
        self.session_key, self.scoped_key = session_key, scoped_key
        self.joined = started + join_s
        self._last: dict[str, str] = {}
        self._lock = threading.Lock()

    @property
    def keys(self) -> list[str]:
        return [self.session_key] + ([self.scoped_key] if self.scoped_key is not None else [])

    def heard(self, key: str, mode: str, now: float) -> bool:
        """Record ``mode`` heard on ``key`` at ``now`` (monotonic s); True when it is news to follow."""
        with self._lock:
            last = self._last.get(key)
            self._last[key] = mode
            if last == mode:
                return False
            joining = now < self.joined and key == self.session_key and self.scoped_key in self._last
            return not (last is None and joining)


class Service:
    """Base of every service process."""

    name: ClassVar[str] = "service"
    Options: ClassVar[type[CommonOptions]] = CommonOptions
    rate_hz: float = 10.0  # loop rate; services that react to messages can keep it low

    def __init__(self, options: CommonOptions) -> None:
        self.options = options
        self.id = options.id or self.default_id()
        self.log = get_logger(f"sbd.{self.name}.{self.id}")
        self.mode = "idle"  # every service starts in idle (docs/WIRE.md §7)
        # the robot this service serves: it also follows mode/<robot> and ui/event/<robot> (docs/WIRE.md §10.1)
        self.robot: str | None = getattr(options, "robot", None)
        self.bus: Bus | None = None
        self.loop = RateLoop(self.rate_hz)
        self.started = time.monotonic()
        self.wake = Wake()  # set it to run the next tick now (react to an input at once)
        self.stop_called = False  # stop() was called: the service ended itself (or was ended by a caller)
        self._pending_mode: str | None = None
        self._stopping = threading.Event()

    # -- to override -------------------------------------------------------------------------------------
    def default_id(self) -> str:
        return self.name

    def setup(self) -> None:
        """Declare publishers and subscriptions (``self.bus`` is open)."""

    def tick(self, now: float) -> None:
        """Periodic work; ``now`` is ``time.time()`` at the tick."""

    def on_mode(self, old: str, new: str) -> None:
        """Called on the loop's thread, before a tick, when the session's mode changes."""

    def status(self) -> dict:
        """Service-specific fields of the status reply."""
        return {}

    def teardown(self) -> None:
        """Put hardware in a safe state; called once on the way out, before the bus closes."""

    # -- provided ----------------------------------------------------------------------------------------
    def publisher(self, channel: str, *ids: str) -> Publisher:
        assert self.bus is not None
        return self.bus.publisher(channel, *ids)

    def follow_events(self, callback: Callable[[str, dict], None]) -> None:
        """``callback(key, msg)`` for every ``ui/event`` addressed to this service: the session-wide key and,
        for a service with a robot, ``ui/event/<robot>`` (docs/WIRE.md §10.1)."""
        assert self.bus is not None
        self.bus.subscribe("ui/event", callback)
        if self.robot is not None:
            self.bus.subscribe("ui/event", callback, self.robot)

    def status_reply(self) -> dict:
        assert self.bus is not None
        counters = self.bus.counters()
        rates = {pub.key: pub.rate.rate() for pub in self.bus._entities if isinstance(pub, Publisher)}
        reply = {"service": self.name, "id": self.id, "version": VERSION, "pid": os.getpid(),
                 "uptime": round(time.monotonic() - self.started, 3), "mode": self.mode, "rates": rates,
                 "rejected": counters["rejected"], "errors": counters["errors"], "loop": self.loop.stats()}
        reply.update(self.status())
        return reply

    def stop(self) -> None:
        """Ask the loop to end (from any thread)."""
        self.stop_called = True
        self._stopping.set()
        self.wake.set()

    def _on_mode_message(self, key: str, msg: dict) -> None:
        # the owners republish every second: only a change is news (ModeKeys)
        # (news equal to the current mode still replaces a pending change it came after)
        if self.mode_keys.heard(key, msg["mode"], time.monotonic()):
            self._pending_mode = msg["mode"]
            self.wake.set()

    def _apply_mode(self) -> None:
        pending = self._pending_mode
        if pending is not None:
            self._pending_mode = None
            if pending != self.mode:
                old, self.mode = self.mode, pending
                self.log.info("mode %s -> %s", old, pending)
                self.on_mode(old, pending)

    def serve(self, bus: Bus, stop: threading.Event | None = None) -> None:
        """Run the service on an open ``bus`` until ``stop`` is set or ``self.stop()`` is called (from any
        thread); ``stop`` is set when this returns. Declares the mode subscription, ``setup``'s entities, the
        status queryable and the liveliness token, runs the loop, then ``teardown``; on the way out it
        undeclares what it declared and leaves the bus open (whoever opened it closes it). No signal handlers
        and no logging set-up: this is the in-process half of ``run``."""
        try:
            self.begin(bus, stop)
            while not self._stopping.is_set():
                self.step(self.loop.wait(self.wake))
        finally:
            self.end()

    # ``serve`` in three parts, for a loop that runs several services on one thread (``serve_together``)
    def begin(self, bus: Bus, stop: threading.Event | None = None) -> None:
        """Everything before the loop: the declarations, ``setup``, the status and the token."""
        self.bus = bus
        self._declared = len(bus._entities)
        if stop is not None:
            self._stopping = stop
            # setting the caller's event must end a loop that is asleep until its next tick
            threading.Thread(target=lambda: (stop.wait(), self.wake.set()), name=f"{self.name}-stop",
                             daemon=True).start()
        self.mode_keys = ModeKeys(bus.keys.mode(), bus.keys.mode(self.robot) if self.robot else None,
                                  time.monotonic())
        bus.subscribe("mode", self._on_mode_message)
        if self.robot is not None:
            bus.subscribe("mode", self._on_mode_message, self.robot)
        self.setup()
        bus.queryable(bus.keys.srv(self.name, self.id, "status"), lambda req: self.status_reply())
        bus.alive_token(self.name, self.id)
        self.log.info("running (session %s)", bus.config.session)
        self.loop.restart()  # the time setup took is not a backlog of missed ticks

    def step(self, now: float) -> None:
        """One tick of the loop, started at ``now`` (``RateLoop.wait`` or ``start``)."""
        try:
            self._apply_mode()
            self.tick(now)
        except Exception as exc:
            self.bus.error("tick", exc)
        self.loop.done()

    def end(self) -> None:
        """``teardown``, then undeclare what ``begin`` declared (safe after a ``begin`` that failed)."""
        if self.bus is None:
            return
        try:
            self.teardown()
        finally:
            self._stopping.set()
            _undeclare_since(self.bus, self._declared)

    def run(self) -> int:
        """The process: logging, SIGINT/SIGTERM, the bus from the options; ``serve`` until a signal or
        ``stop()``. The bus is closed in ``finally`` (an open session can hang the exit). Returns the exit code."""
        setup_logging(self.options.log_level)
        install_signal_handlers()
        bus = Bus(bus_config(self.options))
        try:
            self.serve(bus)
        finally:
            bus.close()
            self.log.info("stopped")
        return 0


def serve_together(services: Sequence[Service], buses: Sequence[Bus],
                   stops: Sequence[threading.Event]) -> dict[Service, BaseException]:
    """Serve ``services`` on the calling thread, each on its own bus (a ``Bus.view`` of one session) with its
    own stop event, until one of the ``stops`` is set (a service's ``stop()`` sets its own); then end them all
    and return the failures by service (a ``begin`` or an ``end`` that raised).

    Their ticks and their subscription handlers all run on this thread, in arrival order: Zenoh's threads only
    queue a message (``Bus.handoff``), and a message one of them publishes to another is queued by the put
    itself, so a pose → target → command chain inside the group runs without a thread hand-off. One loop for
    all of them also means a service whose tick blocks (a serial read) holds up the others: this suits
    services that compute (docs/ARCHITECTURE.md "Several services in one process")."""
    work = threading.Event()  # something to do: a message queued, a service woken, a stop
    get_ident, loop_thread = threading.get_ident, threading.get_ident()
    queue: deque[tuple[Bus, Callable[[str, dict], None], str, dict]] = deque()

    def handoff_for(bus: Bus) -> Callable[[Callable[[str, dict], None], str, dict], None]:
        def handoff(callback: Callable[[str, dict], None], key: str, msg: dict) -> None:
            queue.append((bus, callback, key, msg))
            if get_ident() != loop_thread:  # this thread delivers what it queues before it waits again
                work.set()
        return handoff

    def deliver() -> None:
        while queue:
            bus, callback, key, msg = queue.popleft()
            try:
                callback(key, msg)
            except Exception as exc:
                bus.error(f"handler for {key}", exc)

    failures: dict[Service, BaseException] = {}
    begun: list[Service] = []
    try:
        for service, bus, stop in zip(services, buses, stops):
            service.wake.also, service.wake.loop_thread = work, loop_thread
            bus.handoff = handoff_for(bus)
            begun.append(service)
            try:
                service.begin(bus, stop)
            except Exception as exc:
                failures[service] = exc
                return failures
        # from now (the time the others' set-up took is not a backlog of missed ticks), the loops of one rate
        # spread over their period: ticks that fell due together would wait for each other on this one thread
        by_period: dict[float, list[Service]] = {}
        for service in services:
            by_period.setdefault(service.loop.period, []).append(service)
        for period, group in by_period.items():
            for k, service in enumerate(group):
                service.loop.restart(k * period / len(group))
        while not any(stop.is_set() for stop in stops):
            work.clear()  # before looking: whatever arrives from now on makes the wait below return at once
            deliver()
            ran = False
            for service in services:
                woken = service.wake.is_set()
                if woken or service.loop.due_in() <= 0:
                    if woken:
                        service.wake.clear()
                    service.step(service.loop.start(woken))
                    deliver()  # what this tick published to the others, before their turn
                    ran = True
            if not ran:
                work.wait(max(0.0, min(s.loop.due_in() for s in services)))
    finally:
        for stop in stops:
            stop.set()
        for service in reversed(begun):
            try:
                service.end()
            except Exception as exc:
                failures.setdefault(service, exc)
    return failures


def _undeclare_since(bus: Bus, mark: int) -> None:
    """Undeclare, newest first, what was declared on ``bus`` after its first ``mark`` entities (a service
    served on a bus that outlives it must leave no token, queryable or subscription behind)."""
    entities, bus._entities[mark:] = bus._entities[mark:], []
    for entity in reversed(entities):
        try:
            entity.undeclare()
        except Exception:  # already gone with its session
            pass
