"""DynamixelBus against the emulator over a real pseudo-terminal, Protocol 1.0 and 2.0 (fixtures in conftest)."""

from __future__ import annotations

import time

import pytest

from services.devices.dynamixel.bus import (
    DynamixelBusConfig,
    DynamixelBus,
    DynamixelCommError,
    DynamixelMissingError,
    DynamixelStatusError,
    DynamixelTimeoutError,
)
from services.devices.dynamixel.emulator import DynamixelEmulator, DynamixelEmulatorConfig

IDS = [1, 2, 3, 4]


def test_ping_and_scan(bus: DynamixelBus, emulator: DynamixelEmulator) -> None:
    model = bus.table.model_number
    # retries: a reply 50 ms late on a loaded machine (the emulator's thread not scheduled) is not a missing servo
    assert bus.scan(range(0, 7), retries=2) == {i: model for i in IDS}
    assert bus.ping(2) is True
    assert bus.ping(9) is False
    assert bus.missing == frozenset()  # failed pings and scans do not mark anything missing


def test_read_write(bus: DynamixelBus, emulator: DynamixelEmulator) -> None:
    t = bus.table
    bus.write_register(3, "led", 1)
    assert emulator.register(3, "led") == 1
    assert bus.read_register(3, "led") == 1
    assert bus.read_register(1, "model_number") == t.model_number
    raw = bus.read(1, t.address("present_position"), t.size("present_position"))
    assert t.decode("present_position", raw) == t.centre_ticks
    bus.write(2, t.address("goal_position"), t.encode("goal_position", 100))
    assert emulator.register(2, "goal_position") == 100


def test_torque_on_positions_approach_goals(bus: DynamixelBus, emulator: DynamixelEmulator, emu_clock) -> None:
    t = bus.table
    for i in IDS:
        bus.write_register(i, t.speed_register, 100)
    assert bus.set_torque(IDS, True) == set(IDS)
    centre = t.centre_ticks
    goals = {1: centre + 300, 2: centre - 300, 3: centre + 10, 4: centre}
    bus.write_goal_positions(goals)
    assert bus.read_positions(IDS) == {i: centre for i in IDS}  # the emulator's clock has not moved
    emu_clock.advance(0.1)
    step = t.moving_speed_to_rad_s(100) / t.rad_per_tick * 0.1
    assert step > 20
    pos = bus.read_positions(IDS)
    assert pos[1] == pytest.approx(centre + step, abs=1)
    assert pos[2] == pytest.approx(centre - step, abs=1)
    assert pos[3] == goals[3] and pos[4] == goals[4]  # close goals are reached at once
    assert emulator.register(1, "moving") == 1
    emu_clock.advance(10.0)
    assert bus.read_positions(IDS) == goals
    assert emulator.register(1, "moving") == 0


def test_limp_servo_follows_the_hand(bus: DynamixelBus, emulator: DynamixelEmulator, emu_clock) -> None:
    bus.set_torque(IDS, False)
    bus.write_goal_positions({2: 100})  # stored, ignored while limp
    emulator.move_by_hand(2, 700)
    emulator.move_by_hand(4, 20)
    emu_clock.advance(5.0)
    pos = bus.read_positions(IDS)
    assert pos[2] == 700 and pos[4] == 20
    assert emulator.register(2, "goal_position") == 100
    bus.set_torque([2], True)  # now it drives to the stored goal
    emu_clock.advance(10.0)
    assert bus.read_positions([2]) == {2: 100}


def test_sync_write_and_sync_read(
    bus: DynamixelBus, emulator: DynamixelEmulator, protocol: int, wait_until
) -> None:
    t = bus.table
    goals = {1: 10, 2: 20, 3: 30, 4: 40}
    before = bus.stats.transactions
    bus.write_goal_positions(goals)
    assert bus.stats.transactions == before + 1
    # no reply to a broadcast: wait for the emulator to have handled it
    wait_until(lambda: {i: emulator.register(i, "goal_position") for i in IDS} == goals, what="sync write")
    before = bus.stats.transactions
    data = bus.sync_read(t.address("goal_position"), t.size("goal_position"), IDS)
    assert {i: t.decode("goal_position", d) for i, d in data.items()} == goals
    # 2.0: one SYNC READ packet; 1.0 (AX has no sync read): one READ per servo
    assert bus.stats.transactions - before == (1 if protocol == 2 else 4)


def test_sync_read_is_one_packet_that_every_servo_answers(emu_clock) -> None:
    with DynamixelEmulator(2, {i: "XL430-W250" for i in IDS}, clock=emu_clock) as emu:
        with DynamixelBus(emu.port, 2, timeout_s=0.02) as bus:
            bus.read_positions(IDS)
            assert emu.packets_received == 1
            assert [emu.requests(i) for i in IDS] == [1, 1, 1, 1]


