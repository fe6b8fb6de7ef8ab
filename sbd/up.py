"""``sbd up``: run the graph of ``compose.yaml`` as local child processes, in client mode against a router
of its own; prefixes each one's output with its name; supervises them (Compose ``restart`` policies, with
backoff); stops them all cleanly on Ctrl-C or when a service without a restart policy dies."""
from __future__ import annotations

import argparse
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from sbd import compose
from sbd.procs import start_sbd, terminate

DEFAULT_COMPOSE = Path(__file__).resolve().parent.parent / "compose.yaml"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_port(port: int, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                return True
        except OSError:
            time.sleep(0.05)
    return False


@dataclass
class Child:
    spec: compose.ServiceSpec
    argv: list[str]
    proc: subprocess.Popen | None = None
    restarts: int = 0
    started: float = 0.0
    backoff: float = 0.0
    next_start: float = 0.0
    pump: threading.Thread | None = field(default=None, repr=False)


class Supervisor:
    """Starts, watches and stops the children. ``run()`` returns the exit code of ``sbd up``."""

    MAX_BACKOFF = 10.0
    STABLE_S = 30.0  # a child that ran this long gets its backoff reset

    def __init__(self, specs: list[compose.ServiceSpec], router_port: int, session: str | None,
                 restart: bool = True, out=sys.stdout) -> None:
        self.router = f"tcp/127.0.0.1:{router_port}"
        self.router_port = router_port
        self.restart = restart
        self.out = out
        self._lock = threading.Lock()
        self._stop = threading.Event()
        specs = sorted(specs, key=lambda s: not s.is_router)  # the router first
        self.children = [Child(s, compose.localise(s.argv, self.router, session)) for s in specs]
        self.failed: list[str] = []

    def say(self, name: str, line: str) -> None:
        with self._lock:
            self.out.write(f"[{name}] {line}\n")
            self.out.flush()

    def _pump(self, child: Child) -> None:
        assert child.proc is not None and child.proc.stdout is not None
        for raw in child.proc.stdout:
            self.say(child.spec.name, raw.rstrip("\n"))

    def start(self, child: Child) -> None:
        child.proc = start_sbd(child.argv)
        child.started = time.monotonic()
        child.pump = threading.Thread(target=self._pump, args=(child,), daemon=True)
        child.pump.start()
        self.say("up", f"started {child.spec.name} (pid {child.proc.pid}): sbd {' '.join(child.argv)}")

    def stop_all(self, grace_s: float = 5.0) -> None:
        names = {id(c.proc): c.spec.name for c in self.children if c.proc}
        kill = lambda p: self.say("up", f"{names[id(p)]} did not stop in {grace_s} s: killing it")  # noqa: E731
        # services first, the router last, so that they can say goodbye over it
        terminate([c.proc for c in self.children if c.proc and not c.spec.is_router], grace_s, kill)
        terminate([c.proc for c in self.children if c.proc and c.spec.is_router], grace_s, kill)
        for c in self.children:
            if c.pump:
                c.pump.join(1.0)

    def _policy_restarts(self, child: Child, code: int) -> bool:
        if not self.restart:
            return False
        policy = child.spec.restart
        return policy in ("always", "unless-stopped") or (policy == "on-failure" and code != 0)

    def run(self) -> int:
        routers = [c for c in self.children if c.spec.is_router]
        for c in routers:
            self.start(c)
        if routers and not wait_port(self.router_port, 10.0):
            self.say("up", f"the router did not open port {self.router_port}")
            self.stop_all()
            return 1
        for c in self.children:
            if not c.spec.is_router:
                self.start(c)
        code = 0
        try:
            while not self._stop.wait(0.05):
                for c in self.children:
                    if c.proc is None:
                        if time.monotonic() >= c.next_start:
                            self.start(c)
                        continue
                    rc = c.proc.poll()
                    if rc is None:
                        continue
                    if c.pump:
                        c.pump.join(1.0)
                    if self._policy_restarts(c, rc):
                        if time.monotonic() - c.started > self.STABLE_S:
                            c.backoff = 0.0
                        c.restarts += 1
                        c.next_start = time.monotonic() + c.backoff
                        self.say("up", f"{c.spec.name} exited with code {rc}; restart {c.restarts} "
                                       f"in {c.backoff:.1f} s")
                        # at once the first time (a robot is waiting), then 0.5 s doubling to MAX_BACKOFF
                        c.backoff = min(max(c.backoff * 2, 0.5), self.MAX_BACKOFF)
                        c.proc = None
                        continue
                    if rc == 0 and self.restart and c.spec.restart == "on-failure":
                        self.say("up", f"{c.spec.name} finished (code 0); not restarted")
                        c.proc, c.next_start = None, float("inf")
                        continue
                    self.say("up", f"{c.spec.name} exited with code {rc}: stopping everything")
                    if rc != 0:
                        self.failed.append(c.spec.name)
                        code = 1
                    self._stop.set()
                    break
        except KeyboardInterrupt:
            self.say("up", "interrupted: stopping everything")
        finally:
            self.stop_all()
        return code

    def request_stop(self) -> None:
        self._stop.set()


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
    sup = Supervisor(specs, args.port or free_port(), args.session, restart=not args.no_restart)
    if args.dry_run:
        for c in sup.children:
            print(f"{c.spec.name}: sbd {' '.join(c.argv)}")
        return 0
    signal.signal(signal.SIGTERM, lambda *a: sup.request_stop())
    print(f"sbd up: router at {sup.router}; `sbd status --connect {sup.router}` lists the services", flush=True)
    return sup.run()
