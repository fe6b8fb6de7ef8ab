"""``sbd up --tls DIR``: the simulated graph over mutual TLS and the graph's access control, end to end — the
teaching box pressed by the lab operator's tools (the ``operator`` identity, as ``sbd demo --tls`` does), the
matcher recording and playing, the kinematics' commands moving the simulated Create, ``sbd status`` listing every
service. The one process-spawning test of secure mode."""
from __future__ import annotations

import subprocess
import sys
import time

import pytest

from common.bus import Bus, BusConfig
from sbd import security, status
from support import Collector, free_port, wait_for

pytestmark = pytest.mark.slow  # sbd up: a router and six services as processes

SERVICES = {("tracker", "person"), ("tracker", "broom"), ("device", "robot1"), ("matcher", "robot1"),
            ("kinematics", "robot1"), ("ui-buttons", "box"), ("dashboard", "dashboard")}


@pytest.fixture
def up(tmp_path):
    certs = tmp_path / "certs"
    security.init(certs)
    port = free_port()
    log = open(tmp_path / "up.log", "w+")
    proc = subprocess.Popen([sys.executable, "-m", "sbd", "up", "--tls", str(certs), "--port", str(port),
                             "--no-restart", "--http", "127.0.0.1:0"], cwd=tmp_path, stdout=log, stderr=subprocess.STDOUT)
    bus = None
    try:
        bus = Bus(BusConfig(mode="client", connect=[f"tls/127.0.0.1:{port}"],
                            tls=security.tls_for(certs, security.OPERATOR)))
        yield bus, proc
    finally:
        if bus is not None:
            bus.close()
        proc.terminate()
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.seek(0)
        print(log.read()[-6000:])
        log.close()


def test_up_tls_runs_the_simulated_graph_end_to_end(up):
    bus, proc = up
    seen: set[tuple[str, str]] = set()
    bus.watch_alive(lambda s, i, present: present and seen.add((s, i)))
    wait_for(lambda: SERVICES <= seen or proc.poll() is not None, 60.0, "every service's token")
    assert proc.poll() is None, "sbd up exited"
    modes, poses = Collector(), Collector()
    bus.subscribe("mode", modes)
    bus.subscribe("pose", poses, "robot1")
    button = bus.publisher("device/button", "box")
    wait_for(lambda: button.matched, 10.0, "ui-buttons subscribed to the box's buttons")

    def press(expect: str) -> None:
        for pressed in (True, False):
            button.put({"t": time.time(), "button": "training", "pressed": pressed})
        modes.wait(1, timeout=10.0, where=lambda m: m["mode"] == expect)

    def matcher() -> dict:
        replies = bus.query("sbd/default/srv/matcher/robot1/status", timeout=1.0)
        return replies[0][1] if replies and replies[0][0] else {}

    press("record")
    wait_for(lambda: ((matcher().get("recording") or {}).get("frames") or 0) >= 80, 20.0, "2 s recorded")
    press("play")
    start = poses.wait(1)[-1]
    wait_for(lambda: matcher().get("play_ticks", 0) > 0, 10.0, "the matcher playing")
    # the kinematics' commands reach the device through the router: the simulated Create moves
    moved = lambda m: abs(m["x"] - start["x"]) + abs(m["y"] - start["y"]) > 0.05  # noqa: E731
    poses.wait(1, timeout=15.0, where=moved)
    device = bus.query("sbd/default/srv/device/robot1/status", timeout=1.0)
    assert device and device[0][1]["commands"] > 0
    # sbd status as the operator: every service with its status reply (a loaded machine may miss one query)
    answered = lambda rows: {(r["service"], r["id"]) for r in rows if "error" not in r}  # noqa: E731
    wait_for(lambda: answered(status.collect(bus, timeout=2.0)) == SERVICES, 20.0, "every service's status")
