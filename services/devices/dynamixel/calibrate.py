"""``sbd calibrate dynamixel``: measure each joint's range by hand and write the profile the service reads.

Like LeRobot's leader-arm calibration: torque off, the person moves every joint through its whole range while
the tool reads the positions (a live table of current/min/max per joint), then each joint's zero (``offset``) is
the centre of its measured range and its limits are the measured extremes around that centre, less a margin::

    sbd calibrate dynamixel --port /dev/ttyUSB0 --protocol 1 --ids 1,2,3,4 \\
        --joints head_tilt,body_roll,body_pan,body_tilt --out puppet.toml [--seconds 20] [--directions 1,-1,1,1]

Without ``--seconds`` it reads until Enter. ``--directions`` flips joints whose servo turns against the joint's
positive sense (the range alone cannot tell). Exit codes: 0 written, 1 a servo or the port failed or a joint
did not move enough (nothing written), 2 bad options.
"""
from __future__ import annotations

import argparse
import sys
import termios
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import TextIO

from services.devices.dynamixel.bus import DynamixelBus, DynamixelBusConfig
from services.devices.dynamixel.control_tables import (DEFAULT_TABLE, ControlTable, RegisterError, table_for,
                                                      table_for_model_number)
from services.devices.dynamixel.profile import DxlJoint, DxlProfile, ProfileError, save_profile

MARGIN_RAD = 0.05  # taken off each end of a measured range (our choice: ~3°, 10 AX-12A ticks)
MIN_RANGE_RAD = 0.1  # a joint must have moved at least this far (our choice: it was not moved at all otherwise)
SAMPLE_HZ = 50.0  # position reads per second while recording (our choice)
PRINT_S = 0.2  # progress refresh period, s (our choice)


class CalibrationError(ValueError):
    """A measurement that cannot make a profile; the message names the joint."""


@dataclass
class JointRange:
    """What was seen of one joint while recording, in ticks."""

    name: str
    id: int
    current: int | None = None
    low: int | None = None
    high: int | None = None
    samples: int = 0
    wrapped: bool = False  # crossed the 0 / ticks_max point (X series): the range is not one interval


class RangeRecorder:
    """Min/max/current of every joint from successive position reads (pure logic, no I/O)."""

    def __init__(self, ids: Sequence[int], names: Sequence[str], table: ControlTable) -> None:
        if len(ids) != len(names):
            raise CalibrationError(f"{len(names)} joint names for {len(ids)} ids")
        self.table = table
        self.joints = [JointRange(n, i) for i, n in zip(ids, names)]

    def update(self, positions: Mapping[int, int]) -> None:
        """Fold in one read ``{id: ticks}`` (servos that did not answer are simply absent)."""
        for j in self.joints:
            ticks = positions.get(j.id)
            if ticks is None:
                continue
            if j.current is not None and abs(ticks - j.current) > (self.table.ticks_max + 1) // 2:
                j.wrapped = True  # a jump of over half the scale between two reads 20 ms apart: it went round
            j.current = ticks
            j.low = ticks if j.low is None else min(j.low, ticks)
            j.high = ticks if j.high is None else max(j.high, ticks)
            j.samples += 1

    def profile(self, directions: Sequence[int] | None = None, margin: float = MARGIN_RAD,
                min_range: float = MIN_RANGE_RAD) -> DxlProfile:
        """The profile: offset = centre of the range, limits = ±(half the range − margin)."""
        dirs = list(directions) if directions else [1] * len(self.joints)
        if len(dirs) != len(self.joints):
            raise CalibrationError(f"{len(dirs)} directions for {len(self.joints)} joints")
        t = self.table
        out = []
        for j, direction in zip(self.joints, dirs):
            where = f"joint {j.name!r} (id {j.id})"
            if j.low is None or j.high is None:
                raise CalibrationError(f"{where}: no position was read")
            if j.wrapped:
                raise CalibrationError(f"{where}: its range crosses the servo's 0/{t.ticks_max} point; "
                                       "set the servo's homing offset so that it does not, then calibrate again")
            span = (j.high - j.low) * t.rad_per_tick
            if span < min_range:
                raise CalibrationError(f"{where}: moved only {span:.3f} rad ({j.high - j.low} ticks); move it "
                                       f"through its whole range (at least {min_range} rad)")
            half = span / 2 - margin
            if half <= 0:
                raise CalibrationError(f"{where}: range {span:.3f} rad is not wider than twice the margin {margin}")
            out.append(DxlJoint(name=j.name, id=j.id, offset=t.ticks_to_rad((j.low + j.high) / 2),
                                direction=direction, lower=-half, upper=half))
        return DxlProfile(tuple(out), t.model)

    def notes(self) -> dict[str, str]:
        return {j.name: f"measured: ticks {j.low} .. {j.high} ({j.samples} reads)" for j in self.joints}


