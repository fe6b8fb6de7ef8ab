"""User/password authentication on the router, and the security options of ``sbd run`` (flags and the
``[security]`` table of a TOML config)."""
from __future__ import annotations

import json
import stat

import pytest

from common.bus import Bus, BusConfig, UserPassword
from common.config import ConfigError
from sbd import router, security
from support import Collector, free_port, wait_for
from test_tls_acl import opens, refused


def test_a_wrong_password_is_refused_and_rules_go_by_user_name(tmp_path):
    names = ["kinematics-robot1", "tracker-person", "device-robot1"]
    users = tmp_path / "users.txt"
    passwords = security.write_users(users, names)
    assert stat.S_IMODE(users.stat().st_mode) == 0o600
    acl = tmp_path / "acl.json"
    acl.write_text(json.dumps(security.acl([("kinematics", "robot1", []), ("tracker", "person", []),
                                            ("device", "robot1", [])], by="user")))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    hub = Bus(router.config([endpoint], [], users=str(users), acl=str(acl)))
    client = lambda name, password: BusConfig(mode="client", connect=[endpoint],  # noqa: E731
                                              usrpwd=UserPassword(name, password))
    buses: list[Bus] = []
    try:
        assert refused(client("kinematics-robot1", "not-" + passwords["kinematics-robot1"])), "a wrong password"
        assert refused(BusConfig(mode="client", connect=[endpoint])), "no password"
        assert opens(client("kinematics-robot1", passwords["kinematics-robot1"])), "the right one"
        buses = [Bus(client(n, passwords[n])) for n in names]
        kinematics, tracker, device = buses
        got = Collector()
        device.subscribe("cmd", got, "robot1")
        pub = kinematics.publisher("cmd", "robot1")
        wait_for(lambda: pub.matched, 5.0, "the device's subscription")
        tracker.session.put(tracker.keys.cmd("robot1"), pub._encode({"t": 1.0, "kind": "stop"}))
        pub.put({"t": 2.0, "kind": "stop"})
        got.wait(1, where=lambda m: m["t"] == 2.0)
        assert [m["t"] for m in got.messages] == [2.0], "the tracker's user may not put cmd"
    finally:
        for bus in buses:
            bus.close()
        hub.close()


def test_acl_needs_an_identity_source(tmp_path):
    with pytest.raises(security.SecurityError, match="--acl needs --tls or --users"):
        router.config(["tcp/127.0.0.1:7447"], [], acl=str(tmp_path / "acl.json"))


def test_secure_mode_is_client_mode_and_peer_is_refused(tmp_path):
    argv = ["--robot", "robot1", "--tls", str(tmp_path), "--connect", "tcp/127.0.0.1:7447"]
    _, options, sec = security.options_for("kinematics", argv)
    assert options.mode == "client" and sec.tls == str(tmp_path) and sec.verify_name
    with pytest.raises(ConfigError, match="client mode only.*bypass the router's access control"):
        security.options_for("kinematics", [*argv, "--mode", "peer"])
    _, plain, sec = security.options_for("kinematics", ["--robot", "robot1"])
    assert plain.mode == "peer" and not sec.enabled  # no security flag: nothing changes


def test_the_security_table_of_a_config_file(tmp_path):
    conf = tmp_path / "kin.toml"
    conf.write_text('robot = "robot2"\nmode = "client"\n[security]\ntls = "certs"\nverify-name = false\n')
    _, options, sec = security.options_for("kinematics", ["--config", str(conf)])
    assert (options.robot, sec.tls, sec.verify_name) == ("robot2", "certs", False)
    _, _, sec = security.options_for("kinematics", ["--config", str(conf), "--tls", "other"])
    assert sec.tls == "other", "a flag overrides the file"
    conf.write_text('robot = "robot2"\n[security]\ntls = "certs"\nmode = "peer"\n')
    with pytest.raises(ConfigError, match="'security.mode'.*kin.toml"):
        security.options_for("kinematics", ["--config", str(conf)])
    conf.write_text('robot = "robot2"\nmode = "peer"\n[security]\ntls = "certs"\n')
    with pytest.raises(ConfigError, match="client mode only"):
        security.options_for("kinematics", ["--config", str(conf)])


def test_credentials_name_the_identity_and_the_missing_file(tmp_path):
    security.init(tmp_path, identities=["kinematics-robot1"])
    (tmp_path / "pw").write_text("s3cret\n")
    sec = security.SecurityOptions(tls=str(tmp_path), password_file=str(tmp_path / "pw"))
    tls, usrpwd = security.credentials(sec, "kinematics-robot1")
    assert tls.cert.endswith("kinematics-robot1.crt") and usrpwd == UserPassword("kinematics-robot1", "s3cret")
    with pytest.raises(security.SecurityError, match="no matcher-robot1.crt.*--identity matcher-robot1"):
        security.credentials(sec, "matcher-robot1")


def test_the_security_flags_collide_with_no_service_option():
    """`sbd run S --tls …` parses S's own options beside the security group: a service option named like a
    security flag (the touch service's `--user` once met `--user` here) would break that service's start."""
    import argparse
    import dataclasses

    from common import config
    from sbd import registry
    from sbd.security import SECURITY_FIELDS, SecurityOptions

    classes = []
    for service in registry.service_names():
        entry = registry.chooser(service)
        names = entry.registry.names() if entry else [None]
        classes += [(service, name, registry.resolve(service, name)) for name in names]
    assert len(classes) > 15
    for service, name, cls in classes:
        parser = argparse.ArgumentParser()
        config.add_arguments(parser, cls.Options)
        config.add_arguments(parser.add_argument_group("security"), SecurityOptions)  # argparse: no conflict
        own = {f.name for f in dataclasses.fields(cls.Options)}
        assert not own & SECURITY_FIELDS, (service, name, own & SECURITY_FIELDS)


def test_a_box_of_one_robot_may_say_only_that_robots_mode_and_the_new_services_have_rules():
    box = security.grants("ui-buttons", "box2", ["run", "ui-buttons", "--device", "box2", "--robot", "robot2"])
    assert "mode/robot2" in box.puts and "ui/event/robot2" in box.puts
    assert "mode" not in box.puts and "mode/robot1" not in box.puts and "ui/event" not in box.puts
    session_box = security.grants("ui-buttons", "box", ["run", "ui-buttons", "--device", "box"])
    assert "mode" in session_box.puts and "mode/robot2" not in session_box.puts
    matcher = security.grants("matcher", "robot2", ["run", "matcher", "--robot", "robot2"])
    assert {"mode", "mode/robot2", "ui/event", "ui/event/robot2"} <= set(matcher.subs)
    assert "ui/event/robot1" not in matcher.subs
    touch = security.grants("touch", "op3", ["run", "touch", "--robot", "op3"])
    assert touch.puts == ["cmd/op3"]  # its own robot's posture and limp, nothing else
    assert security.grants("signs", "me", []).puts == ["ui/command"]
    assert security.grants("imitate", "arm1", ["run", "imitate", "--robot", "arm1"]).puts == ["target/arm1"]
    assert security.grants("foxglove", "foxglove", []).puts == []
    assert not any(p.startswith("cmd/") for p in security.operator_grants().puts)
