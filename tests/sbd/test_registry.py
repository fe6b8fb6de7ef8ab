"""Choosing by name: ``sbd run`` finds a service's class from its flags or its ``--config`` file, and a
third-party package adds a driver through an entry point."""
from __future__ import annotations

import textwrap
from pathlib import Path

import pytest

from common.config import ConfigError
from common.plugins import UnknownName
from sbd import registry
from support import free_port, wait_for, wait_status


def _toml(tmp_path: Path, text: str) -> str:
    path = tmp_path / "dev.toml"
    path.write_text(textwrap.dedent(text))
    return str(path)


def test_the_config_file_chooses_the_driver_and_flags_override(tmp_path):
    dev = _toml(tmp_path, """
        driver = "sim-create"
        robot = "r9"
        rate = 20.0
    """)
    cls, options = registry.options_for("device", ["--config", dev])
    assert cls is registry.DRIVERS.get("sim-create")
    assert (options.driver, options.robot, options.rate) == ("sim-create", "r9", 20.0)
    cls, options = registry.options_for("device", ["--config", dev, "--driver", "sim-servos"])
    assert cls is registry.DRIVERS.get("sim-servos") and cls is not registry.DRIVERS.get("sim-create")
    assert (options.driver, options.robot, options.rate) == ("sim-servos", "r9", 20.0)


def test_the_config_file_chooses_the_tracker_source(tmp_path):
    cls, options = registry.options_for("tracker", ["--config", _toml(tmp_path, 'source = "sim-walker"\n')])
    assert cls is registry.SOURCES.get("sim-walker") and options.source == "sim-walker"
    assert cls(options).status()["source"] == "sim-walker"  # the name it was chosen by, written once


def test_a_missing_or_bad_choice_names_the_option(tmp_path):
    with pytest.raises(UnknownName, match=r"needs --driver \(.*sim-create"):
        registry.options_for("device", ["--robot", "r1"])
    with pytest.raises(UnknownName, match=r"unknown --driver 'legs'; known: .*sim-servos"):
        registry.options_for("device", ["--config", _toml(tmp_path, 'driver = "legs"\n')])
    with pytest.raises(ConfigError, match=r"option 'driver' in .*dev.toml: expected a string"):
        registry.options_for("device", ["--config", _toml(tmp_path, "driver = 3\n")])


TOY_DRIVER = '''
from dataclasses import dataclass

from common.config import CommonOptions, option
from common.service import Service


@dataclass
class ToyOptions(CommonOptions):
    driver: str = option("", "device driver")
    robot: str = option("robot1", "robot id")


class ToyDevice(Service):
    """A device from a package of its own."""

    name = "device"
    Options = ToyOptions

    def default_id(self) -> str:
        return self.options.robot

    def status(self) -> dict:
        return {"driver": self.options.driver, "toy": True}
'''


@pytest.mark.slow
def test_a_third_party_driver_installed_by_an_entry_point_runs(tmp_path, spawn, buses):
    # an installed distribution as importlib.metadata finds it on sys.path: a module and its dist-info
    (tmp_path / "toy_driver.py").write_text(TOY_DRIVER)
    info = tmp_path / "toy_driver-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: toy-driver\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text("[sbd.drivers]\ntoy = toy_driver:ToyDevice\n")

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = spawn("run", "device", "--driver", "toy", "--robot", "t1", "--listen", endpoint,
                 env={"PYTHONPATH": str(tmp_path)})
    bus = buses([endpoint])
    reply = wait_status(bus, "device", "t1")
    assert reply["driver"] == "toy" and reply["toy"] is True
    assert wait_for(lambda: ("device", "t1") in bus.alive(), 10.0, "the toy device's liveliness token")
    assert proc.alive()


ID_FIELDS = {"robot", "entity", "leader", "teacher", "device", "avoid", "puppets", "entities", "session", "id"}


def test_every_id_option_of_every_service_is_declared_as_an_id():
    # a subclass that redeclares `robot` for its own help text must keep the id check (id=True)
    import dataclasses

    from sbd import registry

    classes = [registry.resolve(s) for s in registry.service_names() if registry.chooser(s) is None]
    for name in ("tracker", "device"):
        chosen = registry.chooser(name)
        classes += [chosen.registry.get(n) for n in chosen.registry.names() if n != "toy"]
    missing = [f"{cls.__name__}.{f.name}" for cls in classes for f in dataclasses.fields(cls.Options)
               if f.name in ID_FIELDS and not f.metadata.get("id")]
    assert classes and missing == []
