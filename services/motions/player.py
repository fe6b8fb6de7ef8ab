"""Playing a program: its schedule (pure) and a player thread that keeps it (docs/MOTIONS.md §4).

A trajectory's points go out at the program's own times divided by the speed; keyframes are sampled at a fixed
rate between their keys (eased, ``program.sample``). The player waits on an event until each point is due, so
``stop()`` interrupts it at once; every point's lateness against the schedule is kept (the jitter figures).

The schedule runs on a clock: the monotonic wall clock, or a simulator's own time (``SimClock``: the
``sim_time`` its state reports, extrapolated between reports at the rate it advances), so that a program
played on a simulated twin that runs slower or faster than real time keeps the program's timing in the
simulation. Neither depends on any other stream (a leader's poses, the service's loop).
"""
from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .program import Program, sample

SPIN_S = 0.0005     # the player yields in a loop for this last part of each wait (a timed wait wakes ~0.15 ms
                    # late); longer spins made the tail worse on a loaded machine (docs/MOTIONS.md §8); ours
SWITCH_S = 0.0005   # the interpreter's thread switch interval while a player runs (default 5 ms: a busy thread of
                    # the service, e.g. a large `get`, held the GIL that long past a point's time); ours
KEYFRAME_HZ = 50.0   # keyframes are sampled at this rate between keys (a servo board's update rate); ours
REALTIME_PRIORITY = 10  # SCHED_FIFO priority of a player thread where the system allows it (1..99; a robot's
                        # control loops usually run at 50-90, so a player stays below them); ours
SIM_RATE_WINDOW_S = 2.0  # SimClock measures the simulator's rate over this much of its reports (wall s); ours

_switch_lock = threading.Lock()
_switch_users = 0
_switch_before = 0.0


def _fast_switching(on: bool) -> None:
    """Lower the GIL switch interval while at least one player runs (process-wide), restore it after."""
    global _switch_users, _switch_before
    with _switch_lock:
        if on:
            if _switch_users == 0:
                _switch_before = sys.getswitchinterval()
                sys.setswitchinterval(min(SWITCH_S, _switch_before))
            _switch_users += 1
        else:
            _switch_users -= 1
            if _switch_users == 0:
                sys.setswitchinterval(_switch_before)


def _realtime(priority: int) -> bool:
    """This thread to SCHED_FIFO at ``priority``; False where the system refuses (no CAP_SYS_NICE or rtprio
    limit, not Linux). The wake-up of a timed wait then no longer queues behind other processes: on the shared
    2-core machine at load 4-9, p99 lateness 0.03 ms against 2-9 ms (docs/MOTIONS.md §8)."""
    try:
        os.sched_setscheduler(threading.get_native_id(), os.SCHED_FIFO, os.sched_param(priority))
        return True
    except (AttributeError, OSError, ValueError):
        return False


