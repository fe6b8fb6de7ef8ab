"""RateLoop's schedule on a clock the test moves: the rate, missed ticks, wake-ups and statistics, exactly; and
RateMeter's windows."""
import threading
import time

import pytest

from common.timing import Clock, RateLoop, RateMeter

WALL = 5000.0  # the wall clock runs this far ahead of the monotonic one (small: exact sums in floats)


class VirtualClock(Clock):
    """Time moves only when the test advances it or the loop sleeps (a sleep ends at once, at its deadline);
    a sleep that may be woken ends at once, with no time passed, when its event is already set."""

    def __init__(self) -> None:
        self.now = 100.0

    def monotonic(self) -> float:
        return self.now

    def time(self) -> float:
        return self.now + WALL

    def wait(self, seconds: float, wake: threading.Event | None = None) -> bool:
        if wake is not None and wake.is_set():
            return True
        self.now += seconds
        return False

    def advance(self, seconds: float) -> None:
        self.now += seconds


def ticks_over(loop: RateLoop, clock: VirtualClock, seconds: float, work: float = 0.0) -> list[float]:
    """The wall times of the ticks in the next ``seconds``, each tick taking ``work`` seconds."""
    end = clock.now + seconds
    times = []
    while True:
        t = loop.wait()
        if clock.now >= end - 1e-9:
            return times
        times.append(t)
        clock.advance(work)
        loop.done()


@pytest.mark.parametrize("rate", [10.0, 40.0, 100.0])
def test_ticks_come_at_the_rate_whatever_the_work_takes(rate):
    clock = VirtualClock()
    loop = RateLoop(rate, clock=clock)
    times = ticks_over(loop, clock, 2.0, work=0.4 / rate)
    assert len(times) == 2 * rate
    assert times[1:] == pytest.approx([t + 1 / rate for t in times[:-1]], abs=1e-9)
    assert times[0] == pytest.approx(100.0 + WALL)
    stats = loop.stats()
    assert (stats["ticks"], stats["missed"]) == (2 * rate, 0)
    assert stats["tick"]["p50_ms"] == pytest.approx(400 / rate) and stats["lateness"]["p99_ms"] == pytest.approx(0)


def test_a_late_tick_is_counted_missed_and_not_run_in_a_burst():
    clock = VirtualClock()
    loop = RateLoop(10.0, clock=clock)
    loop.wait()
    clock.advance(0.35)  # a tick that overran by two and a half periods
    loop.done()
    late = loop.wait()  # at once (0.35 s), then back on the 0.1 s grid: 0.4, 0.5, ...
    assert late == pytest.approx(100.35 + WALL) and loop.missed == 2
    loop.done()
    assert [loop.wait() - WALL for _ in range(2)] == pytest.approx([100.4, 100.5])
    assert loop.lateness[1] == pytest.approx(0.05)


def test_a_wake_runs_the_tick_now_and_the_timer_falls_back():
    clock = VirtualClock()
    loop = RateLoop(10.0, fallback=1.5, clock=clock)
    wake = threading.Event()
    loop.wait(wake)
    loop.done()
    clock.advance(0.03)
    wake.set()  # an input arrived 30 ms into the period
    assert loop.wait(wake) == pytest.approx(100.03 + WALL) and not wake.is_set()
    loop.done()
    assert loop.wait(wake) == pytest.approx(100.18 + WALL)  # 1.5 periods after the woken tick
    loop.done()
    assert loop.wait(wake) == pytest.approx(100.28 + WALL) and loop.missed == 0  # then the plain period


def test_restart_forgets_the_time_before_it():
    clock = VirtualClock()
    loop = RateLoop(40.0, clock=clock)
    clock.advance(3.0)  # a slow setup
    loop.restart()
    loop.wait()
    assert loop.missed == 0


def test_the_system_clock_is_the_default():
    loop = RateLoop(1000.0)
    assert type(loop.clock) is Clock
    before = time.time()
    assert before <= loop.wait(threading.Event()) <= time.time()  # a wall-clock time, not a monotonic one


def test_a_rate_meter_counts_messages_per_second_over_windows_it_closes_when_read():
    now = [100.0]
    meter = RateMeter(window_s=2.0, clock=lambda: now[0])
    meter.count += 30
    now[0] += 1.0
    assert meter.rate() == 0.0  # the first window is not over yet
    meter.count += 70
    now[0] += 1.5
    assert meter.rate() == 40.0  # 100 messages in the 2.5 s since the start
    meter.count += 10
    now[0] += 1.0
    assert meter.rate() == 40.0  # the open window does not count yet
    now[0] += 1.5
    assert meter.rate() == 4.0  # 10 in the 2.5 s since the last window closed
    now[0] += 2.0
    assert meter.rate() == 0.0  # nothing arrived for a whole window
