"""iRobot Create / Create 2: Open Interface codec, stream parser, profiles, serial driver and a pty emulator.

No Zenoh here; the device service wires ``CreateDriver`` to the bus.
"""
from __future__ import annotations

from services.devices.create.driver import CreateConnectionError, CreateDriver, CreateDriverConfig, SensorState
from services.devices.create.odometry import Odometry, Pose
from services.devices.create.profiles import CREATE, CREATE2, CreateProfile, get_profile
from services.devices.create.protocol import CreateValueError, Note, SpecialRadius
from services.devices.create.stream import Frame, StreamParser, StreamParserConfig

__all__ = ["CREATE", "CREATE2", "CreateConnectionError", "CreateDriver", "CreateDriverConfig", "CreateProfile",
           "CreateValueError", "Frame", "Note", "Odometry", "Pose", "SensorState", "SpecialRadius",
           "StreamParser", "StreamParserConfig", "get_profile"]
