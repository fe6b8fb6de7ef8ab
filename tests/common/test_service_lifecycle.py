"""The service base: served in this process (``Service.serve``) on real Zenoh peers on loopback, then as a real
service process (the simulated Create: ``run``, its signals and exit codes)."""
import json
import os
import signal
import subprocess
import sys
import threading
import time

import msgpack
import pytest

from common.config import CommonOptions, parse
from common.service import Service
from sbd.status import collect, format_table
from support import REPO, Collector, set_mode, wait_for, wait_status


class Probe(Service):
    """A service that writes down each life-cycle call it gets, in order."""

    name = "probe"

    def __init__(self, rate_hz: float = 0.2, fail_in: str = "") -> None:
        self.rate_hz = rate_hz  # 0.2 Hz: a tick that comes within the test was woken, not timed
        super().__init__(parse(CommonOptions, []))
        self.fail_in = fail_in
        self.calls: list[str] = []
        self.ticked = threading.Event()

    def setup(self) -> None:
        self.calls.append("setup")
        if self.fail_in == "setup":
            raise RuntimeError("setup failed")

    def tick(self, now: float) -> None:
        self.calls.append("tick")
        self.ticked.set()
        if self.fail_in == "tick":
            raise RuntimeError("tick failed")

    def on_mode(self, old: str, new: str) -> None:
        self.calls.append(f"mode {old}->{new}")

    def status(self) -> dict:
        return {"calls": len(self.calls)}

    def teardown(self) -> None:
        self.calls.append("teardown")


def test_a_served_service_answers_follows_mode_and_stops_on_its_event(serve, buses):
    probe = Probe()
    served = serve(probe)
    bus = buses([served.endpoint])
    status = wait_status(bus, "probe", "probe")
    assert (status["service"], status["id"], status["mode"], status["pid"]) == ("probe", "probe", "idle", os.getpid())
    assert status["calls"] >= 1 and status["loop"]["rate_hz"] == 0.2
    wait_for(lambda: ("probe", "probe") in bus.alive(timeout=0.3), 5, "the liveliness token")

    probe.ticked.clear()
    probe.wake.set()  # a woken loop ticks now, not at its 5 s period
    assert probe.ticked.wait(2)
    mode = bus.publisher("mode")
    wait_for(lambda: mode.matched, 5, "the service subscribed to mode")
    mode.put({"t": time.time(), "mode": "play"})
    wait_for(lambda: wait_status(bus, "probe", "probe")["mode"] == "play", 5, "mode play")
    assert "mode idle->play" in probe.calls

    served.stop.set()  # the loop sleeps until its next tick, 5 s away: setting the event must wake it
    served.thread.join(2)
    assert not served.thread.is_alive()
    assert probe.calls[0] == "setup" and probe.calls[-1] == "teardown" and probe.calls.count("teardown") == 1
    # the bus it was given is still open, and the service left nothing declared on it
    assert served.bus.session.is_closed() is False
    assert served.bus._entities == []
    wait_for(lambda: ("probe", "probe") not in bus.alive(timeout=0.3), 5, "the token gone")
    assert bus.query(bus.keys.srv("probe", "probe", "status"), timeout=0.5) == []


def test_stop_ends_serve_and_sets_the_callers_event(serve):
    probe = Probe()
    served = serve(probe)
    wait_for(lambda: "setup" in probe.calls, 5, "setup")
    probe.stop()
    served.thread.join(2)
    assert not served.thread.is_alive() and served.stop.is_set() and probe.calls[-1] == "teardown"


def test_a_failing_tick_is_counted_and_the_loop_runs_on(serve, buses):
    probe = Probe(rate_hz=50.0, fail_in="tick")
    served = serve(probe)
    bus = buses([served.endpoint])
    status = wait_for(lambda: (s := wait_status(bus, "probe", "probe"))["errors"] >= 3 and s, 5, "three failed ticks")
    assert status["loop"]["ticks"] >= 3 and served.thread.is_alive()


def test_a_failing_setup_still_tears_down_and_leaves_the_bus_open(buses):
    bus = buses([])
    before = list(bus._entities)
    probe = Probe(fail_in="setup")
    with pytest.raises(RuntimeError, match="setup failed"):
        probe.serve(bus)
    assert probe.calls == ["setup", "teardown"]
    assert bus._entities == before and bus.session.is_closed() is False
    assert bus.alive(timeout=0.2) == []  # the session still answers


@pytest.mark.slow
def test_status_reply_has_the_contract_fields(run_served, buses):
    proc, endpoint = run_served("device", "--driver", "sim-create", "--robot", "r1")
    bus = buses([endpoint])
    status = wait_status(bus, "device", "r1")
    for field in ("service", "id", "version", "uptime", "mode", "rates", "rejected", "errors"):
        assert field in status, field
    assert (status["service"], status["id"], status["mode"]) == ("device", "r1", "idle")


