"""``sbd pack [bus options] -- SERVICE [options] -- SERVICE [options] …``: several services in one process, on
one Zenoh session (docs/WIRE.md §6.7, docs/ARCHITECTURE.md "Several services in one process").

Each part after a ``--`` is what ``sbd run`` takes (``matcher --robot robot1 …``). Every service keeps its own
life cycle (``Service.serve`` on a thread of its own), liveliness token, status queryable and counters (a
``Bus.view`` of the one session); messages between the services of a pack are delivered inside the process,
not through the router. A pack trades isolation for density: one process's floor (its Zenoh runtime, its
wake-ups) instead of one per service, which is what lets a 2-core machine carry many robots (``sbd bench scale
--pack pair``). The bus options (``--session``, ``--mode``, ``--connect``, ``--listen``, ``--log-level``) are the
pack's, given before the first ``--``. When one service fails, the pack stops the others and exits 1, so a
supervisor (``sbd up``, Compose) restarts them together. Secure mode (one certificate per service identity,
docs/SECURITY.md) is refused: run secure services with ``sbd run``.
"""
from __future__ import annotations

import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Sequence

from common import config
from common.bus import Bus
from common.config import CommonOptions, ConfigError, option
from common.log import get_logger, setup_logging
from common.service import Service, bus_config, install_signal_handlers, serve_together

SEPARATOR = "--"
BUS_FLAGS = ("--session", "--mode", "--connect", "--listen", "--log-level")  # the pack's, not a service's
LOOPS = ("own", "shared")


@dataclass
class PackOptions(CommonOptions):
    """The pack's own options: the bus options, and how its services share the process's threads."""

    loop: str = option("own", "own: each service runs on a thread of its own; shared: all on one thread, "
                       "their messages to each other handled there without a thread hand-off (for services "
                       "that compute, not ones that wait on a port)", choices=LOOPS)

STOP_S = 10.0  # s each service has to tear down (a device puts its hardware in a safe state)
log = get_logger("sbd.pack")


def split(argv: Sequence[str]) -> tuple[list[str], list[list[str]]]:
    """The pack's own options and each service's argv (``ConfigError`` for an empty part or none at all)."""
    parts: list[list[str]] = [[]]
    for arg in argv:
        if arg == SEPARATOR:
            parts.append([])
        else:
            parts[-1].append(arg)
    own, services = parts[0], parts[1:]
    if not services:
        raise ConfigError("no services: give each after a '--' (sbd pack -- matcher --robot robot1 "
                          "-- kinematics --robot robot1)")
    for k, part in enumerate(services, 1):
        if not part or part[0].startswith("-"):
            raise ConfigError(f"part {k} after '--' must start with a service name, got {part!r}")
        flag = next((a for a in part if a.split("=", 1)[0] in BUS_FLAGS), None)
        if flag is not None:
            raise ConfigError(f"{part[0]}: option {flag.split('=', 1)[0]!r} belongs to the pack (its "
                              f"services share one session): give it before the first '--'")
    return own, services


@dataclass
class Packed:
    """One service of the pack and its thread."""

    service: Service
    stop: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None
    failure: BaseException | None = None
    ended_alone: bool = False  # it stopped itself (``Service.stop``) before the pack asked

    @property
    def label(self) -> str:
        return f"{self.service.name}/{self.service.id}"


