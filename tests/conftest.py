from __future__ import annotations

import pytest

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
