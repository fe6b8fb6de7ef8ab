"""What a planar goal falls back on when the live window matches the training data badly (docs/ALGORITHMS.md
§4.3): the training data's own match costs as a scale, the style's typical relation to the person, and the goals
of the few best matches.

A short demonstration shows few situations; when the person does what it never showed, the best match is far
worse than anything the demonstration matched to itself, and its goal (where the follower stood relative to the
leader) is an accident of the nearest frame. ``dancer``'s options ``confidence`` and ``top_k``
(``services/matcher/algorithms.py``) use what is here:

- ``self_match_costs``: leave-one-out costs, the best cost of a training window against the rest of the training
  data (its own neighbourhood and that neighbourhood's mirror image left out): how well the demonstration
  matches itself, the scale against which a live cost is judged;
- ``typical_relation``: the demonstration's median distance, |bearing| of the follower seen from the leader and
  |bearing| of the leader seen from the follower (unsigned: a style is taken to be symmetric, §1.1);
- ``toward_typical``: a goal moved part of the way toward that relation, keeping its side;
- ``blend_goals``: a cost-weighted mean of several goals, each brought onto the side of the first.

Planar only: a goal is ``rel = (x, y, theta)``, the follower's pose in the leader's frame (docs/WIRE.md §4.1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from common import fidelity
from common.geometry import wrap_angle

from .datasets import MIRROR_SUFFIX
from .search import DataIndex


@dataclass
class TrainingData:
    """What an algorithm may read of the training data, in the search's frame order (mirror images included)."""

    X: np.ndarray          # N×F normalised, weighted features (docs/ALGORITHMS.md §1.2)
    index: DataIndex
    window: int            # W, live ticks compared
    rel: np.ndarray | None  # N×3 follower pose in the leader's frame (planar), None for joints
    leader: np.ndarray | None = None    # N×3 leader poses (planar), None for joints or not given
    follower: np.ndarray | None = None  # N×3 follower poses (planar), None for joints or not given


def planar_rel(leader: np.ndarray, follower: np.ndarray) -> np.ndarray:
    """Per frame the follower's pose in the leader's frame (as the engine's target ``rel``)."""
    leader = np.asarray(leader, dtype=np.float64)
    follower = np.asarray(follower, dtype=np.float64)
    c, s = np.cos(leader[:, 2]), np.sin(leader[:, 2])
    dx, dy = follower[:, 0] - leader[:, 0], follower[:, 1] - leader[:, 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(follower[:, 2] - leader[:, 2])], axis=1)


def from_engine(engine: Any) -> TrainingData:
    """The training data of a ``MatcherEngine`` as its search sees it (features recomputed through its
    normaliser: the same numbers the search holds)."""
    mats = [engine.normaliser.apply(engine._raw_features(d)) for d in engine._searched()]
    X = np.concatenate(mats, axis=0) if mats else np.zeros((0, engine.normaliser.scale.shape[0]))
    rel = planar_rel(engine._leader, engine._follower) if engine.config.features == "planar" else None
    planar = engine.config.features == "planar"
    return TrainingData(X=X, index=engine.index, window=engine.W, rel=rel,
                        leader=engine._leader if planar else None, follower=engine._follower if planar else None)


def _partner(index: DataIndex) -> np.ndarray:
    """Per dataset the number of its mirror image (or original), -1 when it has none."""
    where = {name: k for k, name in enumerate(index.names)}
    out = np.full(len(index.names), -1, dtype=np.int64)
    for k, name in enumerate(index.names):
        other = name[:-len(MIRROR_SUFFIX)] if name.endswith(MIRROR_SUFFIX) else name + MIRROR_SUFFIX
        out[k] = where.get(other, -1)
    return out


def window_costs(X: np.ndarray, index: DataIndex, W: int, queries: np.ndarray) -> np.ndarray:
    """``D(q, j)`` for each query frame ``q`` (whose full window fits its dataset) against every frame ``j``:
    the windowed cost of docs/ALGORITHMS.md §1.3 with training frames as the live window; ``+inf`` where ``j``'s
    window crosses its dataset's start."""
    n = index.n
    queries = np.asarray(queries, dtype=np.int64)
    out = np.full((queries.size, n), np.inf)
    if n < W or queries.size == 0:
        return out
    xx = np.einsum("ij,ij->i", X, X)
    rows = (queries[:, None] - (W - 1) + np.arange(W)[None, :]).reshape(-1)  # q's window, oldest first
    Q = X[rows]
    M = (xx[rows][:, None] + xx[None, :] - 2.0 * (Q @ X.T)).reshape(queries.size, W, n)
    D = np.zeros((queries.size, n - W + 1))
    for w in range(W):  # window frame w of q against frame j - (W-1) + w
        D += M[:, w, w:n - W + 1 + w]
    np.maximum(D, 0.0, out=D)  # rounding of the expanded square
    out[:, W - 1:] = D
    out[:, index.pos < W - 1] = np.inf
    return out


