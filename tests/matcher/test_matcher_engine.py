from __future__ import annotations

import math

import numpy as np
import pytest

from common import messages
from matcher_synth import FOLLOWER_JOINTS, LEADER_JOINTS, RATE, joints_demo, joints_state, planar_demo
from services.matcher.datasets import DatasetError, DatasetStore
from services.matcher.engine import EngineError, MatcherConfig, MatcherEngine
from services.matcher.features import FeatureError

DT = 1.0 / RATE
NOW = 1_700_000_000.0


def _record_planar(engine: MatcherEngine, n: int = 1200, seed: int = 0, actions: dict | None = None,
                   t0: float = NOW):
    t, lead, fol = planar_demo(n, seed=seed, t0=t0)
    engine.start_recording(t[0])
    for k in range(n):
        engine.record_tick(t[k], tuple(lead[k]), tuple(fol[k]), (actions or {}).get(k, ()))
    return engine.commit_recording(t[-1] + DT), t, lead, fol


def _play(engine: MatcherEngine, lead, fol, frames, t0: float):
    out, acts = [], []
    for j, k in enumerate(frames):
        tg = engine.play_tick(t0 + j * DT, tuple(lead[k]), tuple(fol[k]))
        out.append(tg)
        acts.extend((k, a) for a in engine.pop_actions())
    return out, acts


def test_replaying_a_stretch_gives_targets_from_that_stretch():
    engine = MatcherEngine(MatcherConfig(leader="person"))
    name, t, lead, fol = _record_planar(engine)
    engine.start_play(NOW + 100)
    stretch = range(400, 700)
    targets, _ = _play(engine, lead, fol, stretch, NOW + 100)
    assert all(tg is not None for tg in targets)
    for tg in targets:
        messages.validate("target", dict(tg))  # a valid wire payload
    frames = np.array([tg["frame"] for tg in targets])
    assert np.all((frames >= 400) & (frames < 700)) or np.mean((frames >= 400) & (frames < 700)) > 0.9
    settled = frames[60:] - np.arange(460, 700)
    assert np.all(settled == 0)  # once the window is full of the stretch: exactly the frame being replayed
    tg = targets[-1]
    i = tg["frame"]
    assert tg["kind"] == "planar" and tg["leader"] == "person" and tg["dataset"] == name
    assert tg["cost"] == pytest.approx(0.0, abs=1e-9)
    # rel: the follower in the leader's frame at i; delta: the follower's motion i -> i+1 in its own frame
    L, F, F1 = lead[i], fol[i], fol[i + 1]
    c, s = math.cos(L[2]), math.sin(L[2])
    assert tg["rel"][:2] == pytest.approx([c * (F[0] - L[0]) + s * (F[1] - L[1]),
                                           -s * (F[0] - L[0]) + c * (F[1] - L[1])])
    assert tg["rel"][:2] == pytest.approx([-0.8, 0.5], abs=1e-9)  # the style: behind-left
    c, s = math.cos(F[2]), math.sin(F[2])
    assert tg["delta"] == pytest.approx([c * (F1[0] - F[0]) + s * (F1[1] - F[1]),
                                         -s * (F1[0] - F[0]) + c * (F1[1] - F[1]), F1[2] - F[2]])
    assert tg["dt"] == pytest.approx(DT, abs=1e-6)  # recorded times near 1.7e9 s: float resolution 2e-7
    st = engine.status(NOW + 200)
    assert st["datasets"] == 1 and st["frames"] == 1200 and st["match"]["dataset"] == name
    assert st["match"]["frame"] == 699 and st["seconds"] == pytest.approx(1199 * DT)


def test_actions_are_emitted_once_per_pass():
    engine = MatcherEngine(MatcherConfig())
    _, t, lead, fol = _record_planar(engine, actions={500: ["happy"], 600: ["sad", "happy"]})
    engine.start_play(NOW + 100)
    _, acts = _play(engine, lead, fol, range(400, 700), NOW + 100)
    assert acts == [(499, "happy"), (599, "sad"), (599, "happy")]  # with the frame before (target i, action i+1)
    # a second pass over the same stretch emits them again, once each
    _, acts2 = _play(engine, lead, fol, range(450, 650), NOW + 100 + 300 * DT)
    assert acts2 == [(499, "happy"), (599, "sad"), (599, "happy")]
    # standing still on the action frame does not repeat it every tick
    engine.start_play(NOW + 500)
    _, acts3 = _play(engine, lead, fol, list(range(460, 499)) + [499] * 80, NOW + 500)
    assert [a for _, a in acts3].count("happy") <= 1