def test_alarm_bits_are_reported_by_name(bus: DynamixelBus, emulator: DynamixelEmulator, protocol: int) -> None:
    emulator.set_error(2, "overheating")
    assert set(bus.read_positions(IDS)) == set(IDS)  # data still returned
    alarm = ("overheating",) if protocol == 1 else ("alert",)
    assert bus.alarms == {2: alarm}
    telemetry = bus.read_telemetry(IDS)
    assert telemetry[1].errors == ()
    assert telemetry[2].errors == (("overheating",) if protocol == 1 else ("alert", "overheating"))
    assert telemetry[2].temperature_c == 30.0 and telemetry[2].voltage_v == 12.0
    emulator.clear_errors(2)
    bus.read_positions(IDS)
    assert bus.alarms == {}


def test_alarm_raises_when_configured(emulator: DynamixelEmulator, protocol: int) -> None:
    emulator.set_error(1, "voltage")
    with DynamixelBus(emulator.port, protocol, config=DynamixelBusConfig(timeout_s=0.02, raise_on_alarm=True)) as bus:
        with pytest.raises(DynamixelStatusError) as info:
            bus.read_register(1, "present_position")
        assert info.value.names == (("voltage",) if protocol == 1 else ("alert",))
        assert info.value.servo_id == 1 and len(info.value.params) == bus.table.size("present_position")


def test_failure_bits_raise_by_name(bus: DynamixelBus, emulator: DynamixelEmulator, protocol: int) -> None:
    emulator.set_error(3, "range")
    with pytest.raises(DynamixelStatusError) as info:
        bus.read_register(3, "present_position")
    assert info.value.names == ("range",)
    assert 3 not in bus.read_positions(IDS)
    assert isinstance(bus.last_errors[3], DynamixelStatusError)
    assert bus.missing == frozenset()  # it answered: it is not missing
    emulator.clear_errors(3)
    # errors the emulated servo computes itself
    with pytest.raises(DynamixelStatusError) as info:
        bus.write_register(1, "present_position", 5)  # read-only
    assert info.value.names == (("range",) if protocol == 1 else ("access",))
    if protocol == 1:
        bus.write_register(1, "ccw_angle_limit", 600)
        with pytest.raises(DynamixelStatusError) as info:
            bus.write_register(1, "goal_position", 700)
        assert info.value.names == ("angle_limit",)
    else:
        bus.write_register(1, "max_position_limit", 3000)
        with pytest.raises(DynamixelStatusError) as info:
            bus.write_register(1, "goal_position", 3500)
        assert info.value.names == ("limit",)
        bus.set_torque([1], True)
        with pytest.raises(DynamixelStatusError) as info:
            bus.write_register(1, "return_delay_time", 0)  # EEPROM is locked while torque is on
        assert info.value.names == ("access",)


def test_missing_servo_costs_no_timeout_per_cycle(
    bus: DynamixelBus, emulator: DynamixelEmulator, bus_clock
) -> None:
    assert set(bus.read_positions(IDS)) == set(IDS)
    emulator.set_missing(3)
    cycles = 0
    while 3 not in bus.missing:
        pos = bus.read_positions(IDS)
        assert set(pos) == {1, 2, 4}
        assert isinstance(bus.last_errors[3], DynamixelTimeoutError)
        cycles += 1
        assert cycles <= 3
    assert cycles == 3  # missing_after
    requests, timeouts = emulator.requests(3), bus.stats.timeouts
    for _ in range(20):
        assert set(bus.read_positions(IDS)) == {1, 2, 4}
        assert isinstance(bus.last_errors[3], DynamixelMissingError)
    assert emulator.requests(3) == requests  # not asked once more …
    assert bus.stats.timeouts == timeouts  # … so no timeout spent on it
    with pytest.raises(DynamixelMissingError):
        bus.read_register(3, "present_position")
    # re-probe due while still unplugged: exactly one attempt, then quiet again for reprobe_s
    bus_clock.advance(1.0)
    bus.read_positions(IDS)
    assert emulator.requests(3) == requests + 1
    assert bus.stats.timeouts == timeouts + 1
    for _ in range(5):
        bus.read_positions(IDS)
    assert emulator.requests(3) == requests + 1
    assert bus.missing == frozenset({3})
    # plugged back: recovered at the next re-probe
    emulator.set_missing(3, False)
    bus.read_positions(IDS)
    assert 3 in bus.missing
    bus_clock.advance(1.0)
    assert set(bus.read_positions(IDS)) == set(IDS)
    assert bus.missing == frozenset()
    assert 3 not in bus.last_errors


def test_ping_unmarks_a_missing_servo(bus: DynamixelBus, emulator: DynamixelEmulator) -> None:
    emulator.set_missing(4)
    for _ in range(3):
        bus.read_positions([4])
    assert bus.missing == frozenset({4})
    emulator.set_missing(4, False)
    assert bus.ping(4) is True
    assert bus.missing == frozenset()


def test_corrupt_reply_is_retried(bus: DynamixelBus, emulator: DynamixelEmulator) -> None:
    emulator.corrupt_replies(1)
    assert bus.read_register(1, "present_position") == bus.table.centre_ticks
    assert bus.stats.corrupt == 1 and bus.stats.retries == 1
    emulator.corrupt_replies(2)
    with DynamixelBus(emulator.port, bus.protocol, config=DynamixelBusConfig(timeout_s=0.02, retries=0)) as strict:
        with pytest.raises(DynamixelCommError, match="no valid status"):
            strict.read_register(1, "present_position")


