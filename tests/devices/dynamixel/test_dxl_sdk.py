"""Cross-checks against the official ROBOTIS SDK (`pip install dynamixel-sdk`; skipped when it is absent).

1. Our instruction packets equal the SDK's wherever no byte stuffing is needed (the SDK does not stuff outgoing
   packets: where stuffing is needed it sends the pattern raw, which we show too).
2. The SDK as a client (PortHandler on the pty path) pings, reads and writes our emulator.
"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from services.devices.dynamixel import protocol1 as p1
from services.devices.dynamixel import protocol2 as p2
from services.devices.dynamixel.emulator import DynamixelEmulator

sdk = pytest.importorskip("dynamixel_sdk", reason="dynamixel-sdk not installed (pip install dynamixel-sdk)")

PAT = b"\xff\xff\xfd"


class CapturePort:
    """Stands in for the SDK's PortHandler: records what the SDK writes, never answers."""

    def __init__(self) -> None:
        self.sent: list[bytes] = []
        self.is_using = False

    def clearPort(self) -> None:  # noqa: N802  # SDK naming
        pass

    def writePort(self, packet: list[int]) -> int:  # noqa: N802
        self.sent.append(bytes(packet))
        return len(packet)

    def readPort(self, length: int) -> list[int]:  # noqa: N802
        return []

    def setPacketTimeout(self, length: int) -> None:  # noqa: N802
        pass

    def setPacketTimeoutMillis(self, msec: float) -> None:  # noqa: N802
        pass

    def isPacketTimeout(self) -> bool:  # noqa: N802
        return True

    def getBytesAvailable(self) -> int:  # noqa: N802
        return 0


def sdk_bytes(protocol: float, call) -> bytes:  # type: ignore[no-untyped-def]
    port = CapturePort()
    call(sdk.PacketHandler(protocol), port)
    assert len(port.sent) == 1
    return port.sent[0]


ids = st.integers(0, 0xFD)
ids2 = st.integers(0, 0xFC)
data = st.binary(min_size=1, max_size=8)


# --- 1. same bytes as the SDK --------------------------------------------------------------------------------


@given(ids, st.integers(0, 0xFF), st.integers(1, 0xFF), data)
def test_protocol1_packets_equal_sdk(servo_id: int, address: int, length: int, payload: bytes) -> None:
    assert sdk_bytes(1.0, lambda ph, port: ph.ping(port, servo_id)) == p1.ping(servo_id)
    assert sdk_bytes(1.0, lambda ph, port: ph.readTx(port, servo_id, address, length)) == p1.read(
        servo_id, address, length
    )
    assert sdk_bytes(
        1.0, lambda ph, port: ph.writeTxOnly(port, servo_id, address, len(payload), list(payload))
    ) == p1.write(servo_id, address, payload)
    assert sdk_bytes(
        1.0, lambda ph, port: ph.regWriteTxOnly(port, servo_id, address, len(payload), list(payload))
    ) == p1.reg_write(servo_id, address, payload)
    assert sdk_bytes(1.0, lambda ph, port: ph.action(port, servo_id)) == p1.action(servo_id)
    assert sdk_bytes(1.0, lambda ph, port: ph.factoryReset(port, servo_id)) == p1.reset(servo_id)


@given(st.dictionaries(ids, st.binary(min_size=2, max_size=2), min_size=1, max_size=8), st.integers(0, 0xFF))
def test_protocol1_sync_write_equals_sdk(goals: dict[int, bytes], address: int) -> None:
    port = CapturePort()
    group = sdk.GroupSyncWrite(port, sdk.PacketHandler(1.0), address, 2)
    for servo_id, chunk in goals.items():
        assert group.addParam(servo_id, list(chunk))
    group.txPacket()
    assert port.sent == [p1.sync_write(address, 2, goals)]


def _no_stuffing(packet: bytes) -> bool:
    return PAT not in packet[7:-2]


@given(ids2, st.integers(0, 0xFFFF), st.integers(1, 0xFFFF), data)
def test_protocol2_packets_equal_sdk(servo_id: int, address: int, length: int, payload: bytes) -> None:
    ours = p2.write(servo_id, address, payload)
    assume(_no_stuffing(ours) and _no_stuffing(p2.read(servo_id, address, length)))
    assert sdk_bytes(2.0, lambda ph, port: ph.ping(port, servo_id)) == p2.ping(servo_id)
    assert sdk_bytes(2.0, lambda ph, port: ph.readTx(port, servo_id, address, length)) == p2.read(
        servo_id, address, length
    )
    assert sdk_bytes(
        2.0, lambda ph, port: ph.writeTxOnly(port, servo_id, address, len(payload), list(payload))
    ) == ours
    assert sdk_bytes(
        2.0, lambda ph, port: ph.regWriteTxOnly(port, servo_id, address, len(payload), list(payload))
    ) == p2.reg_write(servo_id, address, payload)
    assert sdk_bytes(2.0, lambda ph, port: ph.action(port, servo_id)) == p2.action(servo_id)
    assert sdk_bytes(2.0, lambda ph, port: ph.reboot(port, servo_id)) == p2.reboot(servo_id)
    assert sdk_bytes(2.0, lambda ph, port: ph.factoryReset(port, servo_id, 0x01)) == p2.reset(servo_id, 0x01)