def progress_lines(rec: RangeRecorder) -> list[str]:
    """One line per joint: current, min and max in ticks, and the range in rad."""
    lines = []
    for j in rec.joints:
        if j.current is None:
            lines.append(f"  {j.name:>12} (id {j.id:>3}): no reading")
            continue
        span = (j.high - j.low) * rec.table.rad_per_tick
        lines.append(f"  {j.name:>12} (id {j.id:>3}): now {j.current:>5}  min {j.low:>5}  max {j.high:>5}  "
                     f"range {span:5.2f} rad")
    return lines


def _ints(text: str, what: str) -> list[int]:
    try:
        return [int(v, 0) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what}: expected comma-separated integers, got {text!r}") from None


def parse_args(argv: Sequence[str]) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="sbd calibrate dynamixel", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--port", required=True, help="serial device path or pyserial URL")
    ap.add_argument("--protocol", type=int, choices=(1, 2), default=1, help="Dynamixel protocol (default 1)")
    ap.add_argument("--baud", type=int, default=1_000_000, help="bit/s (default 1000000)")
    ap.add_argument("--ids", type=lambda s: _ints(s, "--ids"), required=True, help="servo ids in joint order")
    ap.add_argument("--joints", type=lambda s: [v.strip() for v in s.split(",") if v.strip()], required=True,
                    help="joint names, one per id")
    ap.add_argument("--out", required=True, help="profile TOML to write")
    ap.add_argument("--seconds", type=float, default=None, help="record for N s (default: until Enter)")
    ap.add_argument("--directions", type=lambda s: _ints(s, "--directions"), default=None,
                    help="+1/-1 per joint (default all +1)")
    ap.add_argument("--margin", type=float, default=MARGIN_RAD, help=f"rad off each end (default {MARGIN_RAD})")
    ap.add_argument("--model", default=None, help="servo model (default: read from the servos)")
    ap.add_argument("--timeout", type=float, default=0.02, help="s to wait for a reply (default 0.02)")
    args = ap.parse_args(list(argv))
    if len(args.ids) != len(args.joints):
        ap.error(f"--joints: {len(args.joints)} names for {len(args.ids)} ids")
    if len(set(args.ids)) != len(args.ids) or len(set(args.joints)) != len(args.joints):
        ap.error("--ids and --joints must not repeat")
    if args.directions is not None and (len(args.directions) != len(args.ids)
                                        or any(d not in (1, -1) for d in args.directions)):
        ap.error("--directions: one +1 or -1 per id")
    if args.seconds is not None and not args.seconds > 0:
        ap.error("--seconds: must be > 0")
    if not args.margin >= 0:
        ap.error("--margin: must be ≥ 0")
    return args


def _model_table(args: argparse.Namespace, found: Mapping[int, int]) -> ControlTable:
    if args.model:
        table = table_for(args.model)
        if table.protocol != args.protocol:
            raise CalibrationError(f"--model {table.model} speaks Protocol {table.protocol}, not {args.protocol}")
        return table
    tables = [table_for_model_number(n) for n in found.values()]
    models = {t.model if t is not None else None for t in tables}
    if len(models) == 1 and None not in models and tables[0] is not None and tables[0].protocol == args.protocol:
        return tables[0]  # every servo is the same known model
    return DEFAULT_TABLE[args.protocol]


