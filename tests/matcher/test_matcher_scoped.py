"""Two robots' matchers in one session (docs/WIRE.md §10.1), served in this process on real Zenoh peers: an
approve or a reset addressed to robot1 (``ui/event/robot1``) leaves robot2's training and weights, in memory
and on disk, bit-identical; the same press on the session-wide key reaches both."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from common.config import parse
from matcher_synth import RATE, planar_demo
from services.matcher.datasets import DatasetStore
from services.matcher.engine import MatcherConfig, MatcherEngine
from services.matcher.service import MatcherOptions, MatcherService
from support import wait_for, wait_status

ROBOTS = ("robot1", "robot2")


def recorded(folder: Path, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A 15 s planar demonstration recorded into ``folder`` as the matcher stores it; its leader and follower."""
    engine = MatcherEngine(MatcherConfig(leader="person"), DatasetStore(folder))
    t, lead, fol = planar_demo(600, seed=seed)
    engine.start_recording(t[0])
    for k in range(len(t)):
        engine.record_tick(t[k], tuple(lead[k]), tuple(fol[k]))
    engine.commit_recording(t[-1] + 1 / RATE)
    return lead, fol


def training(service: MatcherService) -> tuple:
    """Everything a robot has learnt, as bytes: each dataset's frames and weights, the live reinforcement
    weights, and every file of its data folder."""
    with service._lock:
        engine = service.engine
        memory = [(d.name, d.t.tobytes(), d.leader.tobytes(), d.follower.tobytes(),
                   None if d.weights is None else d.weights.tobytes()) for d in engine.datasets]
        inv = engine.reinforcement.inv_weights.tobytes()
    root = service.store.dir
    files = {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}
    return memory, inv, files


@pytest.fixture
def session(serve, buses, tmp_path):
    demos, services = {}, {}
    for k, robot in enumerate(ROBOTS):
        data = tmp_path / robot
        demos[robot] = recorded(data, seed=k)
        services[robot] = MatcherService(parse(MatcherOptions, ["--robot", robot, "--leader", "person",
                                                                "--data-dir", str(data)]))
    served = [serve(s) for s in services.values()]
    bus = buses([s.endpoint for s in served])
    for robot in ROBOTS:
        assert wait_status(bus, "matcher", robot)["datasets"] == 1
    return bus, services, demos


def play_a_second(bus, demos) -> None:
    """Both robots play 1.2 s of their own demonstration live, so that a press has frames to reinforce."""
    mode, person = bus.publisher("mode"), bus.publisher("pose", "person")
    robots = {r: bus.publisher("pose", r) for r in ROBOTS}
    wait_for(lambda: mode.matched and person.matched and all(p.matched for p in robots.values()), 5,
             "the matchers subscribed")
    mode.put({"t": time.time(), "mode": "play"})
    for robot in ROBOTS:
        wait_for(lambda: wait_status(bus, "matcher", robot)["mode"] == "play", 5, f"{robot} in play")
    lead, _ = demos["robot1"]
    start = time.monotonic()
    for k in range(200, 248):
        now = time.time()
        person.put({"t": now, "x": lead[k, 0], "y": lead[k, 1], "theta": lead[k, 2]})
        for robot, pub in robots.items():
            fol = demos[robot][1]
            pub.put({"t": now, "x": fol[k, 0], "y": fol[k, 1], "theta": fol[k, 2]})
        time.sleep(max(0.0, start + (k - 199) / RATE - time.monotonic()))
    for robot in ROBOTS:
        wait_for(lambda: wait_status(bus, "matcher", robot)["counts"]["targets"] > 20, 5, f"{robot} playing")


def weighted(service: MatcherService) -> bool:
    with service._lock:
        return bool(np.any(service.engine.reinforcement.inv_weights != 1.0))


def test_an_approve_for_robot1_never_reinforces_robot2(session):
    bus, services, demos = session
    play_a_second(bus, demos)
    before = {r: training(s) for r, s in services.items()}
    scoped, everyone = bus.publisher("ui/event", "robot1"), bus.publisher("ui/event")
    wait_for(lambda: scoped.matched and everyone.matched, 5, "the matchers subscribed to ui/event")
    scoped.put({"t": time.time(), "event": "approve"})
    wait_for(lambda: weighted(services["robot1"]), 5, "robot1 reinforced")
    assert training(services["robot1"]) != before["robot1"]  # its weights, in memory and on disk
    assert training(services["robot2"]) == before["robot2"]
    # the session-wide key still addresses every robot: the same press reinforces robot2 too
    everyone.put({"t": time.time(), "event": "approve"})
    wait_for(lambda: weighted(services["robot2"]), 5, "robot2 reinforced by the session-wide approve")


def test_a_reset_for_robot1_forgets_only_robot1(session):
    bus, services, demos = session
    before = training(services["robot2"])
    scoped = bus.publisher("ui/event", "robot1")
    wait_for(lambda: scoped.matched, 5, "robot1's matcher subscribed to ui/event/robot1")
    scoped.put({"t": time.time(), "event": "reset"})
    wait_for(lambda: wait_status(bus, "matcher", "robot1")["datasets"] == 0, 5, "robot1 reset")
    assert wait_status(bus, "matcher", "robot2")["datasets"] == 1
    assert training(services["robot2"]) == before
