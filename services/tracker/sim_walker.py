"""Simulated people walking in an arena: the leader of seed 000's demonstrations, without a tracker.

Two walkers share one interface (``step(dt) -> (x, y, theta)``, plus ``t`` and ``pose``):

- ``SimWalker``: random waypoints inside the arena (walls minus a margin). At each waypoint the person may pause
  (0.5-3 s), then turns on the spot toward the next waypoint at a bounded turn rate, then walks there in a straight
  line at a speed drawn per leg (0.3-1.2 m/s). The heading is the walking direction. Deterministic for a seed, and
  the path does not depend on the step size (phase changes happen at their exact time inside a step).
  ``step(dt, avoid=(x, y))`` makes the person walk around an obstacle (the robot): when it is within
  ``personal_space`` ahead on the way, they pick a new waypoint away from it.
- ``ScriptedWalker``: a path from a file, linearly interpolated in time (see ``load_path`` for the formats).

Poses are world-frame metres and radians (docs/WIRE.md §2.1), theta counter-clockwise from +x, wrapped to (-pi, pi].
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Protocol, Sequence

import numpy as np

from common.geometry import wrap_angle

Pose = tuple[float, float, float]  # (x m, y m, theta rad)

PHASES = ("turn", "walk", "pause")


class WalkerConfigError(ValueError):
    """A walker or arena setting is out of range; the message names the field."""


class PathError(ValueError):
    """A scripted path is malformed; the message names the row and field at fault."""


def check_dt(dt: object) -> float:
    """Validate a simulation time step (finite, >= 0) and return it as a float."""
    if isinstance(dt, bool) or not isinstance(dt, (int, float)) or not math.isfinite(dt) or dt < 0:
        raise ValueError(f"dt: expected a finite number of seconds >= 0, got {dt!r}")
    return float(dt)


def make_rng(seed: int | np.random.Generator | np.random.SeedSequence | None) -> np.random.Generator:
    """``numpy.random.default_rng(seed)``, passing a Generator through unchanged."""
    if isinstance(seed, np.random.Generator):
        return seed
    return np.random.default_rng(seed)


@dataclass(frozen=True)
class Arena:
    """A rectangular floor with walls; default 6×6 m centred on the origin (walls at ±3 m)."""

    x_min: float = -3.0  # m, wall at the low-x side; our choice (6×6 m lab floor)
    x_max: float = 3.0  # m, wall at the high-x side; our choice
    y_min: float = -3.0  # m, wall at the low-y side; our choice
    y_max: float = 3.0  # m, wall at the high-y side; our choice

    def __post_init__(self) -> None:
        for name in ("x_min", "x_max", "y_min", "y_max"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise WalkerConfigError(f"{name}: expected a finite number of metres, got {v!r}")
        if self.x_max <= self.x_min:
            raise WalkerConfigError(f"x_max ({self.x_max}) must be above x_min ({self.x_min})")
        if self.y_max <= self.y_min:
            raise WalkerConfigError(f"y_max ({self.y_max}) must be above y_min ({self.y_min})")

    def contains(self, x: float, y: float, margin: float = 0.0) -> bool:
        """Whether (x, y) lies inside the walls shrunk by ``margin`` metres."""
        return (self.x_min + margin <= x <= self.x_max - margin) and (self.y_min + margin <= y <= self.y_max - margin)

    def ray_distance(self, x: float, y: float, theta: float, margin: float = 0.0) -> float:
        """Distance from (x, y) along heading ``theta`` to the walls shrunk by ``margin`` (0 if already past
        them in that direction)."""
        c, s = math.cos(theta), math.sin(theta)
        d = math.inf
        if c > 1e-12:
            d = min(d, (self.x_max - margin - x) / c)
        elif c < -1e-12:
            d = min(d, (self.x_min + margin - x) / c)
        if s > 1e-12:
            d = min(d, (self.y_max - margin - y) / s)
        elif s < -1e-12:
            d = min(d, (self.y_min + margin - y) / s)
        return max(d, 0.0)


@dataclass(frozen=True)
class WalkerConfig:
    """Settings of ``SimWalker``."""

    arena: Arena = field(default_factory=Arena)  # the floor; 6×6 m, our choice
    margin: float = 0.4  # m kept from the walls by waypoints; our choice
    min_speed: float = 0.3  # m/s, slowest walking leg; our choice (slow stroll)
    max_speed: float = 1.2  # m/s, fastest walking leg; our choice (brisk walk, ~1.4 m/s is typical)
    min_pause: float = 0.5  # s, shortest pause at a waypoint; our choice
    max_pause: float = 3.0  # s, longest pause at a waypoint; our choice
    pause_probability: float = 0.6  # chance of pausing at a waypoint; our choice
    max_turn_rate: float = 2.5  # rad/s, turning on the spot; our choice (half a turn in ~1.3 s)
    min_leg: float = 1.0  # m, shortest distance to the next waypoint; our choice
    personal_space: float = 0.8  # m; an obstacle (the robot) this close ahead makes the person go elsewhere; our choice
    start: Pose | None = None  # starting pose; None: random inside the margin, seeded

    def __post_init__(self) -> None:
        for name in ("min_speed", "max_speed", "max_turn_rate", "min_leg", "personal_space"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise WalkerConfigError(f"{name}: expected a positive number, got {v!r}")
        for name in ("margin", "min_pause", "max_pause"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise WalkerConfigError(f"{name}: expected a number >= 0, got {v!r}")
        if self.max_speed < self.min_speed:
            raise WalkerConfigError(f"max_speed ({self.max_speed}) must be >= min_speed ({self.min_speed})")
        if self.max_pause < self.min_pause:
            raise WalkerConfigError(f"max_pause ({self.max_pause}) must be >= min_pause ({self.min_pause})")
        if not 0.0 <= self.pause_probability <= 1.0:
            raise WalkerConfigError(f"pause_probability: expected 0..1, got {self.pause_probability!r}")
        a = self.arena
        if 2 * self.margin >= min(a.x_max - a.x_min, a.y_max - a.y_min):
            raise WalkerConfigError(f"margin: {self.margin} m leaves no room inside the arena")
        if self.start is not None:
            if len(self.start) != 3 or not all(math.isfinite(float(v)) for v in self.start):
                raise WalkerConfigError(f"start: expected a finite (x, y, theta), got {self.start!r}")
            if not a.contains(float(self.start[0]), float(self.start[1])):
                raise WalkerConfigError(f"start: {self.start!r} is outside the arena")


# Named parameter sets of ``SimWalker`` (``sbd bench style --walker``). ``default`` is the person every figure of
# docs/ALGORITHMS.md §4 was tuned on; ``unseen`` is another person whom no tuning looks at: they walk faster and
# more evenly, turn slower, pause less often but longer, and take longer legs. Our choices.
WALKERS: dict[str, WalkerConfig] = {
    "default": WalkerConfig(),
    "unseen": WalkerConfig(min_speed=0.5, max_speed=1.4, min_pause=1.5, max_pause=5.0, pause_probability=0.35,
                           max_turn_rate=1.5, min_leg=1.8),
}


def walker_config(name: str) -> WalkerConfig:
    """The parameter set ``name`` of ``WALKERS``."""
    try:
        return WALKERS[name]
    except KeyError:
        raise WalkerConfigError(f"walker: unknown {name!r}; expected one of {', '.join(WALKERS)}") from None


class Walker(Protocol):
    """What a tracker's simulated source needs from a walker."""

    @property
    def t(self) -> float: ...

    @property
    def pose(self) -> Pose: ...

    def step(self, dt: float) -> Pose: ...


