"""A simulated chain of position servos (seed 001's AX-12A spine), time injected.

Each joint moves toward its goal at no more than its speed limit (the chain's ``max_speed``, or a lower
per-command ``velocity``), and goals and positions stay within the joint's limits. A ``limp`` chain is what an
AX-12A with torque off is (docs/DEVICES.md §3.2: torque enable 0 = limp, moved by hand, how a puppet is read):
it holds still on its own, ignores commands, and is moved with `move_by_hand`. Turning torque back on holds the
position it was left at.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

from bodies import SpineBody


class ServoChain:
    """Joints ``joints`` with ``limits`` (``(lower, upper)`` rad, per joint) and ``max_speed`` (rad/s)."""

    def __init__(
        self,
        joints: Sequence[str],
        limits: Mapping[str, Sequence[float]] | Sequence[Sequence[float]],
        max_speed: float | Sequence[float] | Mapping[str, float],
        initial: Mapping[str, float] | Sequence[float] | None = None,
        limp: bool = False,
    ) -> None:
        self.names: tuple[str, ...] = tuple(joints)
        if not self.names or len(set(self.names)) != len(self.names):
            raise ValueError(f"joints: need distinct names, got {list(self.names)!r}")
        self._lower, self._upper = [], []
        for i, lim in enumerate(self._per_joint(limits, "limits")):
            lo, hi = (float(v) for v in lim)
            if not lo < hi:
                raise ValueError(f"limits: joint {self.names[i]!r} has lower {lo} >= upper {hi}")
            self._lower.append(lo)
            self._upper.append(hi)
        speeds = (
            [float(max_speed)] * len(self.names)
            if isinstance(max_speed, (int, float))
            else [float(v) for v in self._per_joint(max_speed, "max_speed")]
        )
        for n, v in zip(self.names, speeds):
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"max_speed: joint {n!r} must be > 0, got {v!r}")
        self.max_speed: tuple[float, ...] = tuple(speeds)
        start = [0.0] * len(self.names) if initial is None else [float(v) for v in self._per_joint(initial, "initial")]
        self._pos = [self._clip(i, v) for i, v in enumerate(start)]
        self._goal = list(self._pos)
        self._speed = list(self.max_speed)  # current per-joint speed limit
        self._vel = [0.0] * len(self.names)
        self._t: float | None = None
        self._limp = bool(limp)

    @classmethod
    def for_body(cls, body: SpineBody, initial: Mapping[str, float] | Sequence[float] | None = None,
                 limp: bool = False) -> ServoChain:
        """The chain of ``body`` (``bodies/spine.toml``): its joints, their ranges and speeds."""
        return cls(body.names, [(j.lower, j.upper) for j in body.joints], [j.max_speed for j in body.joints],
                   initial, limp)

    # ----------------------------------------------------------------------------------------- helpers

    def _per_joint(self, values: Any, field: str) -> list[Any]:
        if isinstance(values, Mapping):
            missing = [n for n in self.names if n not in values]
            if missing:
                raise ValueError(f"{field}: no value for joint {missing[0]!r}")
            return [values[n] for n in self.names]
        values = list(values)
        if len(values) != len(self.names):
            raise ValueError(f"{field}: {len(values)} values for {len(self.names)} joints")
        return values

    def _indexed(self, values: Mapping[str, float] | Sequence[float], field: str) -> dict[int, float]:
        """Values by joint index; a mapping may name a subset, a sequence must cover every joint."""
        if isinstance(values, Mapping):
            out = {}
            for name, v in values.items():
                if name not in self.names:
                    raise ValueError(f"{field}: unknown joint {name!r}")
                out[self.names.index(name)] = float(v)
        else:
            out = dict(enumerate(float(v) for v in self._per_joint(values, field)))
        for i, v in out.items():
            if not math.isfinite(v):
                raise ValueError(f"{field}: joint {self.names[i]!r} is not finite")
        return out

    def _clip(self, i: int, v: float) -> float:
        return min(max(v, self._lower[i]), self._upper[i])

    # ----------------------------------------------------------------------------------------- readings

    @property
    def limp(self) -> bool:
        return self._limp

    @property
    def positions(self) -> tuple[float, ...]:
        return tuple(self._pos)

    @property
    def goals(self) -> tuple[float, ...]:
        return tuple(self._goal)

    @property
    def velocities(self) -> tuple[float, ...]:
        """Speeds over the last step, rad/s (signed)."""
        return tuple(self._vel)

    @property
    def limits(self) -> tuple[tuple[float, float], ...]:
        return tuple(zip(self._lower, self._upper))

    def state(self) -> dict[str, Any]:
        """A `joints/<entity>` payload without ``t``."""
        return {"name": list(self.names), "position": list(self._pos), "velocity": list(self._vel)}

    # ----------------------------------------------------------------------------------------- commands

    def set_limp(self, limp: bool, now: float) -> None:
        """Torque off (``True``) or on; either way the chain holds where it is."""
        self.step(now)
        self._limp = bool(limp)
        self._goal = list(self._pos)
        self._vel = [0.0] * len(self.names)

    def command(
        self,
        position: Mapping[str, float] | Sequence[float],
        now: float,
        velocity: Mapping[str, float] | Sequence[float] | None = None,
    ) -> bool:
        """New goals (clamped to the limits), with optional per-joint speed limits (capped at ``max_speed``).

        Returns ``False``, changing nothing, while the chain is limp.
        """
        self.step(now)
        if self._limp:
            return False
        goals = self._indexed(position, "position")
        speeds = self._indexed(velocity, "velocity") if velocity is not None else {}
        for i, g in goals.items():
            self._goal[i] = self._clip(i, g)
            s = speeds.get(i, self.max_speed[i])
            self._speed[i] = min(max(abs(s), 0.0), self.max_speed[i])
        return True

    def move_by_hand(self, position: Mapping[str, float] | Sequence[float], now: float) -> bool:
        """Put joints where a hand moved them (within the limits). Only a limp chain can be moved by hand."""
        self.step(now)
        if not self._limp:
            return False
        for i, p in self._indexed(position, "position").items():
            self._pos[i] = self._clip(i, p)
            self._goal[i] = self._pos[i]
        return True

    def step(self, now: float) -> None:
        """Move toward the goals up to ``now``. A time before the chain's clock is ignored."""
        if self._t is None:
            self._t = float(now)
            return
        dt = now - self._t
        if dt <= 0.0:
            return
        self._t = float(now)
        if self._limp:
            self._vel = [0.0] * len(self.names)
            return
        for i, (p, g) in enumerate(zip(self._pos, self._goal)):
            reach = self._speed[i] * dt
            new = min(max(g, p - reach), p + reach)
            self._vel[i] = (new - p) / dt
            self._pos[i] = new
