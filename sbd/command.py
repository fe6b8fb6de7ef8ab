"""``sbd command WORDS... [--robot R]``: type a command (docs/COMMANDS.md §2) — one ``ui/command`` with source
``typed``, as if it were said: ``sbd command record``, ``sbd command hey bigger 2``, ``sbd command stop``. The
wake word may be left out when typing. A line that is not a command is an error naming the word at fault
(exit 2); nothing is sent. Exit 1 when nobody subscribes to ``ui/command`` within ``--timeout``."""
from __future__ import annotations

import argparse
import sys
import time

from common.bus import Bus, BusConfig
from common.keys import check_id
from common.timing import wait_for
from sbd.router import DEFAULT_ENDPOINT
from services.ui_buttons.words import SPOKEN, CommandError, parse


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd command", description=__doc__,
                                     epilog="words: " + ", ".join(SPOKEN))
    parser.add_argument("words", nargs="+", help="the command, e.g. record, 'hey bigger 2', stop")
    parser.add_argument("--robot", help="for this robot only (default: every robot of the session)")
    parser.add_argument("--session", default="default")
    parser.add_argument("--mode", default="client", choices=("peer", "client"))
    parser.add_argument("--connect", action="append", metavar="EP", help=f"router or peer (default {DEFAULT_ENDPOINT})")
    parser.add_argument("--timeout", type=float, default=3.0, help="s to wait for a listener (default 3)")
    args = parser.parse_args(argv)
    try:
        command = parse(" ".join(args.words), wake=False)
    except CommandError as exc:
        print(f"sbd command: error: {exc}", file=sys.stderr)
        return 2
    robot = check_id(args.robot, "robot") if args.robot is not None else None
    with Bus(BusConfig(session=args.session, mode=args.mode, connect=args.connect or [DEFAULT_ENDPOINT])) as bus:
        pub = bus.publisher("ui/command")
        try:
            wait_for(lambda: pub.matched, args.timeout, "a ui/command listener")
        except TimeoutError:
            print(f"sbd command: nobody listens to ui/command in session {args.session!r}", file=sys.stderr)
            return 1
        pub.put(command.message(time.time(), "typed", robot=robot))
    print(" ".join([command.word, *command.args]) + (f" (robot {robot})" if robot else ""))
    return 0