@given(st.dictionaries(ids2, st.binary(min_size=4, max_size=4), min_size=1, max_size=8), st.integers(0, 0xFFFF))
def test_protocol2_sync_write_and_sync_read_equal_sdk(goals: dict[int, bytes], address: int) -> None:
    ours = p2.sync_write(address, 4, goals)
    assume(_no_stuffing(ours))
    port = CapturePort()
    group = sdk.GroupSyncWrite(port, sdk.PacketHandler(2.0), address, 4)
    for servo_id, chunk in goals.items():
        assert group.addParam(servo_id, list(chunk))
    group.txPacket()
    assert port.sent == [ours]
    port = CapturePort()
    reader = sdk.GroupSyncRead(port, sdk.PacketHandler(2.0), address, 4)
    for servo_id in goals:
        assert reader.addParam(servo_id)
    reader.txPacket()
    assert port.sent == [p2.sync_read(address, 4, list(goals))]


def test_sdk_does_not_stuff_where_we_do() -> None:
    payload = PAT + b"\x00"
    theirs = sdk_bytes(2.0, lambda ph, port: ph.writeTxOnly(port, 1, 116, 4, list(payload)))
    ours = p2.write(1, 116, payload)
    assert ours[7:-2] == b"\x03\x74\x00" + PAT + b"\xfd\x00"  # stuffed, len 10
    if theirs != ours:  # SDK 4.x: sent raw, which a servo parses as a new header
        assert theirs[7:-2] == b"\x03\x74\x00" + payload
        with pytest.raises(p2.PacketError, match="stuffing"):
            p2.decode(theirs, kind="instruction")


# --- 2. the SDK as a client of our emulator ------------------------------------------------------------------


@pytest.fixture
def sdk_port(request: pytest.FixtureRequest) -> Iterator[tuple[DynamixelEmulator, object]]:
    protocol, model = request.param
    emu = DynamixelEmulator(protocol, {1: model, 2: model})
    port = sdk.PortHandler(emu.port)
    assert port.openPort() and port.setBaudRate(1_000_000)
    yield emu, port
    port.closePort()
    emu.close()
    assert emu.faults == []


@pytest.mark.parametrize("sdk_port", [(1, "AX-12A")], indirect=True)
def test_sdk_client_protocol1(sdk_port) -> None:  # type: ignore[no-untyped-def]
    emu, port = sdk_port
    ph = sdk.PacketHandler(1.0)
    model, result, error = ph.ping(port, 1)
    assert (result, error) == (sdk.COMM_SUCCESS, 0) and model == 12  # the SDK reads the model number after ping
    _, result, _ = ph.ping(port, 3)
    assert result == sdk.COMM_RX_TIMEOUT
    value, result, error = ph.read2ByteTxRx(port, 2, 36)
    assert (value, result, error) == (512, sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 24, 1) == (sdk.COMM_SUCCESS, 0)
    assert ph.write2ByteTxRx(port, 1, 32, 1023) == (sdk.COMM_SUCCESS, 0)
    group = sdk.GroupSyncWrite(port, ph, 30, 2)
    group.addParam(1, [0x00, 0x01])
    group.addParam(2, [0x00, 0x03])
    assert group.txPacket() == sdk.COMM_SUCCESS
    value, result, _ = ph.read2ByteTxRx(port, 2, 30)
    assert (value, result) == (768, sdk.COMM_SUCCESS)
    emu.set_error(2, "overload")
    _, result, error = ph.read1ByteTxRx(port, 2, 43)
    assert result == sdk.COMM_SUCCESS and error == 1 << 5
    assert emu.register(1, "torque_enable") == 1


@pytest.mark.parametrize("sdk_port", [(2, "XL430-W250")], indirect=True)
def test_sdk_client_protocol2(sdk_port) -> None:  # type: ignore[no-untyped-def]
    emu, port = sdk_port
    ph = sdk.PacketHandler(2.0)
    assert ph.ping(port, 2) == (1060, sdk.COMM_SUCCESS, 0)
    assert ph.ping(port, 7)[1] == sdk.COMM_RX_TIMEOUT
    assert ph.read4ByteTxRx(port, 1, 132) == (2048, sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 64, 1) == (sdk.COMM_SUCCESS, 0)
    assert ph.write4ByteTxRx(port, 1, 116, 1000) == (sdk.COMM_SUCCESS, 0)
    assert ph.write1ByteTxRx(port, 1, 132, 1)[1] == 7  # present position is read-only: access error
    reader = sdk.GroupSyncRead(port, ph, 116, 4)
    assert reader.addParam(1) and reader.addParam(2)
    assert reader.txRxPacket() == sdk.COMM_SUCCESS
    assert reader.getData(1, 116, 4) == 1000 and reader.getData(2, 116, 4) == 2048
    emu.set_error(2, "overheating")
    value, result, error = ph.read1ByteTxRx(port, 2, 70)
    assert (value, result, error) == (1 << 2, sdk.COMM_SUCCESS, 0x80)  # alert bit, overheating in register 70