def test_joints_targets_and_status():
    engine = MatcherEngine(MatcherConfig(features="joints"))
    t, lead, fol = joints_demo(800, seed=2)
    engine.start_recording(t[0])
    for k in range(800):
        engine.record_tick(t[k], joints_state(LEADER_JOINTS, lead[k]), joints_state(FOLLOWER_JOINTS, fol[k]))
    name = engine.commit_recording()
    engine.start_play(0.0)
    for j, k in enumerate(range(300, 420)):
        tg = engine.play_tick(j * DT, joints_state(LEADER_JOINTS, lead[k]), joints_state(FOLLOWER_JOINTS, fol[k]))
    messages.validate("target", dict(tg))
    assert tg["kind"] == "joints" and tg["name"] == FOLLOWER_JOINTS and tg["dataset"] == name
    i = tg["frame"]
    assert i == 419
    assert tg["position"] == pytest.approx(list(fol[i]))
    assert tg["delta"] == pytest.approx(list(fol[i + 1] - fol[i]))
    with pytest.raises(FeatureError, match="follower"):
        engine.play_tick(200 * DT, joints_state(LEADER_JOINTS, lead[0]), {"name": ["x"], "position": [0.0]})


def test_no_data_no_target_and_bad_calls():
    engine = MatcherEngine()
    engine.start_play(0.0)
    assert engine.play_tick(0.0, (0, 0, 0), (1, 0, 0)) is None
    with pytest.raises(EngineError, match="record_tick"):
        engine.record_tick(0.0, (0, 0, 0), (0, 0, 0))
    engine.start_recording(1.0)
    with pytest.raises(DatasetError, match="leader"):
        engine.record_tick(1.0, (0, 0), (0, 0, 0))
    engine.record_tick(1.0, (0, 0, 0), (0, 0, 0))
    with pytest.raises(DatasetError, match="t"):
        engine.record_tick(1.0, (0, 0, 0), (0, 0, 0))
    assert engine.commit_recording() is not None
    assert engine.commit_recording() is None
    assert engine.play_tick(2.0, (0, 0, 0), (1, 0, 0)) is None  # one frame: nothing with a successor


def test_store_backed_engine_reloads_weights_and_swaps_keep_them(tmp_path):
    store = DatasetStore(tmp_path)
    engine = MatcherEngine(MatcherConfig(), store)
    assert engine.load_from_store(NOW) == []
    name, t, lead, fol = _record_planar(engine, n=600)
    assert store.list() == [name]
    engine.start_play(NOW + 100)
    _play(engine, lead, fol, range(200, 300), NOW + 100)
    assert engine.approve(NOW + 100 + 99 * DT) == [name]
    w = store.load(name).weights
    assert w is not None and np.count_nonzero(w != 1.0) == 40
    for alg in ("master", "random-patches", "dancer"):
        engine.swap(alg)
        assert engine.status()["algorithm"] == alg and engine.status()["frames"] == 600
        np.testing.assert_array_equal(engine.reinforcement.weights_of(name), w)
        tg = engine.play_tick(NOW + 100 + 100 * DT, tuple(lead[300]), tuple(fol[300]))
        assert tg is not None
    engine.undo(NOW + 105)
    assert np.all(store.load(name).weights == 1.0)
    # a fresh engine on the same store finds the dataset and its weights
    assert engine.approve(NOW + 105) == []  # nothing was played during the last second
    fresh = MatcherEngine(MatcherConfig(), store)
    fresh.load_from_store(NOW + 200)
    assert fresh.status()["datasets"] == 1
    np.testing.assert_array_equal(fresh.reinforcement.weights, engine.reinforcement.weights)
    # reset moves it aside; restore brings it back into the training data
    folder = fresh.reset(NOW + 300)
    assert fresh.status()["datasets"] == 0 and store.list() == []
    fresh.restore(name, folder)
    assert fresh.status()["datasets"] == 1
    exported = fresh.export(name)
    new = fresh.import_(exported, NOW + 400)
    assert new != name and fresh.status()["datasets"] == 2
    fresh.remove(new, NOW + 500)
    assert fresh.status()["datasets"] == 1 and store.list() == [name]


def test_crashed_recording_is_recovered_at_start_up(tmp_path):
    store = DatasetStore(tmp_path)
    engine = MatcherEngine(MatcherConfig(), store)
    t, lead, fol = planar_demo(300)
    engine.start_recording(t[0])
    for k in range(300):
        engine.record_tick(t[k], tuple(lead[k]), tuple(fol[k]))
    engine.flush()  # the process dies here: no commit
    fresh = MatcherEngine(MatcherConfig(), store)
    reports = fresh.load_from_store(NOW)
    assert fresh.status()["datasets"] == 1 and fresh.status()["frames"] == 300
    assert any(r.complete for r in reports)


