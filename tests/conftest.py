from __future__ import annotations

import threading
from typing import Callable

import pytest

from common.bus import Bus, BusConfig
from common.service import Service
from support import ServiceProcess, free_port, peer_bus


class Spawner:
    """Starts ``sbd`` processes for one test and stops every one of them afterwards, even on failure."""

    def __init__(self) -> None:
        self.procs: list[ServiceProcess] = []

    def __call__(self, *argv: str, env: dict | None = None) -> ServiceProcess:
        proc = ServiceProcess(list(argv), env)
        self.procs.append(proc)
        return proc

    def service(self, *argv: str) -> tuple[ServiceProcess, str]:
        """``sbd run <argv>`` as a peer listening on a free loopback port; returns it and its endpoint."""
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        return self("run", *argv, "--listen", endpoint), endpoint

    def router(self) -> str:
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        self("router", "--listen", endpoint)
        return endpoint

    def close(self, failed: bool) -> None:
        for proc in self.procs:  # all told first: they exit side by side, not one after another
            proc.terminate()
        for proc in self.procs:
            proc.stop()
            if failed:
                print(f"--- output of sbd {' '.join(proc.argv)} ---\n{proc.output()}")


@pytest.hookimpl(tryfirst=True, hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    rep = outcome.get_result()
    setattr(item, "rep_" + rep.when, rep)


@pytest.fixture
def spawn(request):
    spawner = Spawner()
    yield spawner
    rep = getattr(request.node, "rep_call", None)
    spawner.close(failed=bool(rep and rep.failed))


@pytest.fixture
def buses():
    """A factory of test buses (peers connecting to the given endpoints), all closed after the test."""
    opened = []

    def make(endpoints: list[str], session: str = "default"):
        bus = peer_bus(endpoints, session)
        opened.append(bus)
        return bus

    yield make
    for bus in opened:
        bus.close()


class Served:
    """A service served in this process (``Service.serve``) on its own peer bus, in a thread of its own."""

    def __init__(self, service: Service, before: Callable[[Bus], None] | None = None) -> None:
        self.service = service
        self.before = before
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.bus = Bus(BusConfig(mode="peer", listen=[self.endpoint]))
        self.stop = threading.Event()
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._serve, name=f"serve-{service.name}", daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        try:
            if self.before is not None:  # e.g. the test's subscribers on this bus, before the first message
                self.before(self.bus)
            self.service.serve(self.bus, self.stop)
        except BaseException as exc:  # reported by the fixture: a thread's exception is otherwise lost
            self.error = exc

    def alive(self) -> bool:
        """Still serving, without an exception (``ServiceProcess.alive``'s in-process twin)."""
        return self.thread.is_alive() and self.error is None

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)
        self.bus.close()


@pytest.fixture
def serve():
    """``serve(service, before=None) -> Served``: the service runs in-process until the test ends; its loop must
    have stopped by then without an exception. ``before(bus)`` runs on the service's own bus first (a subscriber
    declared there hears every message the service publishes, from the first)."""
    started: list[Served] = []

    def start(service: Service, before: Callable[[Bus], None] | None = None) -> Served:
        served = Served(service, before)
        started.append(served)
        return served

    yield start
    for served in started:  # every loop told first: they wind down side by side
        served.stop.set()
    for served in started:
        served.close()
    for served in started:
        assert not served.thread.is_alive(), f"{served.service.name} still serving 5 s after stop was set"
        if served.error is not None:
            raise served.error


@pytest.fixture
def run_served(serve):
    """``run_served(service, *argv, before=None) -> (Served, endpoint)``: what ``sbd run <service> <argv>`` runs,
    served in this process on a peer bus of its own (``spawn.service``'s twin, without a process's seconds of
    start-up: for tests of a service's behaviour on the bus; its process life is tested where that is the
    point)."""
    from sbd.registry import options_for

    def start(service: str, *argv: str, before: Callable[[Bus], None] | None = None) -> tuple[Served, str]:
        cls, options = options_for(service, list(argv))
        served = serve(cls(options), before)
        return served, served.endpoint

    return start
