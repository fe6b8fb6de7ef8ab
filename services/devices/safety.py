"""What every device service needs to fail safe, pure and clock-injected (``now`` is passed in): a command
watchdog (stop by itself when no command arrived for 0.25 s), a timer that wakes the loop exactly at the
watchdog's deadline, a reconnect backoff, and the bookkeeping of a supervised connection (``Link``: when to
try again, and the counters every device reports). ``services.devices.base.DeviceService`` wires them up."""
from __future__ import annotations

import threading


class Backoff:
    """Delays between reconnection attempts: ``first``, doubling up to ``limit``; ``reset()`` after a success."""

    def __init__(self, first: float = 0.2, limit: float = 5.0) -> None:
        if not 0 < first <= limit:
            raise ValueError(f"backoff needs 0 < first ({first}) <= limit ({limit})")
        self.first = first
        self.limit = limit
        self._next = first

    def next(self) -> float:
        """The delay to wait now; the following one is twice as long (at most ``limit``)."""
        delay = self._next
        self._next = min(self._next * 2.0, self.limit)
        return delay

    def reset(self) -> None:
        self._next = self.first


class CommandWatchdog:
    """docs/WIRE.md §4.2: a device stops by itself when no command arrived for ``timeout_s``. ``feed(now)`` on
    every motion command, ``disarm()`` on a stop; ``expired(now)`` is True once when the deadline passes."""

    TOLERANCE_S = 0.001  # a timer may wake a hair early; never a reason to wait a whole further tick

    def __init__(self, timeout_s: float = 0.25) -> None:
        if not timeout_s > 0:
            raise ValueError(f"watchdog timeout must be > 0, got {timeout_s}")
        self.timeout_s = timeout_s
        self.last: float | None = None    # time of the last fed command
        self.armed = False                # a motion command is in force
        self.trips = 0                    # times the watchdog stopped the robot
        self.tripped = False              # the last stop was the watchdog's (until the next command)

    def feed(self, now: float) -> None:
        self.last = now
        self.armed = True
        self.tripped = False

    def disarm(self) -> None:
        self.armed = False

    @property
    def deadline(self) -> float | None:
        return self.last + self.timeout_s if self.armed and self.last is not None else None

    def expired(self, now: float) -> bool:
        deadline = self.deadline
        if deadline is None or now < deadline - self.TOLERANCE_S:
            return False
        self.armed = False
        self.trips += 1
        self.tripped = True
        return True


class DeadlineWake:
    """Wakes a loop exactly at a deadline that falls before its next tick (one timer per deadline). Keeps the
    watchdog's stop within a millisecond of its deadline instead of up to a whole loop period late."""

    def __init__(self, wake: threading.Event) -> None:
        self.wake = wake
        self.scheduled: float | None = None  # the last deadline a timer was started for

    def before(self, deadline: float | None, now: float, period: float) -> bool:
        """Start a timer for ``deadline`` if it falls within ``period`` of ``now``; True if one was started."""
        if deadline is None or deadline - now >= period or self.scheduled == deadline:
            return False
        self.scheduled = deadline
        timer = threading.Timer(max(0.0, deadline - now), self.wake.set)
        timer.daemon = True
        timer.start()
        return True


class Link:
    """A supervised connection to a device, as bookkeeping: ``due(now)`` says when to try to open it,
    ``opened``/``failed``/``lost`` record what happened (after a failure or a loss the next try waits
    ``backoff.next()``; a success resets the backoff). The counters are the status fields of every device."""

    def __init__(self, backoff: Backoff) -> None:
        self.backoff = backoff
        self.connected = False
        self.next_try = -float("inf")   # the first try: at once
        self.retry_s = 0.0              # the delay being waited out (0 while connected)
        self.connects = 0               # opens that worked
        self.connect_failures = 0       # opens that failed
        self.losses = 0                 # working connections that were lost
        self.last_error: str | None = None  # why the last open failed or the connection was lost

    def due(self, now: float) -> bool:
        return not self.connected and now >= self.next_try

    def opened(self, now: float) -> None:
        self.connected = True
        self.connects += 1
        self.retry_s = 0.0
        self.backoff.reset()

    def failed(self, error: str, now: float) -> float:
        """An open failed; returns the delay before the next try."""
        self.connect_failures += 1
        return self._retry(error, now)

    def lost(self, error: str, now: float) -> float:
        """A working connection was lost; returns the delay before the next try."""
        self.connected = False
        self.losses += 1
        return self._retry(error, now)

    def _retry(self, error: str, now: float) -> float:
        self.last_error = error
        self.retry_s = self.backoff.next()
        self.next_try = now + self.retry_s
        return self.retry_s

    def status(self) -> dict:
        return {"connected": self.connected, "connects": self.connects, "connect_failures": self.connect_failures,
                "losses": self.losses, "last_error": self.last_error, "retry_s": self.retry_s}
