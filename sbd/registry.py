"""Things ``sbd run`` chooses by name: services (``sbd run <service>``), tracker sources (``--source``), device
drivers (``--driver``). Each name is written here once, mapped to ``"module:Class"`` and imported only when
used; other packages add their own through the entry point groups ``sbd.services``, ``sbd.sources`` and
``sbd.drivers`` (see ``common.plugins``).

A service chosen by an option takes that option from the flags or, failing them, from its ``--config`` file
(``driver = "sim-create"``); the options dataclass of the chosen class has a field of the option's name
(``DeviceOptions.driver``, ``TrackerOptions.source``), which then holds the name it was chosen by. That is
what a device or a tracker reports as status ``driver`` / ``source``: its name is written here and nowhere
else.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Sequence

from common import config
from common.config import CommonOptions
from common.plugins import Registry, UnknownName, load

__all__ = ["SERVICES", "SOURCES", "DRIVERS", "Chosen", "UnknownName", "load", "resolve", "options_for",
           "service_names"]


@dataclass(frozen=True)
class Chosen:
    """A service whose class is chosen by one of its options (``--source``, ``--driver``)."""

    option: str
    registry: Registry[type]


SOURCES: Registry[type] = Registry("--source", "sbd.sources", {
    "sim-walker": "services.tracker.service:WalkerTracker",
    "sim-demonstrator": "services.tracker.service:DemonstratorTracker",
    "sim-puppet": "services.tracker.service:PuppetTracker",
    "replay": "services.tracker.replay:ReplayTracker",
    "aruco": "services.tracker.aruco:ArucoTracker",
    "color": "services.tracker.body_markers:BodyColorTracker",  # the colour tracker, with --body (seed 004)
    "hand": "services.tracker.hand:HandTracker",
})
DRIVERS: Registry[type] = Registry("--driver", "sbd.drivers", {
    "sim-create": "services.devices.sim.service:SimCreateService",
    "sim-servos": "services.devices.sim.service:SimServosService",
    "sim-arm": "services.devices.sim.body_service:SimArmService",
    "sim-humanoid": "services.devices.sim.body_service:SimHumanoidService",
    "create": "services.devices.create.service:CreateService",
    "dynamixel": "services.devices.dynamixel.service:DynamixelService",
    "arduino": "services.devices.arduino.service:ArduinoService",
    "odrive": "services.devices.odrive.service:OdriveService",
})
SERVICES: Registry[type | Chosen] = Registry("service", "sbd.services", {
    "tracker": Chosen("source", SOURCES),
    "matcher": "services.matcher.service:MatcherService",
    "kinematics": "services.kinematics.service:KinematicsService",
    "device": Chosen("driver", DRIVERS),
    "ui-buttons": "services.ui_buttons.service:UiButtonsService",
    "dashboard": "services.dashboard.service:DashboardService",
    "foxglove": "services.dashboard.foxglove_service:FoxgloveBridge",
    "motions": "services.motions.service:MotionsService",
    "touch": "services.motions.touch.service:TouchService",
    "imitate": "services.kinematics.imitation.service:ImitateService",
    "signs": "services.ui_buttons.signs:SignsService",
})


def service_names() -> list[str]:
    return SERVICES.names()


def chooser(service: str) -> Chosen | None:
    """How ``service`` is chosen among its implementations, or None for a service of one class."""
    entry = SERVICES.get(service)
    return entry if isinstance(entry, Chosen) else None


def resolve(service: str, choice: str | None = None) -> type:
    """The class of ``service`` (and, for a service chosen by an option, of ``choice``)."""
    entry = SERVICES.get(service)
    if not isinstance(entry, Chosen):
        return entry
    if choice is None:
        raise UnknownName(f"sbd run {service} needs --{entry.option} ({', '.join(entry.registry.names())})")
    return entry.registry.get(choice)


def chosen_name(entry: Chosen, argv: Sequence[str]) -> str | None:
    """The value of ``entry``'s option: its flag in ``argv``, else the key of the ``--config`` file."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument(f"--{entry.option}")
    pre.add_argument("--config")
    given = pre.parse_known_args(list(argv))[0]
    name = getattr(given, entry.option)
    if name is None and given.config:
        name = config.load_toml(given.config).get(entry.option)
        if name is not None and not isinstance(name, str):
            raise config.ConfigError(f"option {entry.option!r} in {given.config}: expected a string, "
                                     f"got {type(name).__name__}")
    return name


def options_for(service: str, argv: Sequence[str]) -> tuple[type, CommonOptions]:
    """The class ``sbd run <service> <argv>`` runs and its options (flags over the ``--config`` file)."""
    entry = chooser(service)
    cls = resolve(service, chosen_name(entry, argv) if entry else None)
    return cls, config.parse(cls.Options, argv, prog=f"sbd run {service}", description=cls.__doc__)
