"""A simulated leader puppet (seed 001's cat): a 4-joint spine dancing through moves to a beat.

``SimPuppet(config, seed).step(dt) -> (names, positions)`` with ``names == JOINT_NAMES`` (head_tilt, body_roll,
body_pan, body_tilt, the wire order of ``joints/<entity>``) and positions in radians within ±``joint_limit``.

The tempo is drawn once per puppet (100-120 bpm, seed 001 danced to Daft Punk). The puppet dances a sequence of
moves, each a smooth periodic pattern locked to the beat, switching at a bar boundary every 2-4 bars (4 beats a bar)
with a one-beat cross-fade:

- ``nod``: head_tilt once a beat, a little body_tilt a quarter cycle later;
- ``sway``: body_roll side to side over two beats, the head following a little;
- ``twist``: body_pan over two beats, with some roll;
- ``bounce``: body_tilt once a beat, the head countering.

Amplitudes and phases are drawn per move instance, so the dance is not periodic; the next move is never the same as
the current one. Deterministic for a seed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from services.tracker.sim_walker import check_dt, make_rng

JOINT_NAMES: tuple[str, ...] = ("head_tilt", "body_roll", "body_pan", "body_tilt")

# move -> per joint: (amplitude low rad, amplitude high rad, cycles per beat, phase offset rad)
MOVES: dict[str, dict[str, tuple[float, float, float, float]]] = {
    "nod": {"head_tilt": (0.30, 0.50, 1.0, 0.0), "body_tilt": (0.05, 0.15, 1.0, math.pi / 2)},
    "sway": {"body_roll": (0.40, 0.75, 0.5, 0.0), "head_tilt": (0.05, 0.15, 0.5, math.pi / 2)},
    "twist": {"body_pan": (0.40, 0.75, 0.5, 0.0), "body_roll": (0.10, 0.20, 0.5, math.pi / 2)},
    "bounce": {"body_tilt": (0.20, 0.40, 1.0, 0.0), "head_tilt": (0.10, 0.25, 1.0, math.pi)},
}


class PuppetConfigError(ValueError):
    """A puppet setting is invalid; the message names the field."""


@dataclass(frozen=True)
class PuppetConfig:
    """Settings of ``SimPuppet``."""

    tempo_bpm: tuple[float, float] = (100.0, 120.0)  # range the tempo is drawn from; our choice (dance music, seed 001)
    bars_per_move: tuple[int, int] = (2, 4)  # a move lasts this many bars (inclusive range); our choice
    beats_per_bar: int = 4  # beats in a bar; common time, our choice
    crossfade_beats: float = 1.0  # beats to blend one move into the next; our choice
    moves: tuple[str, ...] = ("nod", "sway", "twist", "bounce")  # moves danced, from MOVES; our choice
    joint_limit: float = 1.0  # rad, every joint stays within ±this; our choice (a servo spine's range)

    def __post_init__(self) -> None:
        lo, hi = self.tempo_bpm
        if not (0 < lo <= hi and math.isfinite(hi)):
            raise PuppetConfigError(f"tempo_bpm: expected 0 < low <= high, got {self.tempo_bpm!r}")
        blo, bhi = self.bars_per_move
        if not (isinstance(blo, int) and isinstance(bhi, int) and 1 <= blo <= bhi):
            raise PuppetConfigError(f"bars_per_move: expected integers 1 <= low <= high, got {self.bars_per_move!r}")
        if not (isinstance(self.beats_per_bar, int) and self.beats_per_bar >= 1):
            raise PuppetConfigError(f"beats_per_bar: expected an integer >= 1, got {self.beats_per_bar!r}")
        if not (math.isfinite(self.crossfade_beats) and self.crossfade_beats >= 0):
            raise PuppetConfigError(f"crossfade_beats: expected a number >= 0, got {self.crossfade_beats!r}")
        if not self.moves:
            raise PuppetConfigError("moves: need at least one move")
        for m in self.moves:
            if m not in MOVES:
                raise PuppetConfigError(f"moves: unknown move {m!r} (known: {', '.join(sorted(MOVES))})")
        if not (math.isfinite(self.joint_limit) and self.joint_limit > 0):
            raise PuppetConfigError(f"joint_limit: expected a positive number, got {self.joint_limit!r}")


@dataclass(frozen=True)
class _MoveInstance:
    name: str
    start_beat: float  # beat at which it starts (fading in)
    end_beat: float  # beat at which the next move starts
    amp: np.ndarray  # (4,) rad
    cycles: np.ndarray  # (4,) cycles per beat
    phase: np.ndarray  # (4,) rad

    def positions(self, beat: float) -> np.ndarray:
        return self.amp * np.sin(2 * math.pi * self.cycles * (beat - self.start_beat) + self.phase)


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3 - 2 * x)


class SimPuppet:
    """The dancing leader puppet; see the module docstring. ``move`` names the move being danced."""

    names: tuple[str, ...] = JOINT_NAMES

    def __init__(self, config: PuppetConfig | None = None,
                 seed: int | np.random.Generator | np.random.SeedSequence | None = 0) -> None:
        self.config = config or PuppetConfig()
        self._rng = make_rng(seed)
        lo, hi = self.config.tempo_bpm
        self.tempo_bpm = float(self._rng.uniform(lo, hi))
        self._t = 0.0
        self._prev: _MoveInstance | None = None
        self._cur = self._new_move(0.0, None)

    @property
    def t(self) -> float:
        return self._t

    @property
    def beat(self) -> float:
        """Beats elapsed since the start."""
        return self._t * self.tempo_bpm / 60.0

    @property
    def move(self) -> str:
        return self._cur.name

    def _new_move(self, start_beat: float, previous: str | None) -> _MoveInstance:
        c, r = self.config, self._rng
        choices = [m for m in c.moves if m != previous] or list(c.moves)
        name = choices[int(r.integers(len(choices)))]
        bars = int(r.integers(c.bars_per_move[0], c.bars_per_move[1] + 1))
        amp = np.zeros(4)
        cycles = np.zeros(4)
        phase = np.zeros(4)
        flip = 1.0 if float(r.uniform()) < 0.5 else -1.0  # start to either side
        for joint, (alo, ahi, cyc, ph) in MOVES[name].items():
            i = JOINT_NAMES.index(joint)
            amp[i] = flip * float(r.uniform(alo, ahi))
            cycles[i] = cyc
            phase[i] = ph + float(r.normal(0.0, 0.15))
        return _MoveInstance(name, start_beat, start_beat + bars * c.beats_per_bar, amp, cycles, phase)

    def positions_now(self) -> np.ndarray:
        """Joint positions (rad, JOINT_NAMES order) at the current time."""
        beat = self.beat
        pos = self._cur.positions(beat)
        xf = self.config.crossfade_beats
        if self._prev is not None and xf > 0 and beat < self._cur.start_beat + xf:
            w = _smoothstep((beat - self._cur.start_beat) / xf)
            pos = w * pos + (1 - w) * self._prev.positions(beat)
        lim = self.config.joint_limit
        return np.clip(pos, -lim, lim)

    def step(self, dt: float) -> tuple[tuple[str, ...], tuple[float, ...]]:
        """Advance by ``dt`` seconds; returns ``(JOINT_NAMES, positions)``."""
        self._t += check_dt(dt)
        for _ in range(1000):
            if self.beat < self._cur.end_beat:
                break
            self._prev = self._cur
            self._cur = self._new_move(self._prev.end_beat, self._prev.name)
        return JOINT_NAMES, tuple(float(v) for v in self.positions_now())