def self_match_costs(data: TrainingData, exclude_frames: int, max_queries: int = 256) -> np.ndarray:
    """Leave-one-out costs of up to ``max_queries`` training windows spread evenly over the data: each one's best
    cost against the frames outside its own neighbourhood (``exclude_frames`` either side, in its dataset and in
    that dataset's mirror image). Empty when no window fits."""
    index, W = data.index, data.window
    ok = np.flatnonzero(index.pos >= W - 1)
    if ok.size == 0:
        return np.zeros(0)
    queries = ok[np.unique(np.linspace(0, ok.size - 1, min(max_queries, ok.size)).round().astype(np.int64))]
    D = window_costs(data.X, index, W, queries)
    partner = _partner(index)
    for r, q in enumerate(queries):
        k, pos = int(index.dataset[q]), int(index.pos[q])
        for kk in (k, int(partner[k])):
            if kk < 0:
                continue
            lo = int(index.starts[kk]) + max(0, pos - exclude_frames)
            hi = int(index.starts[kk]) + min(int(index.lengths[kk]), pos + exclude_frames + 1)
            D[r, lo:hi] = np.inf
    best = D.min(axis=1)
    return best[np.isfinite(best)]


@dataclass(frozen=True)
class Relation:
    """A style's typical relation to the person: distance (m), |bearing| of the follower seen from the leader
    and |bearing| of the leader seen from the follower (rad, both in [0, pi])."""

    distance: float
    bearing: float
    look: float