class SimWalker:
    """A person walking between random waypoints, pausing and turning on the spot; see the module docstring.

    ``phase`` is ``"turn"``, ``"walk"`` or ``"pause"`` (at the end of the last step); ``segment`` counts phase
    changes, so two successive ticks with the same ``segment`` lie in one phase.
    """

    def __init__(self, config: WalkerConfig | None = None,
                 seed: int | np.random.Generator | np.random.SeedSequence | None = 0) -> None:
        self.config = config or WalkerConfig()
        self._rng = make_rng(seed)
        c, a = self.config, self.config.arena
        if c.start is None:
            x = float(self._rng.uniform(a.x_min + c.margin, a.x_max - c.margin))
            y = float(self._rng.uniform(a.y_min + c.margin, a.y_max - c.margin))
            th = float(self._rng.uniform(-math.pi, math.pi))
        else:
            x, y, th = (float(v) for v in c.start)
        self._x, self._y, self._theta = x, y, float(wrap_angle(th))
        self._t = 0.0
        self.segment = 0
        self.speed = 0.0  # m/s of the current phase (walking speed, 0 otherwise)
        self._pause_left = 0.0
        self._new_leg()

    # -- state ------------------------------------------------------------------------------------------------
    @property
    def t(self) -> float:
        """Simulated time in seconds since the start."""
        return self._t

    @property
    def pose(self) -> Pose:
        return (self._x, self._y, self._theta)

    @property
    def waypoint(self) -> tuple[float, float]:
        return self._wp

    # -- internals --------------------------------------------------------------------------------------------
    def _sample_waypoint(self, away_from: tuple[float, float] | None = None) -> tuple[float, float]:
        c, a = self.config, self.config.arena
        best, best_d = (self._x, self._y), -1.0
        for _ in range(100):
            wx = float(self._rng.uniform(a.x_min + c.margin, a.x_max - c.margin))
            wy = float(self._rng.uniform(a.y_min + c.margin, a.y_max - c.margin))
            d = math.hypot(wx - self._x, wy - self._y)
            if away_from is not None and ((wx - self._x) * (away_from[0] - self._x)
                                          + (wy - self._y) * (away_from[1] - self._y)) > 0:
                continue  # leads toward the obstacle
            if d >= c.min_leg:
                return (wx, wy)
            if d > best_d:
                best, best_d = (wx, wy), d
        return best

    def _blocked(self, avoid: tuple[float, float]) -> bool:
        """Whether the obstacle is within personal space and ahead on the way to the waypoint."""
        ox, oy = avoid[0] - self._x, avoid[1] - self._y
        d = math.hypot(ox, oy)
        if d >= self.config.personal_space or d < 1e-9:
            return False
        hx, hy = self._wp[0] - self._x, self._wp[1] - self._y
        h = math.hypot(hx, hy)
        return h > 1e-9 and (ox * hx + oy * hy) / (d * h) > 0.5  # within 60° of the way

    def _new_leg(self, away_from: tuple[float, float] | None = None) -> None:
        self._wp = self._sample_waypoint(away_from)
        self._leg_speed = float(self._rng.uniform(self.config.min_speed, self.config.max_speed))
        self._set_phase("turn")

    def _set_phase(self, phase: str) -> None:
        self.phase = phase
        self.segment += 1
        self.speed = self._leg_speed if phase == "walk" else 0.0

    def _end_of_leg(self) -> None:
        c = self.config
        if float(self._rng.uniform()) < c.pause_probability:
            self._pause_left = float(self._rng.uniform(c.min_pause, c.max_pause))
            self._set_phase("pause")
        else:
            self._new_leg()

    # -- API --------------------------------------------------------------------------------------------------
    def step(self, dt: float, avoid: Sequence[float] | None = None) -> Pose:
        """Advance the simulation by ``dt`` seconds and return the new pose.

        ``avoid``: an obstacle's (x, y[, ...]) (the robot); when it is within ``personal_space`` ahead on the way,
        the person gives up the waypoint and turns toward a new one away from it (people walk around robots).
        """
        remaining = check_dt(dt)
        self._t += remaining
        if avoid is not None and self.phase in ("walk", "turn"):
            ob = (float(avoid[0]), float(avoid[1]))
            if math.isfinite(ob[0]) and math.isfinite(ob[1]) and self._blocked(ob):
                self._new_leg(away_from=ob)
        for _ in range(10_000):  # each pass finishes a phase or uses up the step
            if remaining <= 0.0:
                break
            if self.phase == "pause":
                if self._pause_left > remaining:
                    self._pause_left -= remaining
                    remaining = 0.0
                else:
                    remaining -= self._pause_left
                    self._pause_left = 0.0
                    self._new_leg()
            elif self.phase == "turn":
                target = math.atan2(self._wp[1] - self._y, self._wp[0] - self._x)
                err = float(wrap_angle(target - self._theta))
                need = abs(err) / self.config.max_turn_rate
                if need > remaining:
                    turn = math.copysign(self.config.max_turn_rate * remaining, err)
                    self._theta = float(wrap_angle(self._theta + turn))
                    remaining = 0.0
                else:
                    self._theta = float(wrap_angle(target))
                    remaining -= need
                    self._set_phase("walk")
            else:  # walk
                dx, dy = self._wp[0] - self._x, self._wp[1] - self._y
                dist = math.hypot(dx, dy)
                need = dist / self._leg_speed
                if dist > 1e-12 and need > remaining:
                    f = self._leg_speed * remaining / dist
                    self._x += f * dx
                    self._y += f * dy
                    remaining = 0.0
                else:
                    self._x, self._y = self._wp
                    remaining -= need
                    self._end_of_leg()
        return self.pose


