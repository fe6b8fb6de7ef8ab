"""The dashboard's bookkeeping alone (pure, time injected): trails, joints, matchers' timeline, services, drags."""
import math

import pytest

from services.dashboard.service import DashboardOptions, parse_http
from services.dashboard.state import DashboardConfig, DashboardState, clean
from common.config import ConfigError, build


def pose(t, x, y, theta=0.0):
    return {"t": t, "x": x, "y": y, "theta": theta}


def test_trails_keep_the_last_five_seconds_at_most_one_point_per_step():
    s = DashboardState(DashboardConfig(trail_s=5.0, trail_step_s=0.04))
    for k in range(400):  # 10 s at 40 Hz
        now = 100.0 + k * 0.025
        s.on_pose("person", pose(now, k * 0.01, 0.0), now)
    snap = s.snapshot(110.0, "idle")
    trail = snap["trails"]["person"]
    assert 100 <= len(trail) <= 126  # 5 s at <= 25 points a second
    assert trail[0][0] >= 105.0 and trail[-1][0] >= 109.975 - 0.04
    live = snap["live"]["poses"]["person"]
    assert live["x"] == pytest.approx(3.99) and live["n"] == 400 and not live["stale"]
    assert s.live(111.5, "play")["poses"]["person"]["stale"]  # 1.5 s without a message
    assert s.snapshot(120.0, "idle")["trails"]["person"] == []  # trimmed when read, too
    assert "person" not in s.live(100.0 + 400 * 0.025 + 301, "idle")["poses"]  # forgotten after forget_s


def test_joint_history_restarts_when_the_joint_names_change():
    s = DashboardState()
    for k in range(10):
        s.on_joints("spine", {"t": k, "name": ["a", "b"], "position": [k * 0.1, -k * 0.1]}, 10.0 + k * 0.1)
    hist = s.snapshot(11.0, "idle")["joint_history"]["spine"]
    assert hist["name"] == ["a", "b"] and len(hist["t"]) == 10 and hist["position"][-1] == [0.9, -0.9]
    s.on_joints("spine", {"t": 11, "name": ["a"], "position": [1.0]}, 11.1)
    hist = s.snapshot(11.2, "idle")["joint_history"]["spine"]
    assert hist == {"name": ["a"], "t": [11.1], "position": [[1.0]]}


def matcher_status(switches, dataset="d1", frame=10, cost=0.25, robot="robot1"):
    return {"id": robot, "robot": robot, "role": "active", "mode": "play", "patch_switches": switches,
            "datasets": 2, "match": {"dataset": dataset, "frame": frame, "cost": cost, "patch_age_s": 0.5},
            "loop": {"tick": {"p50_ms": float("nan")}}}


def test_patch_switches_make_the_timeline_and_a_restart_only_rebases():
    s = DashboardState()
    assert not s.on_matcher_status("robot1", matcher_status(5), 1.0)  # first seen: the baseline
    assert not s.on_matcher_status("robot1", matcher_status(5), 1.5)
    assert s.on_matcher_status("robot1", matcher_status(8, "d2", 42, 0.5), 2.0)
    assert not s.on_matcher_status("robot1", matcher_status(0), 2.5)  # the matcher restarted
    assert s.on_matcher_status("robot1", matcher_status(1, "d1", 7), 3.0)
    st = s.status(3.2)
    assert [(e["t"], e["dataset"], e["frame"], e["count"]) for e in st["timeline"]] == [
        (2.0, "d2", 42, 3), (3.0, "d1", 7, 1)]
    m = st["matchers"]["robot1"]
    assert m["match"]["dataset"] == "d1" and m["answering"] and "loop" not in m
    assert st["robots"] == ["robot1"]
    assert not s.status(5.0)["matchers"]["robot1"]["answering"]  # 2 s without an answer


def test_services_seen_before_and_gone_are_marked_missing():
    s = DashboardState()
    s.on_alive("matcher", "robot1", True, 1.0)
    s.on_alive("tracker", "person", True, 1.0)
    s.on_alive("matcher", "robot1", False, 2.0)
    services = s.status(3.0)["services"]
    assert [(x["service"], x["id"], x["alive"], x["since"]) for x in services] == [
        ("tracker", "person", True, 1.0), ("matcher", "robot1", False, 2.0)]
    s.on_alive("matcher", "robot1", True, 4.0)  # restarted
    assert all(x["alive"] for x in s.status(4.0)["services"])


