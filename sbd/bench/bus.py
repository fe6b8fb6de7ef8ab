"""``sbd bench bus``: round-trip latency of a 64-byte message between two processes through the common layer
(encode + validate + decode on both sides), beside raw zenoh-python measured in the same run, and beside raw
zenoh-python with MessagePack alone (packed and unpacked on both sides, nothing validated): what the encoding
itself costs, the floor under the common layer's figure.

The echo runs in a child process; the two paths are measured in interleaved blocks so that machine noise
hits both alike. Goal (``goals``; the bench prints FAIL and exits 1 when it is not met): the common layer's
p50 at most ``GOAL_RATIO`` times raw zenoh's.

``--tls``: the same common-layer round trip through a router, over mutual TLS with the router's access control
(docs/SECURITY.md), beside plain TCP through a plain router, both measured in the same run (the routers in this
process, the echo's two client sessions in the child). Goal: TLS p50 at most ``TLS_GOAL_RATIO`` times plain's.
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
MP_PING, MP_PONG = "bench/msgpack/ping", "bench/msgpack/pong"
SESSION = "bench"
GOAL_RATIO = 1.1  # the common layer's p50 over raw zenoh-python's
TLS_GOAL_RATIO = 1.2  # mutual TLS + access control's p50 over plain TCP's, both through a router (our goal)
PING, PONG = "bench-ping", "bench-pong"  # the two identities of --tls (certificate common names)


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
        mp_pong = bus.session.declare_publisher(MP_PONG, **QOS["pose"])
        bus.session.declare_subscriber(MP_PING, lambda s: mp_pong.put(messages.pack(_unpack(s.payload.to_bytes()))))
        pong = bus.publisher("pose", "bench-pong")
        bus.subscribe("pose", lambda key, msg: pong.put(msg), "bench-ping")
        print("ready", flush=True)
        sys.stdin.read()  # until the parent closes our stdin
    finally:
        bus.close()
    return 0


def echo_secure(plain: str, secure: str, certs: str) -> int:
    """The child of ``--tls``: echoes common-layer pings on a plain client session and on a TLS one."""
    from sbd import security

    buses = [Bus(BusConfig(session=SESSION, mode="client", connect=[plain])),
             Bus(BusConfig(session=SESSION, mode="client", connect=[secure], tls=security.tls_for(certs, PONG)))]
    try:
        for bus in buses:
            pong = bus.publisher("pose", PONG)
            bus.subscribe("pose", lambda key, msg, pong=pong: pong.put(msg), PING)
        print("ready", flush=True)
        sys.stdin.read()
    finally:
        for bus in buses:
            bus.close()
    return 0


def _stats(samples: list[float]) -> dict:
    us = np.asarray(samples) * 1e6
    return {"p50_us": round(float(np.percentile(us, 50)), 1), "p99_us": round(float(np.percentile(us, 99)), 1),
            "n": len(samples)}


def measure_tls(n: int, block: int = 200) -> dict:
    """Round trips through a plain router and through a TLS router with access control, interleaved."""
    import tempfile

    from sbd import router, security

    with tempfile.TemporaryDirectory(prefix="sbd-bench-tls-") as tmp:
        security.init(tmp, identities=[PING, PONG])
        rights = {PING: security.Grants(puts=[f"pose/{PING}"], subs=[f"pose/{PONG}"]),
                  PONG: security.Grants(puts=[f"pose/{PONG}"], subs=[f"pose/{PING}"])}
        acl_file = f"{tmp}/acl.json"
        with open(acl_file, "w") as fh:
            json.dump(security.acl_of(rights), fh)
        plain, secure = f"tcp/127.0.0.1:{free_port()}", f"tls/127.0.0.1:{free_port()}"
        routers = [Bus(router.config([plain], [])), Bus(router.config([secure], [], tmp, acl_file))]
        buses = [Bus(BusConfig(session=SESSION, mode="client", connect=[plain])),
                 Bus(BusConfig(session=SESSION, mode="client", connect=[secure], tls=security.tls_for(tmp, PING)))]
        child = subprocess.Popen([sys.executable, "-m", "sbd.bench.bus", "--echo-tls", plain, secure, tmp],
                                 stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
        try:
            if child.stdout.readline().strip() != "ready":
                raise RuntimeError("the echo process did not start")
            got = threading.Event()
            pubs = []
            for bus in buses:
                pubs.append(bus.publisher("pose", PING))
                bus.subscribe("pose", lambda key, msg: got.set(), PONG)
            msg = payload()

            def once(pub) -> float:
                got.clear()
                start = time.perf_counter()
                pub.put(msg)
                if not got.wait(2.0):
                    raise RuntimeError("no reply within 2 s")
                return time.perf_counter() - start

            deadline = time.monotonic() + 10
            while not all(p.matched for p in pubs) and time.monotonic() < deadline:
                time.sleep(0.01)
            for _ in range(200):  # warm up both paths
                for pub in pubs:
                    once(pub)
            samples: list[list[float]] = [[], []]
            while len(samples[0]) < n:
                for got_samples, pub in zip(samples, pubs):
                    got_samples += [once(pub) for _ in range(block)]
        finally:
            child.stdin.close()
            child.wait(10)
            for bus in [*buses, *routers]:
                bus.close()
    result = {"plain": _stats(samples[0]), "tls": _stats(samples[1])}
    result["ratio_p50"] = round(result["tls"]["p50_us"] / result["plain"]["p50_us"], 3)
    return result


def tls_goals(result: dict) -> list[tuple[str, bool]]:
    ratio = result["ratio_p50"]
    return [(f"tls/plain p50 {ratio:.2f} ≤ {TLS_GOAL_RATIO:g}", ratio <= TLS_GOAL_RATIO)]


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
        mp_pub = bus.session.declare_publisher(MP_PING, **QOS["pose"])
        bus.session.declare_subscriber(MP_PONG, lambda s: (_unpack(s.payload.to_bytes()), got.set()))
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
        send_mp = lambda: mp_pub.put(messages.pack(msg))  # noqa: E731
        # warm up both paths (connections, routes) before measuring
        deadline = time.monotonic() + 10
        while not pub.matched and time.monotonic() < deadline:
            time.sleep(0.01)
        for _ in range(200):
            once(send_raw)
            once(send_mp)
            once(send_common)
        raw, mp, common = [], [], []
        while len(raw) < n:
            raw += [once(send_raw) for _ in range(block)]
            mp += [once(send_mp) for _ in range(block)]
            common += [once(send_common) for _ in range(block)]
    finally:
        child.stdin.close()
        child.wait(10)
        bus.close()

    result = {"common": _stats(common), "raw": _stats(raw), "msgpack": _stats(mp)}
    result["ratio_p50"] = round(result["common"]["p50_us"] / result["raw"]["p50_us"], 3)
    result["msgpack_ratio_p50"] = round(result["msgpack"]["p50_us"] / result["raw"]["p50_us"], 3)
    return result


def _unpack(data: bytes) -> object:
    """MessagePack as the common layer reads it (its codec, docs/WIRE.md §2.1), without validation."""
    return messages.unpack(data)


def goals(result: dict) -> list[tuple[str, bool]]:
    """``(what, met)`` for each goal of a ``measure`` result."""
    ratio = result["ratio_p50"]
    return [(f"ratio p50 {ratio:.2f} ≤ {GOAL_RATIO:g}", ratio <= GOAL_RATIO)]


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd bench bus", description=__doc__)
    parser.add_argument("--round-trips", type=int, default=4000, help="per path (default 4000)")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--tls", action="store_true", help="mutual TLS + access control beside plain TCP, "
                        "both through a router")
    parser.add_argument("--echo", help=argparse.SUPPRESS)
    parser.add_argument("--echo-tls", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.echo:
        return echo(args.echo)
    if args.echo_tls:
        return echo_secure(*args.echo_tls)
    if args.tls:
        result = measure_tls(args.round_trips)
        return report(result, tls_goals(result), args.json, "sbd bench bus --tls",
                      f"bus round trip through a router, 64-byte message, two processes, {result['plain']['n']} "
                      "round trips each", [("plain tcp", "plain"), ("mutual TLS + access control", "tls")])
    result = measure(args.round_trips)
    return report(result, goals(result), args.json, "sbd bench bus",
                  f"bus round trip, 64-byte message, two processes, peer to peer, {result['common']['n']} round "
                  "trips each", [("raw zenoh", "raw"), ("raw zenoh + msgpack", "msgpack"), ("common layer", "common")])


def report(result: dict, met: list[tuple[str, bool]], as_json: bool, name: str, title: str,
           rows: list[tuple[str, str]]) -> int:
    """Print ``result`` (JSON, or a table whose first row is the baseline) and its goals; 1 if one failed."""
    failed = [what for what, ok in met if not ok]
    if as_json:
        print(json.dumps({**result, "goals_failed": failed}))
        return 1 if failed else 0
    width = max(len(label) for label, _ in rows) + 2
    print(title)
    print(f"  {'path':<{width}}{'p50 µs':>10}{'p99 µs':>10}")
    for i, (label, key) in enumerate(rows):
        row = result[key]
        print(f"  {label:<{width}}{row['p50_us']:>10.1f}{row['p99_us']:>10.1f}" + ("   (baseline)" if i == 0 else ""))
    for what, ok in met:
        print(f"  goal: {what}: {'ok' if ok else 'FAIL'}")
    if failed:
        print(f"{name}: FAIL")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
