"""Dynamixel servos: our Protocol 1.0/2.0 codecs, control tables, a bus master and a pty emulator (no Zenoh).

- `protocol1`, `protocol2`: packet builders, `decode`, resynchronising `parser()`, error bit names.
- `control_tables`: AX-12A, XL430-W250, XM430-W350 registers and tick/SI conversions.
- `bus.DynamixelBus`: the bus master (retries, missing-servo pacing, echo discard, sync read/write, helpers).
- `emulator.DynamixelEmulator`: servos on a pty for tests; `python -m services.devices.dynamixel.emulator`.

Helpers work in ticks; convert with `bus.table.ticks_to_rad` / `rad_to_ticks` at the service edge.
"""

from __future__ import annotations

from .bus import (
    DynamixelBusConfig,
    BusStats,
    DynamixelBus,
    DynamixelCommError,
    DynamixelError,
    DynamixelMissingError,
    DynamixelStatusError,
    DynamixelTimeoutError,
    Telemetry,
)
from .control_tables import AX12A, MODELS, XL430_W250, XM430_W350, ControlTable, RegisterError, table_for
from .packets import InstructionPacket, PacketError, PacketParser, StatusPacket

__all__ = [
    "AX12A",
    "MODELS",
    "XL430_W250",
    "XM430_W350",
    "DynamixelBusConfig",
    "BusStats",
    "ControlTable",
    "DynamixelBus",
    "DynamixelCommError",
    "DynamixelError",
    "DynamixelMissingError",
    "DynamixelStatusError",
    "DynamixelTimeoutError",
    "InstructionPacket",
    "PacketError",
    "PacketParser",
    "RegisterError",
    "StatusPacket",
    "Telemetry",
    "table_for",
]
