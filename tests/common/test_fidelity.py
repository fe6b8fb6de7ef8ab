"""Tests of the style signature and fidelity module (common/fidelity.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.fidelity import (FEATURES, MIRRORED, SignatureError, confusion, fidelity, fidelity_by_feature,
                             signature, summary, wasserstein_1d, wrap_angle)

RATE = 40.0


def _cdf_w1(a: np.ndarray, b: np.ndarray) -> float:
    """Reference: W1 = integral of |F_a(x) - F_b(x)| dx (independent of the quantile form under test)."""
    a, b = np.sort(a), np.sort(b)
    xs = np.sort(np.concatenate([a, b]))
    fa = np.searchsorted(a, xs[:-1], side="right") / a.size
    fb = np.searchsorted(b, xs[:-1], side="right") / b.size
    return float(np.sum(np.abs(fa - fb) * np.diff(xs)))


def _sig(rng: np.random.Generator, n: int = 2000) -> dict[str, np.ndarray]:
    return {
        "distance": rng.gamma(4.0, 0.4, n),
        "bearing": rng.normal(0.2, 0.5, n),
        "speed": rng.uniform(-0.1, 0.5, n),
        "turn_rate": rng.normal(0.0, 0.8, n),
        "facing": np.cos(rng.uniform(-math.pi, math.pi, n)),
    }


# -- wrap_angle -------------------------------------------------------------------------------------------------

def test_wrap_angle_range_and_values() -> None:
    a = np.linspace(-20, 20, 4001)
    w = wrap_angle(a)
    assert np.all(w > -math.pi) and np.all(w <= math.pi)
    assert np.allclose(np.cos(w), np.cos(a)) and np.allclose(np.sin(w), np.sin(a))
    assert wrap_angle(math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert float(wrap_angle(np.array([-math.pi]))[0]) == pytest.approx(math.pi)


# -- Wasserstein ------------------------------------------------------------------------------------------------

def test_wasserstein_identical_and_shift() -> None:
    rng = np.random.default_rng(1)
    a = rng.normal(size=500)
    assert wasserstein_1d(a, a) == 0.0
    assert wasserstein_1d(a, rng.permutation(a)) == 0.0
    assert wasserstein_1d(a, a + 0.7) == pytest.approx(0.7)
    assert wasserstein_1d(a + 0.7, a) == pytest.approx(0.7)


def test_wasserstein_unequal_lengths_exact() -> None:
    assert wasserstein_1d([0.0], [0.0, 1.0]) == pytest.approx(0.5)
    assert wasserstein_1d([0.0, 1.0], [0.0, 0.0, 1.0, 1.0]) == pytest.approx(0.0)
    rng = np.random.default_rng(2)
    for n, m in [(7, 3), (100, 37), (1000, 999), (5, 1)]:
        a, b = rng.normal(size=n), rng.exponential(size=m)
        assert wasserstein_1d(a, b) == pytest.approx(_cdf_w1(a, b), rel=1e-9, abs=1e-12)
        assert wasserstein_1d(b, a) == pytest.approx(wasserstein_1d(a, b), rel=1e-12)


def test_wasserstein_rejects_bad_samples() -> None:
    with pytest.raises(SignatureError, match="no samples"):
        wasserstein_1d([], [1.0])
    with pytest.raises(SignatureError, match="non-finite"):
        wasserstein_1d([1.0, float("nan")], [1.0])


# -- fidelity ---------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("mirror", [True, False])
def test_fidelity_identical_is_zero(mirror: bool) -> None:
    s = _sig(np.random.default_rng(3))
    assert fidelity(s, s, mirror=mirror) == 0.0
    assert fidelity(s, {k: v[::-1].copy() for k, v in s.items()}, mirror=mirror) == 0.0


def test_fidelity_shift_by_one_std_is_one() -> None:
    s = _sig(np.random.default_rng(4))
    shifted = {k: v + np.std(v) for k, v in s.items()}
    assert fidelity(s, shifted, mirror=False) == pytest.approx(1.0)
    plain = [f for f in FEATURES if f not in MIRRORED]
    assert fidelity(s, shifted, features=plain) == pytest.approx(1.0)
    per = fidelity_by_feature(s, {k: v + 2 * np.std(v) for k, v in s.items()}, mirror=False)
    assert all(v == pytest.approx(2.0) for v in per.values())


@pytest.mark.parametrize("mirror", [True, False])
def test_fidelity_scale_invariant(mirror: bool) -> None:
    rng = np.random.default_rng(5)
    demo, gen = _sig(rng), _sig(rng, 1500)
    gen = {k: v * 1.3 + 0.1 for k, v in gen.items()}
    base = fidelity(demo, gen, mirror=mirror)
    assert base > 0.05
    for scale in (0.2, 3.7, 1000.0):  # (far below 0.1 the std floors of SCALE_FLOOR would take over)
        scaled = fidelity({k: v * scale for k, v in demo.items()}, {k: v * scale for k, v in gen.items()},
                          mirror=mirror)
        assert scaled == pytest.approx(base, rel=1e-9)


def test_fidelity_unequal_lengths() -> None:
    rng = np.random.default_rng(6)
    demo = _sig(rng, 4000)
    same_dist = _sig(np.random.default_rng(7), 1000)
    assert fidelity(demo, same_dist) < 0.1
    sub = {k: v[::3] for k, v in demo.items()}  # a third of the same samples
    assert fidelity(demo, sub) < 0.05
    far = {k: v + 3 * np.std(v) for k, v in same_dist.items()}
    assert fidelity(demo, far, mirror=False) > 2.5


def test_fidelity_mirror_invariance() -> None:
    s = _sig(np.random.default_rng(8))
    mirrored = dict(s, bearing=-s["bearing"], turn_rate=-s["turn_rate"])
    assert fidelity(s, mirrored) == pytest.approx(0.0, abs=1e-12)
    assert fidelity(s, mirrored, mirror=False) > 0.05
    # mirrored features compare |x|, scaled by the demonstration's RMS
    per = fidelity_by_feature(s, dict(s, bearing=s["bearing"] * 2.0), features=["bearing"])
    rms = float(np.sqrt(np.mean(s["bearing"] ** 2)))
    assert per["bearing"] == pytest.approx(wasserstein_1d(np.abs(s["bearing"]), 2 * np.abs(s["bearing"])) / rms)


def test_fidelity_constant_feature_uses_floor() -> None:
    demo = {"speed": np.zeros(100)}
    assert fidelity(demo, {"speed": np.zeros(50)}) == 0.0
    value = fidelity(demo, {"speed": np.full(50, 0.02)})
    assert math.isfinite(value) and value == pytest.approx(0.02 / 0.01)


def test_fidelity_feature_errors() -> None:
    s = _sig(np.random.default_rng(9), 50)
    with pytest.raises(SignatureError, match="speed: feature missing from the generation"):
        fidelity(s, {k: v for k, v in s.items() if k != "speed"})
    with pytest.raises(SignatureError, match="nope: feature missing from the demonstration"):
        fidelity(s, s, features=["nope"])
    with pytest.raises(SignatureError, match="distance \\(generation\\): no samples"):
        fidelity(s, dict(s, distance=np.array([])))
    with pytest.raises(ValueError):
        fidelity(s, s, features=[])


# -- signature --------------------------------------------------------------------------------------------------

def test_signature_geometry() -> None:
    n = 5
    robot = np.zeros((n, 3))  # at the origin, facing +x, still
    leader = np.tile([2.0, 0.0, math.pi], (n, 1))  # 2 m ahead, looking at the robot
    sig = signature(leader, robot, RATE)
    assert set(sig) == set(FEATURES)
    assert all(v.shape == (n - 1,) for v in sig.values())
    assert np.allclose(sig["distance"], 2.0)
    assert np.allclose(sig["bearing"], 0.0)
    assert np.allclose(sig["facing"], 1.0)
    assert np.allclose(sig["speed"], 0.0) and np.allclose(sig["turn_rate"], 0.0)

    leader2 = np.tile([0.0, 1.0, math.pi / 2], (n, 1))  # on the robot's left, looking away from it
    sig2 = signature(leader2, robot, RATE)
    assert np.allclose(sig2["bearing"], math.pi / 2)
    assert np.allclose(sig2["facing"], -1.0)
    leader3 = np.tile([-1.0, 0.0, math.pi / 2], (n, 1))  # straight behind: bearing pi, not -pi
    assert np.allclose(signature(leader3, robot, RATE)["bearing"], math.pi)
    assert np.allclose(signature(leader3, robot, RATE)["facing"], 0.0, atol=1e-12)


def test_signature_motion() -> None:
    n = 81
    t = np.arange(n) / RATE
    v, w = 0.4, 0.5  # forward 0.4 m/s on an arc turning left at 0.5 rad/s
    th = w * t
    robot = np.column_stack([v / w * np.sin(th), v / w * (1 - np.cos(th)), th])
    leader = np.tile([5.0, 5.0, 0.0], (n, 1))
    sig = signature(leader, robot, RATE)
    chord_factor = math.sin(w / RATE / 2) / (w / RATE / 2)  # projected chord is a hair shorter than the arc
    assert np.allclose(sig["speed"], v * chord_factor)
    assert np.allclose(sig["turn_rate"], w)
    back = signature(leader, robot[::-1].copy(), RATE)  # the same arc driven backwards
    assert np.allclose(back["speed"], -v * chord_factor)
    assert np.allclose(back["turn_rate"], -w)


def test_signature_turn_rate_wraps_across_pi() -> None:
    robot = np.array([[0.0, 0.0, math.pi - 0.01], [0.0, 0.0, -math.pi + 0.01]])
    sig = signature(np.array([[1.0, 0, 0], [1.0, 0, 0]]), robot, 10.0)
    assert sig["turn_rate"][0] == pytest.approx(0.2)


def test_signature_input_errors() -> None:
    good = np.zeros((4, 3))
    with pytest.raises(SignatureError, match="leader: expected an N×3"):
        signature(np.zeros((4, 2)), good, RATE)
    with pytest.raises(SignatureError, match="robot: 3 poses but leader has 4"):
        signature(good, np.zeros((3, 3)), RATE)
    with pytest.raises(SignatureError, match="leader: need at least 2"):
        signature(good[:1], good[:1], RATE)
    bad = good.copy()
    bad[2, 1] = np.inf
    with pytest.raises(SignatureError, match="robot: non-finite value in row 2"):
        signature(good, bad, RATE)
    for rate in (0, -1.0, float("nan"), True):
        with pytest.raises(SignatureError, match="rate"):
            signature(good, good, rate)


# -- summary and confusion --------------------------------------------------------------------------------------

def test_summary_values() -> None:
    sig = {"distance": np.array([1.0, 2.0, 3.0, 2.0]), "speed": np.array([0.0, 0.04, -0.2, 0.3]),
           "turn_rate": np.array([-1.0, 1.0, 0.0, 0.5])}
    s = summary(sig)
    assert s == pytest.approx({"mean_distance": 2.0, "mean_speed": 0.135, "still_share": 0.5,
                               "mean_turn_rate": 0.625})
    with pytest.raises(SignatureError, match="turn_rate: feature missing"):
        summary({"distance": np.ones(2), "speed": np.ones(2)})


def test_confusion_layout() -> None:
    rng = np.random.default_rng(10)
    a, b = _sig(rng, 300), {k: v + 1.0 for k, v in _sig(rng, 300).items()}
    c = confusion({"x": a, "y": b}, {"x": a, "y": b, "z": a})
    assert set(c) == {"x", "y"} and all(set(row) == {"x", "y", "z"} for row in c.values())
    assert c["x"]["x"] == 0.0 and c["y"]["y"] == 0.0 and c["x"]["z"] == 0.0
    assert c["x"]["y"] == pytest.approx(fidelity(b, a))
    with pytest.raises(SignatureError, match="generations: empty"):
        confusion({}, {"x": a})
