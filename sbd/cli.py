"""The ``sbd`` command: ``sbd run <service>``, ``sbd router``, ``sbd status``, ``sbd up``, ``sbd bench`` …"""
from __future__ import annotations

import ctypes
import os
import signal
import sys
from typing import Callable, Sequence

from common.config import ConfigError
from common.keys import InvalidIdError
from common.plugins import UnknownName

USAGE = """sbd <command> [options]

commands:
  run <service> [options]   run one service (sbd run <service> --help)
  pack -- SVC [opts] -- ...  several services in one process (docs/WIRE.md §6.7)
  router --listen EP        a Zenoh router for a lab network (--tls DIR --acl FILE: secure)
  security init|acl|users   certificates, the router's access control, passwords (docs/SECURITY.md)
  status                    live services and their status
  up                        run the graph of compose.yaml as local processes
  demo                      the whole graph in simulation: teach a style, play it, report
                            (--imitate, --press, --touch: the arm and humanoid seeds' demos)
  data ls|show|export|...   the matcher's datasets
  programs ls|export|...    motion programs (JSON or CSV, between labs)
  record --out FILE         record every message of a session (MCAP)
  calibrate <what>          camera, color, hand, dynamixel
  signs teach|ls|forget     your own hand signs for commands (sbd run signs recognises them)
  command WORDS [--robot R] type a command: record, 'hey bigger 2', stop (docs/COMMANDS.md)
  bench <name>              benchmarks: bus, matcher, blend, ...
"""


DEMOS = {  # `sbd demo --FLAG`: the demo of another seed
    "--imitate": "sbd.bench.imitate:demo_main",    # seed 004 (docs/IMITATION.md §6)
    "--press": "sbd.press_demo:main",              # seed 003 (docs/COMMANDS.md §5)
    "--touch": "sbd.bench.touch_demo:main",        # seed 002 (docs/TOUCH.md §8)
}


def cmd_run(argv: list[str]) -> int:
    from sbd import registry

    if not argv or argv[0] in ("-h", "--help"):
        print("usage: sbd run <service> [options]\nservices: " + ", ".join(registry.service_names()))
        return 0
    service, rest = argv[0], argv[1:]
    entry = registry.chooser(service)
    if entry and registry.chosen_name(entry, rest) is None and any(a in ("-h", "--help") for a in rest):
        print(f"usage: sbd run {service} --{entry.option} NAME [options]\n"
              f"{entry.option}s: {', '.join(entry.registry.names())}")
        return 0
    from common.bus import use_security
    from sbd import security

    cls, options, sec = security.options_for(service, rest)
    instance = cls(options)
    if sec.enabled:  # every bus of this process: its identity's certificate, client mode (docs/SECURITY.md §2)
        use_security(*security.credentials(sec, security.identity(instance.name, instance.id)))
    return instance.run()


# command -> "module:function" taking argv and returning the exit code; imported only when used
COMMANDS = {
    "router": "sbd.router:main",
    "pack": "sbd.pack:main",
    "status": "sbd.status:main",
    "security": "sbd.security:main",
    "up": "sbd.up:main",
    "bench": "sbd.bench:main",
    "demo": "sbd.demo:main",
    "data": "sbd.data:main",
    "programs": "sbd.programs:main",
    "record": "sbd.record:main",
    "calibrate": "sbd.calibrate:main",
    "signs": "services.ui_buttons.signs:main",
    "command": "sbd.command:main",
}


def _commands() -> dict[str, Callable[[list[str]], int]]:
    from common.plugins import load

    table: dict[str, Callable[[list[str]], int]] = {"run": cmd_run}
    for name, path in COMMANDS.items():
        table[name] = lambda argv, path=path: load(path)(argv)
    return table


DIE_WITH = "SBD_DIE_WITH"  # set by sbd.procs.start_sbd: the pid of the parent whose death ends this process


def die_with_parent() -> None:
    """End with a SIGTERM (a clean stop) when the process that started us dies, even by SIGKILL (Linux's
    PR_SET_PDEATHSIG). The variable is consumed, so only the direct parent counts."""
    parent = os.environ.pop(DIE_WITH, None)
    if not parent or not sys.platform.startswith("linux"):
        return
    PR_SET_PDEATHSIG = 1
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    if os.getppid() != int(parent):  # it died before the tie was made
        os.kill(os.getpid(), signal.SIGTERM)


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    die_with_parent()
    if not args or args[0] in ("-h", "--help"):
        print(USAGE)
        return 0
    commands = _commands()
    if args[0] == "demo":  # the seeds' other demos, each a flag of `sbd demo`
        variant = next((DEMOS[a] for a in args[1:] if a in DEMOS), None)
        if variant:
            from common.plugins import load

            commands["demo"] = load(variant)
    if args[0] not in commands:
        print(f"sbd: unknown command {args[0]!r}\n\n{USAGE}", file=sys.stderr)
        return 2
    try:
        return commands[args[0]](args[1:])
    except (ConfigError, InvalidIdError, UnknownName) as exc:
        print(f"sbd {args[0]}: error: {exc}", file=sys.stderr)
        return 2
    except ConnectionError as exc:
        print(f"sbd {args[0]}: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130
