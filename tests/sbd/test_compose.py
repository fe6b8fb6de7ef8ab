"""compose.yaml is the one description of the graph: valid Compose, and every command a valid sbd line."""
import os
import shutil
import subprocess

import pytest

from sbd import compose, registry
from support import REPO

COMPOSE = REPO / "compose.yaml"


def test_compose_file_is_valid_per_docker_compose():
    tool = shutil.which("docker-compose")
    if tool is None:
        if os.environ.get("CI"):
            pytest.fail("docker-compose (Debian package) must be installed in CI to validate compose.yaml")
        pytest.skip("docker-compose is not installed here (.ci/run installs it)")
    out = subprocess.run([tool, "-f", str(COMPOSE), "config", "-q"], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_profiles_and_router():
    specs = compose.load(COMPOSE)
    assert any(s.is_router and not s.profiles for s in specs.values()), "a router in every profile"
    sim = {s.name for s in compose.select(specs, ["sim"])}
    hardware = {s.name for s in compose.select(specs, ["hardware"])}
    assert {"router", "walker", "teacher", "robot", "matcher", "kinematics", "ui"} <= sim
    assert "create" not in sim and "create" in hardware and "robot" not in hardware


@pytest.mark.parametrize("name", sorted(compose.load(COMPOSE)))
def test_every_command_parses_as_its_service(name):
    from sbd import security

    spec = compose.load(COMPOSE)[name]
    if spec.is_router:
        assert spec.argv[:2] == ["router", "--listen"]
        return
    if spec.argv[0] == "security":  # the secure profile's certificates
        assert spec.argv[:2] == ["security", "init"] and spec.profiles == ["secure"]
        return
    assert spec.argv[0] == "run"
    service, rest = spec.argv[1], spec.argv[2:]
    if "secure" in spec.profiles:
        _, options, sec = security.options_for(service, rest)
        assert options.mode == "client" and options.connect == ["tls/secure-router:7448"] and sec.tls == "/certs"
        return
    _, options = registry.options_for(service, rest)
    assert options.mode == "client" and options.connect == ["tcp/router:7447"]


def test_the_secure_profile_is_the_sim_graph_over_tls():
    """docs/SECURITY.md §2: certificates, a TLS router enforcing the graph's access control, and every service
    of the sim profile with its certificate against it."""
    from sbd import graph

    secure = {s.name: s for s in compose.load(COMPOSE).values() if s.profiles == ["secure"]}
    assert secure["secure-router"].argv == ["router", "--listen", "tls/0.0.0.0:7448", "--tls", "/certs",
                                            "--acl", "/certs/acl.json"]
    assert secure["certs"].argv[:4] == ["security", "init", "--dir", "/certs"]
    sim = [s for s in graph.profile("sim") if not s.is_router]
    assert sorted(secure) == sorted(["certs", "secure-router", *(f"secure-{s.name}" for s in sim)])
    for spec in sim:
        assert secure[f"secure-{spec.name}"].argv == [*spec.argv, "--tls", "/certs", "--connect",
                                                      "tls/secure-router:7448"], spec.name


def test_localise_rewrites_endpoints_and_session():
    argv = ["run", "matcher", "--robot", "r1", "--mode", "client", "--connect", "tcp/router:7447"]
    assert compose.localise(argv, "tcp/127.0.0.1:9", "s2") == [
        "run", "matcher", "--robot", "r1", "--mode", "client", "--connect", "tcp/127.0.0.1:9", "--session", "s2"]
    assert compose.localise(["router", "--listen", "tcp/0.0.0.0:7447"], "tcp/127.0.0.1:9") == [
        "router", "--listen", "tcp/127.0.0.1:9"]


def test_bad_compose_files_are_named(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("services:\n  a:\n    command: python x.py\n")
    with pytest.raises(compose.ComposeError, match="'a'.*start with 'sbd'"):
        compose.load(f)
    f.write_text("services:\n  a:\n    command: sbd router\n    restart: sometimes\n")
    with pytest.raises(compose.ComposeError, match="restart"):
        compose.load(f)
    f.write_text("services: [")
    with pytest.raises(compose.ComposeError, match="YAML"):
        compose.load(f)


@pytest.mark.parametrize("profile", ["sim", "hardware", "arm"])
def test_compose_is_the_graph_of_sbd_graph(profile):
    """compose.yaml is written by hand for people and docker compose; sbd/graph.py is what the code starts.
    Each profile's services, commands (less the container's endpoints) and restart policies must agree."""
    from sbd import graph

    in_compose = {s.name: s for s in compose.select(compose.load(COMPOSE), [profile])}
    in_graph = {s.name: s for s in graph.profile(profile)}
    assert list(in_compose) == list(in_graph)
    for name, spec in in_graph.items():
        endpoints = [] if spec.is_router else ["--mode", "client", "--connect", "tcp/router:7447"]
        assert in_compose[name].argv == [*spec.argv, *endpoints], name
        assert in_compose[name].restart == spec.restart, name


def test_a_dumped_graph_loads_back(tmp_path):
    from sbd import graph

    f = tmp_path / "compose.yaml"
    specs = graph.profile("sim")
    f.write_text(compose.dump(specs))
    loaded = compose.load(f)
    assert [(s.name, s.argv, s.restart) for s in loaded.values()] == [(s.name, s.argv, s.restart) for s in specs]
