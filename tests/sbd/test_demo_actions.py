"""The demo's action report without processes: the style's cues run on the play walk say where the
demonstration's situations recur; each generation's actions are scored there, beside random timing."""
from __future__ import annotations

from sbd import demo
from sbd.demo import DANCE, PLANAR, Run


def walk_and_stop(n_laps: int = 4, rate: float = 40.0, t0: float = 1000.0) -> Run:
    """A person walking 3 s at 0.6 m/s and standing 3 s, ``n_laps`` times, sampled at ``rate``."""
    run, x = Run(), 0.0
    for lap in range(n_laps):
        for k in range(int(6 * rate)):
            x += 0.6 / rate if k < 3 * rate else 0.0
            run.times.append(t0 + len(run.times) / rate)
            run.leader.append((x, 0.0, 0.0))
            run.follower.append((x - 1.0, 0.0, 0.0))
    return run


def test_actions_are_scored_where_the_situation_recurs_beside_random_timing():
    demonstration = Run(actions=[(1.0, "happy"), (7.0, "happy")])
    on_cue, late, pursuit = walk_and_stop(), walk_and_stop(), walk_and_stop()
    # polite says happy when the person stops: at 3, 9, 15, 21 s (+ the detector's lag, under a second)
    stops = [1000.0 + 3 + 6 * k for k in range(4)]
    on_cue.actions = [(t + 0.8, "happy") for t in stops]
    late.actions = [(t + 3.0, "happy") for t in stops[:2]] + [(t + 0.8, "sad") for t in stops[2:]]
    a = demo.action_report("polite", PLANAR, demonstration, {"dancer": on_cue, "master": late, "pursuit": pursuit})
    assert a["cues"] == ["happy when the person stops"] and a["demonstrated"] == 2
    assert a["scores"]["dancer"] == {"precision": 1.0, "recall": 1.0, "hits": 4, "generated": 4, "expected": 4}
    assert a["scores"]["master"]["hits"] == 0  # late, or the wrong action at the right time
    assert "pursuit" not in a["scores"]        # the reference follows; it has no actions to place
    assert a["random"]["precision"] < 0.5 and a["random"]["generated"] == 4
    line = demo.actions_line(a)
    assert "dancer P 1.00 R 1.00 (4 of 4/4)" in line and "random timing P 0." in line


def test_no_action_report_for_the_spines():
    assert demo.action_report("mirror", DANCE, Run(), {"dancer": walk_and_stop(1)}) is None


def test_compare_plays_the_wizard_of_oz_too():
    import argparse

    args = argparse.Namespace(compare=True, session="s")
    d = demo.Demo.__new__(demo.Demo)
    d.args, d.world, d.pairs = args, PLANAR, demo.pairs_for(["polite"], PLANAR)
    assert d.algorithms() == ["dancer", "master", "random-patches", "pursuit", "imitate"]
    d.world = DANCE
    assert d.algorithms() == ["dancer", "master", "random-patches", "imitate"]
    puppet = PLANAR.teacher_spec(d.pairs[0], 3, puppet=True)
    assert puppet.argv[-2:] == ["--robot", "robot1"]  # the wizard puppets the robot it teaches
    assert "--robot" not in PLANAR.teacher_spec(d.pairs[0], 3).argv  # one robot: presses on the session's key