# ---------------------------------------------------------------------------------------------------------------
# Scripted paths


@dataclass(frozen=True)
class ScriptedPath:
    """Timed way-poses: ``t`` strictly increasing seconds, ``x``/``y`` metres, ``theta`` radians or None (then the
    heading follows the motion)."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray | None = None

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @classmethod
    def from_rows(cls, rows: Iterable[Sequence[float]], source: str = "path") -> "ScriptedPath":
        """Build from rows ``(t, x, y)`` or ``(t, x, y, theta)``; all rows must have the same length."""
        data: list[list[float]] = []
        width = None
        names = ("t", "x", "y", "theta")
        for i, row in enumerate(rows):
            row = list(row)
            if len(row) not in (3, 4):
                raise PathError(f"{source}: row {i}: expected t,x,y[,theta], got {len(row)} values")
            if width is None:
                width = len(row)
            elif len(row) != width:
                raise PathError(f"{source}: row {i}: theta must be given on every row or on none")
            vals = []
            for name, v in zip(names, row):
                if isinstance(v, bool):
                    raise PathError(f"{source}: row {i}: {name}: expected a number, got {v!r}")
                try:
                    f = float(v)
                except (TypeError, ValueError):
                    raise PathError(f"{source}: row {i}: {name}: expected a number, got {v!r}") from None
                if not math.isfinite(f):
                    raise PathError(f"{source}: row {i}: {name}: not finite ({v!r})")
                vals.append(f)
            if data and vals[0] <= data[-1][0]:
                raise PathError(f"{source}: row {i}: t: must increase ({vals[0]} after {data[-1][0]})")
            data.append(vals)
        if len(data) < 1:
            raise PathError(f"{source}: no rows")
        arr = np.asarray(data, dtype=float)
        theta = arr[:, 3].copy() if arr.shape[1] == 4 else None
        return cls(t=arr[:, 0].copy(), x=arr[:, 1].copy(), y=arr[:, 2].copy(), theta=theta)


def _parse_csv(text: str, source: str) -> list[list[str]]:
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    rows = [[c.strip() for c in r] for r in csv.reader(io.StringIO("\n".join(lines)))]
    if not rows:
        raise PathError(f"{source}: no rows")
    head = rows[0]
    try:
        float(head[0])
        return rows
    except ValueError:
        pass
    cols = [h.lower() for h in head]
    for needed in ("t", "x", "y"):
        if needed not in cols:
            raise PathError(f"{source}: header: missing column {needed!r} (have {', '.join(head)})")
    order = [cols.index(n) for n in ("t", "x", "y")] + ([cols.index("theta")] if "theta" in cols else [])
    out = []
    for i, r in enumerate(rows[1:], start=1):
        if len(r) < len(cols):
            raise PathError(f"{source}: row {i}: expected {len(cols)} columns, got {len(r)}")
        out.append([r[j] for j in order])
    return out


def _parse_json(text: str, source: str) -> list[list[object]]:
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PathError(f"{source}: not valid JSON: {exc}") from None
    if not isinstance(data, list):
        raise PathError(f"{source}: expected a JSON list of points")
    rows: list[list[object]] = []
    for i, item in enumerate(data):
        if isinstance(item, dict):
            for needed in ("t", "x", "y"):
                if needed not in item:
                    raise PathError(f"{source}: row {i}: {needed}: missing")
            rows.append([item["t"], item["x"], item["y"]] + ([item["theta"]] if "theta" in item else []))
        elif isinstance(item, list):
            rows.append(item)
        else:
            raise PathError(f"{source}: row {i}: expected an object {{t, x, y[, theta]}} or a list [t, x, y[, theta]]")
    return rows


def parse_path(text: str, fmt: str, source: str = "path") -> ScriptedPath:
    """Parse path text; ``fmt`` is ``"csv"`` or ``"json"`` (see ``load_path``)."""
    if fmt == "csv":
        return ScriptedPath.from_rows(_parse_csv(text, source), source)
    if fmt == "json":
        return ScriptedPath.from_rows(_parse_json(text, source), source)
    raise PathError(f"format: unknown path format {fmt!r} (expected 'csv' or 'json')")


def load_path(path: str | Path) -> ScriptedPath:
    """Load a scripted path.

    - ``.json``: a list of ``{"t": s, "x": m, "y": m, "theta": rad}`` objects (``theta`` optional) or of
      ``[t, x, y]`` / ``[t, x, y, theta]`` lists.
    - anything else is CSV: rows ``t,x,y`` or ``t,x,y,theta``; blank lines and ``#`` comments are skipped; an
      optional header row names the columns (``t``, ``x``, ``y``, optional ``theta``, any order, extra columns
      ignored).

    ``t`` must strictly increase. ``theta`` is given on every row or on none; without it the heading follows the
    direction of motion (held while standing still).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise PathError(f"path: cannot read {str(p)!r}: {exc.strerror or exc}") from None
    return parse_path(text, "json" if p.suffix.lower() == ".json" else "csv", source=p.name)