def build(argv: Sequence[str]) -> tuple[PackOptions, list[Service]]:
    """The pack's options and its services, each built as ``sbd run`` builds it (``ConfigError`` naming the
    service and the field for a bad option; two services with one name and id are refused)."""
    from sbd import security

    own, parts = split(argv)
    options = config.parse(PackOptions, own, prog="sbd pack", description=__doc__.split("\n\n")[0])
    shared = ["--session", options.session, "--mode", options.mode, "--log-level", options.log_level,
              *[a for ep in options.connect for a in ("--connect", ep)],
              *[a for ep in options.listen for a in ("--listen", ep)]]
    services: list[Service] = []
    for part in parts:
        try:
            cls, service_options, sec = security.options_for(part[0], [*part[1:], *shared])
        except ConfigError as exc:
            raise ConfigError(f"{part[0]}: {exc}") from None
        if sec.enabled:
            raise ConfigError(f"{part[0]}: secure mode gives each service its own identity and "
                              "certificate; run secure services with sbd run")
        services.append(cls(service_options))
    labels = [f"{s.name}/{s.id}" for s in services]
    twice = sorted({x for x in labels if labels.count(x) > 1})
    if twice:
        raise ConfigError(f"{', '.join(twice)} given twice (a service's name and id are its address)")
    return options, services


def run(options: CommonOptions, services: list[Service]) -> int:
    """Serve every service on one bus until a signal (``SystemExit``, after every service stopped) or until one
    of them ends by itself or fails; then stop the others, close the bus and return 1. With ``loop`` shared
    (``PackOptions``) one thread serves them all (``serve_together``), else each has its own."""
    bus = Bus(bus_config(options))
    packed = [Packed(s) for s in services]
    ended, asked = threading.Event(), threading.Event()
    shared = getattr(options, "loop", "own") == "shared"

    def serve(group: list[Packed]) -> None:
        try:
            if shared:
                failures = serve_together([p.service for p in group], [bus.view() for _ in group],
                                          [p.stop for p in group])
                for p in group:
                    p.failure = failures.get(p.service)
            else:
                group[0].service.serve(bus.view(), group[0].stop)
        except BaseException as exc:  # noqa: BLE001 — reported, and it ends the pack
            group[0].failure = exc
        finally:
            for p in group:
                p.ended_alone = p.service.stop_called and not asked.is_set()
            ended.set()

    groups = [packed] if shared else [[p] for p in packed]
    try:
        for group in groups:
            thread = threading.Thread(target=serve, args=(group,), name="+".join(p.label for p in group),
                                      daemon=True)
            for p in group:
                p.thread = thread
            thread.start()
        log.info("serving %s in one process (session %s, %s)", ", ".join(p.label for p in packed),
                 options.session, "one thread for all" if shared else "a thread each")
        ended.wait()  # a signal raises SystemExit here
    finally:
        asked.set()
        for p in packed:
            p.stop.set()
        deadline = time.monotonic() + STOP_S
        for thread in {id(p.thread): p.thread for p in packed if p.thread is not None}.values():
            thread.join(max(0.0, deadline - time.monotonic()))
            if thread.is_alive():
                log.error("%s did not stop within %g s", thread.name, STOP_S)
        bus.close()
        log.info("stopped")
    for p in packed:
        if p.failure is not None:
            log.error("%s failed: %r; the pack stopped its other services", p.label, p.failure)
        elif p.ended_alone:
            log.error("%s ended by itself; the pack stopped its other services", p.label)
    return 1


USAGE = """usage: sbd pack [--session S] [--mode peer|client] [--connect EP] [--listen EP] [--log-level L]
                [--loop own|shared] -- SERVICE [options] -- SERVICE [options] ...

Several services in one process, on one Zenoh session: each part after a '--' is what `sbd run` takes.
Each service keeps its liveliness token, status and counters; messages between them stay in the process.
The bus options are the pack's (before the first '--'). If one service fails, the pack stops and exits 1.
--loop shared runs every service on one thread (ticks and message handlers): the least CPU and latency for
services that compute (matcher, kinematics, simulated devices); keep 'own' (the default) for a device that
waits on a serial port or a bus.
Secure mode is refused (each secure service has its own certificate). See docs/WIRE.md §6.7.

example: sbd pack --connect tcp/127.0.0.1:7447 -- device --driver sim-create --robot robot1 \\
             -- kinematics --robot robot1 --model create --leader person"""


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(USAGE)
        return 0
    options, services = build(argv)
    setup_logging(options.log_level)
    install_signal_handlers()
    return run(options, services)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
