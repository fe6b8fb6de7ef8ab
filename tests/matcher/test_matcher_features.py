from __future__ import annotations

import math

import numpy as np
import pytest

from matcher_synth import FOLLOWER_JOINTS, LEADER_JOINTS, joints_demo, joints_state, planar_demo
from services.matcher.datasets import Dataset, mirrored
from services.matcher.features import (GROUPS, PLANAR_FEATURES, PLANAR_GROUPS, PLANAR_MIRROR, FeatureConfig,
                                       FeatureError, FeatureExtractor, Normaliser, batch_features, ema, feature_names)


def test_planar_batch_equals_tick_by_tick():
    t, lead, fol = planar_demo(1000, seed=3)
    t = t.copy()
    t[500] = t[499]  # two ticks sharing a time: dt falls back to 1/rate in both paths
    cfg = FeatureConfig(kind="planar", velocity_alpha=0.3)
    ex = FeatureExtractor(cfg)
    live = np.array([ex.update(t[k], tuple(lead[k]), tuple(fol[k])) for k in range(len(t))])
    batch = batch_features("planar", t, lead, fol, cfg)
    assert batch.shape == (1000, len(PLANAR_FEATURES))
    np.testing.assert_allclose(live, batch, rtol=0, atol=1e-12)


def test_joints_batch_equals_tick_by_tick_and_reorders_names():
    t, lead, fol = joints_demo(50)
    ex = FeatureExtractor(FeatureConfig(kind="joints"), LEADER_JOINTS, FOLLOWER_JOINTS)
    rows = []
    for k in range(50):
        shuffled = {"name": LEADER_JOINTS[::-1], "position": list(lead[k][::-1])}
        rows.append(ex.update(t[k], shuffled, joints_state(FOLLOWER_JOINTS, fol[k])))
    np.testing.assert_allclose(np.array(rows), batch_features("joints", t, lead, fol))
    assert ex.names == [f"leader.{j}" for j in LEADER_JOINTS] + [f"follower.{j}" for j in FOLLOWER_JOINTS]
    with pytest.raises(FeatureError, match="leader.name"):
        ex.update(2.0, {"name": ["x", "y", "z", "w"], "position": [0, 0, 0, 0]}, joints_state(FOLLOWER_JOINTS, fol[0]))


def test_planar_feature_values():
    # leader at (1, 0) facing +y; follower at origin facing +x, moving forward at 1 m/s
    ex = FeatureExtractor(FeatureConfig(kind="planar", velocity_alpha=1.0))
    ex.update(0.0, (1.0, 0.0, math.pi / 2), (-0.025, 0.0, 0.0))
    f = dict(zip(PLANAR_FEATURES, ex.update(0.025, (1.0, 0.0, math.pi / 2), (0.0, 0.0, 0.0))))
    assert f["follower_v"] == pytest.approx(1.0) and f["follower_omega"] == pytest.approx(0.0)
    assert f["leader_v"] == pytest.approx(0.0)
    assert (f["leader_in_follower_x"], f["leader_in_follower_y"]) == pytest.approx((1.0, 0.0))
    assert (f["follower_in_leader_x"], f["follower_in_leader_y"]) == pytest.approx((0.0, 1.0))
    assert (f["follower_look_sin"], f["follower_look_cos"]) == pytest.approx((0.0, 1.0))  # looks straight at it
    assert (f["leader_look_sin"], f["leader_look_cos"]) == pytest.approx((1.0, 0.0))      # follower on its left
    # heading wrap: a turn across ±pi is a small turn
    ex2 = FeatureExtractor(FeatureConfig(kind="planar", velocity_alpha=1.0))
    ex2.update(0.0, (0, 0, 0), (5, 5, math.pi - 0.01))
    f2 = dict(zip(PLANAR_FEATURES, ex2.update(0.025, (0, 0, 0), (5, 5, -math.pi + 0.01))))
    assert f2["follower_omega"] == pytest.approx(0.02 / 0.025)


def test_ema_matches_recursion():
    rng = np.random.default_rng(0)
    raw = rng.standard_normal((1000, 3))
    for alpha in (0.05, 0.5, 1.0):
        s, ref = np.zeros(3), []
        for r in raw:
            s = s + alpha * (r - s)
            ref.append(s)
        np.testing.assert_allclose(ema(raw, alpha), np.array(ref), atol=1e-12)


def test_normaliser_std_group_weights_and_floor():
    rng = np.random.default_rng(1)
    a = rng.normal(0, 2.0, (500, 3))
    a[:, 2] = 7.0  # constant in training
    groups = ["leader", "leader", "follower"]
    norm = Normaliser.fit([a[:200], a[200:]], groups, {"leader": 2.0})
    x = norm.apply(a)
    assert np.std(x[:, 0]) == pytest.approx(2.0) and np.std(x[:, 1]) == pytest.approx(2.0)
    assert np.all(x[:, 2] == 0.0) and norm.scale[2] == 1.0  # std floor: compared in its own units
    assert GROUPS["planar"] == ("follower_motion", "leader_motion", "relative_position", "look")
    assert feature_names("planar")[1] == list(PLANAR_GROUPS)


def test_bad_input_names_the_field():
    with pytest.raises(FeatureError, match="group_weights"):
        FeatureConfig(kind="planar", group_weights={"nope": 1.0}).check()
    with pytest.raises(FeatureError, match="kind"):
        FeatureConfig(kind="wheels").check()
    ex = FeatureExtractor(FeatureConfig())
    with pytest.raises(FeatureError, match="follower"):
        ex.update(0.0, (0, 0, 0), (0, float("nan"), 0))
    with pytest.raises(FeatureError, match="leader"):
        ex.update(0.0, (0, 0), (0, 0, 0))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_features_of_a_mirrored_recording_are_the_originals_times_planar_mirror(seed):
    """The engine builds a mirror image's features by sign (the search then reads the originals only): they must
    be the very numbers the mirrored poses give."""
    t, lead, fol = planar_demo(600, seed)
    image = mirrored(Dataset(name="walk", kind="planar", rate=40.0, created=0.0, t=t, leader=lead, follower=fol))
    original = batch_features("planar", t, lead, fol)
    assert np.array_equal(batch_features("planar", image.t, image.leader, image.follower), original * PLANAR_MIRROR)
    assert (PLANAR_MIRROR < 0).sum() == 6  # the turn rates, the lateral offsets, the look's sines