class ScriptedWalker:
    """Plays a ``ScriptedPath``: linear interpolation of x, y (and of theta along the shorter arc when given).

    Time starts at the path's first ``t``. Before it the walker stands at the first point, after the last point it
    stands at the last one, unless ``loop`` (then the path repeats; a jump back to the start is not smoothed).
    """

    def __init__(self, path: ScriptedPath, loop: bool = False) -> None:
        self.path = path
        self.loop = bool(loop)
        self._t = float(path.t[0])
        n = path.t.size
        # Heading of each segment from the motion, held through standing segments.
        if path.theta is None:
            seg = np.full(max(n - 1, 0), np.nan)
            for i in range(n - 1):
                dx, dy = path.x[i + 1] - path.x[i], path.y[i + 1] - path.y[i]
                if math.hypot(dx, dy) > 1e-9:
                    seg[i] = math.atan2(dy, dx)
            last = next((h for h in seg if not np.isnan(h)), 0.0)
            for i in range(seg.size):
                if np.isnan(seg[i]):
                    seg[i] = last
                else:
                    last = seg[i]
            self._seg_heading = seg
            self._start_heading = float(seg[0]) if seg.size else 0.0
        else:
            self._seg_heading = None
            self._start_heading = float(path.theta[0])

    @property
    def t(self) -> float:
        return self._t

    @property
    def pose(self) -> Pose:
        return self.pose_at(self._t)

    def pose_at(self, t: float) -> Pose:
        """The pose at path time ``t`` (seconds, same clock as the file's ``t`` column)."""
        p = self.path
        t = float(t)
        if self.loop and p.duration > 0:
            t = p.t[0] + (t - p.t[0]) % p.duration
        n = p.t.size
        if n == 1 or t <= p.t[0]:
            x, y = float(p.x[0]), float(p.y[0])
            th = self._start_heading
            return (x, y, float(wrap_angle(th)))
        if t >= p.t[-1]:
            i, f = n - 2, 1.0
        else:
            i = int(np.searchsorted(p.t, t, side="right")) - 1
            f = (t - p.t[i]) / (p.t[i + 1] - p.t[i])
        x = float(p.x[i] + f * (p.x[i + 1] - p.x[i]))
        y = float(p.y[i] + f * (p.y[i + 1] - p.y[i]))
        if self._seg_heading is not None:
            th = float(self._seg_heading[i])
        else:
            given = np.asarray(p.theta, dtype=float)
            d = float(wrap_angle(given[i + 1] - given[i]))
            th = float(given[i] + f * d)
        return (x, y, float(wrap_angle(th)))

    def step(self, dt: float) -> Pose:
        """Advance by ``dt`` seconds and return the new pose."""
        self._t += check_dt(dt)
        return self.pose_at(self._t)


def make_walker(path: str | Path | None = None, config: WalkerConfig | None = None,
                seed: int | np.random.Generator | None = 0, loop: bool = False) -> SimWalker | ScriptedWalker:
    """A ``ScriptedWalker`` for a path file, else a random ``SimWalker``."""
    if path is not None:
        return ScriptedWalker(load_path(path), loop=loop)
    return SimWalker(config, seed)
