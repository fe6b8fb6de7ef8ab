"""Fixed-rate loop with tick statistics, and small timing helpers shared by services and benchmarks."""
from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any, Callable

import numpy as np


def percentiles_ms(samples_s, qs=(50, 99)) -> dict[str, float]:
    """``{"p50_ms": .., "p99_ms": ..}`` of durations in seconds (NaN when there are none)."""
    arr = np.asarray(samples_s, dtype=float)
    if arr.size == 0:
        return {f"p{q}_ms": float("nan") for q in qs}
    values = np.percentile(arr, qs) * 1e3
    return {f"p{q}_ms": round(float(v), 4) for q, v in zip(qs, values)}


class Clock:
    """Where a ``RateLoop`` reads the time and waits: the system's clocks. A test passes a clock it moves
    itself, so that a schedule is checked tick by tick without sleeping."""

    def monotonic(self) -> float:
        return time.monotonic()

    def time(self) -> float:
        return time.time()

    def wait(self, seconds: float, wake: threading.Event | None = None) -> bool:
        """Sleep ``seconds``, or less if ``wake`` is set; True when it was."""
        if wake is None:
            time.sleep(seconds)
            return False
        return wake.wait(seconds)


class RateLoop:
    """Calls come at a fixed rate on a monotonic schedule; a tick that is late by a whole period is counted
    as missed and skipped instead of being run in a burst (a robot wants the newest tick, not a backlog)."""

    def __init__(self, rate_hz: float, history: int = 2000, fallback: float = 1.0, clock: Clock | None = None) -> None:
        if rate_hz <= 0:
            raise ValueError(f"rate must be > 0 Hz, got {rate_hz}")
        self.period = 1.0 / rate_hz
        self.rate_hz = rate_hz
        # after a tick run by ``wake``, the next timed tick comes ``fallback`` periods later: > 1 makes the
        # inputs pace the loop (no phase-locking of the timer just ahead of them), the timer only a fallback
        self.fallback = fallback
        self.clock = clock or Clock()
        self.ticks = 0
        self.missed = 0
        self.durations: deque[float] = deque(maxlen=history)
        self.lateness: deque[float] = deque(maxlen=history)
        self._next = self.clock.monotonic()
        self._tick_start = 0.0

    def restart(self, delay: float = 0.0) -> None:
        """Start the schedule from now, its first tick ``delay`` seconds from now."""
        self._next = self.clock.monotonic() + delay

    def wait(self, wake: threading.Event | None = None) -> float:
        """Sleep until the next tick, or until ``wake`` is set (then the tick runs now and the schedule
        restarts from it); returns the tick's wall-clock time (the clock's ``time()``)."""
        clock = self.clock
        now = clock.monotonic()
        if now < self._next:
            clock.wait(self._next - now, wake)
        woken = False
        if wake is not None:
            woken = wake.is_set()
            wake.clear()
        return self.start(woken)

    def due_in(self) -> float:
        """Seconds until the next timed tick (≤ 0: it is due): for a caller that waits itself (``start``)."""
        return self._next - self.clock.monotonic()

    def start(self, woken: bool = False) -> float:
        """Begin a tick now, for a caller that did its own waiting (one thread running several loops): a tick
        ``woken`` before its time restarts the schedule from now, as ``wait`` does; returns the tick's
        wall-clock time."""
        clock = self.clock
        now = clock.monotonic()
        if woken and now < self._next:
            self._next = now
        late = now - self._next
        if late >= self.period:
            skipped = int(late // self.period)
            self.missed += skipped
            self._next += skipped * self.period
            late -= skipped * self.period
        self.lateness.append(late)
        self._next += self.period * (self.fallback if woken else 1.0)
        self._tick_start = now
        return clock.time()

    def done(self) -> None:
        """Mark the end of the work of the current tick (for tick-duration statistics)."""
        self.ticks += 1
        self.durations.append(self.clock.monotonic() - self._tick_start)

    def stats(self) -> dict:
        return {"rate_hz": self.rate_hz, "ticks": self.ticks, "missed": self.missed,
                "tick": percentiles_ms(self.durations), "lateness": percentiles_ms(self.lateness)}


class RateMeter:
    """Messages per second over the last completed window. The sender only adds to ``count`` (a publisher does it
    per message, often cold on Zenoh's threads, where reading the clock each time cost more than the rest of its
    bookkeeping); ``rate`` closes a window when it finds one at least ``window_s`` long."""

    def __init__(self, window_s: float = 2.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.window_s = window_s
        self.count = 0
        self._clock = clock
        self._window_count = 0  # count when the current window began
        self._window_start = clock()
        self._rate = 0.0

    def rate(self) -> float:
        now = self._clock()
        span = now - self._window_start
        if span >= self.window_s:
            self._rate = (self.count - self._window_count) / span
            self._window_count, self._window_start = self.count, now
        return round(self._rate, 2)


def wait_for(predicate: Callable[[], Any], timeout: float, what: str = "a condition",
             interval: float = 0.01) -> Any:
    """Poll ``predicate`` until it returns something truthy and return that; ``TimeoutError`` naming ``what``
    after ``timeout`` seconds. The predicate is asked once more at the deadline, so a short timeout still
    sees a condition that holds."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise TimeoutError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(interval)
