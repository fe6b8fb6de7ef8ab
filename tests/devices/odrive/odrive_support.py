"""Shared by the ODrive tests: does UDP multicast loop back here (python-can's udp_multicast interface)?"""
from __future__ import annotations

import functools

import can

from support import free_port


@functools.lru_cache(maxsize=1)
def multicast_works() -> bool:
    """Two udp_multicast buses on a fresh port exchange one frame within 1 s."""
    port = free_port()
    try:
        a = can.Bus(interface="udp_multicast", channel="239.74.163.2", port=port, fd=False)
        b = can.Bus(interface="udp_multicast", channel="239.74.163.2", port=port, fd=False)
    except Exception:  # noqa: BLE001 - no multicast socket at all
        return False
    try:
        a.send(can.Message(arbitration_id=0x7FF, data=b"probe", is_extended_id=False))
        msg = b.recv(1.0)
        return msg is not None and bytes(msg.data) == b"probe"
    except Exception:  # noqa: BLE001 - no route for multicast
        return False
    finally:
        a.shutdown()
        b.shutdown()
