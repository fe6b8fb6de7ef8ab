"""What every device service needs to fail safe: a command watchdog (WIRE.md: stop by itself when no command
arrived for 0.25 s), a timer that wakes the loop exactly at the watchdog's deadline, and a reconnect backoff."""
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
    """WIRE.md, Commands: a device stops by itself when no command arrived for ``timeout_s``. ``feed(now)`` on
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


def wake_before(deadline: float | None, now: float, period: float, wake: threading.Event,
                scheduled: list[float]) -> None:
    """If ``deadline`` falls before the loop's next tick, set ``wake`` exactly then (one timer per deadline;
    ``scheduled`` holds the last deadline a timer was started for). Keeps the watchdog's stop within a
    millisecond of its deadline instead of up to a whole loop period late."""
    if deadline is None or deadline - now >= period or (scheduled and scheduled[0] == deadline):
        return
    scheduled[:] = [deadline]
    timer = threading.Timer(max(0.0, deadline - now), wake.set)
    timer.daemon = True
    timer.start()
