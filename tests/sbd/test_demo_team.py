"""``sbd demo --robots N`` without processes: its pairs, the graph it starts (each command a valid ``sbd`` line,
each box scoped to its robot, docs/WIRE.md §10.1), and its report's layout on synthetic runs."""
from __future__ import annotations

import argparse
import json

import numpy as np

from sbd import demo, graph, registry
from sbd.demo import PLANAR, Pair, Run, pairs_for, team_report


def test_one_style_is_the_one_robot_demo_and_several_are_side_by_side():
    assert pairs_for(["happy"], PLANAR) == [Pair("robot1", "broom", "box", "happy", y=-1.5)]
    two = pairs_for(["polite", "happy"], PLANAR)
    assert [(p.robot, p.teacher, p.box, p.style, p.suffix, p.scoped) for p in two] == [
        ("robot1", "broom1", "box1", "polite", "1", True), ("robot2", "broom2", "box2", "happy", "2", True)]
    assert two[0].y != two[1].y


def test_the_two_robot_graph_parses_and_each_box_teaches_its_robot_alone(tmp_path):
    specs = []
    for p in pairs_for(["polite", "happy"], PLANAR):
        specs += graph.taught_robot(p.robot, p.teacher, p.box, device_args=PLANAR.device_args(p),
                                    data_dir=tmp_path / p.robot, scoped=p.scoped, suffix=p.suffix)
        specs.append(PLANAR.teacher_spec(p, seed=1))
    names = [s.name for s in specs]
    assert len(set(names)) == len(names) and len({s.alive for s in specs}) == len(specs)
    parsed = {s.name: registry.options_for(s.argv[1], s.argv[2:])[1] for s in specs}
    for k in ("1", "2"):
        robot = f"robot{k}"
        ui, matcher = parsed[f"ui{k}"], parsed[f"matcher{k}"]
        assert (ui.device, ui.robot) == (f"box{k}", robot)
        assert (matcher.robot, matcher.teacher, matcher.data_dir) == (robot, f"broom{k}", str(tmp_path / robot))
        assert parsed[f"robot{k}"].robot == parsed[f"kinematics{k}"].robot == robot
        assert parsed[f"teacher{k}"].entity == f"broom{k}"
    # the one-robot demo's box stays on the session-wide keys
    one = graph.taught_robot("robot1", "broom", "box")
    assert registry.options_for("ui-buttons", one[-1].argv[2:])[1].robot is None


def synthetic_run(offset: float, n: int = 400) -> Run:
    """A leader walking a circle and a follower ``offset`` m behind it, wobbling (a style, 10 s at 40 Hz)."""
    k = np.arange(n)
    a = k / 60.0
    lead = np.stack([1.5 * np.cos(a), 1.5 * np.sin(a), a + np.pi / 2], axis=1)
    fol = lead.copy()
    fol[:, 0] -= offset * np.cos(lead[:, 2]) + 0.05 * np.sin(k / 7.0)
    fol[:, 1] -= offset * np.sin(lead[:, 2])
    run = Run(leader=lead.tolist(), follower=fol.tolist(), latencies=[0.004, 0.006], ticks=n)
    return run


def test_the_report_has_every_robot_s_report_and_its_confusion_row(tmp_path, monkeypatch):
    plotted = []  # the plots are the one-robot demo's (its end-to-end test draws them): only where they go here
    monkeypatch.setattr(demo, "plot", lambda path, *rest: plotted.append(path))
    pairs = pairs_for(["polite", "happy"], PLANAR)
    args = argparse.Namespace(record_s=10.0, play_s=10.0, seed=1)
    near, far = 0.6, 2.0
    demos = {"robot1": synthetic_run(near), "robot2": synthetic_run(far)}
    plays = {"robot1": {"dancer": synthetic_run(near + 0.05), "pursuit": synthetic_run(1.0)},
             "robot2": {"dancer": synthetic_run(far - 0.05), "pursuit": synthetic_run(1.0)}}
    result = team_report(pairs, args, PLANAR, demos, plays, {"robot1": [], "robot2": []}, tmp_path)
    on_disk = json.loads((tmp_path / "report.json").read_text())
    assert set(on_disk) == {"robots"} and set(on_disk["robots"]) == {"robot1", "robot2"}
    one_robot_fields = {"style", "record_s", "play_s", "ticks", "missed_ticks", "latency_ms", "fidelity",
                        "confusion", "demonstration", "generation", "datasets", "seed"}
    for robot, style in (("robot1", "polite"), ("robot2", "happy")):
        r = on_disk["robots"][robot]
        assert one_robot_fields <= set(r) and r["style"] == style and r["robot"] == robot
        assert set(r["confusion"]) == {"robot1", "robot2"} and r["closest_to_own"] and r["beats_pursuit"]
        assert tmp_path / robot / "report.png" in plotted
        assert json.loads((tmp_path / robot / "report.json").read_text()) == r
    assert result == on_disk
    assert "closest to its own demonstration: 2 of 2" in demo.team_summary(result)
