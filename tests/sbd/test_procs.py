"""``sbd.procs.Harness``: the graph's specs as local processes, and waits that notice a dead child."""
import pytest

from sbd import graph
from sbd.procs import GraphError, Harness


def test_a_wait_fails_at_once_naming_the_child_that_died_and_its_log(tmp_path):
    harness = Harness("test-procs", logs=tmp_path / "logs", out=None)
    bad = graph.ServiceSpec("bad", ["run", "device", "--driver", "sim-create", "--robot", "r1", "--rate", "-1"])
    try:
        harness.start(bad)
        with pytest.raises(GraphError, match=r"bad exited with code 2 \(see logs/bad.log\)"):
            harness.wait_for(lambda: False, 60, "something that never comes")
        assert "rate" in (tmp_path / "logs" / "bad.log").read_text()
    finally:
        harness.close()
    assert harness.children == {}


def test_local_commands_are_client_mode_against_the_harness_router():
    harness = Harness("s1", port=7999)
    assert harness.command(graph.router()) == ["router", "--listen", "tcp/127.0.0.1:7999"]
    assert harness.command(graph.kinematics("r1")) == [
        "run", "kinematics", "--robot", "r1", "--model", "create", "--leader", "person",
        "--mode", "client", "--connect", "tcp/127.0.0.1:7999", "--session", "s1"]
