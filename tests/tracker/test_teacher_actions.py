"""The scripted teacher in-process on Zenoh: it presses its style's action when the person's situation comes
(polite: happy when the person stops), on its robot's ui/event/<robot>; in imitate it puppets that robot live,
targets that put it where the teacher is and presses straight to action/<robot> (seed 001's wizard of oz)."""
import math
import time

import pytest

from common.config import parse
from common.geometry import relative
from common.timing import RateLoop
from services.tracker.service import DemonstratorOptions, DemonstratorTracker
from support import Collector, wait_for


def test_the_polite_teacher_says_happy_when_the_person_stops_and_puppets_its_robot_in_imitate(serve, buses):
    teacher = DemonstratorTracker(parse(DemonstratorOptions, ["--source", "sim-demonstrator", "--style", "polite",
                                                              "--entity", "broom", "--robot", "robot1",
                                                              "--seed", "3"]))
    served = serve(teacher)
    bus = buses([served.endpoint])
    events, actions, targets, brooms = Collector(), Collector(), Collector(), Collector()
    bus.subscribe("ui/event", events, "robot1")
    bus.subscribe("action", actions, "robot1")
    bus.subscribe("target", targets, "robot1")
    bus.subscribe("pose", brooms, "broom")
    person, mode = bus.publisher("pose", "person"), bus.publisher("mode", "robot1")
    wait_for(lambda: person.matched, 5, "the teacher subscribed to the person")
    mode.put({"t": time.time(), "mode": "imitate"})
    wait_for(lambda: teacher.mode == "imitate", 5, "imitate followed on mode/robot1")
    loop, x, stopped_at, sent = RateLoop(40.0), 0.0, None, {}
    for k in range(int(3.2 * 40)):  # walk 1.5 s at 0.6 m/s, then stand
        now = loop.wait()
        if k < 60:
            x += 0.6 / 40
        elif stopped_at is None:
            stopped_at = now
        person.put({"t": now, "x": x, "y": 0.0, "theta": 0.0})
        sent[now] = (x, 0.0, 0.0)
    press = events.wait(1, timeout=2)[0]
    assert press["event"] == "action" and press["action"] == "happy"
    assert 0.3 < press["t"] - stopped_at < 1.5  # the person's speed decays, then the stop holds
    assert [m["action"] for m in actions.wait(1)] == ["happy"] and len(events.messages) == 1
    # each target puts the robot where the teacher is, relative to the person, moving as the teacher moved
    by_t = {m["t"]: m for m in brooms.messages}
    checked = 0
    for tgt in targets.messages:
        broom = by_t.get(tgt["t"])  # the teacher's pose of the same tick
        heard = [t for t in sent if t <= tgt["t"]]
        if broom is None or not heard:
            continue
        lead = sent[max(heard)]  # the newest person pose sent; the teacher may have heard one a few ticks older
        assert tgt["kind"] == "planar" and tgt["leader"] == "person" and tgt["dataset"] == "imitate"
        assert tgt["rel"] == pytest.approx(list(relative(lead, (broom["x"], broom["y"], broom["theta"]))),
                                           abs=0.05)  # 3 ticks of the person; a wrong frame is metres off
        assert math.hypot(*tgt["delta"][:2]) <= 0.5 / 40 + 1e-9  # one tick of a Create at most
        checked += 1
    assert checked > 60 and teacher.status()["mirrored"] >= checked


def test_mirror_target_is_the_teacher_in_the_leader_frame_and_its_last_motion():
    from common.geometry import compose
    from services.tracker.sim_demonstrator import mirror_target

    leader, before, after = (1.0, 2.0, 0.5), (0.0, 0.0, 1.0), (0.01, 0.02, 1.05)
    tgt = mirror_target("person", leader, before, after, 0.025, 7, 100.0)
    assert compose(leader, tgt["rel"]) == pytest.approx(after)
    assert compose(before, tgt["delta"]) == pytest.approx(after)
    assert (tgt["leader"], tgt["frame"], tgt["dt"], tgt["t"]) == ("person", 7, 0.025, 100.0)


def test_without_imitate_the_teacher_only_teaches(serve, buses):
    teacher = DemonstratorTracker(parse(DemonstratorOptions, ["--source", "sim-demonstrator", "--style", "happy"]))
    served = serve(teacher)
    bus = buses([served.endpoint])
    events = Collector()
    bus.subscribe("ui/event", events)  # no --robot: the session-wide key
    person = bus.publisher("pose", "person")
    wait_for(lambda: person.matched, 5, "the teacher subscribed to the person")
    loop = RateLoop(40.0)
    for k in range(int(2.0 * 40)):  # stand 0.8 s, then set off: the happy teacher is happy
        now = loop.wait()
        person.put({"t": now, "x": 0.0 if k < 32 else (k - 32) * 0.6 / 40, "y": 0.0, "theta": 0.0})
    assert events.wait(1, timeout=2)[0]["action"] == "happy"
    assert teacher.status()["mirrored"] == 0
