"""From per-frame marker observations to one entity's pose: two-marker people, heading from motion, and the
short-gap smoother.

- One marker: the marker's position and its own heading (its orientation on the floor).
- Two markers (a person's shoes, ``L+R``): the midpoint; heading from the person's motion — the direction of the
  displacement over the last ``heading_window`` seconds once it is at least ``heading_min_distance`` (so it is
  averaged over several steps and noise); until the person has moved, the mean orientation of the visible shoe
  markers (toes forward). While only one shoe is seen, the midpoint is that shoe plus its last known offset to
  the midpoint.
- Short gaps: a frame without the entity's markers within ``max_gap`` seconds of the last observation publishes
  a constant-velocity prediction (velocity over the same window); after that the entity is *lost*: nothing is
  published (no stale poses) until a marker is seen again, and its motion history starts afresh.

Time is injected: every call takes the frame's capture time ``t`` (docs/CONVENTIONS.md).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from common.geometry import wrap_angle
from common.config import check_fields, option

Observation = tuple[float, float, float]  # one marker on the floor: (x m, y m, heading rad)


@dataclass
class TrackConfig:
    """How observations become poses."""

    max_gap: float = option(0.15, ge=0)  # s a missing entity is predicted before it is lost (our choice: ~4 frames)
    # s of motion a person's heading is measured over (our choice: about a step)
    heading_window: float = option(0.5, gt=0)
    # m the person must move in the window for a new heading (our choice)
    heading_min_distance: float = option(0.05, gt=0)

    def validate(self) -> None:
        check_fields(self, ValueError, "{}")


class EntityTrack:
    """The pose of one entity over time, from the markers it wears (``ids``: one, or left+right shoes)."""

    def __init__(self, entity: str, ids: tuple[int, ...], config: TrackConfig | None = None) -> None:
        if len(ids) not in (1, 2):
            raise ValueError(f"entity {entity!r}: one or two marker ids, got {len(ids)}")
        self.entity = entity
        self.ids = ids
        self.config = config or TrackConfig()
        self.config.validate()
        self.history: deque[tuple[float, float, float]] = deque()  # observed (t, x, y) within the window
        self.last_seen = -math.inf
        self.last_pose: tuple[float, float, float] | None = None
        self.heading: float | None = None  # a person's heading from motion, once known
        self.offsets: dict[int, np.ndarray] = {}  # a shoe's offset to the midpoint, last seen with both
        self.lost = True
        self.state = "lost"  # of the last step: seen | predicted | lost
        # counters for status
        self.observed = 0
        self.predicted = 0
        self.lost_count = 0

    @property
    def person(self) -> bool:
        return len(self.ids) == 2

    def step(self, t: float, markers: dict[int, Observation]) -> tuple[float, float, float] | None:
        """The pose at ``t`` given this frame's markers (id → observation); None when not published."""
        seen = {i: markers[i] for i in self.ids if i in markers}
        if seen:
            return self._observe(t, seen)
        if not self.lost and t - self.last_seen <= self.config.max_gap and self.last_pose is not None:
            self.predicted += 1
            self.state = "predicted"
            vx, vy = self.velocity()
            dt = t - self.last_seen
            x, y, theta = self.last_pose
            return x + vx * dt, y + vy * dt, theta
        self.state = "lost"
        if not self.lost:
            self.lost = True
            self.lost_count += 1
            self.history.clear()
        return None

    def _observe(self, t: float, seen: dict[int, Observation]) -> tuple[float, float, float]:
        self.lost = False
        self.state = "seen"
        self.observed += 1
        if not self.person:
            (x, y, theta), = seen.values()
            self._remember(t, x, y)
        else:
            pts = {i: np.array(o[:2]) for i, o in seen.items()}
            if len(pts) == 2:
                mid = (pts[self.ids[0]] + pts[self.ids[1]]) / 2
                self.offsets = {i: mid - p for i, p in pts.items()}
            else:
                (i, p), = pts.items()
                mid = p + self.offsets.get(i, np.zeros(2))
            x, y = float(mid[0]), float(mid[1])
            self._remember(t, x, y)
            theta = self._motion_heading(x, y)
            if theta is None:
                theta = _mean_angle([o[2] for o in seen.values()])
        self.last_seen, self.last_pose = t, (x, y, theta)
        return self.last_pose

    def _remember(self, t: float, x: float, y: float) -> None:
        self.history.append((t, x, y))
        while len(self.history) > 2 and self.history[1][0] <= t - self.config.heading_window:
            self.history.popleft()

    def _motion_heading(self, x: float, y: float) -> float | None:
        _, x0, y0 = self.history[0]
        dx, dy = x - x0, y - y0
        if math.hypot(dx, dy) >= self.config.heading_min_distance:
            self.heading = math.atan2(dy, dx)
        return self.heading

    def velocity(self) -> tuple[float, float]:
        """Mean velocity over the observation window (m/s); 0 with fewer than two observations."""
        if len(self.history) < 2:
            return 0.0, 0.0
        t0, x0, y0 = self.history[0]
        t1, x1, y1 = self.history[-1]
        if t1 - t0 <= 0:
            return 0.0, 0.0
        return (x1 - x0) / (t1 - t0), (y1 - y0) / (t1 - t0)

    def status(self) -> dict:
        return {"ids": list(self.ids), "state": self.state, "observed": self.observed,
                "predicted": self.predicted, "lost": self.lost_count}


def _mean_angle(angles: list[float]) -> float:
    return float(wrap_angle(math.atan2(sum(math.sin(a) for a in angles), sum(math.cos(a) for a in angles))))
