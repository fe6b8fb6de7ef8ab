"""Playing a program: its schedule (pure) and a player thread that keeps it (docs/MOTIONS.md §4).

A trajectory's points go out at the program's own times divided by the speed; keyframes are sampled at a fixed
rate between their keys (eased, ``program.sample``). The player waits on an event until each point is due, so
``stop()`` interrupts it at once; every point's lateness against the schedule is kept (the jitter figures).
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .program import Program, sample

SPIN_S = 0.002      # the player yields in a loop for this last part of each wait (timer wake-ups are late); ours
KEYFRAME_HZ = 50.0   # keyframes are sampled at this rate between keys (a servo board's update rate); ours


def schedule(p: Program, speed: float = 1.0, rate_hz: float = KEYFRAME_HZ) -> tuple[np.ndarray, np.ndarray]:
    """``(times, points)`` of a play: seconds after the start, and what is due then."""
    if not speed > 0:
        raise ValueError(f"speed: must be > 0, got {speed!r}")
    if p.kind == "keyframes":
        n = int(np.floor(p.duration * rate_hz)) + 1
        t = np.arange(n) / rate_hz
        if p.duration - t[-1] > 1e-9:
            t = np.append(t, p.duration)
        return t / speed, sample(p, t)
    return p.t / speed, p.points


def percentiles(late_s: list[float]) -> dict:
    """p50 / p99 / max of lateness, in ms."""
    if not late_s:
        return {"p50": None, "p99": None, "max": None}
    a = np.abs(np.asarray(late_s)) * 1000.0
    return {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


@dataclass
class PlayResult:
    sent: int = 0
    total: int = 0
    complete: bool = False
    late_s: list[float] = field(default_factory=list)   # actual − scheduled send time per point, s
    stopped_after_s: float | None = None                # stop() → the thread's last instruction, s

    def jitter_ms(self) -> dict:
        return percentiles(self.late_s)


class Player:
    """Sends ``points[k]`` at ``start + times[k]`` by ``clock`` through ``send(k, point, dt)`` on a thread."""

    def __init__(self, times: np.ndarray, points: np.ndarray, send: Callable[[int, np.ndarray, float], None],
                 clock: Callable[[], float] = time.monotonic, on_done: Callable[[PlayResult], None] | None = None):
        self.times, self.points, self.send, self.clock, self.on_done = times, points, send, clock, on_done
        self.result = PlayResult(total=int(times.shape[0]))
        self._stop = threading.Event()
        self._stop_at: float | None = None
        self.start_at = 0.0
        self.thread = threading.Thread(target=self._run, name="motions-player", daemon=True)

    def start(self) -> "Player":
        self.start_at = self.clock()
        self.thread.start()
        return self

    @property
    def playing(self) -> bool:
        return self.thread.is_alive()

    def progress(self) -> float:
        return self.result.sent / self.result.total if self.result.total else 1.0

    def stop(self, wait: float = 1.0) -> PlayResult:
        """Interrupt the play (it sends nothing more); returns its result."""
        self._stop_at = self.clock()
        self._stop.set()
        if self.thread.is_alive() and threading.current_thread() is not self.thread:
            self.thread.join(wait)
        return self.result

    def _run(self) -> None:
        r = self.result
        try:
            prev = 0.0
            for k in range(r.total):
                due = self.start_at + float(self.times[k])
                left = due - self.clock() - SPIN_S
                if left > 0 and self._stop.wait(left):
                    break
                while self.clock() < due and not self._stop.is_set():
                    time.sleep(0)   # the last SPIN_S: a timed wait wakes up to a few ms late on a busy machine
                if self._stop.is_set():
                    break
                r.late_s.append(self.clock() - due)
                self.send(k, self.points[k], max(float(self.times[k]) - prev, 1e-3))
                prev = float(self.times[k])
                r.sent += 1
            r.complete = r.sent == r.total
        finally:
            if self._stop_at is not None:
                r.stopped_after_s = self.clock() - self._stop_at
            if self.on_done is not None:
                self.on_done(r)