def test_a_drag_heads_where_it_moves_clamped_inside_the_walls():
    s = DashboardState(DashboardConfig(arena_m=6.0, drag_step_m=0.02))
    s.on_pose("person", pose(0, 0.0, 0.0, theta=1.0), 0.0)
    assert s.drag("person", 0.0, 0.0, 1.0)["theta"] == 1.0  # no motion yet: the last known heading
    assert s.drag("person", 0.005, 0.0, 1.1)["theta"] == 1.0  # jitter below drag_step_m
    assert s.drag("person", 0.0, 0.5, 1.2)["theta"] == pytest.approx(math.pi / 2)
    msg = s.drag("person", -9.0, 0.5, 1.3)
    assert (msg["x"], msg["y"], msg["theta"]) == (-3.0, 0.5, pytest.approx(math.pi))
    assert s.drag("person", -2.0, 2.0, 1.4, theta=0.25)["theta"] == 0.25  # an explicit heading wins
    s.end_drag("person")
    s.on_pose("person", pose(2, -2.0, 2.0, theta=0.3), 2.0)
    assert s.drag("person", -2.0, 2.0, 3.0)["theta"] == 0.3  # a new drag starts from the last pose
    assert s.drag("robot1", 1.0, 1.0, 3.0)["theta"] == 0.0  # never heard of: heading 0


def test_json_cleaning_and_options():
    assert clean({"a": float("nan"), "b": (1.0, float("inf")), 3: "x"}) == {"a": None, "b": [1.0, None], "3": "x"}
    assert parse_http("127.0.0.1:8080") == ("127.0.0.1", 8080)
    assert parse_http("[::1]:0") == ("::1", 0)
    for bad in ("8080", "host:", ":80", "h:70000", "h:x"):
        with pytest.raises(ConfigError, match="'http'"):
            parse_http(bad)
    with pytest.raises(ConfigError, match="'puppets'"):
        build(DashboardOptions, {"puppets": ["person", "Bad Name"]})
    with pytest.raises(ConfigError, match="'arena'"):
        build(DashboardOptions, {"arena": 0.0})
    with pytest.raises(ValueError, match="trail_s"):
        DashboardConfig(trail_s=0)


def test_each_frame_repeats_the_last_second_of_trail_at_the_pose_rate():
    """A page that missed frames (a full SSE queue) fills the gap from the next frame, not with a straight line."""
    s = DashboardState(DashboardConfig(trail_step_s=0.04, trail_sent_s=1.0))
    for k in range(200):  # 5 s at 40 Hz
        now = 100.0 + k * 0.025
        s.on_pose("person", pose(now, k * 0.01, 0.0), now)
    recent = s.live(now, "record")["poses"]["person"]["trail"]
    times = [t for t, _, _ in recent]
    assert times[0] >= now - 1.0 and times[-1] == pytest.approx(now, abs=0.04)
    assert 24 <= len(recent) <= 26 and max(b - a for a, b in zip(times, times[1:])) <= 0.05 + 1e-6


def test_a_stale_entity_fades_out_and_leaves_the_arena_until_heard_again():
    s = DashboardState(DashboardConfig(stale_s=1.0, fade_s=3.0))
    s.on_pose("teacher", pose(0.0, 1.0, 2.0), 100.0)
    fades = [s.live(100.0 + age, "play")["poses"]["teacher"]["fade"] for age in (0.5, 1.0, 2.5, 3.9)]
    assert fades[:2] == [1.0, 1.0] and fades[2] == pytest.approx(0.5) and 0 < fades[3] < 0.05
    assert "teacher" not in s.live(104.1, "play")["poses"]  # faded out: not drawn "stale" for the session
    s.on_pose("teacher", pose(0.0, 1.0, 2.0), 200.0)
    assert s.live(200.0, "play")["poses"]["teacher"]["fade"] == 1.0  # back when heard again


def test_colours_are_fixed_per_entity_distinct_and_the_same_for_every_mode_and_session():
    s = DashboardState()
    names = ["person", "robot1", "robot2", "teacher1", "teacher2", "cat"]
    for k, e in enumerate(names):
        s.on_pose(e, pose(0.0, k, 0.0), 100.0)
    colours = {e: s.live(100.0, "record")["poses"][e]["colour"] for e in names}
    assert len(set(colours.values())) == len(names)  # told apart
    assert {e: s.live(100.5, "play")["poses"][e]["colour"] for e in names} == colours  # record or play alike
    other = DashboardState()  # another session, the entities heard in another order
    assert {e: other.colour(e) for e in reversed(names[:2])} == {e: colours[e] for e in names[:2]}
