"""`sbd bench style`: the demo's record and play on simulated time — reproducible, and it tells styles apart."""
from __future__ import annotations

import json
import math

import pytest

import numpy as np

from sbd.bench.style import (PLAY_SEED_OFFSET, RATE, ROBOT_START, Walk, action_score, goals, main, parse_seeds,
                             perform, play, record, run_style, score)


def last_json(capsys) -> dict:
    """The JSON object a bench prints as its last line."""
    return json.loads(capsys.readouterr().out.strip().splitlines()[-1])


@pytest.mark.slow  # runs a bench
def test_the_bench_prints_its_table_goals_and_reproducible_figures(capsys):
    argv = ["--style", "happy", "--seeds", "1", "--record-s", "20", "--play-s", "20", "--json"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "baseline: pursuit" in text and "blend 'correction'" in text and "happy" in text
    assert "  goal: dancer beats random-patches and pursuit on 1 of 1 single walks (>= 1; the teacher itself: 1): ok" \
        in text
    first = json.loads(text.strip().splitlines()[-1])
    assert {"record_s", "seeds", "walks_won", "walks", "seeds_4of4", "mean"} <= set(first)
    assert first["record_s"] == 20 and first["seeds"] == [1] and first["walks"] == 1 and first["walks_won"] == 1
    assert first["seeds_4of4"] is None  # one style: no confusion table
    mean = first["mean"]["happy"]
    assert set(mean) == {"dancer", "master", "random-patches", "pursuit", "teacher"}
    assert first["teacher"]["walks_won"] == 1 and first["teacher"]["seeds_4of4"] is None
    assert all(math.isfinite(v) and v > 0 for v in mean.values())
    # happy circles and wiggles: the matcher's generation is far closer to it than following at 1 m
    assert mean["dancer"] < mean["pursuit"] and mean["dancer"] < mean["random-patches"]
    acts = first["actions"]  # dancer's discrete actions, scored as sbd demo scores them
    assert acts["hits"] <= min(acts["generated"], acts["expected"]) and "dancer's actions" in text
    assert main(argv) == 0  # same seeds, same figures: nothing depends on wall time
    assert last_json(capsys) == first


def test_seed_ranges_and_lists_parse_and_bad_ones_are_named():
    assert parse_seeds("11-30") == list(range(11, 31))
    assert parse_seeds("1, 2,5-7") == [1, 2, 5, 6, 7]
    assert parse_seeds("4") == [4]
    for bad, says in (("3-1", "'3-1'"), ("1,x", "'x'"), ("1-3,2", "2 given twice"), ("", "no seed"),
                      ("-2", "'-2'")):
        with pytest.raises(ValueError, match=says):
            parse_seeds(bad)


@pytest.mark.slow  # runs a bench
def test_goals_count_walks_and_seeds_and_a_miss_fails_the_bench(capsys):
    met = {"walks": 80, "walks_won": 76, "seeds": list(range(11, 31)), "seeds_4of4": 18}
    assert [ok for _, ok in goals(met)] == [True, True]
    assert [ok for _, ok in goals({**met, "walks_won": 75, "seeds_4of4": 17})] == [False, False]
    assert len(goals({**met, "seeds_4of4": None})) == 1  # one style: only the walks count
    # 2 s of polite (following at about 1.2 m) against pursuit (following at 1 m) on a 2 s walk: too little to
    # win; the bench says FAIL and exits 1
    rc = main(["--style", "polite", "--seeds", "1", "--record-s", "2", "--play-s", "2", "--json"])
    out = last_json(capsys)
    assert rc == 1 and out["walks_won"] == 0 and len(out["goals_failed"]) == 1


@pytest.mark.slow  # runs a bench
def test_a_generation_is_closer_to_its_own_style_than_to_another():
    scores, happy_demo, happy_gen = run_style("happy", 2, 30, 30, algorithms=("dancer",))
    stalker_demo = record("stalker", 2, 30)
    assert score(happy_demo, happy_gen) == scores["dancer"]
    assert score(happy_demo, happy_gen) < score(stalker_demo, happy_gen)


@pytest.mark.slow  # runs a bench
def test_the_seed_blend_and_an_inexact_body_run_too():
    from sbd.bench.blend import BenchConfig, bench_profile

    average = bench_profile(BenchConfig(blend="average"))
    assert average.blend == "average" and average.deadband_m < 1.0
    walk = play(None, 7, 5, "pursuit", profile=average, wheel_error=0.05)
    assert walk.leader.shape == walk.follower.shape == (200, 3)
    exact = play(None, 7, 5, "pursuit", profile=average)
    assert not (walk.follower == exact.follower).all()  # the wheel error changed the path


@pytest.mark.slow  # runs a bench
def test_a_profile_file_is_used_and_a_bad_one_is_named(tmp_path, capsys):
    import pytest

    from bodies import body_path

    own = tmp_path / "no_look.toml"
    own.write_text(body_path("create").read_text() + "\n[kinematics]\nlook_gain = 0.0\n")
    args = ["--style", "polite", "--seeds", "3", "--record-s", "15", "--play-s", "15", "--json"]
    main([*args, "--profile", str(own)])
    without_look = last_json(capsys)["mean"]["polite"]["dancer"]
    main(args)
    assert last_json(capsys)["mean"]["polite"]["dancer"] != without_look
    bad = tmp_path / "bad.toml"
    bad.write_text(body_path("create").read_text() + "\n[kinematics]\nlook_gain = -1\n")
    with pytest.raises(SystemExit) as exc:
        main(["--profile", str(bad)])
    assert exc.value.code == 2 and "look_gain" in capsys.readouterr().err


def test_actions_are_scored_against_the_situations_of_the_walk():
    # the person stands 3 s, walks 3 s at 1 m/s, stands 3 s: burglar says "sad" when the person stops
    speed = np.concatenate([np.zeros(120), np.ones(120), np.zeros(120)])
    x = np.cumsum(speed) / RATE
    leader = np.stack([x, np.zeros_like(x), np.zeros_like(x)], axis=1)
    on_time = action_score("burglar", Walk(leader, leader, [(260, "sad")]))
    assert on_time == {"precision": 1.0, "recall": 1.0, "hits": 1, "generated": 1, "expected": 1}
    late = action_score("burglar", Walk(leader, leader, [(340, "sad"), (260, "happy")]))
    assert late["hits"] == 0 and late["precision"] == 0.0 and late["recall"] == 0.0


def test_the_ceiling_is_the_demonstrations_teacher_on_the_play_walk_from_the_robots_start():
    demo, again = record("stalker", 4, 5), perform("stalker", 4, 5)
    played = play(None, 4 + PLAY_SEED_OFFSET, 5, "pursuit")
    assert (again.leader == played.leader).all()  # the person of the play walk
    assert not np.allclose(again.leader, demo.leader)
    first = again.follower[0]  # where the robot starts, one step on at most
    assert math.dist(first[:2], ROBOT_START[:2]) < 0.05
    # the same teacher: the same style parameters, acting on what it sees; its own demonstration walk again
    # (from its own start) is reproduced exactly
    assert (record("stalker", 4, 5).follower == demo.follower).all()


def test_goals_say_what_the_teacher_itself_reaches():
    result = {"walks": 80, "walks_won": 71, "seeds": list(range(11, 31)), "seeds_4of4": 10,
              "teacher": {"walks_won": 76, "seeds_4of4": 13}}
    texts = [what for what, _ in goals(result)]
    assert "71 of 80 single walks (>= 76; the teacher itself: 76)" in texts[0]
    assert "10 of 20 seeds (>= 18; the teacher itself: 13)" in texts[1]