def _raw_values(lead, fol, i):
    L, F, F1 = lead[i], fol[i], fol[i + 1]
    c, s = math.cos(L[2]), math.sin(L[2])
    rel = [c * (F[0] - L[0]) + s * (F[1] - L[1]), -s * (F[0] - L[0]) + c * (F[1] - L[1]), F[2] - L[2]]
    c, s = math.cos(F[2]), math.sin(F[2])
    delta = [c * (F1[0] - F[0]) + s * (F1[1] - F[1]), -s * (F1[0] - F[0]) + c * (F1[1] - F[1]), F1[2] - F[2]]
    return np.array(rel + delta)


def test_long_gap_restarts_the_live_window():
    engine = MatcherEngine(MatcherConfig())
    _, t, lead, fol = _record_planar(engine, n=600)
    engine.start_play(0.0)
    _play(engine, lead, fol, range(100, 200), 0.0)
    assert engine.status()["live_frames"] == engine.config.window == 20  # planar: 0.5 s at 40 Hz
    engine.play_tick(100.0, tuple(lead[300]), tuple(fol[300]))  # 97 s later
    assert engine.status()["live_frames"] == 1


def test_master_output_is_exponentially_smoothed():
    engine = MatcherEngine(MatcherConfig(algorithm="master"))
    _, t, lead, fol = _record_planar(engine, n=600)
    engine.start_play(0.0)
    targets, _ = _play(engine, lead, fol, list(range(100, 160)) + list(range(400, 460)), 0.0)
    alpha = engine.algorithm.config.output_alpha
    y = None
    for tg in targets:
        x = _raw_values(lead, fol, tg["frame"])
        y = x if y is None else y + alpha * (x - y)
        assert np.concatenate([tg["rel"], tg["delta"]]) == pytest.approx(y, abs=1e-9)
    after_jump = targets[62]  # the live input jumped at tick 60: the output lags behind the raw frame
    assert not np.allclose(_raw_values(lead, fol, after_jump["frame"]),
                           np.concatenate([after_jump["rel"], after_jump["delta"]]), atol=1e-3)


def test_group_weights_renormalise():
    engine = MatcherEngine(MatcherConfig())
    _, t, lead, fol = _record_planar(engine, n=400)
    before = engine.normaliser.scale.copy()
    engine.set_group_weights({"look": 0.0, "leader_motion": 2.0})
    after = engine.normaliser.scale
    assert np.all(after[8:] == 0.0) and np.allclose(after[2:4], 2 * before[2:4])
    with pytest.raises(FeatureError, match="group_weights"):
        engine.set_group_weights({"nope": 1.0})


def test_a_hold_on_the_same_frame_is_not_a_patch_switch():
    from services.matcher import algorithms

    class Scripted(algorithms.MatcherAlgorithm):
        """Chooses the frames it is given, in order (a plug-in, as a lab would write one)."""
        script = [100, 101, 101, 101, 102, 400, 401, 300]

        def reset(self) -> None:
            self.k = 0

        def choose(self, now, costs, inv_weights):
            i = self.script[min(self.k, len(self.script) - 1)]
            self.k += 1
            return i

    algorithms.register("scripted", Scripted)
    try:
        engine = MatcherEngine(MatcherConfig(algorithm="scripted"))
        _, t, lead, fol = _record_planar(engine)
        engine.start_play(NOW + 100)
        targets, _ = _play(engine, lead, fol, range(8), NOW + 100)
        assert [tg["frame"] for tg in targets] == Scripted.script
        status = engine.status(NOW + 100 + 7 * DT)
        assert (status["holds"], status["patch_switches"]) == (2, 2)  # 101 twice again; to 400 and to 300
        assert status["match"]["frame"] == 300 and status["match"]["patch_age_s"] == 0.0
    finally:
        algorithms.ALGORITHMS.remove("scripted")


def test_a_target_without_a_match_cost_leaves_cost_out():
    """A frame whose window crosses its dataset's start has no match cost (random-patches jumps to such frames):
    its target leaves ``cost`` out, where a -1 would read as the best match, and is still a valid payload."""
    engine = MatcherEngine(MatcherConfig(leader="person", algorithm="random-patches"))
    _, t, lead, fol = _record_planar(engine, n=100)  # 100 frames, of which the first 39 have no whole window
    engine.start_play(NOW + 100)
    targets, _ = _play(engine, lead, fol, [k % 100 for k in range(1000)], NOW + 100)
    without = [tg for tg in targets if tg is not None and "cost" not in tg]
    assert without and all(tg["frame"] < 39 for tg in without)
    assert all(tg["cost"] >= 0.0 for tg in targets if tg is not None and "cost" in tg)
    for tg in without:
        messages.decode("target", messages.encode("target", tg))


