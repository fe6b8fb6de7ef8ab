"""``sbd pack``: several services in one process on one session (docs/WIRE.md §6.7)."""
from __future__ import annotations

import signal
import threading

import pytest

from common.config import CommonOptions, ConfigError
from common.service import Service
from sbd import graph, pack
from sbd.compose import localise
from support import Collector, free_port, peer_bus, wait_for, wait_status


def test_split_and_build_refuse_what_a_pack_cannot_do():
    own, parts = pack.split(["--session", "s", "--", "matcher", "--robot", "r1", "--", "kinematics"])
    assert own == ["--session", "s"] and parts == [["matcher", "--robot", "r1"], ["kinematics"]]
    with pytest.raises(ConfigError, match="no services"):
        pack.split(["--session", "s"])
    with pytest.raises(ConfigError, match="part 2 .* service name"):
        pack.split(["--", "matcher", "--", "--robot", "r1"])
    with pytest.raises(ConfigError, match="kinematics: option '--connect' belongs to the pack"):
        pack.split(["--", "matcher", "--", "kinematics", "--connect=tcp/127.0.0.1:1"])
    with pytest.raises(ConfigError, match="kinematics/robot1 given twice"):
        pack.build(["--", "kinematics", "--robot", "robot1", "--", "kinematics", "--robot", "robot1"])
    with pytest.raises(ConfigError, match="kinematics: .*'stale'"):  # the service's own bad option, named
        pack.build(["--", "kinematics", "--robot", "robot1", "--stale", "-1"])
    with pytest.raises(ConfigError, match="secure mode"):
        pack.build(["--", "kinematics", "--robot", "robot1", "--tls", "certs"])
    options, services = pack.build(["--session", "lab", "--", "kinematics", "--robot", "r1", "--", "kinematics",
                                    "--robot", "r2"])
    assert options.session == "lab" and [s.id for s in services] == ["r1", "r2"]
    assert all(s.options.session == "lab" for s in services)  # each service's options say the pack's session


def test_a_graph_pack_runs_its_specs_in_one_process_and_is_up_when_all_are():
    specs = graph.robot_pair("robot3", "person3", data_dir="d", seed=3, suffix="3")
    packed = graph.pack("pair3", specs)
    assert packed.argv[0] == "pack" and packed.argv.count("--") == 4
    assert packed.tokens == {("tracker", "person3"), ("device", "robot3"), ("matcher", "robot3"),
                             ("kinematics", "robot3")}
    # run locally, the endpoints are the pack's own (before its first "--"), not the last service's
    local = localise(packed.argv, "tcp/127.0.0.1:9", "s1")
    assert local[:8] == ["pack", "--mode", "client", "--connect", "tcp/127.0.0.1:9", "--session", "s1", "--"]
    pack.split(local[1:])  # and no part carries a bus option
    with pytest.raises(ValueError, match="only sbd run"):
        graph.pack("x", [graph.router()])


class Failing(Service):
    name = "failing"

    def setup(self) -> None:
        raise RuntimeError("no such port")


def test_a_failing_service_stops_the_pack_and_takes_its_others_down():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    options = CommonOptions(mode="peer", listen=[endpoint])
    _, (good,) = pack.build(["--", "kinematics", "--robot", "robot1"])
    gate = threading.Event()

    class Late(Failing):  # fails once the good one is up, so that the test sees both states
        def setup(self) -> None:
            gate.wait(10)
            super().setup()

    result: list[int] = []
    thread = threading.Thread(target=lambda: result.append(pack.run(options, [good, Late(CommonOptions())])))
    thread.start()
    watcher = peer_bus([endpoint])
    try:
        wait_for(lambda: ("kinematics", "robot1") in watcher.alive(timeout=0.5), 10, "kinematics up")
        gate.set()
        thread.join(15)
        assert result == [1]
        assert ("kinematics", "robot1") not in watcher.alive(timeout=0.5)
    finally:
        gate.set()
        watcher.close()


@pytest.mark.slow  # starts a process
def test_sbd_pack_serves_each_service_with_its_own_status_and_stops_cleanly(spawn, buses):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = spawn("pack", "--listen", endpoint, "--", "device", "--driver", "sim-create", "--robot", "robot1",
                 "--", "kinematics", "--robot", "robot1", "--model", "create", "--leader", "person")
    bus = buses([endpoint])
    wait_for(lambda: {("device", "robot1"), ("kinematics", "robot1")} <= set(bus.alive(timeout=0.5)), 30,
             "both services of the pack up")
    device, kinematics = wait_status(bus, "device", "robot1"), wait_status(bus, "kinematics", "robot1")
    assert device["pid"] == kinematics["pid"] == proc.pid
    own = lambda status: {key.split("/")[2] for key in status["rates"]}  # noqa: E731  the channels it publishes
    assert "pose" in own(device) and "pose" not in own(kinematics)  # each status counts its own publishers
    # a message between them stays in the process, and the pair still works over the wire: the device's pose
    poses = Collector()
    bus.subscribe("pose", poses, "robot1")
    poses.wait(3, timeout=10)
    proc.signal(signal.SIGTERM)
    assert proc.wait(15) == 0
    assert not {("device", "robot1"), ("kinematics", "robot1")} & set(bus.alive(timeout=0.5))


def test_sbd_up_packs_each_robots_services_into_one_process(capsys):
    specs = graph.profile("sim")
    packed = graph.pack_by_robot(specs)
    robot1 = [s for s in packed if s.name == "robot1"]
    assert len(robot1) == 1 and robot1[0].argv[0] == "pack"
    members = [s for s in specs if graph.robot_of(s) == "robot1"]
    assert len(members) >= 2 and robot1[0].tokens == set().union(*(m.tokens for m in members))
    assert robot1[0].restart == max((m.restart for m in members), key=graph.RESTART_ORDER.index)
    assert [s.name for s in packed if s not in robot1] == [s.name for s in specs if s not in members]
    from sbd import up

    assert up.main(["--pack", "robot", "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(line.startswith("robot1: sbd pack --mode client --connect tcp/127.0.0.1:") for line in lines)
    assert up.main(["--pack", "robot", "--tls", "certs", "--dry-run"]) == 2
    assert "--pack robot cannot run with --tls" in capsys.readouterr().err
