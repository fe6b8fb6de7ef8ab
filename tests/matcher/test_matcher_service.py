"""The matcher service alone on Zenoh: record a demonstration, play it back against a live leader."""
import signal
import time

import msgpack
import numpy as np
import pytest

from services.matcher.datasets import DatasetStore
from services.tracker.sim_demonstrator import run_demonstration
from support import Collector, wait_for, wait_status

pytestmark = pytest.mark.slow  # spawns processes

RATE = 40.0


@pytest.fixture(scope="module")
def demo():
    t, leader, robot = run_demonstration("happy", duration=8.0, rate=RATE, seed=3)
    return leader, robot


class Rig:
    def __init__(self, bus, instance="r1"):
        self.bus, self.instance = bus, instance
        self.mode = bus.publisher("mode")
        self.event = bus.publisher("ui/event")
        self.person = bus.publisher("pose", "person")
        self.broom = bus.publisher("pose", "broom")
        self.robot = bus.publisher("pose", "r1")
        self.targets, self.actions = Collector(), Collector()
        bus.subscribe("target", self.targets, "r1")
        bus.subscribe("action", self.actions, "r1")
        wait_for(lambda: self.person.matched and self.mode.matched, 10, "matcher subscribed")

    def status(self, instance=None):
        return wait_status(self.bus, "matcher", instance or self.instance)

    def set_mode(self, mode, instance=None):
        self.mode.put({"t": time.time(), "mode": mode})
        wait_for(lambda: self.status(instance)["mode"] == mode, 5, f"mode {mode}")

    def feed(self, leader, follower_pub, follower, rate=RATE):
        """Publish the poses in real time (the input under test is a live 40 Hz stream)."""
        start = time.monotonic()
        for k, (l, f) in enumerate(zip(leader, follower)):
            now = time.time()
            self.person.put({"t": now, "x": l[0], "y": l[1], "theta": l[2]})
            follower_pub.put({"t": now, "x": f[0], "y": f[1], "theta": f[2]})
            delay = start + (k + 1) / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)


def start_matcher(spawn, buses, tmp_path, *extra):
    proc, endpoint = spawn.service("matcher", "--robot", "r1", "--leader", "person", "--teacher", "broom",
                                   "--data-dir", str(tmp_path / "data"), *extra)
    bus = buses([endpoint])
    wait_status(bus, "matcher", "r1")
    return proc, endpoint, Rig(bus)


