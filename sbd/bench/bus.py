"""``sbd bench bus``: round-trip latency of a 64-byte message between two processes through the common layer
(encode + validate + decode on both sides), beside raw zenoh-python measured in the same run.

The echo runs in a child process; the two paths are measured in interleaved blocks so that machine noise
hits both alike. Goal (``goals``; the bench prints FAIL and exits 1 when it is not met): the common layer's
p50 at most ``GOAL_RATIO`` times raw zenoh's.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import threading
import time

import numpy as np

from common import messages
from common.bus import QOS, Bus, BusConfig
from sbd.procs import free_port

RAW_PING, RAW_PONG = "bench/raw/ping", "bench/raw/pong"
SESSION = "bench"
GOAL_RATIO = 1.1  # the common layer's p50 over raw zenoh-python's


def payload() -> dict:
    """A pose padded so that its MessagePack encoding is 64 bytes."""
    msg = {"t": time.time(), "x": 1.25, "y": -0.5, "theta": 0.3, "pad": ""}
    msg["pad"] = "x" * (64 - len(messages.pack(msg)))
    assert len(messages.pack(msg)) == 64
    return msg


def echo(endpoint: str) -> int:
    """The child: answers raw pings with raw pongs, and common-layer pings with common-layer pongs."""
    bus = Bus(BusConfig(session=SESSION, mode="peer", connect=[endpoint]))
    try:
        raw_pong = bus.session.declare_publisher(RAW_PONG, **QOS["pose"])  # the same QoS as the layer's
        bus.session.declare_subscriber(RAW_PING, lambda s: raw_pong.put(s.payload.to_bytes()))
        pong = bus.publisher("pose", "bench-pong")
        bus.subscribe("pose", lambda key, msg: pong.put(msg), "bench-ping")
        print("ready", flush=True)
        sys.stdin.read()  # until the parent closes our stdin
    finally:
        bus.close()
    return 0


def measure(n: int, block: int = 200) -> dict:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    bus = Bus(BusConfig(session=SESSION, mode="peer", listen=[endpoint]))
    child = subprocess.Popen([sys.executable, "-m", "sbd.bench.bus", "--echo", endpoint],
                             stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        if child.stdout.readline().strip() != "ready":
            raise RuntimeError("the echo process did not start")
        got = threading.Event()
        raw_pub = bus.session.declare_publisher(RAW_PING, **QOS["pose"])
        bus.session.declare_subscriber(RAW_PONG, lambda s: (s.payload.to_bytes(), got.set()))
        pub = bus.publisher("pose", "bench-ping")
        bus.subscribe("pose", lambda key, msg: got.set(), "bench-pong")
        msg = payload()
        raw_bytes = messages.pack(msg)

        def once(send) -> float:
            got.clear()
            start = time.perf_counter()
            send()
            if not got.wait(2.0):
                raise RuntimeError("no reply within 2 s")
            return time.perf_counter() - start

        send_raw = lambda: raw_pub.put(raw_bytes)  # noqa: E731
        send_common = lambda: pub.put(msg)  # noqa: E731
        # warm up both paths (connections, routes) before measuring
        deadline = time.monotonic() + 10
        while not pub.matched and time.monotonic() < deadline:
            time.sleep(0.01)
        for _ in range(200):
            once(send_raw)
            once(send_common)
        raw, common = [], []
        while len(raw) < n:
            raw += [once(send_raw) for _ in range(block)]
            common += [once(send_common) for _ in range(block)]
    finally:
        child.stdin.close()
        child.wait(10)
        bus.close()

    def stats(samples: list[float]) -> dict:
        us = np.asarray(samples) * 1e6
        return {"p50_us": round(float(np.percentile(us, 50)), 1), "p99_us": round(float(np.percentile(us, 99)), 1),
                "n": len(samples)}

    result = {"common": stats(common), "raw": stats(raw)}
    result["ratio_p50"] = round(result["common"]["p50_us"] / result["raw"]["p50_us"], 3)
    return result


def goals(result: dict) -> list[tuple[str, bool]]:
    """``(what, met)`` for each goal of a ``measure`` result."""
    ratio = result["ratio_p50"]
    return [(f"ratio p50 {ratio:.2f} ≤ {GOAL_RATIO:g}", ratio <= GOAL_RATIO)]


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd bench bus", description=__doc__)
    parser.add_argument("--round-trips", type=int, default=4000, help="per path (default 4000)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--echo", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.echo:
        return echo(args.echo)
    result = measure(args.round_trips)
    failed = [what for what, met in goals(result) if not met]
    if args.json:
        print(json.dumps({**result, "goals_failed": failed}))
    else:
        c, r = result["common"], result["raw"]
        print(f"bus round trip, 64-byte message, two processes, peer to peer, {c['n']} round trips each")
        print(f"  {'path':<14}{'p50 µs':>10}{'p99 µs':>10}")
        print(f"  {'raw zenoh':<14}{r['p50_us']:>10.1f}{r['p99_us']:>10.1f}   (baseline)")
        print(f"  {'common layer':<14}{c['p50_us']:>10.1f}{c['p99_us']:>10.1f}")
        for what, met in goals(result):
            print(f"  goal: {what}: {'ok' if met else 'FAIL'}")
        if failed:
            print("sbd bench bus: FAIL")
    return 1 if failed else 0

if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