def test_a_mirrored_walk_is_matched_on_the_mirror_image_of_the_recording():
    flip = np.array([1.0, -1.0, -1.0])
    plain, mirror = MatcherEngine(MatcherConfig(mirror=False)), MatcherEngine(MatcherConfig())
    for engine in (plain, mirror):
        name, t, lead, fol = _record_planar(engine)
        engine.start_play(NOW + 100)
    # the same walk seen in a mirror: the follower keeps behind-right instead of behind-left
    got = {e: _play(e, lead * flip, fol * flip, range(400, 700), NOW + 100)[0] for e in (plain, mirror)}
    tg = got[mirror][-1]
    messages.validate("target", dict(tg))
    assert tg["dataset"] == name and tg["mirrored"] is True and tg["frame"] == 699
    assert tg["cost"] == pytest.approx(0.0, abs=1e-9)
    assert tg["rel"][:2] == pytest.approx([-0.8, -0.5], abs=1e-9)  # the style, mirrored: behind-right
    assert "mirrored" not in got[plain][-1] and got[plain][-1]["cost"] > 1.0  # without the image: no good match
    assert mirror.status()["datasets"] == 1 and mirror.status()["frames"] == 1200 and mirror.index.n == 2400
    assert [d["name"] for d in mirror.datasets_info()] == [name]  # the image is searched, never listed or stored
    # an unmirrored walk still finds the recording itself
    tg = _play(mirror, lead, fol, range(400, 700), NOW + 200)[0][-1]
    assert "mirrored" not in tg and tg["frame"] == 699 and tg["rel"][:2] == pytest.approx([-0.8, 0.5], abs=1e-9)


def test_approving_a_mirrored_frame_keeps_its_weight_in_memory_and_stores_nothing(tmp_path):
    flip = np.array([1.0, -1.0, -1.0])
    engine = MatcherEngine(MatcherConfig(mirror=True), DatasetStore(tmp_path))
    name, t, lead, fol = _record_planar(engine)
    engine.start_play(NOW + 100)
    targets, _ = _play(engine, lead * flip, fol * flip, range(400, 700), NOW + 100)
    assert targets[-1]["mirrored"] is True
    assert engine.approve(NOW + 100 + 299 * DT) == [name + "~mirrored"]
    assert np.all(engine.datasets[0].weights is None or engine.datasets[0].weights == 1.0)  # the recording's own
    assert engine.reinforcement.weights.max() == pytest.approx(1.3)                         # the image's, in memory


def test_an_action_and_its_mirror_image_are_one_action():
    engine = MatcherEngine(MatcherConfig())
    _, t, lead, fol = _record_planar(engine, actions={450: ["wave"]})
    engine.start_play(NOW + 100)
    _, acts = _play(engine, lead, fol, range(400, 470), NOW + 100)
    assert [a for _, a in acts] == ["wave"]
    image = 1200 + 449  # the image of frame 449; playing it passes the image of the action frame
    now = NOW + 100 + 70 * DT
    engine._emit_actions(now, None, image)  # the same moment seen in the mirror, within the refractory second
    assert engine.pop_actions() == []
    engine._emit_actions(now + 1.5, None, image)  # a later pass: again
    assert engine.pop_actions() == ["wave"]


def test_the_window_is_half_a_second_on_the_floor_and_seed_001s_second_for_joints_unless_given():
    assert MatcherConfig(features="planar").window == 20
    assert MatcherConfig(features="joints").window == 40
    assert MatcherConfig(features="planar", window_s=1.0).window == 40
    assert MatcherEngine(MatcherConfig(features="joints")).W == 40


def test_actions_are_chosen_on_a_second_of_their_own_while_the_motion_matches_half_a_second():
    pressed = {k: ["wave"] for k in range(150, 1200, 150)}
    half, second = MatcherEngine(MatcherConfig()), MatcherEngine(MatcherConfig(window_s=1.0))
    _, t, lead, fol = _record_planar(half, actions=pressed)
    _record_planar(second, actions=pressed)
    assert (half.W, half.W_actions, half.status()["action_window"]) == (20, 40, 40)
    assert second._actions_by is None and second.status()["action_window"] == 40  # one window: one search
    # another walk than the demonstration: the two windows choose differently, the actions come the same
    play_lead, play_fol = lead[::-1].copy(), fol[::-1].copy()
    for e in (half, second):
        e.start_play(NOW + 100)
    (moved_half, acts_half), (moved_second, acts_second) = (
        _play(e, play_lead, play_fol, range(0, 1200), NOW + 100) for e in (half, second))
    assert acts_half == acts_second and len(acts_half) >= 3
    assert [m["frame"] for m in moved_half] != [m["frame"] for m in moved_second]


def test_no_second_search_without_actions_or_for_the_dance():
    plain = MatcherEngine(MatcherConfig())
    _record_planar(plain)
    assert plain._actions_by is None and plain.status()["action_window"] == plain.W == 20
    assert MatcherEngine(MatcherConfig(features="joints"))._actions_by is None