class SimClock:
    """A simulator's time, from its reports ``(sim_time, t)`` (``t``: the sender's wall time): the straight line
    fitted to the reports of the last ``window_s`` (least squares: a simulator steps to catch up with the wall
    once a tick, so each report's own offset wobbles by up to a tick, which the fit averages out), real time
    from the one report until there are two; never backwards (a slower report holds it until the simulation
    catches up). ``now()`` and ``rate()`` are what ``Player`` takes; ``wall`` is injected for tests."""

    def __init__(self, wall: Callable[[], float] = time.time, window_s: float = SIM_RATE_WINDOW_S) -> None:
        self.wall, self.window_s = wall, window_s
        self._reports: deque[tuple[float, float]] = deque()
        self._last_out = -math.inf
        self._lock = threading.Lock()

    @property
    def ready(self) -> bool:
        return bool(self._reports)

    def observe(self, sim_time: float, t: float) -> None:
        with self._lock:
            if self._reports and sim_time < self._reports[-1][0]:   # the simulation restarted
                self._reports.clear()
                self._last_out = -math.inf
            if self._reports and t <= self._reports[-1][1]:
                return
            self._reports.append((float(sim_time), float(t)))
            while len(self._reports) > 2 and t - self._reports[1][1] >= self.window_s:
                self._reports.popleft()

    def rate(self) -> float:
        """Simulated seconds per wall second."""
        with self._lock:
            return self._rate()

    def _fit(self) -> tuple[float, float, float]:
        """(rate, sim time at t_ref, t_ref) of the line through the reports."""
        s1, t1 = self._reports[-1]
        if len(self._reports) < 2:
            return 1.0, s1, t1
        a = np.array(self._reports)
        ts, ss = a[:, 1] - t1, a[:, 0]
        tm, sm = ts.mean(), ss.mean()
        var = float(((ts - tm) ** 2).sum())
        rate = max(float(((ts - tm) * (ss - sm)).sum()) / var, 1e-3) if var > 0 else 1.0
        return rate, float(sm - rate * tm), t1

    def _rate(self) -> float:
        return self._fit()[0] if self._reports else 1.0

    def now(self) -> float:
        with self._lock:
            if not self._reports:
                raise RuntimeError("SimClock: no report of the simulator's time yet")
            rate, s_ref, t_ref = self._fit()
            out = max(s_ref + (self.wall() - t_ref) * rate, self._last_out)
            self._last_out = out
            return out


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
    realtime: bool = False                              # the thread ran at a real-time priority
    stopped_after_s: float | None = None                # stop() → the thread's last instruction, s

    def jitter_ms(self) -> dict:
        return percentiles(self.late_s)


class Player:
    """Sends ``points[k]`` at ``start + times[k]`` by ``clock`` through ``send(k, point, dt)`` on a thread;
    ``rate`` is the clock's seconds per wall second (a simulator's, ``SimClock.rate``), which turns a wait on
    the clock into a wait on the wall."""

    def __init__(self, times: np.ndarray, points: np.ndarray, send: Callable[[int, np.ndarray, float], None],
                 clock: Callable[[], float] = time.monotonic, on_done: Callable[[PlayResult], None] | None = None,
                 rate: Callable[[], float] = lambda: 1.0, realtime: int = 0):
        self.times, self.points, self.send, self.clock, self.on_done = times, points, send, clock, on_done
        self.rate = rate
        self.realtime = realtime   # SCHED_FIFO priority for the thread (0: the normal scheduler)
        self.result = PlayResult(total=int(times.shape[0]))
        self._stop = threading.Event()
        self._stop_at: float | None = None
        self.start_at = 0.0
        self.thread = threading.Thread(target=self._run, name="motions-player", daemon=True)

    def start(self) -> "Player":
        _fast_switching(True)   # here, not on the thread: it holds from the moment start returns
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
        if self.realtime > 0:
            r.realtime = _realtime(self.realtime)
        try:
            prev = 0.0
            for k in range(r.total):
                due = self.start_at + float(self.times[k])
                # wait (on the wall) for what is left by the clock, again after each wake: a simulator's clock may
                # change its rate or hold meanwhile; yield in a loop only for the last SPIN_S (a timed wait wakes
                # a fraction of a ms late), so a real-time thread never spins for longer
                while not self._stop.is_set():
                    left = (due - self.clock()) / self.rate()
                    if left <= 0:
                        break
                    if left > SPIN_S:
                        self._stop.wait(left - SPIN_S)
                    else:
                        time.sleep(0)
                if self._stop.is_set():
                    break
                r.late_s.append(self.clock() - due)
                self.send(k, self.points[k], max(float(self.times[k]) - prev, 1e-3))
                prev = float(self.times[k])
                r.sent += 1
            r.complete = r.sent == r.total
        finally:
            _fast_switching(False)
            if self._stop_at is not None:
                r.stopped_after_s = self.clock() - self._stop_at
            if self.on_done is not None:
                self.on_done(r)
