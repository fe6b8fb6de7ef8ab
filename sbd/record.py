"""``sbd record [--session S] --out FILE``: every message published in a session (``sbd/<session>/**``, not query
replies, not liveliness) into an MCAP file, with receive timestamps, until Ctrl-C / SIGTERM (or ``--duration``);
then a summary (messages per key). It answers ``srv/record/<id>/status`` (``{messages, flushed, keys, file}``:
``flushed`` is how many are safe on the disk) and holds ``alive/record/<id>`` (id: ``--id``, default ``record``).
The file is what Foxglove opens (docs/FOXGLOVE.md): a JSON-schema'd channel per key and Foxglove's own schemas
beside them (``services/dashboard/foxglove``), written by the Foxglove SDK's MCAP writer; the layout is
``services/tracker/session_file``'s version 2. Replay it with ``sbd run tracker --source replay --file FILE``.

Crash safety: the chunk in progress is closed and flushed to the disk (fsync) every ``--flush-interval`` seconds
(1 s), so a crash loses at most about that much; such a file has no footer and is still read by the replay.
"""
from __future__ import annotations

import os
import queue
import signal
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

import foxglove
from foxglove.mcap import MCAPCompression, MCAPWriteOptions

from common.bus import Bus
from common.config import CommonOptions, ConfigError, option
from common.log import get_logger, setup_logging
from common.service import bus_config
from services.dashboard.foxglove import SessionLog
from services.dashboard.state import DashboardConfig
from services.tracker.session_file import METADATA_NAME

log = get_logger("sbd.record")
SKIP = ("srv", "alive")  # queryables and liveliness tokens are not publications
VERSION = "2"            # the file layout (services/tracker/session_file: 1 was msgpack, before Foxglove)


class SessionWriter:
    """Appends received messages to an MCAP file through the Foxglove SDK's writer; ``flush()`` makes everything
    so far safe on disk, ``close()`` writes the summary and footer (a complete, indexed file)."""

    def __init__(self, path: str | Path, session: str, chunk_size: int = 256 * 1024,
                 metadata: dict[str, str] | None = None, arena_m: float = DashboardConfig.arena_m) -> None:
        self.path = Path(path)
        self._fh: BinaryIO = open(self.path, "wb")  # ours, not the SDK's: flush() fsyncs it
        context = foxglove.Context()  # this file's channels only: not the global context, not another writer's
        self._writer = foxglove.open_mcap(self._fh, context=context, writer_options=MCAPWriteOptions(
            compression=MCAPCompression.Zstd, chunk_size=chunk_size, profile="",
            compression_threads=0))  # chunks of 256 KiB: a thread per core buys nothing on a 2-core machine
        self._writer.write_metadata(METADATA_NAME, {"session": session, "recorder": "sbd record", "version": VERSION,
                                                    "started": f"{time.time():.6f}", **(metadata or {})})
        self.log = SessionLog(context, DashboardConfig(arena_m=arena_m))
        self.flushed = 0   # messages safe on the disk
        self.closed = False

    @property
    def counts(self) -> Counter[str]:
        """Messages written per key."""
        return self.log.counts

    @property
    def total(self) -> int:
        """Messages written."""
        return self.log.total

    def write(self, key: str, data: bytes, received: float) -> None:
        """One message: ``key``, its payload bytes, its receive time (``time.time()`` seconds)."""
        self.log.write(key, data, received)

    def flush(self) -> None:
        """Close the chunk in progress and push it to the disk (fsync); nothing to do when nothing is new."""
        if self.flushed == self.total:
            return
        total = self.total
        self._writer.flush()
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.flushed = total

    def close(self) -> None:
        """Write the summary and footer."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.close()
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self.flushed = self.total
        finally:
            self._fh.close()


@dataclass
class RecordOptions(CommonOptions):
    out: str = option("", "MCAP file to write", metavar="FILE")
    duration: float = option(0.0, "stop after this many seconds (0: until Ctrl-C / SIGTERM)", ge=0)
    flush_interval: float = option(1.0, "s between flushes to the disk: what a crash can lose at most", gt=0)
    arena: float = option(DashboardConfig.arena_m, "side of the square arena drawn in /arena, m", gt=0)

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
    from sbd import security

    # --tls DIR: as the lab operator (docs/SECURITY.md §3)
    options = security.parse_tool(RecordOptions, argv, prog="sbd record", description=__doc__.split("\n\n")[0])
    setup_logging(options.log_level)
    stop = threading.Event()  # set by SIGINT/SIGTERM: the loop ends between two writes, never inside one
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.set())
    inbox: queue.SimpleQueue[tuple[str, bytes, float]] = queue.SimpleQueue()
    writer = SessionWriter(options.out, options.session, arena_m=options.arena)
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
