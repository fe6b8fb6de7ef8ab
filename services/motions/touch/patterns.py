"""Touch edges → touch patterns — pure, time injected (docs/TOUCH.md §2).

``touch/<robot>`` carries edges only (``{t, sensor, pressed}``); the receiver measures the presses. A pattern is
the press time of each sensor between its first press and the moment no sensor has been pressed for
``close_after_s`` (seed 002's interface: the clicking time of each sensor is the interpreter's input). Presses
may overlap; a sensor pressed twice in one pattern counts its total time. A press held longer than
``max_press_s`` is a contact, not a touch (a foot on the floor, the robot leaning on its stand): it leaves the
pattern and does not hold it open. Sensors matching ``ignore`` (shell patterns) are never part of one.
"""
from __future__ import annotations

import fnmatch
import math
from dataclasses import dataclass, field

CLOSE_AFTER_S = 0.5   # a pattern closes this long after its last release (ours; configurable)
MAX_PRESS_S = 10.0    # a press held longer is a contact, not a touch (ours)


@dataclass(frozen=True)
class TouchPattern:
    """Press time per sensor (s), the first press and the last release (the senders' ``t``)."""

    durations: dict[str, float]
    start: float
    end: float
    presses: int

    def as_dict(self) -> dict:
        return {"touch": dict(self.durations), "start": self.start, "end": self.end, "presses": self.presses}


@dataclass
class PatternCounts:
    edges: int = 0
    patterns: int = 0
    repeated: int = 0      # a press of a sensor already down, or a release of one already up (ignored)
    contacts: int = 0      # presses longer than max_press_s (dropped)
    ignored: int = 0       # edges of sensors matching `ignore`


@dataclass
class PatternBuilder:
    """Feed it ``edge(sensor, pressed, t)``; ``poll(now)`` returns a pattern once it has closed."""

    close_after_s: float = CLOSE_AFTER_S
    max_press_s: float = MAX_PRESS_S
    ignore: tuple[str, ...] = ()
    counts: PatternCounts = field(default_factory=PatternCounts)

    def __post_init__(self) -> None:
        for name in ("close_after_s", "max_press_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name}: expected a number of seconds > 0, got {v!r}")
        self._down: dict[str, float] = {}       # sensor -> t of its press, while held
        self._contact: set[str] = set()         # held past max_press_s: its release is not a touch
        self._total: dict[str, float] = {}      # finished presses of the open pattern
        self._start: float | None = None
        self._last_release = -math.inf
        self._presses = 0

    @property
    def held(self) -> list[str]:
        """Sensors pressed now (contacts included)."""
        return sorted(set(self._down) | self._contact)

    @property
    def open(self) -> bool:
        return self._start is not None

    def edge(self, sensor: str, pressed: bool, t: float) -> bool:
        """One ``touch`` edge; False when it changes nothing (counted)."""
        self.counts.edges += 1
        if any(fnmatch.fnmatchcase(sensor, p) for p in self.ignore):
            self.counts.ignored += 1
            return False
        if pressed:
            if sensor in self._down or sensor in self._contact:
                self.counts.repeated += 1
                return False
            self._down[sensor] = t
            if self._start is None:
                self._start = t
            self._presses += 1
            return True
        if sensor in self._contact:
            self._contact.discard(sensor)
            return True
        since = self._down.pop(sensor, None)
        if since is None:
            self.counts.repeated += 1
            return False
        self._total[sensor] = self._total.get(sensor, 0.0) + max(0.0, t - since)
        self._last_release = max(self._last_release, t)
        return True

    def poll(self, now: float) -> TouchPattern | None:
        """The pattern, once no touch has been held for ``close_after_s``; None while it is open (or empty)."""
        for sensor, since in list(self._down.items()):
            if now - since > self.max_press_s:   # a contact: out of the pattern
                del self._down[sensor]
                self._contact.add(sensor)
                self._presses -= 1
                self.counts.contacts += 1
        if self._start is None or self._down or now - self._last_release < self.close_after_s:
            return None
        durations, start, end, presses = self._total, self._start, self._last_release, self._presses
        self._total, self._start, self._last_release, self._presses = {}, None, -math.inf, 0
        if not durations:
            return None   # only contacts
        self.counts.patterns += 1
        return TouchPattern(dict(sorted(durations.items())), start, end, presses)

    def reset(self) -> None:
        """Forget the open pattern (the contacts held stay contacts)."""
        self._down.clear()
        self._total, self._start, self._last_release, self._presses = {}, None, -math.inf, 0