@pytest.mark.slow
def test_sigkill_vanishes_from_status_within_1s(spawn):
    router = spawn.router()
    proc = spawn("run", "device", "--driver", "sim-create", "--robot", "r1", "--mode", "client", "--connect", router)
    from common.bus import Bus, BusConfig
    with Bus(BusConfig(mode="client", connect=[router])) as bus:
        wait_for(lambda: [r for r in collect(bus, 0.5) if r["id"] == "r1" and "error" not in r], 15,
                 "the service in sbd status")
        proc.signal(signal.SIGKILL)
        killed = time.monotonic()
        wait_for(lambda: not bus.alive(timeout=0.3), 1.0, "the token to disappear")
        assert time.monotonic() - killed < 1.0
        assert collect(bus, 0.3) == []


@pytest.mark.slow
def test_sbd_status_cli_lists_services(spawn):
    router = spawn.router()
    spawn("run", "device", "--driver", "sim-create", "--robot", "r1", "--mode", "client", "--connect", router)
    spawn("run", "device", "--driver", "sim-create", "--robot", "r2", "--mode", "client", "--connect", router)

    def listed():
        out = subprocess.run([sys.executable, "-m", "sbd", "status", "--connect", router, "--json"], cwd=REPO,
                             capture_output=True, text=True, timeout=30)
        rows = json.loads(out.stdout)
        return rows if sorted(r["id"] for r in rows if "uptime" in r) == ["r1", "r2"] else None

    rows = wait_for(listed, 20, "both services in sbd status --json")
    table = format_table(rows)
    assert table.splitlines()[0].startswith("SERVICE")
    assert "r1" in table and "r2" in table
    out = subprocess.run([sys.executable, "-m", "sbd", "status", "--connect", router], cwd=REPO,
                         capture_output=True, text=True, timeout=30)
    assert "device" in out.stdout and "r2" in out.stdout


@pytest.mark.slow
def test_sigterm_exits_within_2s_with_code_0(spawn, buses):
    proc, endpoint = spawn.service("device", "--driver", "sim-create", "--robot", "r1")
    bus = buses([endpoint])
    wait_status(bus, "device", "r1")
    # a connected subscriber (the exit-hang case of docs/ZENOH.md §6)
    poses = Collector()
    bus.subscribe("pose", poses, "r1")
    poses.wait(1)
    proc.signal(signal.SIGTERM)
    start = time.monotonic()
    assert proc.wait(2.0) == 0
    assert time.monotonic() - start < 2.0
    assert "stopped" in proc.output()


@pytest.mark.slow
def test_sigint_exits_with_code_0(spawn, buses):
    proc, endpoint = spawn.service("device", "--driver", "sim-create", "--robot", "r1")
    wait_status(buses([endpoint]), "device", "r1")
    proc.signal(signal.SIGINT)
    assert proc.wait(2.0) == 0


@pytest.mark.slow
def test_garbage_on_a_subscribed_key_is_counted_and_the_service_runs_on(run_served, buses):
    proc, endpoint = run_served("device", "--driver", "sim-create", "--robot", "r1")
    bus = buses([endpoint])
    wait_status(bus, "device", "r1")
    key = bus.keys.cmd("r1")
    hostile = [b"\x00\x01garbage", msgpack.packb({"t": 1.0, "kind": "drive", "v": "fast", "omega": 0}),
               msgpack.packb({"t": 1.0, "kind": "drive", "v": float("nan"), "omega": 0}),
               msgpack.packb({"t": 1.0, "kind": "warp"}), msgpack.packb([1, 2, 3]), b"\x91" * 80000]
    for data in hostile:
        bus.session.put(key, data)
    status = wait_for(lambda: (s := wait_status(bus, "device", "r1")) and s["rejected"].get(key) == len(hostile)
                      and s, 5, "every hostile message counted")
    assert status["commands"] == 0  # none of them drove the robot
    assert status["pose"] == [0.0, 0.0, 0.0]
    assert proc.alive()
    # the service still works: a valid command is obeyed (in play: it refuses drive in idle, docs/SECURITY.md §6)
    from common.messages import encode
    set_mode(bus, bus.publisher("mode"), "play", "device", "r1")
    bus.session.put(key, encode("cmd", {"t": time.time(), "kind": "drive", "v": 0.2, "omega": 0.0}))
    wait_for(lambda: wait_status(bus, "device", "r1")["commands"] == 1, 5, "the valid command")


@pytest.mark.slow
def test_bad_option_is_a_clear_error(spawn):
    proc = spawn("run", "device", "--driver", "sim-create", "--robot", "Robot One")
    assert proc.wait(20) == 2
    assert "robot" in proc.output() and "[a-z0-9]" in proc.output()
    proc = spawn("run", "device", "--driver", "warp-drive", "--robot", "r1")
    assert proc.wait(20) == 2
    assert "unknown --driver 'warp-drive'" in proc.output()
