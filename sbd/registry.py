"""Things chosen by name: services (``sbd run <service>``), tracker sources (``--source``), device drivers
(``--driver``). Each name maps to ``"module:Class"``, imported only when used; other packages add their own
through entry points (groups ``sbd.services``, ``sbd.sources``, ``sbd.drivers``), the way python-can finds
its interfaces.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from importlib.metadata import entry_points


@dataclass(frozen=True)
class Choice:
    """A service whose implementation is chosen by one of its options (``--source``, ``--driver``)."""

    option: str
    group: str              # entry point group for third-party implementations
    builtin: dict[str, str]

    def names(self) -> dict[str, str]:
        found = dict(self.builtin)
        for ep in entry_points(group=self.group):
            found.setdefault(ep.name, ep.value)
        return found


SERVICES: dict[str, str | Choice] = {
    "tracker": Choice("source", "sbd.sources", {
        "sim-walker": "services.tracker.service:WalkerTracker",
        "sim-demonstrator": "services.tracker.service:DemonstratorTracker",
        "sim-puppet": "services.tracker.service:PuppetTracker",
        "replay": "services.tracker.replay:ReplayTracker",
        "aruco": "services.tracker.aruco:ArucoTracker",
        "color": "services.tracker.color:ColorTracker",
    }),
    "matcher": "services.matcher.service:MatcherService",
    "kinematics": "services.kinematics.service:KinematicsService",
    "device": Choice("driver", "sbd.drivers", {
        "sim-create": "services.devices.sim.service:SimCreateService",
        "sim-servos": "services.devices.sim.service:SimServosService",
        "create": "services.devices.create.service:CreateService",
        "dynamixel": "services.devices.dynamixel.service:DynamixelService",
        "arduino": "services.devices.arduino.service:ArduinoService",
        "odrive": "services.devices.odrive.service:OdriveService",
    }),
    "ui-buttons": "services.ui_buttons.service:UiButtonsService",
    "dashboard": "services.dashboard.service:DashboardService",
}


class UnknownName(ValueError):
    pass


def service_names() -> list[str]:
    names = dict(SERVICES)
    for ep in entry_points(group="sbd.services"):
        names.setdefault(ep.name, ep.value)
    return sorted(names)


def resolve(service: str, choice: str | None = None) -> type:
    """The class of ``service`` (and, for services chosen by an option, of ``choice``)."""
    entry = SERVICES.get(service)
    if entry is None:
        for ep in entry_points(group="sbd.services"):
            if ep.name == service:
                entry = ep.value
    if entry is None:
        raise UnknownName(f"unknown service {service!r}; known: {', '.join(service_names())}")
    if isinstance(entry, Choice):
        names = entry.names()
        if choice is None:
            raise UnknownName(f"sbd run {service} needs --{entry.option} ({', '.join(sorted(names))})")
        if choice not in names:
            raise UnknownName(f"unknown --{entry.option} {choice!r}; known: {', '.join(sorted(names))}")
        entry = names[choice]
    return load(entry)


def load(path: str) -> type:
    module, _, attr = path.partition(":")
    return getattr(importlib.import_module(module), attr)
