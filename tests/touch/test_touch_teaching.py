"""Teaching by moving the limp robot: when a move has begun, settled, and which joints it changed."""
from __future__ import annotations

import numpy as np
import pytest

from services.motions.touch.teaching import MoveWatcher


def test_a_move_ends_when_the_joints_have_been_still_for_the_settle_time():
    w = MoveWatcher(np.zeros(3), move_tol=0.03, still_tol=0.005, settle_s=0.4)
    assert w.update(0.0, [0.0, 0.02, 0.0]) is None and not w.moved      # within the move tolerance: no move
    for k, v in enumerate(np.linspace(0.05, 0.3, 6)):                       # the hand moves joint 0
        assert w.update(0.1 + 0.1 * k, [v, 0.0, 0.002]) is None
    assert w.moved
    assert w.update(0.9, [0.3, 0.0, 0.002]) is None                        # still for 0.3 s only
    final = w.update(1.0, [0.301, 0.0, 0.002])                              # still for 0.4 s
    assert final is not None and np.allclose(final, [0.301, 0.0, 0.002])
    assert w.shown(final).tolist() == [True, False, False]                 # sag within noise is not shown


def test_a_jitter_after_the_move_restarts_the_wait():
    w = MoveWatcher(np.zeros(2), settle_s=0.2)
    w.update(0.0, [0.1, 0.0])
    assert w.update(0.1, [0.1, 0.0]) is None
    assert w.update(0.2, [0.12, 0.0]) is None                              # moved again: not still over 0.2 s
    assert w.update(0.3, [0.12, 0.0]) is None
    assert w.update(0.4, [0.12, 0.0]) is not None


def test_bad_settings_and_shapes_name_the_field():
    with pytest.raises(ValueError, match="settle_s"):
        MoveWatcher(np.zeros(2), settle_s=0)
    with pytest.raises(ValueError, match="joints"):
        MoveWatcher(np.zeros(2)).update(0.0, [0.0])
