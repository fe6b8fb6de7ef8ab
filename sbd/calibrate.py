"""``sbd calibrate <what>``: camera (floor homography / intrinsics), color (HSV ranges), hand (the workspace mapping's hand box), dynamixel (joint ranges)."""
from __future__ import annotations

import sys

CALIBRATIONS = {
    "camera": "services.tracker.calibrate:camera_main",
    "color": "services.tracker.calibrate:color_main",
    "hand": "services.tracker.hand:calibrate_main",
    "dynamixel": "services.devices.dynamixel.calibrate:main",
}


def main(argv: list[str]) -> int:
    from sbd.registry import load

    if not argv or argv[0] not in CALIBRATIONS:
        print("usage: sbd calibrate <what> [options]\nwhat: " + ", ".join(CALIBRATIONS),
              file=sys.stdout if not argv or argv[0] in ("-h", "--help") else sys.stderr)
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    return load(CALIBRATIONS[argv[0]])(argv[1:])
