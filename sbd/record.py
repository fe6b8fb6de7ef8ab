"""``sbd record [--session S] --out FILE``: every message published in a session (``sbd/<session>/**``, not query
replies, not liveliness) into an MCAP file, with receive timestamps, until Ctrl-C / SIGTERM (or ``--duration``);
then a summary (messages per key). It answers ``srv/record/<id>/status`` (``{messages, flushed, keys, file}``:
``flushed`` is how many are safe on the disk) and holds ``alive/record/<id>`` (id: ``--id``, default ``record``).
The file layout is ``services/tracker/session_file``'s; replay it with ``sbd run tracker --source replay --file FILE``.

Crash safety: the chunk in progress is closed and flushed to the disk (fsync) every ``--flush-interval`` seconds
(1 s), so a crash loses at most about that much; such a file has no footer and is still read by the replay.
"""
from __future__ import annotations

import queue
import signal
import threading
import time
from dataclasses import dataclass

from common.bus import Bus
from common.config import CommonOptions, ConfigError, option, parse
from common.log import get_logger, setup_logging
from common.service import bus_config
from services.tracker.session_file import SessionWriter

log = get_logger("sbd.record")
SKIP = ("srv", "alive")  # queryables and liveliness tokens are not publications


@dataclass
class RecordOptions(CommonOptions):
    out: str = option("", "MCAP file to write", metavar="FILE")
    duration: float = option(0.0, "stop after this many seconds (0: until Ctrl-C / SIGTERM)", ge=0)
    flush_interval: float = option(1.0, "s between flushes to the disk: what a crash can lose at most", gt=0)

    def validate(self) -> None:
        super().validate()
        if not self.out:
            raise ConfigError("option 'out': say where to write the recording (--out FILE)")


def summary(counts: dict[str, int], seconds: float, path: str) -> str:
    width = max([len(k) for k in counts] + [3])
    lines = [f"{key:<{width}}  {n}" for key, n in sorted(counts.items())]
    total = sum(counts.values())
    lines.append(f"{total} messages on {len(counts)} keys in {seconds:.1f} s -> {path}")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    options = parse(RecordOptions, argv, prog="sbd record", description=__doc__.split("\n\n")[0])
    setup_logging(options.log_level)
    stop = threading.Event()  # set by SIGINT/SIGTERM: the loop ends between two writes, never inside one
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.set())
    inbox: queue.SimpleQueue[tuple[str, bytes, float]] = queue.SimpleQueue()
    writer = SessionWriter(options.out, options.session)
    bus = None
    sub = None
    started = time.monotonic()
    try:
        bus = Bus(bus_config(options))
        prefix = bus.keys.prefix + "/"

        def on_sample(sample) -> None:  # a Zenoh thread: stamp, queue, return
            received = time.time()
            key = str(sample.key_expr)
            if key[len(prefix):].split("/", 1)[0] in SKIP:
                return
            inbox.put((key, sample.payload.to_bytes(), received))

        sub = bus.session.declare_subscriber(bus.keys.everything(), on_sample)
        name = options.id or "record"
        bus.queryable(bus.keys.srv("record", name, "status"), lambda request: {
            "service": "record", "id": name, "file": options.out, "uptime": round(time.monotonic() - started, 3),
            "messages": writer.total, "flushed": writer.flushed, "keys": len(writer.counts)})
        bus.alive_token("record", name)
        log.info("recording %s** to %s", prefix, options.out)
        next_flush = time.monotonic() + options.flush_interval
        deadline = started + options.duration if options.duration else float("inf")
        while not stop.is_set() and time.monotonic() < deadline:
            wake = min(next_flush, deadline, time.monotonic() + 0.1)  # 0.1: how soon a signal is noticed
            try:
                writer.write(*inbox.get(timeout=max(0.0, wake - time.monotonic())))
            except queue.Empty:
                pass
            if time.monotonic() >= next_flush:
                writer.flush()
                next_flush = time.monotonic() + options.flush_interval
    finally:
        if sub is not None:
            sub.undeclare()
        if bus is not None:
            bus.close()
        while True:  # what arrived before the session closed
            try:
                writer.write(*inbox.get_nowait())
            except queue.Empty:
                break
        writer.close()
        print(summary(dict(writer.counts), time.monotonic() - started, options.out), flush=True)
    return 0
