"""dancer's goal when the match is poor: ``confidence`` and ``top_k`` (docs/ALGORITHMS.md §4.3)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from matcher_synth import RATE, follower_style, leader_walk, planar_demo
from services.matcher import algorithms
from services.matcher.algorithms import AlgorithmError
from services.matcher.confidence import (Relation, TrainingData, blend_goals, from_engine, planar_rel,
                                         self_match_costs, toward_typical, typical_relation, window_costs)
from services.matcher.engine import MatcherConfig, MatcherEngine
from services.matcher.search import DataIndex


def trained(n: int = 800, seed: int = 0, **options) -> MatcherEngine:
    engine = MatcherEngine(MatcherConfig(features="planar", rate=RATE, **options))
    engine.start_recording(0.0)
    t, lead, fol = planar_demo(n, seed=seed)
    for k in range(n):
        engine.record_tick(t[k], tuple(lead[k]), tuple(fol[k]))
    engine.commit_recording()
    return engine


def play(engine: MatcherEngine, leader: np.ndarray, follower: np.ndarray, options: dict | None = None,
         training: bool = True) -> list[dict]:
    engine.swap("dancer", options)
    if training:
        engine.algorithm.set_training(from_engine(engine))
    engine.start_play(0.0)
    out = []
    for k in range(leader.shape[0]):
        target = engine.play_tick(1000.0 + k / RATE, tuple(leader[k]), tuple(follower[k]))
        out.append(target)
    return out


def polar(rel) -> tuple[float, float, float]:
    x, y, th = rel
    return math.hypot(x, y), math.atan2(y, x), float(np.angle(np.exp(1j * (math.atan2(-y, -x) - th))))


def test_the_goals_and_costs_are_the_engines_own():
    engine = trained(400)
    data = from_engine(engine)
    assert data.X.shape[0] == engine.index.n == 800  # the recording and its mirror image
    assert np.allclose(data.rel, planar_rel(engine._leader, engine._follower))
    # the target of a frame carries the same rel; the window costs are the search's (a training window as live)
    lead, fol = leader_walk(400), follower_style(leader_walk(400))
    targets = play(engine, lead[:100], fol[:100])
    last = targets[-1]
    i = engine.index.global_frame(0, last["frame"]) + (400 if last.get("mirrored") else 0)
    assert np.allclose(last["rel"], data.rel[i])
    D = window_costs(data.X, data.index, data.window, np.array([99]))
    assert D[0, 99] == pytest.approx(0.0, abs=1e-9) and np.isinf(D[0, :data.window - 1]).all()
    j = 250
    brute = sum(np.sum((data.X[99 - w] - data.X[j - w]) ** 2) for w in range(data.window))
    assert D[0, j] == pytest.approx(brute, rel=1e-9)


def test_leave_one_out_costs_are_low_for_a_repeated_walk_and_exclude_the_mirror():
    index = DataIndex(["a"], [400])
    X = np.tile(np.random.default_rng(1).normal(size=(200, 3)), (2, 1))  # the same 5 s twice
    data = TrainingData(X=X, index=index, window=40, rel=None)
    own = self_match_costs(data, exclude_frames=80)
    assert own.size > 0 and np.median(own) < 1e-9  # each window finds its repeat 200 frames away
    # a recording with its exact mirror image: the image is left out too, so nothing matches at zero
    index2 = DataIndex(["b", "b~mirrored"], [200, 200])
    own2 = self_match_costs(TrainingData(X=X, index=index2, window=40, rel=None), exclude_frames=80)
    assert own2.size > 0 and own2.min() > 1.0


def test_toward_typical_keeps_the_side_and_reaches_the_relation():
    typical = Relation(distance=2.0, bearing=2.5, look=0.2)
    rel = [0.5, -0.6, 1.0]
    assert toward_typical(rel, typical, 0.0) == pytest.approx(rel)
    d, b, look = polar(toward_typical(rel, typical, 1.0))
    assert (d, b, look) == pytest.approx((2.0, -2.5, 0.2 * np.sign(polar(rel)[2])))
    d_half = polar(toward_typical(rel, typical, 0.5))[0]
    look_only = polar(toward_typical(rel, typical, 1.0, "look"))
    dist_only = polar(toward_typical(rel, typical, 1.0, "distance"))
    assert look_only[:2] == pytest.approx(polar(rel)[:2])
    assert look_only[2] == pytest.approx(0.2 * np.sign(polar(rel)[2]))
    assert dist_only[0] == pytest.approx(2.0) and dist_only[1:] == pytest.approx(polar(rel)[1:])
    assert d_half == pytest.approx((math.hypot(0.5, -0.6) + 2.0) / 2)
    rels = planar_rel(leader_walk(300), follower_style(leader_walk(300)))
    t = typical_relation(rels)
    assert t.distance == pytest.approx(math.hypot(0.8, 0.5), abs=1e-6)
    assert t.bearing == pytest.approx(math.atan2(0.5, -0.8), abs=1e-6)


def test_blended_goals_take_the_other_side_in_its_mirror_image():
    left, right = [-1.0, 1.0, 0.0], [-1.0, -1.0, 0.0]
    g = blend_goals(np.array([left, right]), np.array([1.0, 1.0]))
    assert g == pytest.approx(left)  # not straight behind at 1 m
    far = [-3.0, 3.0, 0.0]
    g = blend_goals(np.array([left, far]), np.array([3.0, 1.0]))
    assert polar(g)[0] == pytest.approx((3 * math.sqrt(2) + 3 * math.sqrt(2)) / 4)


def test_off_by_default_and_bit_identical_with_training_handed_over():
    engine = trained(400)
    lead = leader_walk(150, seed=5)
    fol = follower_style(lead, back=-2.0, left=-1.5)  # a situation the demonstration never showed
    plain = play(engine, lead, fol, training=False)
    handed = play(engine, lead, fol, training=True)
    assert plain == handed
    assert "poor_match" not in engine.algorithm.status()


def test_the_engine_hands_the_training_data_over_only_to_options_that_read_it():
    engine = trained(400)
    engine.swap("dancer", {"confidence": True})
    assert engine.algorithm.training is not None and engine.algorithm.training.X.shape[0] == engine.index.n
    assert engine.algorithm.status()["poor_match"]["training"] is True
    engine.swap("dancer", {"top_k": 3})
    assert engine.algorithm.training is not None
    engine.swap("dancer")
    assert getattr(engine.algorithm, "training", None) is None   # off: no copy of every feature is made


def test_confidence_moves_a_poor_goal_toward_the_typical_relation_and_leaves_a_good_one():
    engine = trained(400, window_s=1.0)  # the walk below is built to be poorly matched over 1 s
    typical = typical_relation(from_engine(engine).rel)
    # replaying the demonstration itself: every match is good, the goals stay the frames'
    t, lead, fol = planar_demo(400)
    same = play(engine, lead[:80], fol[:80], {"confidence": True})
    plain = play(engine, lead[:80], fol[:80])
    assert [x["rel"] for x in same] == [x["rel"] for x in plain]
    # a walk unlike it, the robot far off: goals move toward the typical distance
    lead2 = leader_walk(150, seed=9)[:, [1, 0, 2]] * np.array([3.0, 3.0, -1.0])
    fol2 = follower_style(lead2, back=3.0, left=-2.0, wobble=1.5)
    off = play(engine, lead2, fol2, {"confidence": True, "confidence_from": 1.5})
    status = engine.algorithm.status()["poor_match"]
    assert status["training"] and status["scale"] > 0
    base = play(engine, lead2, fol2)
    err = lambda ts: np.mean([abs(polar(x["rel"])[0] - typical.distance) for x in ts[40:]])
    moved = sum(a["rel"] != b["rel"] for a, b in zip(off, base))
    assert moved > 50 and err(off) < err(base)
    assert [a["delta"] for a in off] == [b["delta"] for b in base]  # the texture stays the frame's


def test_top_k_blends_close_matches_only():
    engine = trained(400)
    data = from_engine(engine)
    algo = algorithms.create("dancer", {"top_k": 3, "top_k_ratio": 1.5})
    algo.set_data(engine.index)
    algo.set_training(data)
    costs = np.full(engine.index.n, 50.0)
    costs[100], costs[300] = 1.0, 1.2  # two distinct regions match about equally
    i = algo.choose(0.0, costs, np.ones(engine.index.n))
    assert i == 100
    values = np.concatenate([data.rel[i], [0.01, 0.0, 0.0]])
    out = algo.output(0.0, values, np.zeros(6, dtype=bool), True)
    want = blend_goals(data.rel[[100, 300]], np.array([1.0, 1 / 1.2]))
    assert out[:3] == pytest.approx(want) and out[3:] == pytest.approx(values[3:])
    costs[300] = 2.0  # the best is clearly better: its goal alone
    algo.reset()
    algo.choose(0.0, costs, np.ones(engine.index.n))
    assert algo.output(0.0, values, np.zeros(6, dtype=bool), True) is values


def test_bad_options_are_named():
    with pytest.raises(AlgorithmError, match="top_k"):
        algorithms.create("dancer", {"top_k": 0})
    with pytest.raises(AlgorithmError, match="confidence_full"):
        algorithms.create("dancer", {"confidence_from": 5.0, "confidence_full": 4.0})
    with pytest.raises(AlgorithmError, match="confidence_quantile"):
        algorithms.create("dancer", {"confidence_quantile": 1.5})


def test_window_costs_in_chunks_are_the_costs_of_each_query(monkeypatch):
    from services.matcher import confidence

    index = DataIndex(["a", "b"], [150, 120])
    X = np.random.default_rng(3).normal(size=(270, 4))
    queries = np.array([39, 60, 149, 189, 269])
    whole = window_costs(X, index, 40, queries)
    monkeypatch.setattr(confidence, "_CHUNK_VALUES", 2 * 40 * 270)  # two queries a chunk: three chunks
    chunked = window_costs(X, index, 40, queries)
    assert np.array_equal(np.isinf(chunked), np.isinf(whole))
    ok = np.isfinite(whole)
    assert ok.sum() == 5 * (270 - 2 * 39) and np.allclose(chunked[ok], whole[ok], rtol=1e-12, atol=1e-9)
    j = 100
    brute = sum(np.sum((X[60 - w] - X[j - w]) ** 2) for w in range(40))
    assert chunked[1, j] == pytest.approx(brute, rel=1e-9)
