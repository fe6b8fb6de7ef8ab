"""Discrete actions (seed 000's happy/sad sounds): when a scripted teacher presses them, and how well a generation
places them. Pure: times are passed in, randomness takes a seed.

**Cues.** A style presses an action at a *situation* of the person it reacts to: ``stops`` (the person comes to a
halt after walking) or ``starts`` (the person sets off after standing). ``CueDetector`` tells them from the
person's positions: the speed, low-passed, must stay above ``moving_speed`` (or below ``still_speed``) for
``hold_s`` before the person counts as walking (or standing), so a stumble is no stop; a situation is the change
from one to the other, and a cue fires at most once every ``refractory_s``. The scripted teacher runs one on the
live person while it demonstrates; the demo runs the same one on the person of the play walk, which says where the
demonstrated situations recur.

**Scoring.** ``score(generated, expected, tol_s)``: a generated action is a hit when an expected one of the same
name lies within ``tol_s`` (each expected one matched once, in time order); precision is hits over generated,
recall hits over expected. ``random_baseline`` places the same number of each action at uniformly random times
over the same span, averaged over many draws: the score of right counts at the wrong times.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np

from common.config import check_fields, option

SITUATIONS = ("stops", "starts")
Event = tuple[float, str]  # (t s, action)


@dataclass(frozen=True)
class Cue:
    """Press ``action`` when the person ``when``s (one of ``SITUATIONS``)."""

    action: str
    when: str

    def __post_init__(self) -> None:
        if self.when not in SITUATIONS:
            raise ValueError(f"Cue.when: {self.when!r} is not one of {', '.join(SITUATIONS)}")
        if not self.action:
            raise ValueError("Cue.action: empty")


@dataclass(frozen=True)
class CueConfig:
    still_speed: float = option(0.12, gt=0)    # m/s: slower is standing (the demonstrator's leader_still_speed)
    moving_speed: float = option(0.25, gt=0)   # m/s: faster is walking (our choice: about half a slow walk)
    hold_s: float = option(0.4, gt=0)          # s a speed must hold before the state changes (our choice)
    tau_s: float = option(0.3, gt=0)           # s, low-pass of the speed (the demonstrator's leader_speed_tau)
    refractory_s: float = option(2.0, ge=0)    # s between two presses of one cue (our choice)

    def __post_init__(self) -> None:
        check_fields(self, ValueError, "CueConfig.{}")
        if self.moving_speed <= self.still_speed:
            raise ValueError("CueConfig.moving_speed: must be above still_speed")


class CueDetector:
    """``step(t, x, y)`` with each position of the person → the actions whose cue fired then."""

    def __init__(self, cues: Sequence[Cue], config: CueConfig | None = None) -> None:
        self.cues, self.config = tuple(cues), config or CueConfig()
        self.state: str | None = None          # "walking" | "standing" once known
        self.speed = 0.0                       # m/s, low-passed
        self._last: tuple[float, float, float] | None = None
        self._since: float | None = None       # when the speed last crossed into the other state's band
        self._fired: dict[Cue, float] = {}

    def step(self, t: float, x: float, y: float) -> list[str]:
        c = self.config
        if self._last is not None:
            t0, x0, y0 = self._last
            dt = t - t0
            if dt <= 0:
                return []
            a = 1.0 - math.exp(-dt / c.tau_s)
            self.speed += a * (math.hypot(x - x0, y - y0) / dt - self.speed)
        self._last = (t, x, y)
        band = "walking" if self.speed > c.moving_speed else "standing" if self.speed < c.still_speed else None
        if band is None or band == self.state:
            self._since = None
            return []
        if self._since is None:
            self._since = t
        if t - self._since < c.hold_s:
            return []
        before, self.state, self._since = self.state, band, None
        if before is None:
            return []  # the first state known is no change
        when = "stops" if band == "standing" else "starts"
        out = []
        for cue in self.cues:
            if cue.when == when and t - self._fired.get(cue, -math.inf) >= c.refractory_s:
                self._fired[cue] = t
                out.append(cue.action)
        return out


def cue_events(t: Sequence[float], xy: np.ndarray, cues: Sequence[Cue], config: CueConfig | None = None) -> list[Event]:
    """Every (t, action) the cues fire along a person's path (``xy``: N×2, at the times ``t``)."""
    detector = CueDetector(cues, config)
    return [(float(ti), a) for ti, (x, y) in zip(t, np.asarray(xy, float)[:, :2]) for a in detector.step(ti, x, y)]


def score(generated: Iterable[Event], expected: Iterable[Event], tol_s: float = 1.0) -> dict:
    """``{precision, recall, hits, generated, expected}`` (precision None with nothing generated, recall None with
    nothing expected)."""
    gen = sorted(generated)
    free = sorted(expected)
    n_expected = len(free)
    hits = 0
    for t, action in gen:
        best = None
        for k, (te, ae) in enumerate(free):
            if ae == action and abs(te - t) <= tol_s and (best is None or abs(te - t) < abs(free[best][0] - t)):
                best = k
        if best is not None:
            hits += 1
            free.pop(best)
    return {"precision": hits / len(gen) if gen else None, "recall": hits / n_expected if n_expected else None,
            "hits": hits, "generated": len(gen), "expected": n_expected}


def random_baseline(generated: Sequence[Event], expected: Sequence[Event], span: tuple[float, float],
                    tol_s: float = 1.0, draws: int = 200, seed: int = 0) -> dict:
    """The mean precision and recall of as many of each action as ``generated`` has (or, with none generated,
    as ``expected`` has) at uniformly random times in ``span``."""
    counts: dict[str, int] = {}
    for _, a in (generated or expected):
        counts[a] = counts.get(a, 0) + 1
    rng = np.random.default_rng(seed)
    p, r = [], []
    for _ in range(draws):
        fake = [(float(rng.uniform(*span)), a) for a, n in counts.items() for _ in range(n)]
        s = score(fake, expected, tol_s)
        if s["precision"] is not None:
            p.append(s["precision"])
        if s["recall"] is not None:
            r.append(s["recall"])
    return {"precision": float(np.mean(p)) if p else None, "recall": float(np.mean(r)) if r else None,
            "generated": sum(counts.values()), "draws": draws}
