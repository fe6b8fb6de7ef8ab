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
    return TrainingData(X=X, index=engine.index, window=engine.W, rel=rel)


def _partner(index: DataIndex) -> np.ndarray:
    """Per dataset the number of its mirror image (or original), -1 when it has none."""
    where = {name: k for k, name in enumerate(index.names)}
    out = np.full(len(index.names), -1, dtype=np.int64)
    for k, name in enumerate(index.names):
        other = name[:-len(MIRROR_SUFFIX)] if name.endswith(MIRROR_SUFFIX) else name + MIRROR_SUFFIX
        out[k] = where.get(other, -1)
    return out


_CHUNK_VALUES = 4_000_000  # squared distances held at once by ``window_costs`` (32 MB); ours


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
    # queries in chunks: one chunk's squared distances are (chunk·W)×N numbers, kept to about _CHUNK_VALUES
    chunk = max(1, _CHUNK_VALUES // (W * n))
    for a in range(0, queries.size, chunk):
        qs = queries[a:a + chunk]
        rows = (qs[:, None] - (W - 1) + np.arange(W)[None, :]).reshape(-1)  # q's window, oldest first
        M = (xx[rows][:, None] + xx[None, :] - 2.0 * (X[rows] @ X.T)).reshape(qs.size, W, n)
        D = np.zeros((qs.size, n - W + 1))
        for w in range(W):  # window frame w of q against frame j - (W-1) + w
            D += M[:, w, w:n - W + 1 + w]
        np.maximum(D, 0.0, out=D)  # rounding of the expanded square
        out[a:a + qs.size, W - 1:] = D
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
