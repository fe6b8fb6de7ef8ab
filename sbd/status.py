"""``sbd status``: the live services of a session (from liveliness) with each one's status reply."""
from __future__ import annotations

import argparse
import json

from common.bus import PEER_REFUSED, Bus, BusConfig
from sbd import security
from sbd.router import DEFAULT_ENDPOINT


def collect(bus: Bus, timeout: float = 1.0) -> list[dict]:
    """One status reply per live service; a service that does not answer gets ``{"error": ...}``."""
    rows = []
    for service, instance in bus.alive(timeout=timeout):
        try:
            reply = bus.call(bus.keys.srv(service, instance, "status"), timeout=timeout)
        except RuntimeError as exc:
            reply = {"error": str(exc)}
        rows.append({"service": service, "id": instance, **reply})
    return rows


def format_table(rows: list[dict]) -> str:
    header = ("SERVICE", "ID", "MODE", "UPTIME s", "TICK p99 ms", "MISSED", "REJECTED", "ERRORS")
    lines = [header]
    for r in rows:
        loop = r.get("loop", {})
        lines.append((r["service"], r["id"], r.get("mode", "?"), f"{r.get('uptime', float('nan')):.1f}",
                      f"{loop.get('tick', {}).get('p99_ms', float('nan')):.2f}", str(loop.get("missed", "")),
                      str(sum(r.get("rejected", {}).values())), str(r.get("errors", r.get("error", "")))))
    widths = [max(len(row[i]) for row in lines) for i in range(len(header))]
    return "\n".join("  ".join(c.ljust(w) for c, w in zip(row, widths)).rstrip() for row in lines)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd status", description=__doc__)
    parser.add_argument("--session", default="default")
    parser.add_argument("--mode", default="client", choices=("peer", "client"))
    parser.add_argument("--connect", action="append", metavar="EP",
                        help=f"router or peer to ask (default {DEFAULT_ENDPOINT})")
    parser.add_argument("--timeout", type=float, default=1.0)
    parser.add_argument("--json", action="store_true", help="print the replies as JSON")
    security.add_operator_tls(parser)
    args = parser.parse_args(argv)
    if args.tls is not None and args.mode == "peer":
        parser.error(PEER_REFUSED)
    with Bus(BusConfig(session=args.session, mode=args.mode, connect=args.connect or [DEFAULT_ENDPOINT])) as bus:
        rows = collect(bus, args.timeout)
    if args.json:
        print(json.dumps(rows, indent=2, default=str))
    elif rows:
        print(format_table(rows))
    else:
        print(f"no live services in session {args.session!r}")
    return 0