def test_garbage_before_the_reply(bus: DynamixelBus, emulator: DynamixelEmulator, protocol: int) -> None:
    emulator.inject_garbage(b"RESET banner\r\n\xff\x00\xff")
    assert bus.read_register(2, "present_position") == bus.table.centre_ticks
    false_header = b"\xff\xff\x02\xf0" if protocol == 1 else b"\xff\xff\xfd\x00\x02\xf0\x00\x55"
    emulator.inject_garbage(false_header)  # claims a long packet: the real reply is found when the bus drains
    assert bus.read_register(2, "present_position") == bus.table.centre_ticks
    assert bus.stats.retries == 0


@pytest.mark.parametrize("bus_echo", [None, True])
def test_echo_is_discarded(protocol: int, emu_clock, bus_echo: bool | None) -> None:
    model = "AX-12A" if protocol == 1 else "XL430-W250"
    with DynamixelEmulator(protocol, {1: model, 2: model}, DynamixelEmulatorConfig(echo=True), clock=emu_clock) as emu:
        with DynamixelBus(emu.port, protocol, config=DynamixelBusConfig(timeout_s=0.02, echo=bus_echo)) as bus:
            assert bus.scan([1, 2, 3]) == {1: bus.table.model_number, 2: bus.table.model_number}
            bus.set_torque([1, 2], True)
            bus.write_goal_positions({1: 300, 2: 400})  # broadcast: its echo must not precede the next reply
            emu_clock.advance(10.0)
            assert bus.read_positions([1, 2]) == {1: 300, 2: 400}
            assert bus.stats.echo_bytes > 0 and bus.stats.retries == 0


def test_return_delay_is_honoured(bus: DynamixelBus, emulator: DynamixelEmulator) -> None:
    bus.write_register(1, "return_delay_time", 250)  # 2 µs units: 0.5 ms
    t0 = time.monotonic()
    for _ in range(5):
        bus.read_register(1, "led")
    assert (time.monotonic() - t0) / 5 >= 0.0005


def test_status_return_level(emulator: DynamixelEmulator, protocol: int) -> None:
    with DynamixelBus(emulator.port, protocol, timeout_s=0.02) as bus:
        bus.write_register(1, "status_return_level", 1)
    with DynamixelBus(emulator.port, protocol, config=DynamixelBusConfig(timeout_s=0.02, status_return_level=1)) as bus:
        bus.write_register(1, "led", 1)  # not answered, not waited for
        assert bus.stats.timeouts == 0
        assert bus.read_register(1, "led") == 1
        assert bus.ping(1)


def test_reg_write_action_and_broadcast(bus: DynamixelBus, emulator: DynamixelEmulator) -> None:
    t = bus.table
    bus.reg_write(1, t.address("goal_position"), t.encode("goal_position", 111))
    bus.reg_write(2, t.address("goal_position"), t.encode("goal_position", 222))
    assert emulator.register(1, "goal_position") == t.centre_ticks
    timeouts = bus.stats.timeouts
    bus.action()
    assert bus.stats.timeouts == timeouts  # broadcast: no reply awaited
    assert bus.read_register(1, "goal_position") == 111 and bus.read_register(2, "goal_position") == 222
    bus.write(0xFE, t.address("led"), b"\x01")  # broadcast write
    assert bus.read_register(4, "led") == 1
    assert bus.stats.timeouts == timeouts


def test_reboot_clears_hardware_errors(emu_clock) -> None:
    with DynamixelEmulator(2, {1: "XM430-W350"}, clock=emu_clock) as emu:
        with DynamixelBus(emu.port, 2, timeout_s=0.02) as bus:
            bus.set_torque([1], True)
            emu.set_error(1, "overload")
            assert bus.read_telemetry([1])[1].errors == ("alert", "overload")
            bus.reboot(1)
            assert bus.read_register(1, "torque_enable") == 0
            assert bus.read_telemetry([1])[1].errors == ()
    with DynamixelEmulator(1, {1: "AX-12A"}) as emu1, DynamixelBus(emu1.port, 1) as p1bus:
        with pytest.raises(ValueError, match="REBOOT"):
            p1bus.reboot(1)


def test_bad_arguments_are_rejected(emulator: DynamixelEmulator, protocol: int) -> None:
    with pytest.raises(ValueError, match="protocol 3"):
        DynamixelBus(emulator.port, 3)
    with DynamixelBus(emulator.port, protocol) as bus, pytest.raises(ValueError, match="goal position of id 1"):
        bus.write_goal_positions({1: 5000})


def test_corrupt_reply_in_a_group_read_is_retried_alone(bus: DynamixelBus, emulator: DynamixelEmulator) -> None:
    emulator.corrupt_replies(1)  # the first servo's reply
    assert bus.read_positions(IDS) == {i: bus.table.centre_ticks for i in IDS}
    assert bus.stats.retries == 1 and bus.last_errors == {}
