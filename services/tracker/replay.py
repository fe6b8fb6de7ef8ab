"""``sbd run tracker --source replay --file FILE [--speed X] [--entity E] [--entities a,b]
[--channels pose,joints,points,pixels] [--keep-time] [--loop] [--wait S] [--exit-at-end]``.

Republishes a recording of ``sbd record`` (either layout, ``session_file``: the JSON channels of today's files or
the msgpack ones of before Foxglove) in real time (or ``--speed`` times faster), so that a real session can
be re-run against a new matcher. By default only the trackers' channels (``pose``, ``joints``, ``points``,
``pixels``);
``--channels`` chooses others (any channel but ``srv`` and ``alive``), ``--entity`` / ``--entities`` keep only
those ids. Keys are moved into this service's ``--session``. Each message's ``t`` is shifted so that the recording
starts now (``session_file.ReplayClock``), or kept with ``--keep-time``. Messages are validated as any receiver
would: one that breaks its schema is skipped and counted, never sent. ``--wait S``: wait up to S seconds for a
subscriber to one of the replayed keys before starting (a matcher started after the replay misses nothing).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Iterator

from common import messages
from common.bus import Publisher
from common.config import ConfigError, option
from common.keys import CHANNEL_IDS, InvalidKeyError, parse_key
from common.service import Service
from services.tracker.options import TrackerOptions
from services.tracker.session_file import Recorded, ReplayClock, SessionFileError, read_metadata, read_session

TRACKER_CHANNELS = ["pose", "joints", "points", "pixels"]
REPLAYABLE = tuple(c for c in CHANNEL_IDS if c not in ("srv", "alive"))
SPIN_S = 0.002  # a message due within this is sent now (our choice: well under a 40 Hz tick)


@dataclass
class ReplayOptions(TrackerOptions):
    file: str = option("", "recording to replay (sbd record --out FILE)", metavar="FILE")
    speed: float = option(1.0, "replay speed: 2 plays twice as fast", gt=0)
    entity: str | None = option(None, "replay only this entity / robot (the key's id; with --entities: one more)",
                                id=True)
    entities: list[str] = option([], "replay only these entities / robots (the key's id; default: all)", id=True)
    channels: list[str] = option(TRACKER_CHANNELS, "channels to replay", choices=REPLAYABLE)
    keep_time: bool = option(False, "keep each message's t instead of shifting it to now")
    loop: bool = option(False, "start again at the end")
    wait: float = option(0.0, "s to wait for a subscriber before starting (0: start at once)", ge=0)
    exit_at_end: bool = option(False, "exit when the recording ends (without --loop)")

    def validate(self) -> None:
        super().validate()
        if not self.file:
            raise ConfigError("option 'file': say which recording to replay (--file FILE)")

    def selected_entities(self) -> set[str]:
        """The ids ``--entity`` and ``--entities`` keep (empty: every id)."""
        return set(self.entities) | ({self.entity} if self.entity is not None else set())


class ReplayTracker(Service):
    """A recorded session, republished."""

    name = "tracker"
    Options = ReplayOptions
    rate_hz = 100.0  # each tick sends what is due and sleeps to messages due within the tick

    def __init__(self, options: ReplayOptions) -> None:
        super().__init__(options)
        try:
            self.metadata = read_metadata(options.file)
            self.keys = self._scan()
        except SessionFileError as exc:
            raise ConfigError(f"option 'file': {exc}") from None
        self.pubs: dict[str, Publisher] = {}
        self.sent = 0
        self.skipped = 0     # messages that break their schema
        self.passes = 0      # times the recording was played to its end
        self.done = False
        self._it: Iterator[tuple[Recorded, str, tuple[str, ...]]] | None = None
        self._next: tuple[Recorded, str, tuple[str, ...]] | None = None
        self._clock: ReplayClock | None = None
        self._wait_until = 0.0
        self._started = False

    def default_id(self) -> str:
        return "replay"

    def _selected(self) -> Iterator[tuple[Recorded, str, tuple[str, ...]]]:
        """The recording's messages that this replay sends: (message, channel, ids)."""
        entities = self.options.selected_entities()
        for rec in read_session(self.options.file):
            try:
                parsed = parse_key(rec.key)
            except InvalidKeyError:
                continue
            if parsed.channel not in self.options.channels:
                continue
            if entities and parsed.ids and parsed.ids[0] not in entities:  # id-less channels (mode) pass
                continue
            yield rec, parsed.channel, parsed.ids

    def _scan(self) -> list[tuple[str, tuple[str, ...]]]:
        seen: dict[tuple[str, tuple[str, ...]], None] = {}
        for _, channel, ids in self._selected():
            seen.setdefault((channel, ids), None)
        return list(seen)

    def setup(self) -> None:
        for channel, ids in self.keys:
            self.pubs[self.bus.keys.channel_key(channel, *ids)] = self.publisher(channel, *ids)
        self._wait_until = time.monotonic() + self.options.wait
        if not self.keys:
            self.log.warning("%s has nothing on channels %s", self.options.file, ",".join(self.options.channels))

    def _restart(self) -> None:
        self._it = self._selected()
        self._next = next(self._it, None)
        if self._next is not None:
            self._clock = ReplayClock(first=self._next[0].received, start=time.monotonic(), wall_start=time.time(),
                                      speed=self.options.speed, keep_time=self.options.keep_time)

    def tick(self, now: float) -> None:
        if self.done:
            return
        if not self._started:
            if self.options.wait and time.monotonic() < self._wait_until and \
                    not any(p.matched for p in self.pubs.values()):
                return
            self._started = True
            self._restart()
            self.log.info("replaying %s at %gx", self.options.file, self.options.speed)
        horizon = time.monotonic() + self.loop.period
        while self._next is not None:
            rec, channel, ids = self._next
            due = self._clock.due(rec.received)
            wait = due - time.monotonic()
            if due > horizon:
                return
            if wait > SPIN_S:
                time.sleep(wait - SPIN_S / 2)
            self._send(rec, channel, ids)
            self._next = next(self._it, None)
        self.passes += 1
        if self.options.loop and self.keys:
            self._restart()
            return
        self.done = True
        self.log.info("replay of %s done: %d messages sent, %d skipped", self.options.file, self.sent, self.skipped)
        if self.options.exit_at_end:
            self.stop()

    def _send(self, rec: Recorded, channel: str, ids: tuple[str, ...]) -> None:
        try:
            msg = messages.decode(channel, rec.data)
        except messages.MessageError:
            self.skipped += 1
            return
        msg["t"] = self._clock.rewrite(msg["t"])
        self.pubs[self.bus.keys.channel_key(channel, *ids)].put(msg)
        self.sent += 1

    def status(self) -> dict:
        return {"source": self.options.source, "file": self.options.file,
                "recorded_session": self.metadata.get("session"), "speed": self.options.speed,
                "channels": list(self.options.channels),
                "keys": len(self.keys), "sent": self.sent, "skipped": self.skipped, "passes": self.passes,
                "started": self._started, "done": self.done}
