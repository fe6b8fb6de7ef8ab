"""``sbd up``: run the graph of ``compose.yaml`` as local child processes, in client mode against a router
of its own; prefixes each one's output with its name; supervises them (Compose ``restart`` policies, with
backoff); stops them all cleanly on Ctrl-C or when a service without a restart policy dies.

``--tls DIR`` runs it secure (docs/SECURITY.md): the router speaks mutual TLS only with the certificates of
``sbd security init --dir DIR`` and enforces the access control of the graph it runs; every service connects
with its own identity's certificate."""
from __future__ import annotations

import argparse
import json
import signal
import sys
import tempfile
from pathlib import Path
from typing import Any

from sbd import compose
from sbd.graph import ServiceSpec
from sbd.procs import GraphError, Harness

DEFAULT_COMPOSE = Path(__file__).resolve().parent.parent / "compose.yaml"
SECURE_PROFILE = "secure"  # compose.yaml's containers of `sbd up --tls` (docs/SECURITY.md §2)


class SecureHarness(Harness):
    """The graph over mutual TLS: the router with ``--tls DIR --acl FILE``, every service with ``--tls DIR``."""

    def __init__(self, tls_dir: str, acl_file: str, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.router = f"tls/127.0.0.1:{self.port}"
        self.tls_dir, self.acl_file = tls_dir, acl_file

    def command(self, spec: ServiceSpec) -> list[str]:
        argv = super().command(spec)
        extra = ["--acl", self.acl_file] if spec.is_router else []
        return [*argv, "--tls", self.tls_dir, *extra]


def secure_acl(tls_dir: str, specs: list[ServiceSpec], out: Path) -> Path:
    """Write the access control of ``specs`` to ``out`` after checking that ``tls_dir`` holds the router's
    certificate and every service's (``SecurityError`` naming the first one missing)."""
    from sbd import security

    services = security.graph_services(specs=specs)
    for name in [security.ROUTER, *(security.identity(s, i) for s, i, _ in services)]:
        security.tls_for(tls_dir, name)
    out.write_text(json.dumps(security.acl(services)))
    return out


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd up", description=__doc__)
    parser.add_argument("--file", "-f", default=str(DEFAULT_COMPOSE), help="compose file (default: the repo's)")
    parser.add_argument("--profile", action="append", default=[], help="Compose profile to run, repeatable "
                        "(sim, hardware); default sim")
    parser.add_argument("--session", help="override the session of every service")
    parser.add_argument("--port", type=int, default=0, help="port of the local router (default: a free one)")
    parser.add_argument("--tls", metavar="DIR", help="secure: mutual TLS and the graph's access control with "
                        "the certificates of DIR (sbd security init --dir DIR)")
    parser.add_argument("--no-restart", action="store_true", help="ignore restart policies")
    parser.add_argument("--dry-run", action="store_true", help="print the commands and exit")
    args = parser.parse_args(argv)
    profiles = args.profile or ["sim"]
    if SECURE_PROFILE in profiles:
        print(f"sbd up: profile {SECURE_PROFILE} is for containers; here run `sbd security init --dir DIR` "
              f"then `sbd up --tls DIR`", file=sys.stderr)
        return 2
    try:
        specs = compose.select(compose.load(args.file), profiles)
    except compose.ComposeError as exc:
        print(f"sbd up: {exc}", file=sys.stderr)
        return 2
    if not specs:
        print(f"sbd up: no service in profiles {profiles}", file=sys.stderr)
        return 2
    scratch = tempfile.TemporaryDirectory(prefix="sbd-up-")
    if args.tls:
        acl_file = secure_acl(args.tls, specs, Path(scratch.name) / "acl.json")
        harness: Harness = SecureHarness(args.tls, str(acl_file), args.session, args.port)
    else:
        harness = Harness(args.session, args.port)
    with scratch:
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
