"""Emulator behaviour not covered through the bus, and its command-line entry point."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import serial

from services.devices.dynamixel import protocol1 as p1
from services.devices.dynamixel import protocol2 as p2
from services.devices.dynamixel.bus import DynamixelBusConfig, DynamixelBus
from services.devices.dynamixel.emulator import DynamixelEmulator

ROOT = Path(__file__).resolve().parents[3]


def transact(path: str, protocol: int, packet: bytes, replies: int, timeout_s: float = 1.0) -> list:
    """Send one raw packet on the pty and collect `replies` status packets (or what came before the deadline)."""
    parser = (p1 if protocol == 1 else p2).parser("status")
    got: list = []
    with serial.serial_for_url(path, timeout=0.01) as ser:
        ser.write(packet)
        deadline = time.monotonic() + timeout_s
        while len(got) < replies and time.monotonic() < deadline:
            got += parser.feed(ser.read(ser.in_waiting or 1))
    return got


def test_rejects_bad_setups() -> None:
    with pytest.raises(ValueError, match="AX-12A speaks Protocol 1, not 2"):
        DynamixelEmulator(2, {1: "AX-12A"}, start=False).close()
    with pytest.raises(ValueError, match="protocol 3"):
        DynamixelEmulator(3, {})
    with DynamixelEmulator(1, {1: "AX-12A"}, start=False) as emu:
        with pytest.raises(ValueError, match="no emulated servo with id 7"):
            emu.set_missing(7)
        with pytest.raises(ValueError, match="'bogus'"):
            emu.set_error(1, "bogus")


def test_id_change_reset_and_checksum_error(emu_clock) -> None:
    with DynamixelEmulator(1, {5: "AX-12A"}, clock=emu_clock) as emu:
        with DynamixelBus(emu.port, 1, config=DynamixelBusConfig(timeout_s=0.02)) as bus:
            bus.write_register(5, "id", 9)  # answered under the old id
            assert emu.ids == [9]
            assert bus.ping(9) and not bus.ping(5)
        assert [s.id for s in transact(emu.port, 1, p1.reset(9), 1)] == [9]  # factory reset: back to id 1
        assert emu.ids == [1]
        bad = bytearray(p1.ping(1))
        bad[-1] ^= 1  # a packet with a bad checksum is answered with the checksum bit
        assert [s.errors for s in transact(emu.port, 1, bytes(bad), 1)] == [("checksum",)]


def test_protocol2_broadcast_ping_answers_in_id_order(emu_clock) -> None:
    with DynamixelEmulator(2, {3: "XL430-W250", 1: "XM430-W350", 2: "XL430-W250"}, clock=emu_clock) as emu:
        emu.set_missing(2)
        got = transact(emu.port, 2, p2.ping(p2.BROADCAST_ID), 2)
        assert [(s.id, int.from_bytes(s.params[:2], "little")) for s in got] == [(1, 1020), (3, 1060)]


def test_reg_write_is_held_until_action(emu_clock) -> None:
    with DynamixelEmulator(2, {1: "XL430-W250"}, clock=emu_clock) as emu:
        transact(emu.port, 2, p2.reg_write(1, 116, (1234).to_bytes(4, "little")), 1)
        assert emu.register(1, "registered_instruction") == 1
        assert emu.register(1, "goal_position") == 2048
        assert transact(emu.port, 2, p2.action(1), 1)[0].errors == ()
        assert emu.register(1, "goal_position") == 1234
        assert emu.register(1, "registered_instruction") == 0
        assert transact(emu.port, 2, p2.encode_packet(1, 0x77), 1)[0].errors == ("instruction",)


@pytest.mark.slow
def test_command_line_entry_point() -> None:
    proc = subprocess.Popen(
        [sys.executable, "-m", "services.devices.dynamixel.emulator", "--protocol", "2", "--ids", "1,2"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    try:
        assert proc.stdout is not None
        path = proc.stdout.readline().strip()
        assert path.startswith("/dev/")
        with DynamixelBus(path, 2, timeout_s=0.05) as bus:
            assert bus.scan([1, 2, 3]) == {1: 1060, 2: 1060}
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=5) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
