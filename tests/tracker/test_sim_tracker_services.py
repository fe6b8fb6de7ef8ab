"""The simulated trackers alone on Zenoh: served in this process (``run_served``), but for the two tests of the
processes themselves (a bad option's exit, two trackers linked by ``--connect``)."""
import math
import time

import pytest

from support import Collector, wait_for, wait_status

pytestmark = pytest.mark.slow  # spawns processes, runs trackers for seconds


def run_walker(run_served, buses, *extra):
    proc, endpoint = run_served("tracker", "--source", "sim-walker", "--entity", "person", *extra)
    bus = buses([endpoint])
    poses = Collector()
    bus.subscribe("pose", poses, "person")
    return proc, bus, poses


def test_walker_is_deterministic_for_a_seed(run_served, buses):
    _, _, a = run_walker(run_served, buses, "--seed", "3")
    _, _, b = run_walker(run_served, buses, "--seed", "3")
    _, _, c = run_walker(run_served, buses, "--seed", "4")
    # a subscriber joins some way into its walk (a second or more on a loaded machine): take 4 s of each and
    # align the two on the first pose both saw
    first_a = a.wait(160, timeout=15)
    first_b = b.wait(160, timeout=15)
    c.wait(5)
    xy = lambda m: (round(m["x"], 9), round(m["y"], 9), round(m["theta"], 9))  # noqa: E731
    seq_a = [xy(m) for m in first_a]
    seq_b = [xy(m) for m in first_b]
    if seq_b[0] in seq_a:
        start = seq_a.index(seq_b[0])
        assert seq_a[start:start + 20] == seq_b[:20]
    else:
        start = seq_b.index(seq_a[0])  # ValueError: the walks share no pose
        assert seq_b[start:start + 20] == seq_a[:20]
    assert xy(c.messages[0]) not in seq_a


def test_walker_stays_in_the_arena_and_walks_at_human_speeds(run_served, buses):
    _, bus, poses = run_walker(run_served, buses, "--seed", "1", "--rate", "40")
    msgs = poses.wait(80)
    assert all(abs(m["x"]) <= 3 and abs(m["y"]) <= 3 for m in msgs)
    steps = [math.hypot(b["x"] - a["x"], b["y"] - a["y"]) * 40 for a, b in zip(msgs, msgs[1:])]
    assert max(steps) <= 1.2 + 1e-6


def test_walker_scripted_path(run_served, buses, tmp_path):
    path = tmp_path / "path.csv"
    path.write_text("t,x,y\n0,0,0\n1,1,0\n2,1,1\n")
    _, bus, poses = run_walker(run_served, buses, "--path", str(path))
    # the path takes 2 s from whenever the walker started: wait for it to arrive at its end, and hold there
    at_end = lambda m: m["x"] == pytest.approx(1.0) and m["y"] == pytest.approx(1.0)  # noqa: E731
    poses.wait(10, timeout=10, where=at_end)
    msgs = poses.messages
    assert all(-1e-9 <= m["x"] <= 1 + 1e-9 and -1e-9 <= m["y"] <= 1 + 1e-9 for m in msgs)
    arrived = next(i for i, m in enumerate(msgs) if at_end(m))
    assert all(at_end(m) for m in msgs[arrived:])  # and stays there


def test_demonstrator_waits_for_its_leader_then_follows_within_the_create_limits(run_served, buses):
    proc, endpoint = run_served("tracker", "--source", "sim-demonstrator", "--style", "happy",
                                "--entity", "broom", "--leader", "person", "--seed", "2")
    bus = buses([endpoint])
    broom = Collector()
    bus.subscribe("pose", broom, "broom")
    status = wait_status(bus, "tracker", "broom")
    wait_for(lambda: wait_status(bus, "tracker", "broom")["waiting"] > 5, 5, "the teacher waiting")
    assert broom.messages == [] and status["steps"] == 0
    person = bus.publisher("pose", "person")
    for i in range(60):
        person.put({"t": time.time(), "x": 0.02 * i, "y": 0.0, "theta": 0.0})
        time.sleep(0.025)  # the leader walks at 0.8 m/s in real time: this is the input, not a wait
    msgs = broom.wait(20)
    for a, b in zip(msgs, msgs[1:]):
        dt = 1 / 40
        heading = a["theta"]
        dx, dy = b["x"] - a["x"], b["y"] - a["y"]
        sideways = -math.sin(heading) * dx + math.cos(heading) * dy
        assert abs(sideways) < 0.003  # a differential drive moves along arcs, never sideways
        assert math.hypot(dx, dy) / dt <= 0.5 + 1e-6


def test_unknown_style_is_named(spawn):
    proc = spawn("run", "tracker", "--source", "sim-demonstrator", "--style", "grumpy")
    assert proc.wait(20) == 2
    assert "'style'" in proc.output() and "polite" in proc.output()


def test_puppet_dances_and_the_dance_teacher_reacts(spawn, buses):
    _, puppet_ep = spawn.service("tracker", "--source", "sim-puppet", "--entity", "cat", "--seed", "5")
    _, teacher_ep = spawn.service("tracker", "--source", "sim-demonstrator", "--features", "joints", "--style",
                                  "mirror", "--entity", "dog", "--leader", "cat", "--connect", puppet_ep)
    bus = buses([puppet_ep, teacher_ep])
    cat, dog = Collector(), Collector()
    bus.subscribe("joints", cat, "cat")
    bus.subscribe("joints", dog, "dog")
    cats = cat.wait(40)
    dogs = dog.wait(40)
    names = ["head_tilt", "body_roll", "body_pan", "body_tilt"]
    assert cats[0]["name"] == names and dogs[0]["name"] == names
    assert all(abs(p) <= 1.0 + 1e-9 for m in cats + dogs for p in m["position"])
    moved = max(abs(p) for m in dogs for p in m["position"])
    assert moved > 0.05  # the teacher moves because the puppet does
