"""Child ``sbd`` processes: start one, stop a group cleanly (SIGTERM, then SIGKILL after a grace period), and
``Harness``, the one way the graph's specs (``sbd.graph``) run as local processes — for ``sbd up``, the demo
and the system benches: a router of its own, every service in client mode against it, output prefixed with
the service's name (or in ``logs/<name>.log``), waits that notice a dead child, restart policies, and a stop
in order (services first, the router last)."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Callable, Iterable

from common import timing
from sbd.cli import DIE_WITH
from sbd.compose import localise
from sbd.graph import ServiceSpec


def start_sbd(argv: list[str], out: IO | int | None = subprocess.PIPE) -> subprocess.Popen:
    """``sbd <argv>`` as a child in its own session (a Ctrl-C at the terminal reaches only the parent,
    which then stops the children in order). The child ends by itself if this process dies without stopping
    it (a SIGKILL, a crash): no graph is left driving a robot with nobody supervising it."""
    env = dict(os.environ, PYTHONUNBUFFERED="1", **{DIE_WITH: str(os.getpid())})
    return subprocess.Popen([sys.executable, "-m", "sbd", *argv], stdin=subprocess.DEVNULL, stdout=out,
                            stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True)


def terminate(procs: list[subprocess.Popen], grace_s: float = 5.0,
              on_kill: Callable[[subprocess.Popen], None] | None = None) -> None:
    """SIGTERM every running process, wait up to ``grace_s`` for all, SIGKILL the ones left."""
    running = [p for p in procs if p.poll() is None]
    for p in running:
        p.send_signal(signal.SIGTERM)
    deadline = time.monotonic() + grace_s
    for p in running:
        try:
            p.wait(max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            if on_kill:
                on_kill(p)
            p.kill()
            p.wait()


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_open(port: int) -> bool:
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.2):
            return True
    except OSError:
        return False


def wait_port(port: int, timeout: float) -> bool:
    """Whether something listens on loopback ``port`` within ``timeout`` seconds."""
    try:
        return timing.wait_for(lambda: port_open(port), timeout, f"port {port}", interval=0.05)
    except TimeoutError:
        return False


class GraphError(RuntimeError):
    """A process of the graph died, or did not come up in time; the message names it (and its log)."""


@dataclass
class Child:
    spec: ServiceSpec
    argv: list[str]                      # the local command after "sbd"
    proc: subprocess.Popen | None = None
    restarts: int = 0
    started: float = 0.0
    backoff: float = 0.0
    next_start: float = 0.0
    pump: threading.Thread | None = field(default=None, repr=False)


class Harness:
    """The graph's processes on this machine. With ``logs`` each child writes ``logs/<name>.log``; without,
    its lines go to ``out`` prefixed ``[name]``, and so do the harness's own notices (``[up] …``)."""

    MAX_BACKOFF = 10.0
    STABLE_S = 30.0  # a child that ran this long gets its backoff reset

    def __init__(self, session: str | None = None, port: int = 0, logs: Path | None = None,
                 out: IO | None = sys.stdout) -> None:
        self.port = port or free_port()
        self.router = f"tcp/127.0.0.1:{self.port}"
        self.session = session
        self.logs = logs
        if logs is not None:
            logs.mkdir(parents=True, exist_ok=True)
        self.out = out
        self.children: dict[str, Child] = {}
        self.failed: list[str] = []
        self._files: list[IO] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()

    # -- output ---------------------------------------------------------------------------------------------
    def say(self, name: str, line: str) -> None:
        if self.out is None:
            return
        with self._lock:
            self.out.write(f"[{name}] {line}\n")
            self.out.flush()

    def _pump(self, child: Child) -> None:
        assert child.proc is not None and child.proc.stdout is not None
        for raw in child.proc.stdout:
            self.say(child.spec.name, raw.rstrip("\n"))

    def _where(self, name: str) -> str:
        return f" (see logs/{name}.log)" if self.logs is not None else ""

    # -- starting and stopping ------------------------------------------------------------------------------
    def command(self, spec: ServiceSpec) -> list[str]:
        """What ``spec`` runs here, after ``sbd``."""
        return localise(spec.argv, self.router, self.session)

    def start(self, spec: ServiceSpec) -> Child:
        """Start ``spec`` (a router: and wait until it listens; ``GraphError`` when it does not)."""
        child = self.children.get(spec.name) or Child(spec, self.command(spec))
        self.children[spec.name] = child
        self._launch(child)
        if spec.is_router and not wait_port(self.port, 10.0):
            raise GraphError(f"the router did not open port {self.port}{self._where(spec.name)}")
        return child

    def start_all(self, specs: Iterable[ServiceSpec]) -> None:
        """The routers first, then the others."""
        for spec in sorted(specs, key=lambda s: not s.is_router):
            self.start(spec)

    def _launch(self, child: Child) -> None:
        if self.logs is not None:
            log = open(self.logs / f"{child.spec.name}.log", "a")
            self._files.append(log)
            child.proc = start_sbd(child.argv, log)
        else:
            child.proc = start_sbd(child.argv)
            child.pump = threading.Thread(target=self._pump, args=(child,), daemon=True)
            child.pump.start()
        child.started = time.monotonic()
        self.say("up", f"started {child.spec.name} (pid {child.proc.pid}): sbd {' '.join(child.argv)}")

    def stop(self, *names: str, grace_s: float = 5.0) -> None:
        """Stop these children (together) and forget them."""
        children = [self.children.pop(n) for n in names if n in self.children]
        by_pid = {c.proc.pid: c.spec.name for c in children if c.proc}
        kill = lambda p: self.say("up", f"{by_pid[p.pid]} did not stop in {grace_s} s: killing it")  # noqa: E731
        terminate([c.proc for c in children if c.proc], grace_s, kill)
        for c in children:
            if c.pump:
                c.pump.join(1.0)

    def close(self, grace_s: float = 5.0) -> None:
        """Services first, the router last, so that they can say goodbye over it."""
        self.stop(*[n for n, c in self.children.items() if not c.spec.is_router], grace_s=grace_s)
        self.stop(*list(self.children), grace_s=grace_s)
        for f in self._files:
            f.close()
        self._files.clear()

    # -- watching -------------------------------------------------------------------------------------------
    @property
    def pids(self) -> dict[str, int]:
        return {n: c.proc.pid for n, c in self.children.items() if c.proc}

    def check(self) -> None:
        """``GraphError`` if a child has exited."""
        for name, c in self.children.items():
            if c.proc is not None and c.proc.poll() is not None:
                raise GraphError(f"{name} exited with code {c.proc.returncode}{self._where(name)}")

    def _checked(self, predicate: Callable[[], Any], every: Callable[[], None] | None) -> Callable[[], Any]:
        def poll() -> Any:
            value = predicate()
            if not value:
                self.check()
                if every is not None:
                    every()
            return value
        return poll

    def wait_for(self, predicate: Callable[[], Any], timeout: float, what: str,
                 every: Callable[[], None] | None = None, interval: float = 0.05) -> Any:
        """``common.timing.wait_for`` that also fails (``GraphError``) as soon as a child dies, calling
        ``every()`` at each poll (e.g. to republish a latched mode)."""
        try:
            return timing.wait_for(self._checked(predicate, every), timeout, what, interval)
        except TimeoutError as exc:
            raise GraphError(str(exc)) from None

    def wait_alive(self, bus: Any, specs: Iterable[ServiceSpec], timeout: float = 30.0) -> None:
        """Until every spec's liveliness token is on ``bus`` (``GraphError`` naming the missing ones)."""
        tokens = set().union(*(s.tokens for s in specs))
        try:
            timing.wait_for(self._checked(lambda: tokens <= set(bus.alive(timeout=0.5)), None), timeout,
                            "services", interval=0.1)
        except TimeoutError:
            missing = tokens - set(bus.alive(timeout=0.5))
            raise GraphError(f"services did not come up: {sorted(missing)}") from None

    # -- supervision (sbd up) -------------------------------------------------------------------------------
    def _policy_restarts(self, child: Child, code: int, restart: bool) -> bool:
        if not restart:
            return False
        policy = child.spec.restart
        return policy in ("always", "unless-stopped") or (policy == "on-failure" and code != 0)

    def supervise(self, restart: bool = True) -> int:
        """Watch the started children until one without a restart policy exits, ``request_stop()`` or Ctrl-C;
        apply Compose ``restart`` policies on the way; then stop everything. Returns 1 if a child failed."""
        code = 0
        try:
            while not self._stop.wait(0.05):
                for c in self.children.values():
                    if c.proc is None:
                        if time.monotonic() >= c.next_start:
                            self._launch(c)
                        continue
                    rc = c.proc.poll()
                    if rc is None:
                        continue
                    if c.pump:
                        c.pump.join(1.0)
                    if self._policy_restarts(c, rc, restart):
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
                    if rc == 0 and restart and c.spec.restart == "on-failure":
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
            self.close()
        return code

    def request_stop(self) -> None:
        self._stop.set()
