"""The service base through a real service process (the simulated Create) on a real Zenoh network."""
import json
import signal
import subprocess
import sys
import time

import msgpack

from sbd.status import collect, format_table
from support import REPO, Collector, wait_for, wait_status


def test_status_reply_has_the_contract_fields(spawn, buses):
    proc, endpoint = spawn.service("device", "--driver", "sim-create", "--robot", "r1")
    bus = buses([endpoint])
    status = wait_status(bus, "device", "r1")
    for field in ("service", "id", "version", "uptime", "mode", "rates", "rejected", "errors"):
        assert field in status, field
    assert (status["service"], status["id"], status["mode"]) == ("device", "r1", "idle")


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


def test_sigterm_exits_within_2s_with_code_0(spawn, buses):
    proc, endpoint = spawn.service("device", "--driver", "sim-create", "--robot", "r1")
    bus = buses([endpoint])
    wait_status(bus, "device", "r1")
    # a connected subscriber (the exit-hang case of ZENOH.md)
    poses = Collector()
    bus.subscribe("pose", poses, "r1")
    poses.wait(1)
    proc.signal(signal.SIGTERM)
    start = time.monotonic()
    assert proc.wait(2.0) == 0
    assert time.monotonic() - start < 2.0
    assert "stopped" in proc.output()


def test_sigint_exits_with_code_0(spawn, buses):
    proc, endpoint = spawn.service("device", "--driver", "sim-create", "--robot", "r1")
    wait_status(buses([endpoint]), "device", "r1")
    proc.signal(signal.SIGINT)
    assert proc.wait(2.0) == 0


def test_garbage_on_a_subscribed_key_is_counted_and_the_service_runs_on(spawn, buses):
    proc, endpoint = spawn.service("device", "--driver", "sim-create", "--robot", "r1")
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
    # the service still works: a valid command is obeyed
    from common.messages import encode
    bus.session.put(key, encode("cmd", {"t": time.time(), "kind": "drive", "v": 0.2, "omega": 0.0}))
    wait_for(lambda: wait_status(bus, "device", "r1")["commands"] == 1, 5, "the valid command")


def test_bad_option_is_a_clear_error(spawn):
    proc = spawn("run", "device", "--driver", "sim-create", "--robot", "Robot One")
    assert proc.wait(20) == 2
    assert "robot" in proc.output() and "[a-z0-9]" in proc.output()
    proc = spawn("run", "device", "--driver", "warp-drive", "--robot", "r1")
    assert proc.wait(20) == 2
    assert "unknown --driver 'warp-drive'" in proc.output()
