"""Simulated devices that behave like the real ones (no Zenoh here; the service wires them to the bus)."""

from __future__ import annotations

from .diff_drive_body import DiffDriveBody, DiffDriveBodyConfig
from .servo_chain import ServoChain

__all__ = ["DiffDriveBody", "DiffDriveBodyConfig", "ServoChain"]
