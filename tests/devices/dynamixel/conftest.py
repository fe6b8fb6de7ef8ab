"""Fixtures for the Dynamixel tests: a manual clock, an emulator on a real pty, and a bus on it."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from services.devices.dynamixel.bus import DynamixelBusConfig, DynamixelBus
from services.devices.dynamixel.control_tables import DEFAULT_TABLE
from services.devices.dynamixel.emulator import DynamixelEmulator, DynamixelEmulatorConfig
from support import wait_for

IDS = (1, 2, 3, 4)


class ManualClock:
    """A clock that only moves when told to."""

    def __init__(self, start: float = 1000.0) -> None:
        self.now = start

    def __call__(self) -> float:
        return self.now

    def advance(self, dt: float) -> None:
        self.now += dt


def wait_until(predicate: Callable[[], bool], timeout_s: float = 2.0, what: str = "condition") -> None:
    """Poll `predicate` until it holds or the deadline passes (a fine-grained ``support.wait_for``)."""
    wait_for(predicate, timeout_s, what, interval=0.001)


@pytest.fixture(params=[1, 2], ids=["p1", "p2"])
def protocol(request: pytest.FixtureRequest) -> int:
    return request.param


@pytest.fixture
def emu_clock() -> ManualClock:
    return ManualClock()


@pytest.fixture
def bus_clock() -> ManualClock:
    return ManualClock()


@pytest.fixture
def emulator(protocol: int, emu_clock: ManualClock) -> Iterator[DynamixelEmulator]:
    model = DEFAULT_TABLE[protocol]
    emu = DynamixelEmulator(protocol, {i: model for i in IDS}, DynamixelEmulatorConfig(), clock=emu_clock)
    yield emu
    emu.close()
    assert emu.faults == []


@pytest.fixture
def bus(emulator: DynamixelEmulator, protocol: int, bus_clock: ManualClock) -> Iterator[DynamixelBus]:
    cfg = DynamixelBusConfig(timeout_s=0.02, retries=1, missing_after=3, reprobe_s=1.0)
    b = DynamixelBus(emulator.port, protocol, config=cfg, clock=bus_clock)
    yield b
    b.close()


@pytest.fixture(name="wait_until")
def wait_until_fixture() -> Callable[..., None]:
    return wait_until
