"""``sbd bench motions``' timing figures, run briefly: their shape, and the simulated-time player keeping a
simulation's time (the figures themselves depend on the machine's load and are only reported)."""
import pytest

from sbd.bench.motions import jitter, jitter_busy, jitter_sim, timer

pytestmark = pytest.mark.slow  # a bench


def test_the_timing_figures_are_measured():
    for figures in (timer(0.3), jitter_busy(0.3), jitter(0.3, realtime=0)):
        assert {"p50", "p99", "max"} <= set(figures) and 0 <= figures["p50"] <= figures["p99"] <= figures["max"]
    sim = jitter_sim(0.6, warm_s=0.3)
    # on a simulation at 0.8× real time a wall-clock player would be 0.6 s × 0.2 = 120 ms early by the end
    assert sim["p50"] < 20 and sim["max"] < 100, sim
