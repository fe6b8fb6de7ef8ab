"""``sbd up``: run the graph of ``compose.yaml`` as local child processes, in client mode against a router
of its own; prefixes each one's output with its name; supervises them (Compose ``restart`` policies, with
backoff); stops them all cleanly on Ctrl-C or when a service without a restart policy dies."""
from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path

from sbd import compose
from sbd.procs import GraphError, Harness

DEFAULT_COMPOSE = Path(__file__).resolve().parent.parent / "compose.yaml"


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd up", description=__doc__)
    parser.add_argument("--file", "-f", default=str(DEFAULT_COMPOSE), help="compose file (default: the repo's)")
    parser.add_argument("--profile", action="append", default=[], help="Compose profile to run, repeatable "
                        "(sim, hardware); default sim")
    parser.add_argument("--session", help="override the session of every service")
    parser.add_argument("--port", type=int, default=0, help="port of the local router (default: a free one)")
    parser.add_argument("--no-restart", action="store_true", help="ignore restart policies")
    parser.add_argument("--dry-run", action="store_true", help="print the commands and exit")
    args = parser.parse_args(argv)
    profiles = args.profile or ["sim"]
    try:
        specs = compose.select(compose.load(args.file), profiles)
    except compose.ComposeError as exc:
        print(f"sbd up: {exc}", file=sys.stderr)
        return 2
    if not specs:
        print(f"sbd up: no service in profiles {profiles}", file=sys.stderr)
        return 2
    harness = Harness(args.session, args.port)
    if args.dry_run:
        for spec in sorted(specs, key=lambda s: not s.is_router):
            print(f"{spec.name}: sbd {' '.join(harness.command(spec))}")
        return 0
    signal.signal(signal.SIGTERM, lambda *a: harness.request_stop())
    print(f"sbd up: router at {harness.router}; `sbd status --connect {harness.router}` lists the services",
          flush=True)
    try:
        harness.start_all(specs)
    except GraphError as exc:
        harness.say("up", str(exc))
        harness.close()
        return 1
    return harness.supervise(restart=not args.no_restart)
