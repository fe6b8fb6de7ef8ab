"""The player's schedule on the wall clock and on a simulator's own time (``SimClock``), with no bus."""
from __future__ import annotations

import os
import sys
import threading
import time

import numpy as np
import pytest

from services.motions.player import Player, SimClock
from support import wait_for


class Wall:
    """A wall clock the test moves by hand."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def test_sim_clock_extrapolates_at_the_measured_rate_and_never_goes_back():
    wall = Wall()
    clock = SimClock(wall)
    assert not clock.ready
    with pytest.raises(RuntimeError, match="no report"):
        clock.now()
    clock.observe(10.0, 100.0)
    assert clock.rate() == 1.0                  # one report: real time until the rate is known
    clock.observe(10.5, 101.0)                  # the simulation runs at half speed
    assert clock.rate() == pytest.approx(0.5)
    wall.t = 102.0
    assert clock.now() == pytest.approx(11.0)   # extrapolated: 10.5 + 1 s × 0.5
    clock.observe(10.9, 102.0)                  # it fell further behind: the clock holds, not back
    assert clock.now() == pytest.approx(11.0)
    wall.t = 103.0
    assert clock.now() >= 11.0
    clock.observe(0.0, 104.0)                   # the simulator restarted: a new time line
    wall.t = 104.5
    assert clock.now() == pytest.approx(0.5) and clock.rate() == 1.0


def test_the_window_forgets_old_rates():
    wall = Wall()
    clock = SimClock(wall, window_s=1.0)
    for k in range(20):                       # 2 s at half speed, then 2 s at double speed
        clock.observe(0.05 * k if k < 10 else 0.5 + 0.4 * (k - 9), 100.0 + 0.2 * k)
    assert clock.rate() == pytest.approx(2.0)


class FakeSim:
    """A simulator that runs at ``rate`` simulated seconds per wall second, reporting its time at 20 Hz with
    its time quantised to 2 ms steps, as a MuJoCo body service does."""

    def __init__(self, clock: SimClock, rate: float) -> None:
        self.clock, self.rate, self.w0 = clock, rate, time.time()
        self.reports = 0
        self._stop = threading.Event()
        self.report()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def true_time(self, wall: float | None = None) -> float:
        return ((wall if wall is not None else time.time()) - self.w0) * self.rate

    def report(self) -> None:
        now = time.time()
        self.clock.observe(np.floor(self.true_time(now) / 0.002) * 0.002, now)
        self.reports += 1

    def _run(self) -> None:
        while not self._stop.wait(0.05):   # the simulator's state stream is the input under test
            self.report()

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(1)


def test_a_play_on_simulated_time_keeps_the_simulations_timing():
    clock = SimClock()
    sim = FakeSim(clock, rate=0.5)
    try:
        # a few reports, so the rate is known before the play starts
        wait_for(lambda: sim.reports >= 4, 5.0, "four reports of the simulator's time")
        sent: list[tuple[float, float]] = []   # (sim time when sent, due sim time)
        times = np.linspace(0.0, 0.4, 21)
        done = threading.Event()
        player = Player(times, np.zeros((21, 3)), lambda k, p, dt: sent.append((sim.true_time(), times[k])),
                        clock=clock.now, rate=clock.rate, on_done=lambda r: done.set())
        w0 = time.monotonic()
        player.start()
        assert done.wait(5)
        wall = time.monotonic() - w0
    finally:
        sim.stop()
    # 0.4 s of the program is 0.4 s of simulated time: 0.8 s of wall time at half speed (wall clock: 0.4 s)
    assert wall == pytest.approx(0.8, abs=0.1)
    start = sent[0][0]
    lateness = np.array([s - start - due for s, due in sent])
    assert np.abs(lateness).max() < 0.02, lateness   # against the simulation's own time
    assert player.result.complete and len(player.result.late_s) == 21


def test_a_player_lowers_the_switch_interval_while_it_plays():
    before = sys.getswitchinterval()
    t = np.arange(0, 5, 0.01)
    player = Player(t, np.zeros((len(t), 3)), lambda k, p, dt: None).start()
    try:
        assert sys.getswitchinterval() == min(0.0005, before)
    finally:
        player.stop()
    assert sys.getswitchinterval() == before


def test_a_player_takes_a_real_time_priority_where_the_system_allows_it():
    def allowed() -> bool:   # what this system says, asked the same way from a thread of its own
        out = []

        def probe() -> None:
            try:
                os.sched_setscheduler(threading.get_native_id(), os.SCHED_FIFO, os.sched_param(10))
                out.append(True)
            except (AttributeError, OSError):
                out.append(False)

        t = threading.Thread(target=probe)
        t.start()
        t.join()
        return out[0]

    times = np.arange(0, 0.05, 0.01)
    for priority, expected in ((0, False), (10, allowed())):
        player = Player(times, np.zeros((5, 3)), lambda k, p, dt: None, realtime=priority).start()
        player.thread.join(2)
        assert player.result.realtime is expected and player.result.complete
