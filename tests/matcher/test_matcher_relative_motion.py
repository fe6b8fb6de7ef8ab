"""The planar features' relative_motion group (docs/ALGORITHMS.md §4.3): pure, in-process."""
from __future__ import annotations

import math

import numpy as np
import pytest

from matcher_synth import planar_demo
from services.matcher.features import (DEFAULT_GROUP_WEIGHTS, PLANAR_FEATURES, PLANAR_GROUPS, FeatureConfig,
                                       FeatureExtractor, Normaliser, batch_features, group_weight)

VX, VY = PLANAR_FEATURES.index("relative_vx"), PLANAR_FEATURES.index("relative_vy")


def test_relative_motion_is_the_leaders_velocity_seen_from_the_follower():
    # follower at the origin facing +y; the leader walks along +x at 1 m/s: to the follower's right, -y
    ex = FeatureExtractor(FeatureConfig(kind="planar", velocity_alpha=1.0))
    ex.update(0.0, (2.0, 0.0, 0.0), (0.0, 0.0, math.pi / 2))
    f = ex.update(0.025, (2.025, 0.0, 0.0), (0.0, 0.0, math.pi / 2))
    assert f[VX] == pytest.approx(0.0, abs=1e-12) and f[VY] == pytest.approx(-1.0)
    # the follower keeping pace beside it: no relative motion, whatever the leader's own speed
    f = ex.update(0.05, (2.05, 0.0, 0.0), (0.025, 0.0, math.pi / 2))
    assert f[VX] == pytest.approx(0.0, abs=1e-12) and f[VY] == pytest.approx(0.0, abs=1e-12)
    assert f[PLANAR_FEATURES.index("leader_v")] == pytest.approx(1.0)


def test_relative_motion_batch_equals_live_and_weight_0_turns_it_off():
    t, lead, fol = planar_demo(400, seed=5)
    ex = FeatureExtractor(FeatureConfig(kind="planar"))
    live = np.array([ex.update(t[k], tuple(lead[k]), tuple(fol[k])) for k in range(len(t))])
    batch = batch_features("planar", t, lead, fol)
    np.testing.assert_allclose(live[:, [VX, VY]], batch[:, [VX, VY]], rtol=0, atol=1e-12)
    assert np.std(batch[:, VX]) > 0.01  # the synthetic walk does move relative to its follower
    assert DEFAULT_GROUP_WEIGHTS == {"relative_motion": 1.0}
    assert group_weight({}, "relative_motion") == 1.0 and group_weight({"relative_motion": 0}, "relative_motion") == 0
    assert group_weight({}, "look") == 1.0
    off = Normaliser.fit([batch], PLANAR_GROUPS, {"relative_motion": 0.0}).apply(batch)
    assert np.all(off[:, [VX, VY]] == 0.0)  # weight 0: every distance is as without the group
    on = Normaliser.fit([batch], PLANAR_GROUPS).apply(batch)
    assert np.std(on[:, VX]) == pytest.approx(1.0)
