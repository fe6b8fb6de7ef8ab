"""Robot profiles: what differs between the iRobot Create and the Create 2 (docs/DEVICES.md §2). The body's facts
(wheel base, wheel speed limit) come from its description, ``bodies/<name>.toml``; the rest is the device's."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Mapping

from bodies import load_body
from services.devices.create.protocol import Note

# Stream packets both robots send: bumps, distance, angle, charging state, voltage, current, charge,
# capacity, OI mode (docs/DEVICES.md §2.5); the Create 2 adds the wheel encoders 43/44.
BASE_STREAM_PACKETS: tuple[int, ...] = (7, 19, 20, 21, 22, 23, 25, 26, 35)
ENCODER_PACKETS: tuple[int, ...] = (43, 44)


def _default_songs() -> dict[str, tuple[Note, ...]]:
    # our choice: a rising major arpeggio for "happy", a falling minor third for "sad"
    return {
        "happy": (Note(72, 0.125), Note(76, 0.125), Note(79, 0.125), Note(84, 0.25)),
        "sad": (Note(67, 0.25), Note(64, 0.25), Note(60, 0.5)),
    }


class UnknownProfileError(ValueError):
    """A robot profile name that is not in PROFILES."""


class UnknownSongError(ValueError):
    """An action with no song in the profile."""


@dataclass(frozen=True)
class CreateProfile:
    """The facts of one robot model the driver needs."""

    name: str                                # profile name ("create" or "create2")
    baud: int                                # serial rate (Create 57600, Create 2 115200: docs/DEVICES.md §2.1)
    wheel_base: float                        # m between the wheels (bodies/<name>.toml)
    has_encoders: bool                       # packets 43/44 exist (Create 2 only, docs/DEVICES.md §2.5)
    has_stop: bool                           # opcodes 173 Stop / 7 Reset exist (Create 2 only, docs/DEVICES.md §2.1)
    max_song_number: int                     # highest song slot (OI specs: Create 15, Create 2 4)
    stream_packets: tuple[int, ...] = BASE_STREAM_PACKETS  # ids requested with 148 (docs/DEVICES.md §2.4)
    max_wheel_speed: float = 0.5             # m/s per wheel (bodies/<name>.toml; ±500 mm/s: docs/DEVICES.md §2.2)
    max_stream_frame: int = 172              # bytes per frame (172 at 115200, 86 at 57600; docs/DEVICES.md §2.4)
    song_slot: int = 0                       # slot songs are stored into before playing (our choice)
    songs: Mapping[str, tuple[Note, ...]] = field(default_factory=_default_songs)  # action -> notes (our choice)

    def song(self, action: str) -> tuple[Note, ...]:
        """The notes for ``action``; ``UnknownSongError`` lists the known ones."""
        try:
            return self.songs[action]
        except KeyError:
            raise UnknownSongError(
                f"no song for action {action!r} in profile {self.name!r}; known: {', '.join(sorted(self.songs))}"
            ) from None


def for_body(name: str, **device: Any) -> CreateProfile:
    """The profile of the body ``name`` (its wheel base and speed limit) with the device's own facts."""
    body = load_body(name)
    return CreateProfile(name=name, wheel_base=body.wheel_base, max_wheel_speed=body.max_wheel_speed, **device)


CREATE = for_body("create", baud=57600, has_encoders=False, has_stop=False, max_song_number=15,
                  max_stream_frame=86)
CREATE2 = for_body("create2", baud=115200, has_encoders=True, has_stop=True, max_song_number=4,
                   stream_packets=BASE_STREAM_PACKETS + ENCODER_PACKETS)

PROFILES: dict[str, CreateProfile] = {p.name: p for p in (CREATE, CREATE2)}


def get_profile(name: str) -> CreateProfile:
    """The profile called ``name`` ("create" or "create2"); ``UnknownProfileError`` lists the known ones."""
    try:
        return PROFILES[name]
    except KeyError:
        raise UnknownProfileError(f"unknown Create profile {name!r}; known: {', '.join(PROFILES)}") from None
