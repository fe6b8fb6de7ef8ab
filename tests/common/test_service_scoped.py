"""Mode and events scoped to one robot (docs/WIRE.md §10.1): the pure rule of which key wins, then two robots'
services served in this process on real Zenoh peers, each following the session-wide key and its own."""
from __future__ import annotations

import time
from dataclasses import dataclass

from common.config import CommonOptions, option, parse
from common.service import ModeKeys, Service
from support import Collector, wait_for, wait_status

SESSION, SCOPED = "sbd/default/mode", "sbd/default/mode/robot1"


def test_the_newest_change_of_either_key_wins_and_republishes_are_no_news():
    keys = ModeKeys(SESSION, SCOPED, started=0.0)
    heard = lambda key, mode: keys.heard(key, mode, now=5.0)  # noqa: E731 (long joined)
    assert heard(SESSION, "idle")                # first heard: followed
    assert heard(SCOPED, "record")               # the robot's own box: record
    assert not heard(SESSION, "idle")            # the session-wide box republishing idle: no news
    assert not heard(SCOPED, "record")
    assert heard(SESSION, "play")                # the session-wide box changed: it is the newest
    assert not heard(SCOPED, "record")           # the robot's box republishing what it said before
    assert heard(SCOPED, "idle")
    assert heard(SESSION, "idle")                # a change back to a value the robot is in is still news


def test_joining_while_both_keys_are_latched_takes_the_robot_s_own():
    keys = ModeKeys(SESSION, SCOPED, started=10.0, join_s=1.0)
    assert keys.heard(SCOPED, "record", 10.2)
    assert not keys.heard(SESSION, "idle", 10.5)  # heard while joining: older news than the scoped one
    assert keys.heard(SESSION, "play", 10.7)      # but a change of it is news
    late = ModeKeys(SESSION, SCOPED, started=10.0, join_s=1.0)
    assert late.heard(SCOPED, "record", 10.2)
    assert late.heard(SESSION, "idle", 12.0)      # a one-shot session-wide mode, once joined, is news
    unscoped = ModeKeys(SESSION)
    assert unscoped.keys == [SESSION] and unscoped.heard(SESSION, "idle", 0.0)
    assert not unscoped.heard(SESSION, "idle", 0.5)


@dataclass
class RobotOptions(CommonOptions):
    robot: str | None = option(None, "the robot served", id=True)


class RobotProbe(Service):
    """A service of one robot (or of none) that writes down its modes and the events it is given."""

    name = "probe"
    Options = RobotOptions

    def __init__(self, robot: str | None) -> None:
        self.rate_hz = 0.2  # only woken ticks within the test
        super().__init__(parse(RobotOptions, ["--robot", robot] if robot else ["--id", "none"]))
        self.modes: list[str] = []
        self.events = Collector()

    def default_id(self) -> str:
        return self.options.robot

    def setup(self) -> None:
        self.follow_events(self.events)

    def on_mode(self, old: str, new: str) -> None:
        self.modes.append(new)


def test_each_robot_follows_its_own_key_and_the_session_wide_one(serve, buses):
    r1, r2, none = RobotProbe("robot1"), RobotProbe("robot2"), RobotProbe(None)
    served = [serve(p) for p in (r1, r2, none)]
    bus = buses([s.endpoint for s in served])
    for instance in ("robot1", "robot2", "none"):
        wait_status(bus, "probe", instance)
    session, scoped1, scoped2 = bus.publisher("mode"), bus.publisher("mode", "robot1"), bus.publisher("mode", "robot2")
    wait_for(lambda: session.matched and scoped1.matched and scoped2.matched, 5, "the probes subscribed to mode")

    def modes() -> tuple[str, str, str]:
        return tuple(wait_status(bus, "probe", i)["mode"] for i in ("robot1", "robot2", "none"))

    session.put({"t": time.time(), "mode": "idle"})
    scoped1.put({"t": time.time(), "mode": "record"})
    wait_for(lambda: modes() == ("record", "idle", "idle"), 5, "robot1 alone in record")
    scoped2.put({"t": time.time(), "mode": "play"})
    wait_for(lambda: modes() == ("record", "play", "idle"), 5, "robot2 alone in play")
    session.put({"t": time.time(), "mode": "idle"})  # a republish of the session's idle: no news to anyone
    scoped1.put({"t": time.time(), "mode": "record"})
    session.put({"t": time.time(), "mode": "play"})  # a change of the session-wide key reaches every robot
    wait_for(lambda: modes() == ("play", "play", "play"), 5, "everyone in play")
    scoped1.put({"t": time.time(), "mode": "record"})  # robot1's box republishing: no news
    scoped2.put({"t": time.time(), "mode": "idle"})    # robot2's box changed
    wait_for(lambda: modes() == ("play", "idle", "play"), 5, "robot2 back in idle, robot1 still in play")
    assert r1.modes == ["record", "play"] and r2.modes == ["play", "idle"] and none.modes == ["play"]

    events = {p: bus.publisher("ui/event", *scope) for p, scope in (("all", ()), ("r1", ("robot1",)))}
    wait_for(lambda: all(pub.matched for pub in events.values()), 5, "the probes subscribed to ui/event")
    events["r1"].put({"t": time.time(), "event": "approve"})
    r1.events.wait(where=lambda m: m["event"] == "approve")  # two keys, two subscriptions: no order between them
    events["all"].put({"t": time.time(), "event": "reset"})
    for probe in (r1, r2, none):
        probe.events.wait(where=lambda m: m["event"] == "reset")
    assert [m["event"] for m in r1.events.messages] == ["approve", "reset"]
    assert [m["event"] for m in r2.events.messages] == ["reset"]  # robot1's approve never reached robot2
    assert [m["event"] for m in none.events.messages] == ["reset"]


def test_a_robot_s_kinematics_device_and_motions_follow_its_key(serve, buses, tmp_path):
    from services.devices.sim.service import SimCreateOptions, SimCreateService
    from services.kinematics.service import KinematicsOptions, KinematicsService
    from services.motions.service import MotionsOptions, MotionsService

    services = [KinematicsService(parse(KinematicsOptions, ["--robot", "robot2", "--model", "create"])),
                SimCreateService(parse(SimCreateOptions, ["--robot", "robot2"])),
                MotionsService(parse(MotionsOptions, ["--robot", "robot2", "--data-dir", str(tmp_path)]))]
    served = [serve(s) for s in services]
    bus = buses([s.endpoint for s in served])
    names = [(s.name, s.id) for s in services]
    for name, instance in names:
        wait_status(bus, name, instance)
    other, own = bus.publisher("mode", "robot1"), bus.publisher("mode", "robot2")
    wait_for(lambda: own.matched, 5, "subscribed to mode/robot2")
    assert not other.matched  # none of robot2's services listens to robot1's key
    other.put({"t": time.time(), "mode": "record"})
    own.put({"t": time.time(), "mode": "play"})
    wait_for(lambda: all(wait_status(bus, n, i)["mode"] == "play" for n, i in names), 5, "robot2's services in play")
    assert all(s.robot == "robot2" for s in services) and all(s.mode == "play" for s in services)
