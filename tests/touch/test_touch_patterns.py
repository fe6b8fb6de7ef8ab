"""Touch edges → patterns: durations, the closing delay, overlapping presses, contacts (docs/TOUCH.md §2)."""
from __future__ import annotations

import pytest

from services.motions.touch.patterns import PatternBuilder


def test_one_press_closes_after_the_delay() -> None:
    b = PatternBuilder(close_after_s=0.5)
    b.edge("thigh/front", True, 10.0)
    b.edge("thigh/front", False, 10.8)
    assert b.poll(10.8) is None and b.poll(11.29) is None
    p = b.poll(11.3)
    assert p is not None and p.durations == {"thigh/front": pytest.approx(0.8)}
    assert (p.start, p.end, p.presses) == (10.0, 10.8, 1)
    assert b.poll(20.0) is None   # closed once


def test_overlapping_presses_each_keep_their_time() -> None:
    b = PatternBuilder()
    b.edge("a", True, 0.0)
    b.edge("b", True, 0.2)
    b.edge("a", False, 0.5)
    assert b.poll(1.2) is None    # b still held
    b.edge("b", False, 1.5)
    assert b.poll(1.9) is None
    p = b.poll(2.0)
    assert p.durations == {"a": pytest.approx(0.5), "b": pytest.approx(1.3)} and p.presses == 2


def test_a_press_within_the_delay_extends_the_pattern() -> None:
    b = PatternBuilder(close_after_s=0.5)
    b.edge("a", True, 0.0)
    b.edge("a", False, 0.3)
    b.edge("a", True, 0.6)     # 0.3 s later: the same pattern
    b.edge("a", False, 0.8)
    b.edge("b", True, 1.1)
    b.edge("b", False, 1.2)
    assert b.poll(1.6) is None
    p = b.poll(1.7)
    assert p.durations == {"a": pytest.approx(0.5), "b": pytest.approx(0.1)} and p.presses == 3


def test_the_delay_is_configurable() -> None:
    b = PatternBuilder(close_after_s=2.0)
    b.edge("a", True, 0.0)
    b.edge("a", False, 0.1)
    assert b.poll(2.0) is None and b.poll(2.1) is not None
    with pytest.raises(ValueError, match="close_after_s"):
        PatternBuilder(close_after_s=0)


def test_contacts_and_ignored_sensors_stay_out() -> None:
    b = PatternBuilder(max_press_s=5.0, ignore=("*_ank_roll/bottom",))
    b.edge("l_ank_roll/bottom", True, 0.0)       # the sole on the floor: ignored by name
    b.edge("body_link/back", True, 0.0)          # the robot leaning on its stand: a contact after 5 s
    assert b.poll(4.0) is None
    assert b.poll(5.1) is None and b.held == ["body_link/back"]
    b.edge("head_tilt/top", True, 6.0)
    b.edge("head_tilt/top", False, 6.4)
    p = b.poll(7.0)
    assert p.durations == {"head_tilt/top": pytest.approx(0.4)}
    assert b.counts.contacts == 1 and b.counts.ignored == 1
    b.edge("body_link/back", False, 9.0)         # the contact's release is not a touch
    assert b.poll(12.0) is None and b.held == []


def test_repeated_and_stray_edges_are_counted_and_change_nothing() -> None:
    b = PatternBuilder()
    assert not b.edge("a", False, 0.0)           # a release never pressed
    assert b.edge("a", True, 1.0)
    assert not b.edge("a", True, 1.2)            # pressed again while down: the first press counts
    b.edge("a", False, 2.0)
    assert b.poll(3.0).durations == {"a": pytest.approx(1.0)}
    assert b.counts.repeated == 2
