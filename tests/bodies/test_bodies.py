from __future__ import annotations

from pathlib import Path

import pytest

from bodies import DiffDriveBody, SpineBody, available_bodies, load_body
from common.config import ConfigError
from services.devices.create.profiles import CREATE, CREATE2
from services.devices.dynamixel.profile import load_profile as load_servo_profile
from services.devices.sim.diff_drive_body import DiffDriveBodyConfig
from services.devices.sim.servo_chain import ServoChain
from services.kinematics.profiles import load_profile


def test_shipped_bodies() -> None:
    assert {"create", "create2", "spine", "so101", "op3"} <= set(available_bodies())
    create = load_body("create")
    assert isinstance(create, DiffDriveBody) and (create.wheel_base, create.max_wheel_speed) == (0.26, 0.5)
    assert isinstance(load_body("spine"), SpineBody)


def test_kinematics_device_and_simulator_read_the_same_body() -> None:
    for name, device in (("create", CREATE), ("create2", CREATE2)):
        body = load_body(name)
        assert load_profile(name).body == body
        assert (device.wheel_base, device.max_wheel_speed) == (body.wheel_base, body.max_wheel_speed)
    assert DiffDriveBodyConfig().wheel_base == load_body("create").wheel_base
    spine = load_body("spine")
    servos = load_servo_profile("spine_ax12")
    assert [(j.name, j.lower, j.upper, j.max_speed) for j in servos.joints] == \
        [(j.name, j.lower, j.upper, j.max_speed) for j in spine.joints]
    chain = ServoChain.for_body(spine)
    assert chain.names == spine.names and chain.max_speed == tuple(j.max_speed for j in spine.joints)


def test_errors_name_the_file_and_key(tmp_path: Path) -> None:
    bad = tmp_path / "limp.toml"
    bad.write_text('kind = "spine"\n[[joints]]\nname = "a"\nlower = -1.0\nupper = 1.0\nmax_speed = 1.0\n'
                   '[[joints]]\nname = "b"\nlower = -1.0\nupper = 1.0\nmax_speed = -1\n')
    with pytest.raises(ConfigError, match=r"option 'joints\[1\]\.max_speed' in limp\.toml: must be > 0, got -1"):
        load_body(bad)
    bad.write_text('kind = "hovercraft"\n')
    with pytest.raises(ConfigError, match="known: arm, diff_drive, humanoid, spine"):
        load_body(bad)
    with pytest.raises(ConfigError, match="no such body"):
        load_body("no_such_robot")
