"""common.actions: the cues a scripted teacher presses at, and precision/recall of generated actions."""
import numpy as np
import pytest

from common.actions import Cue, CueConfig, CueDetector, cue_events, random_baseline, score

RATE = 40.0


def walk_stop_walk(walk_s=3.0, stand_s=3.0, speed=0.6, laps=2):
    """A person walking ``walk_s`` at ``speed``, standing ``stand_s``, ``laps`` times: times and positions."""
    t, xy, x = [], [], 0.0
    for lap in range(laps):
        for k in range(int(walk_s * RATE)):
            x += speed / RATE
            t.append(len(t) / RATE)
            xy.append((x, 0.0))
        for k in range(int(stand_s * RATE)):
            t.append(len(t) / RATE)
            xy.append((x, 0.0))
    return np.array(t), np.array(xy)


def test_stops_and_starts_fire_once_each_after_the_hold():
    t, xy = walk_stop_walk()
    events = cue_events(t, xy, [Cue("happy", "stops"), Cue("sad", "starts")])
    assert [a for _, a in events] == ["happy", "sad", "happy"]  # the first walk is no start: nothing before it
    stops = [3.0, 9.0]
    for (te, _), ts in zip([e for e in events if e[1] == "happy"], stops):
        assert 0.4 < te - ts < 1.2  # the speed decays (tau 0.3 s), then holds 0.4 s
    start = [e for e in events if e[1] == "sad"][0][0]
    assert 0.4 < start - 6.0 < 1.0


def test_a_stumble_is_no_stop_and_the_refractory_holds():
    t, xy = walk_stop_walk(walk_s=2.0, stand_s=0.2, laps=3)  # 0.2 s pauses: shorter than the hold
    assert cue_events(t, xy, [Cue("happy", "stops")]) == []
    t, xy = walk_stop_walk(walk_s=1.0, stand_s=1.0, laps=4)
    config = CueConfig(refractory_s=5.0)
    fired = [te for te, _ in cue_events(t, xy, [Cue("happy", "stops")], config)]
    assert fired and all(b - a >= 5.0 for a, b in zip(fired, fired[1:])) and len(fired) < 4


def test_bad_cues_and_configs_are_named():
    with pytest.raises(ValueError, match="Cue.when"):
        Cue("happy", "jumps")
    with pytest.raises(ValueError, match="moving_speed"):
        CueConfig(still_speed=0.3, moving_speed=0.2)
    with pytest.raises(ValueError, match="hold_s"):
        CueConfig(hold_s=0)
    assert CueDetector([Cue("a", "stops")]).step(0.0, 0.0, 0.0) == []


def test_score_matches_each_expected_action_once_within_the_tolerance():
    expected = [(10.0, "happy"), (20.0, "happy"), (30.0, "sad")]
    generated = [(10.5, "happy"), (10.7, "happy"), (29.2, "sad"), (30.5, "happy"), (50.0, "sad")]
    s = score(generated, expected, tol_s=1.0)
    # 10.5 takes 10.0; 10.7 finds it taken; 29.2 is 0.8 s from the sad; 30.5 is a happy where a sad was due
    assert (s["hits"], s["generated"], s["expected"]) == (2, 5, 3)
    assert s["precision"] == pytest.approx(2 / 5) and s["recall"] == pytest.approx(2 / 3)
    assert score([], expected)["precision"] is None and score([], expected)["recall"] == 0.0
    assert score(generated, [])["recall"] is None


def test_random_timing_scores_what_chance_gives():
    expected = [(float(t), "happy") for t in range(10, 60, 10)]  # 5 in 60 s
    exact = score(expected, expected)
    assert exact["precision"] == exact["recall"] == 1.0
    base = random_baseline(expected, expected, (0.0, 60.0), tol_s=1.0, draws=400, seed=1)
    # each random press has 5 windows of 2 s in 60 s: about 1/6 of them hit
    assert 0.08 < base["precision"] < 0.25 and 0.08 < base["recall"] < 0.25 and base["generated"] == 5
    assert random_baseline([], expected, (0.0, 60.0), draws=10)["generated"] == 5  # nothing generated: as many
    assert random_baseline(expected, expected, (0.0, 60.0), draws=50, seed=3) == \
        random_baseline(expected, expected, (0.0, 60.0), draws=50, seed=3)