def record(bus: DynamixelBus, rec: RangeRecorder, done: threading.Event, out: TextIO,
           deadline: float | None) -> None:
    """Read positions at SAMPLE_HZ into ``rec`` until ``done`` is set or ``deadline`` (monotonic) passes."""
    tty = out.isatty()
    shown = 0
    next_print = 0.0
    period = 1.0 / SAMPLE_HZ
    while not done.is_set():
        now = time.monotonic()
        if deadline is not None and now >= deadline:
            break
        rec.update(bus.read_positions([j.id for j in rec.joints]))
        if now >= next_print:
            lines = progress_lines(rec)
            if tty and shown:
                out.write(f"\x1b[{shown}F")  # redraw the table in place
            out.write("\n".join(lines) + "\n")
            out.flush()
            shown = len(lines)
            next_print = now + PRINT_S
        done.wait(max(0.0, period - (time.monotonic() - now)))


def main(argv: list[str]) -> int:
    args = parse_args(argv)
    out, err = sys.stdout, sys.stderr
    try:
        bus = DynamixelBus(args.port, args.protocol, config=DynamixelBusConfig(baud=args.baud,
                                                                              timeout_s=args.timeout))
    except (OSError, ValueError) as exc:
        print(f"sbd calibrate dynamixel: cannot open {args.port}: {exc}", file=err)
        return 1
    try:
        found = bus.scan(args.ids, retries=2)
        absent = [i for i in args.ids if i not in found]
        if absent:
            print(f"sbd calibrate dynamixel: no answer from servo id(s) {', '.join(map(str, absent))} on "
                  f"{args.port} (Protocol {args.protocol}, {args.baud} bit/s)", file=err)
            return 1
        table = _model_table(args, found)
        limp = bus.set_torque(args.ids, False)
        if set(limp) != set(args.ids):
            print(f"sbd calibrate dynamixel: could not turn the torque off on id(s) "
                  f"{', '.join(str(i) for i in args.ids if i not in limp)}", file=err)
            return 1
        rec = RangeRecorder(args.ids, args.joints, table)
        done = threading.Event()
        if args.seconds is None:
            print("Torque is off. Move every joint by hand through its whole range, then press Enter.", file=out)
            threading.Thread(target=lambda: (sys.stdin.readline(), done.set()), daemon=True).start()
            deadline = None
        else:
            print(f"Torque is off. Move every joint by hand through its whole range ({args.seconds:g} s).",
                  file=out)
            deadline = time.monotonic() + args.seconds
        record(bus, rec, done, out, deadline)
        profile = rec.profile(args.directions, args.margin)
    except (CalibrationError, ProfileError, RegisterError) as exc:
        print(f"sbd calibrate dynamixel: {exc}; nothing written", file=err)
        return 1
    except (OSError, termios.error) as exc:
        print(f"sbd calibrate dynamixel: port {args.port}: {exc}", file=err)
        return 1
    finally:
        bus.close()
    stamp = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    header = [f"Dynamixel joint profile ({table.model}, Protocol {args.protocol}) for",
              "`sbd run device --driver dynamixel --profile FILE`.",
              f"Written by `sbd calibrate dynamixel` on {stamp}: ranges measured by hand; offset = centre of the",
              f"range, limits = the range around it less {args.margin} rad at each end."]
    save_profile(profile, args.out, header, rec.notes())
    for j in profile.joints:
        print(f"  {j.name:>12} (id {j.id:>3}): offset {j.offset:+.4f} rad  limits {j.lower:+.3f} .. {j.upper:+.3f} "
              f"rad  direction {j.direction:+d}", file=out)
    print(f"wrote {args.out}", file=out)
    return 0