def _polar(rel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(distance, bearing of the follower from the leader, bearing of the leader from the follower) per row."""
    x, y, th = rel[..., 0], rel[..., 1], rel[..., 2]
    return np.hypot(x, y), np.arctan2(y, x), wrap_angle(np.arctan2(-y, -x) - th)


def typical_relation(rel: np.ndarray) -> Relation:
    """Medians over the training frames (unsigned angles: which side is the walk's accident)."""
    d, b, look = _polar(np.asarray(rel, dtype=np.float64).reshape(-1, 3))
    return Relation(float(np.median(d)), float(np.median(np.abs(b))), float(np.median(np.abs(look))))


def _from_polar(d: float, b: float, look: float) -> list[float]:
    x, y = d * math.cos(b), d * math.sin(b)
    return [x, y, float(wrap_angle(math.atan2(-y, -x) - look))]


PARTS = ("relation", "distance", "look")  # what ``toward_typical`` moves: all three, or one


def toward_typical(rel: Sequence[float], typical: Relation, alpha: float, parts: str = "relation") -> list[float]:
    """``rel`` moved the share ``alpha`` (0..1) of the way toward ``typical`` in distance, bearing and look
    (``parts`` "relation"; "distance" or "look": that one alone), each angle keeping its side (its sign)."""
    d, b, look = (float(v) for v in _polar(np.asarray(rel, dtype=np.float64)))
    if parts in ("relation", "distance"):
        d = d + alpha * (typical.distance - d)
    if parts == "relation":
        b = b + alpha * float(wrap_angle(math.copysign(typical.bearing, b) - b))
    if parts in ("relation", "look"):
        look = look + alpha * float(wrap_angle(math.copysign(typical.look, look) - look))
    return _from_polar(d, b, look)


def blend_goals(rels: np.ndarray, weights: np.ndarray) -> list[float]:
    """The weighted mean goal of ``rels`` (K×3, the first the chosen one), in distance, bearing and look; a
    goal on the other side of the leader than the first is taken in its mirror image (the style is symmetric,
    §1.1), so two sides never average to straight behind."""
    rels = np.asarray(rels, dtype=np.float64).reshape(-1, 3)
    w = np.asarray(weights, dtype=np.float64).reshape(-1)
    d, b, look = _polar(rels)
    flip = np.sign(b) * math.copysign(1.0, b[0]) < 0
    b = np.where(flip, -b, b)
    look = np.where(flip, -look, look)
    w = w / w.sum()
    # angles as offsets from the first (wrapped), so a mean near +-pi does not fold
    b2 = b[0] + float(np.dot(w, wrap_angle(b - b[0])))
    l2 = look[0] + float(np.dot(w, wrap_angle(look - look[0])))
    return _from_polar(float(np.dot(w, d)), b2, l2)


# -- balance: the chosen frames' style values against the demonstration's -----------------------------------------
def frame_values(data: TrainingData) -> np.ndarray | None:
    """Per training frame the fidelity's style features (``common.fidelity.FEATURES``; the mirrored ones
    unsigned), as ``fidelity.signature`` computes them: positions at the frame, motion from it to the next
    (what its target plays). N×F, or None without planar poses."""
    if data.leader is None or data.follower is None:
        return None
    index = data.index
    names = fidelity.FEATURES
    out = np.zeros((index.n, len(names)))
    rate = 1.0  # speed and turn rate in units per frame: the bins are quantiles, the unit does not matter
    for k in range(len(index.names)):
        lo, hi = int(index.starts[k]), int(index.ends[k])
        if hi - lo < 2:
            continue
        sig = fidelity.signature(data.leader[lo:hi], data.follower[lo:hi], rate)
        for f, name in enumerate(names):
            v = np.abs(sig[name]) if name in fidelity.MIRRORED else sig[name]
            if name in ("speed", "turn_rate"):  # sample j: the motion from frame j to j + 1
                out[lo:hi - 1, f], out[hi - 1, f] = v, v[-1]
            else:  # sample j: the positions of frame j + 1
                out[lo + 1:hi, f], out[lo, f] = v, v[0]
    return out


class Balance:
    """How often the chosen frames fall in each quantile bin of each style feature (exponentially forgotten
    over ``tau_s``), against the share of the training frames in that bin; a frame whose bins are over-used
    gets its cost multiplied by ``prod_f (share_f / demo_share_f) ** (strength / F)`` over its over-used
    bins. Nearest-neighbour matching keeps the robot in whatever relation it is in; this pulls the played
    distribution of distance, bearing, speed, turn rate and facing toward the demonstration's, the
    distributions the fidelity compares (docs/ALGORITHMS.md §4.3), without pulling toward one typical value."""

    def __init__(self, values: np.ndarray, bins: int, tau_s: float, strength: float, warmup_s: float) -> None:
        values = np.asarray(values, dtype=np.float64)
        self.n, self.F = values.shape
        self.bins, self.tau_s, self.strength, self.warmup_s = bins, tau_s, strength, warmup_s
        self.bin = np.zeros((self.n, self.F), dtype=np.int64)
        self.demo = np.zeros((self.F, bins))
        for f in range(self.F):
            # a value on an edge goes below it: a run of ties (standing still) is one bin, not the next one's
            edges = np.unique(np.quantile(values[:, f], np.linspace(0.0, 1.0, bins + 1)[1:-1]))
            self.bin[:, f] = np.searchsorted(edges, values[:, f], side="left")
            self.demo[f] = np.bincount(self.bin[:, f], minlength=bins) / max(self.n, 1)
        self._flat = self.bin + np.arange(self.F)[None, :] * bins  # index into the F×bins table, flattened
        self.reset()

    def reset(self) -> None:
        self.h = np.zeros((self.F, self.bins))
        self.mass = 0.0
        self.t: float | None = None
        self.t0: float | None = None

    def note(self, now: float, frame: int) -> None:
        """The frame chosen at ``now``."""
        if self.t is not None:
            k = math.exp(-max(0.0, now - self.t) / self.tau_s)
            self.h *= k
            self.mass *= k
        else:
            self.t0 = now
        self.t = now
        self.h[np.arange(self.F), self.bin[frame]] += 1.0
        self.mass += 1.0

    def factors(self, now: float) -> np.ndarray | None:
        """Per frame the cost multiplier (>= 1), or None while there is too little play to judge."""
        if self.t0 is None or now - self.t0 < self.warmup_s or self.mass <= 0:
            return None
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = np.where(self.demo > 0, (self.h / self.mass) / self.demo, 1.0)
        over = np.log(np.maximum(ratio, 1.0)) * (self.strength / self.F)
        return np.exp(over.reshape(-1)[self._flat].sum(axis=1))