def test_targets_come_from_the_stretch_the_live_leader_repeats(spawn, buses, tmp_path, demo):
    leader, robot = demo
    proc, endpoint, rig = start_matcher(spawn, buses, tmp_path)
    rig.set_mode("idle")
    rig.set_mode("record")
    rig.feed(leader, rig.broom, robot)
    rig.set_mode("play")
    status = rig.status()
    assert status["datasets"] == 1
    assert status["frames"] >= len(leader) * 0.9
    assert status["window"] == 20 and status["action_window"] == 20  # planar: 0.5 s; no actions, one search
    stretch = slice(120, 220)
    rig.targets.clear()
    rig.feed(leader[stretch], rig.robot, robot[stretch])
    targets = rig.targets.messages
    assert len(targets) > 60
    late = targets[len(targets) // 2:]  # once the live window is full
    frames = np.array([tg["frame"] for tg in late])
    inside = np.mean((frames >= stretch.start - 5) & (frames <= stretch.stop + 5))
    assert inside > 0.8, frames
    assert all(tg["kind"] == "planar" and tg["leader"] == "person" for tg in targets)
    # idle publishes nothing
    rig.set_mode("idle")
    rig.targets.clear()
    rig.feed(leader[:20], rig.robot, robot[:20])
    assert rig.targets.messages == []


def test_kill_during_record_loses_at_most_a_second(spawn, buses, tmp_path, demo):
    leader, robot = demo
    proc, endpoint, rig = start_matcher(spawn, buses, tmp_path)
    rig.set_mode("record")
    rig.feed(leader[:160], rig.broom, robot[:160])  # 4 s
    recorded = rig.status()["counts"]["recorded"]
    proc.signal(signal.SIGKILL)
    proc.wait(5)
    store = DatasetStore(tmp_path / "data")
    reports = store.recover(time.time())
    datasets, _ = store.load_all()
    assert len(datasets) == 1
    assert len(datasets[0]) >= recorded - RATE  # at most the last second lost
    assert reports and reports[0].frames == len(datasets[0])


def test_swap_between_ticks_keeps_playing(spawn, buses, tmp_path, demo):
    leader, robot = demo
    proc, endpoint, rig = start_matcher(spawn, buses, tmp_path)
    rig.set_mode("record")
    rig.feed(leader[:200], rig.broom, robot[:200])
    rig.set_mode("play")
    rig.feed(leader[:40], rig.robot, robot[:40])
    before = rig.status()
    reply = rig.bus.call(rig.bus.keys.srv("matcher", "r1", "swap"), {"algorithm": "master"})
    assert reply == {"algorithm": "master", "previous": "dancer"}
    rig.targets.clear()
    rig.feed(leader[40:80], rig.robot, robot[40:80])
    after = rig.status()
    assert after["algorithm"] == "master" and after["datasets"] == before["datasets"]
    assert after["loop"]["missed"] == before["loop"]["missed"]
    assert len(rig.targets.messages) >= 30
    with pytest.raises(RuntimeError, match="unknown"):
        rig.bus.call(rig.bus.keys.srv("matcher", "r1", "swap"), {"algorithm": "telepathy"})


def test_datasets_export_import_reset_restore_over_queries(spawn, buses, tmp_path, demo):
    leader, robot = demo
    proc, endpoint, rig = start_matcher(spawn, buses, tmp_path)
    rig.set_mode("record")
    rig.feed(leader[:80], rig.broom, robot[:80])
    rig.set_mode("idle")
    srv = lambda op: rig.bus.keys.srv("matcher", "r1", op)  # noqa: E731
    (info,) = rig.bus.call(srv("datasets"))["datasets"]
    exported = rig.bus.call(srv("export"), {"name": info["name"]})
    assert len(exported["frames"]["t"]) == info["frames"]
    imported = rig.bus.call(srv("import"), {"data": exported})["name"]
    assert len(rig.bus.call(srv("datasets"))["datasets"]) == 2
    trash = rig.bus.call(srv("reset"))["trash"]
    assert rig.bus.call(srv("datasets"))["datasets"] == []
    rig.bus.call(srv("restore"), {"name": imported})
    assert [d["name"] for d in rig.bus.call(srv("datasets"))["datasets"]] == [imported]
    assert trash


def test_standby_takes_over_within_half_a_second(spawn, buses, tmp_path, demo):
    leader, robot = demo
    proc, endpoint, rig = start_matcher(spawn, buses, tmp_path)
    standby, standby_ep = spawn.service("matcher", "--robot", "r1", "--leader", "person", "--standby",
                                        "--data-dir", str(tmp_path / "standby"), "--connect", endpoint)
    bus2 = buses([standby_ep])
    wait_status(bus2, "matcher", "r1-standby")
    rig.set_mode("record")
    rig.feed(leader[:200], rig.broom, robot[:200])
    rig.set_mode("play")
    wait_for(lambda: wait_status(bus2, "matcher", "r1-standby")["datasets"] == 1, 10, "standby in sync")
    assert wait_status(bus2, "matcher", "r1-standby")["role"] == "standby"
    got = Collector()
    bus2.subscribe("target", got, "r1")
    rig.feed(leader[:40], rig.robot, robot[:40])
    proc.signal(signal.SIGKILL)
    killed = time.monotonic()
    # the live inputs keep coming; the standby must produce targets within 0.5 s
    got.clear()
    start = time.monotonic()
    k = 40
    while not got.items and time.monotonic() - killed < 3:
        l, f = leader[k % len(leader)], robot[k % len(robot)]
        now = time.time()
        rig.person.put({"t": now, "x": l[0], "y": l[1], "theta": l[2]})
        rig.robot.put({"t": now, "x": f[0], "y": f[1], "theta": f[2]})
        k += 1
        time.sleep(max(0.0, start + (k - 40) / RATE - time.monotonic()))
    assert got.items, "the standby never published"
    assert got.items[0][0] - killed < 0.5
    status = wait_status(bus2, "matcher", "r1")
    assert status["role"] == "active"


def test_malformed_inputs_are_counted_and_ignored(spawn, buses, tmp_path):
    proc, endpoint, rig = start_matcher(spawn, buses, tmp_path)
    keys = rig.bus.keys
    for key in (keys.pose("person"), keys.pose("broom"), keys.ui_event(), keys.mode()):
        for data in (b"\xc1garbage", msgpack.packb({"t": "x"}), msgpack.packb({"t": 1.0, "x": float("nan"),
                     "y": 0, "theta": 0, "mode": "dance", "event": "explode"})):
            rig.bus.session.put(key, data)
    status = wait_for(lambda: (s := rig.status()) and sum(s["rejected"].values()) == 12 and s, 5, "12 rejected")
    assert status["mode"] == "idle" and status["datasets"] == 0
    assert proc.alive()
