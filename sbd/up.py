"""``sbd up``: run the graph of ``compose.yaml`` as local child processes, in client mode against a router
of its own; prefixes each one's output with its name; supervises them (Compose ``restart`` policies, with
backoff); stops them all cleanly on Ctrl-C or when a service without a restart policy dies.

Services run on this machine as their containers would (``sbd.compose.on_host``): compose's ``devices`` put the
host's paths in the commands (``--device HOST:CONTAINER`` overrides one, as ``docker run --device`` does), and
``ports`` turn a container's all-interfaces bind into the published address (the dashboard on 127.0.0.1:8080;
``--http`` moves it). ``--check`` opens every device of the profile and says what is missing (``sbd.check``).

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

from sbd import compose, graph
from sbd.graph import ServiceSpec
from sbd.procs import GraphError, Harness, free_port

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


def dashboard_http(spec: ServiceSpec) -> str | None:
    """The ``--http`` of a dashboard's command, or None for another service."""
    if spec.argv[:2] != ["run", "dashboard"]:
        return None
    return graph.flag_value(spec.argv, "--http") or "127.0.0.1:8080"  # the dashboard's own default


def local_specs(specs: list[ServiceSpec], devices: list[str], http: str | None) -> list[ServiceSpec]:
    """``specs`` as they run here: compose's device and port mappings (``devices``: ``--device HOST:CONTAINER``
    overrides) and the dashboard on ``http`` (port 0: a free one). ``ComposeError`` for a ``--device`` that no
    service opens."""
    overrides = {}
    for text in devices:
        host, container = compose.device_pair(text, "--device")
        overrides[container] = host
    known = {compose.device_pair(d)[1] for s in specs for d in s.devices}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise compose.ComposeError(f"--device: no service of these profiles opens {', '.join(unknown)} (they open "
                                   f"{', '.join(sorted(known)) or 'no device'})")
    out = [compose.on_host(s, overrides) for s in specs]
    if http is not None:
        host, _, port = http.rpartition(":")
        if not host or not port.isdigit():
            raise compose.ComposeError(f"--http: {http!r} is not HOST:PORT")
        http = f"{host}:{port if port != '0' else free_port()}"
        for s in out:
            old = dashboard_http(s)
            if old is not None:
                s.argv = [a for a in _without_http(s.argv)] + ["--http", http]
    return out


def _without_http(argv: list[str]) -> list[str]:
    out, skip = [], False
    for arg in argv:
        if skip:
            skip = False
        elif arg == "--http":
            skip = True
        elif not arg.startswith("--http="):
            out.append(arg)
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
    parser.add_argument("--device", action="append", default=[], metavar="HOST:CONTAINER",
                        help="run the service that opens CONTAINER (a path of compose's devices, e.g. /dev/ttyUSB0) "
                        "on the host's HOST instead, repeatable")
    parser.add_argument("--http", metavar="HOST:PORT", help="where the dashboard serves (port 0: a free one; "
                        "default: compose's ports, 127.0.0.1:8080)")
    parser.add_argument("--pack", choices=("none", "robot"), default="none", help="robot: each robot's services "
                        "in one process (sbd pack: denser, less isolated; docs/WIRE.md §6.7); default none")
    parser.add_argument("--no-restart", action="store_true", help="ignore restart policies")
    parser.add_argument("--dry-run", action="store_true", help="print the commands and exit")
    parser.add_argument("--check", action="store_true", help="open every device of the profiles, check the "
                        "graph, say what is missing, and exit (1 if something is)")
    args = parser.parse_args(argv)
    profiles = args.profile or ["sim"]
    if SECURE_PROFILE in profiles:
        print(f"sbd up: profile {SECURE_PROFILE} is for containers; here run `sbd security init --dir DIR` "
              f"then `sbd up --tls DIR`", file=sys.stderr)
        return 2
    try:
        specs = compose.select(compose.load(args.file), profiles)
        specs = local_specs(specs, args.device, args.http)
        if args.pack == "robot":
            if args.tls:
                raise compose.ComposeError("--pack robot cannot run with --tls: each secure service has its own "
                                           "certificate (docs/WIRE.md §6.7)")
            specs = graph.pack_by_robot(specs)
    except compose.ComposeError as exc:
        print(f"sbd up: {exc}", file=sys.stderr)
        return 2
    if not specs:
        print(f"sbd up: no service in profiles {profiles}", file=sys.stderr)
        return 2
    if args.check:
        from sbd import check

        print(f"sbd up --check: profile {', '.join(profiles)} ({args.file})", flush=True)
        return check.report(check.run(specs), sys.stdout)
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
        scheme = "https" if args.tls else "http"
        for spec in specs:
            http = dashboard_http(spec)
            if http is not None:
                print(f"sbd up: dashboard at {scheme}://{http}/" + ("" if http.startswith("127.") else
                      " (it prints the token it asks for)"), flush=True)
        try:
            harness.start_all(specs)
        except GraphError as exc:
            harness.say("up", str(exc))
            harness.close()
            return 1
        return harness.supervise(restart=not args.no_restart)
