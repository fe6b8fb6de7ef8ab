"""``common.timing.wait_for``: the one polling helper."""
import itertools

import pytest

from common.timing import wait_for


def test_returns_the_first_truthy_value():
    counter = itertools.count()
    assert wait_for(lambda: (n := next(counter)) >= 3 and n, 5.0, interval=0.001) == 3


def test_times_out_naming_what_it_waited_for():
    with pytest.raises(TimeoutError, match="0.05 s waiting for the moon"):
        wait_for(lambda: None, 0.05, "the moon", interval=0.01)


def test_a_zero_timeout_still_asks_once():
    assert wait_for(lambda: "yes", 0.0) == "yes"
