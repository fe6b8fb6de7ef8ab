"""Windowed nearest-neighbour search over the training frames (docs/ALGORITHMS.md §1.3).

The cost of training frame ``i`` at live tick ``t`` is the squared distance between the live window and the
window of training data that *ends at* ``i``::

    D_t(i) = sum_{w=0}^{L-1} || q_{t-w} - x_{i-w} ||^2          L = min(W, live frames seen)

A window that would reach before the first frame of ``i``'s dataset is ``+inf`` (a window never crosses a dataset
boundary).

Short live window: until ``W`` live frames exist (the first second of play, or after ``reset_live``) the window
is the ``L`` live frames we have, compared against the ``L`` training frames ending at ``i``; frames whose
``L``-window would cross a dataset start are ``+inf``. Costs are then on a smaller scale than full-window costs,
which is harmless: selection only compares costs of the same tick.

Incremental update, one ``O(N·F)`` pass per tick (the window slides by one tick on both sides)::

    D_{t+1}(i+1) = D_t(i) + ||q_{t+1} - x_{i+1}||^2 - ||q_{t+1-W} - x_{i+1-W}||^2

"Window ends at ``i``" means the recurrence reads frame ``i-1``'s cost to make frame ``i``'s; at a dataset's
first frame there is nothing to read. The first ``W`` frames of every dataset therefore keep, on the side, the
sum truncated at the dataset start (``min(L, pos(i)+1)`` terms, always finite), from which their first full
window (``pos(i) = W-1``) follows by the same recurrence; the cost vector itself holds ``+inf`` there until the
window fits, so ``update`` returns it without a copy. The new and the dropped term come from one matrix
product: the training frames are stored as ``A = [-2·x, 1, ||x||^2]`` ((F+2)×N), so ``[q, ||q||^2, 1] · A`` is
``||q - x_i||^2`` for all ``i`` at once (one read of the training data per tick, float64 throughout).

Drift: every ``recompute_s`` seconds (by the caller's clock) the vector is refreshed exactly. By default the
refresh is amortised: a fresh accumulator starts from zero and sums new terms only (no subtraction) for ``W``
ticks, then replaces ``D``; it costs one extra pass per tick during those ticks instead of a blocking
``O(N·W·F)`` recompute, and its result is a from-scratch sum of the ``W`` terms. ``recompute()`` does the
blocking version; ``set_data`` (datasets or normalisation changed, e.g. new feature group weights) and
``set_live`` call it. Reinforcement weights do not enter ``D`` (selection divides by them), so a press costs
nothing here.

Pruned search (large training data, ``method``; docs/ALGORITHMS.md §1.3): every pass above reads all ``N·F``
values, which at hours of training is longer than a tick. The frames are cut into blocks of ``B`` consecutive
frames with their bounding box per feature. A window ending in block ``k`` only touches frames of blocks
``k - s .. k`` (``s = ceil((W-1)/B)``), so ``||q - x||^2 >= h_k(q) = min over those boxes of dist(q, box)^2`` for
every term, and ``LB_k = sum of h_k over the live window`` bounds every cost in the block from below (a sliding
sum: one ``O(N/B·F)`` pass per tick for the newest live frame). Selection asks ``Costs.best`` for its one
answer; blocks are opened in the order of their bound until the bound of the next exceeds the best found; in
an opened block each sub-block of ``b`` frames gets a tighter bound (per lag, the nearer of the sub-block
boxes holding the frames it meets), and its frames are summed exactly, side by side, until none can beat the
best. A tick touches a few sub-blocks instead of all frames; nothing drifts (every value is computed afresh),
and a block is only skipped when its bound exceeds the best by more than rounding could. The loops are compiled
(``kernels.py``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from common.config import check_fields, option


# M·N·K of a matrix product at or below which OpenBLAS stays on the calling thread (65536 × its default
# GEMM_MULTITHREAD_THRESHOLD of 4), halved for margin; our choice
_BLAS_SINGLE_THREAD_MNK = 131072


class SearchError(ValueError):
    """Bad input to the search; the message names the argument at fault."""


@dataclass
class SearchConfig:
    window: int = option(40, ge=1)  # W, live ticks compared: 1 s at 40 Hz (seeds 000 and 001)
    recompute_s: float = option(5.0, gt=0)  # exact refresh against float drift, s (docs/ALGORITHMS.md §1.3; ours)
    amortised_refresh: bool = True  # refresh by a fresh accumulator over W ticks instead of blocking; our choice
    method: str = option("auto", choices=("auto", "incremental", "pruned"))  # auto: by the number of frames
    # auto: the pruned search from this many frames; ours. A live walker against a real demonstration prunes
    # far worse than the bench's data: at 48 000 frames a play tick took 1.25 ms incremental, 3.5 ms pruned;
    # at 288 000 both about 9 ms (docs/ALGORITHMS.md §1.3)
    pruned_from: int = option(100_000, ge=0)
    block: int = option(128, ge=1)  # B, frames per block of the pruned search (bench matcher); ours
    # b, frames per sub-block of the pruned search's second bound: the largest divisor of B at most this (0:
    # none finer than B); ours, after bench matcher (docs/ALGORITHMS.md §1.3)
    fine: int = option(16, ge=0)

    def check(self) -> None:
        check_fields(self, SearchError, "{}")


class DataIndex:
    """Where each dataset lies in the concatenated frame array: names, lengths, starts, and per-frame
    dataset id and offset inside its dataset."""

    def __init__(self, names: Sequence[str], lengths: Sequence[int]) -> None:
        if len(names) != len(lengths):
            raise SearchError(f"lengths: {len(lengths)} lengths for {len(names)} names")
        self.names: tuple[str, ...] = tuple(names)
        self.lengths = np.asarray(lengths, dtype=np.int64).reshape(-1)
        if np.any(self.lengths < 0):
            raise SearchError("lengths: negative dataset length")
        self.ends = np.cumsum(self.lengths)
        self.starts = self.ends - self.lengths
        self.n = int(self.ends[-1]) if len(self.lengths) else 0
        self.dataset = np.repeat(np.arange(len(self.lengths), dtype=np.int64), self.lengths)
        self.pos = np.arange(self.n, dtype=np.int64) - self.starts[self.dataset] if self.n else \
            np.zeros(0, dtype=np.int64)
        nonempty = self.lengths > 0
        self.nonempty_starts = self.starts[nonempty]
        self.last_frames = self.ends[nonempty] - 1
        self._heads: dict[int, np.ndarray] = {}

    @classmethod
    def empty(cls) -> DataIndex:
        return cls((), ())

    def __len__(self) -> int:
        return self.n

    def locate(self, i: int) -> tuple[int, int]:
        """Global frame ``i`` → (dataset number, frame inside that dataset)."""
        if not 0 <= i < self.n:
            raise SearchError(f"frame: {i} outside 0..{self.n - 1}")
        k = int(self.dataset[i])
        return k, int(i - self.starts[k])

    def global_frame(self, k: int, local: int) -> int:
        return int(self.starts[k] + local)

    def same_dataset(self, i: int, j: int) -> bool:
        return 0 <= i < self.n and 0 <= j < self.n and self.dataset[i] == self.dataset[j]

    def heads(self, k: int) -> np.ndarray:
        """Global indices of the frames less than ``k`` frames after their dataset's start (cached)."""
        got = self._heads.get(k)
        if got is None:
            got = np.flatnonzero(self.pos < k) if k > 0 else np.zeros(0, dtype=np.int64)
            self._heads[k] = got
        return got


def _check_frames(X: np.ndarray, index: DataIndex) -> np.ndarray:
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2:
        raise SearchError(f"X: expected an N×F array, got shape {X.shape}")
    if X.shape[0] != index.n:
        raise SearchError(f"X: {X.shape[0]} frames but the index has {index.n}")
    if not np.all(np.isfinite(X)):
        raise SearchError(f"X: non-finite value in frame {int(np.argwhere(~np.isfinite(X))[0][0])}")
    return X


_REL_SLACK = 1e-9  # a block is skipped only when its bound exceeds the best by more than this, relative; ours
_ABS_SLACK = 1e-12  # and by more than this × L·(max ||x||^2 + max ||q||^2): the rounding of a product; ours


_NO_SCALE = np.zeros(0)  # best_frame's "no scale"


def _check_mirror(X: np.ndarray, index: DataIndex, mirror: np.ndarray) -> None:
    """``X``'s second half is its first half seen in ``mirror`` (F signs), dataset for dataset."""
    signs = np.asarray(mirror, dtype=np.float64)
    if signs.shape != (X.shape[1],) or not np.isin(signs, (-1.0, 1.0)).all():
        raise SearchError(f"mirror: expected {X.shape[1]} signs of ±1, got {mirror!r}")
    k = len(index.names) // 2
    if len(index.names) % 2 or not np.array_equal(index.lengths[:k], index.lengths[k:]):
        raise SearchError("mirror: the datasets are not an original half and its mirror image")
    h = index.n // 2
    if not np.array_equal(X[h:], X[:h] * signs):
        raise SearchError("mirror: the second half of the frames is not the first seen in the mirror")


def _ranges(exclude: Sequence[tuple[int, int]]) -> tuple[np.ndarray, np.ndarray]:
    """Excluded ``[lo, hi)`` ranges, sorted and merged, behind a sentinel: (los, his)."""
    los, his = [-1], [-1]
    for lo, hi in sorted((int(a), int(b)) for a, b in exclude if b > a):
        if lo <= his[-1]:
            his[-1] = max(his[-1], hi)
        else:
            los.append(lo)
            his.append(hi)
    return np.array(los, dtype=np.int64), np.array(his, dtype=np.int64)


class Costs:
    """The windowed costs ``D(i)`` of one tick, valid until the next ``WindowedSearch.step``; asked for as
    selection needs them: ``best`` (its one answer), ``at`` (one frame), ``vector()`` (all ``N``, the slow way
    for the pruned search). Array-like (``np.asarray(costs)``, ``costs[i]``) for algorithms that want the vector."""

    index: DataIndex

    @property
    def n(self) -> int:
        return self.index.n

    def at(self, i: int) -> float:
        """``D(i)`` (``+inf`` where the window crosses the dataset start)."""
        raise NotImplementedError

    def best(self, scale: np.ndarray | None = None, exclude: Sequence[tuple[int, int]] = (),
             skip_last: bool = False, limit: float = math.inf) -> tuple[int | None, float]:
        """The frame with the smallest ``D(i)·scale(i)`` (``scale``: N positive factors, default 1) outside the
        ``exclude`` ranges ``[lo, hi)`` (and the last frame of each dataset with ``skip_last``), the lowest such
        frame on a tie (as ``np.argmin``), and that value; ``(None, inf)`` when none is finite. ``limit``: only a
        best value at or below it is needed; above it the answer may be any frame or ``(None, inf)``."""
        raise NotImplementedError

    def vector(self) -> np.ndarray:
        """All ``N`` costs (read-only)."""
        raise NotImplementedError

    @property
    def shape(self) -> tuple[int]:
        return (self.n,)

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, key):  # noqa: ANN001 (an int, or anything ndarray indexing takes)
        if isinstance(key, (int, np.integer)):
            return self.at(int(key))
        return self.vector()[key]

    def __array__(self, dtype=None, copy=None):  # noqa: ANN001 (numpy's protocol)
        v = self.vector()
        return v.astype(dtype) if dtype is not None else v


class OnesCache:
    """Whether a scale is all ones, remembered for the last read-only array asked about: the reinforcement's
    weights are replaced, never changed in place (``selection.Reinforcement._set_inv``), and are all ones until
    someone approves or disapproves."""

    def __init__(self) -> None:
        self._array: np.ndarray | None = None
        self._ones = False

    def ones(self, scale: np.ndarray) -> bool:
        if scale is self._array:
            return self._ones
        ones = bool((scale == 1.0).all())
        if not scale.flags.writeable:
            self._array, self._ones = scale, ones
        return ones


class VectorCosts(Costs):
    """Costs held as the whole vector (the incremental search, or a vector given to selection).

    ``buffer``: the vector itself, writable (the search's own): a ``best`` with no scale, or an all-ones one,
    then bars frames by writing ``+inf`` over them and puts them back, instead of copying the vector first (one
    pass over the memory instead of three)."""

    def __init__(self, costs: np.ndarray, index: DataIndex, scratch: np.ndarray | None = None,
                 buffer: np.ndarray | None = None, ones: OnesCache | None = None) -> None:
        self.costs = costs
        self.index = index
        self._scratch = scratch if scratch is not None and scratch.shape == costs.shape else np.empty(costs.shape)
        self._buffer = buffer
        self._ones = ones or OnesCache()

    def at(self, i: int) -> float:
        return float(self.costs[i])

    def best(self, scale: np.ndarray | None = None, exclude: Sequence[tuple[int, int]] = (),
             skip_last: bool = False, limit: float = math.inf) -> tuple[int | None, float]:
        if self.index.n == 0:
            return None, math.inf
        if scale is not None and self._ones.ones(scale):
            scale = None
        if scale is None and self._buffer is not None:
            return self._best_in_place(exclude, skip_last)
        eff = self._scratch
        if scale is not None:
            np.multiply(self.costs, scale, out=eff)
        else:
            eff[:] = self.costs
        if skip_last:
            eff[self.index.last_frames] = np.inf
        for lo, hi in exclude:
            eff[lo:hi] = np.inf
        i = int(np.argmin(eff))
        v = float(eff[i])
        return (i, v) if math.isfinite(v) else (None, math.inf)

    def _best_in_place(self, exclude: Sequence[tuple[int, int]], skip_last: bool) -> tuple[int | None, float]:
        D = self._buffer
        last = self.index.last_frames if skip_last else None
        kept_last = D[last] if last is not None else None
        kept = [(lo, hi, D[lo:hi].copy()) for lo, hi in exclude]
        try:
            if last is not None:
                D[last] = np.inf
            for lo, hi in exclude:
                D[lo:hi] = np.inf
            i = int(np.argmin(D))
            v = float(D[i])
        finally:  # back as they were, in reverse: a barred range may hold a dataset's last frame
            for lo, hi, values in reversed(kept):
                D[lo:hi] = values
            if last is not None:
                D[last] = kept_last
        return (i, v) if math.isfinite(v) else (None, math.inf)

    def vector(self) -> np.ndarray:
        return self.costs


class _Blocks:
    """The training frames for the pruned search: blocks of ``B`` consecutive frames and their boxes, the
    frames padded in front by ``W-1`` rows (so a block's window rows are one slice), and per-frame flags."""

    def __init__(self, X: np.ndarray, index: DataIndex, W: int, B: int, fine: int = 0) -> None:
        n, f = X.shape
        self.n, self.F, self.W, self.B = n, f, W, B
        nb = max(1, -(-n // B))
        self.nb = nb
        ext = nb * B
        Xe = np.empty((ext, f))
        Xe[:n] = X
        Xe[n:] = X[-1] if n else 0.0  # the last block padded with its last frame: its box is unchanged
        cube = Xe.reshape(nb, B, f)
        self.lo = np.ascontiguousarray(cube.min(axis=1).T)  # F × nb
        self.hi = np.ascontiguousarray(cube.max(axis=1).T)
        self.span = -(-(W - 1) // B)  # a window ending in block k reaches back into blocks k - span .. k
        self.Xp = np.zeros((W - 1 + ext, f))
        self.Xp[W - 1:W - 1 + n] = X
        self.xxp = np.einsum("ij,ij->i", self.Xp, self.Xp)
        self.xx_max = float(self.xxp.max(initial=0.0))
        # sum of ||x||^2 over the full window ending at each frame (static: the data does not move)
        self.xxw = np.lib.stride_tricks.sliding_window_view(self.xxp, W).sum(axis=1)
        self.posp = np.full(ext, -1, dtype=np.int64)  # -1 past the last frame: never a window
        self.posp[:n] = index.pos
        self.lastp = np.zeros(ext, dtype=bool)
        self.lastp[index.last_frames] = True
        self.block_starts = np.arange(nb, dtype=np.int64) * B
        # the full-window sums with the masks of best() folded in: +inf where a full window crosses a dataset
        # start (or lies past the last frame), and also at each dataset's last frame
        self.xxw_valid = np.where(self.posp < W - 1, np.inf, self.xxw[:ext])
        self.xxw_last = np.where(self.lastp, np.inf, self.xxw_valid)
        self.offsets = np.arange(B + W, dtype=np.int64)
        from . import kernels  # numba: imported (and compiled, once per machine) only for a pruned search
        self._kernels = kernels
        self._g = np.empty(nb)
        self.bound_args = (self.lo, self.hi, min(self.span, nb - 1))
        # the second bound, per sub-block of b frames (b divides B, m of them a block): their own boxes
        self.b = max(d for d in range(1, B + 1) if B % d == 0 and d <= fine) if 0 < fine < B else B
        self.m = B // self.b
        sub = Xe.reshape(nb * self.m, self.b, f)
        self.sub_lo, self.sub_hi = sub.min(axis=1), sub.max(axis=1)
        self._scale: np.ndarray | None = None
        self._scale_minmax = (np.ones(nb), np.ones(nb * self.m), 1.0)

    def terms(self, q: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """``h_k(q)``: at most the least squared distance from ``q`` to the boxes of blocks ``k - span .. k``
        (float64: the rounding of a sum of F squares is far inside _REL_SLACK), into ``out`` (nb) when given."""
        out = np.empty(self.nb) if out is None else out
        self._kernels.block_terms(*self.bound_args, q, self._g, out)
        return out

    def scale_minmax(self, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """Per-block and per-sub-block minimum and overall maximum of ``scale``; cached for a read-only array
        (reinforcement weights are replaced, not changed in place, so the same read-only array means the same
        values)."""
        if scale is self._scale and not scale.flags.writeable:
            return self._scale_minmax
        scale = np.asarray(scale, dtype=np.float64)
        if scale.shape != (self.n,):
            raise SearchError(f"scale: expected {self.n} factors, got shape {scale.shape}")
        sub = np.ones(self.nb * self.m)  # past the last frame: no frame to scale
        sub[:-(-self.n // self.b)] = np.minimum.reduceat(scale, np.arange(0, self.n, self.b))
        got = (np.minimum.reduceat(scale, self.block_starts), sub, float(scale.max()))
        if not scale.flags.writeable:
            self._scale, self._scale_minmax = scale, got
        return got

    def evaluate(self, ks: np.ndarray, Q: np.ndarray, qq: float, masked: bool | None = None) -> np.ndarray:
        """Exact ``D`` of the ``B`` frames of each block in ``ks`` for the live window ``Q`` (L×F, oldest
        first): ``sum_l ||x||^2 + sum_l ||q_l||^2 - 2 sum_l x·q_l`` with the cross term from one batched
        product (one small product per block, each on the calling thread: see _BLAS_SINGLE_THREAD_MNK), summed
        along its diagonals. ``masked`` (a full window only, else ignored): ``+inf`` where the window reaches
        before a dataset's start, and with True at each dataset's last frame too; None: nothing masked."""
        B, W, L = self.B, self.W, Q.shape[0]
        R = B + L - 1
        nc = ks.shape[0]
        rows = (ks * B + (W - L))[:, None] + self.offsets[:R]
        P = np.matmul(Q, self.Xp[rows].transpose(0, 2, 1))   # (nc, L, R): P[c, l, m + l] = q_l · x(m, lag l)
        out = np.ndarray((nc, L, B), np.float64, P, 0, (L * R * 8, (R + 1) * 8, 8)).sum(axis=1)
        out *= -2.0
        if L == W:
            xxw = self.xxw if masked is None else self.xxw_last if masked else self.xxw_valid
            out += xxw[rows[:, :B]]
        else:
            xr = self.xxp[rows]
            out += np.ndarray((L, nc, B), np.float64, xr, 0, (8, R * 8, 8)).sum(axis=0)
        out += qq
        return out


class PrunedCosts(Costs):
    """Costs of the pruned search: nothing is computed until asked (see the module docstring)."""

    def __init__(self, search: "WindowedSearch", tick: int) -> None:
        self._search = search
        self._tick = tick
        self.index = search.index
        self._counts = np.zeros(3, dtype=np.int64)
        self.evaluated = 0  # blocks opened by the last ``best`` (the rest were pruned)
        self.searched = 0   # sub-blocks of those searched (the rest bounded out)
        self.summed = 0     # frames of those whose sum went to the end (the rest stopped past the best)

    def _live(self) -> np.ndarray:
        """This tick's live window (L×F, oldest first; a view into the search's doubled ring)."""
        if self._search._tick != self._tick:
            raise SearchError("costs: stale (a later step replaced them)")
        return self._search._live_rows()

    def at(self, i: int) -> float:
        Q = self._live()
        L = Q.shape[0]
        if not 0 <= i < self.index.n:
            raise SearchError(f"frame: {i} outside 0..{self.index.n - 1}")
        if L == 0 or self.index.pos[i] < L - 1:
            return math.inf
        bl = self._search._pruned
        return float(bl._kernels.frame_cost(bl.Xp, Q, i + bl.W - L, math.inf))

    def vector(self) -> np.ndarray:
        Q = self._live()
        qq = float(np.einsum("ij,ij->", Q, Q))
        n, L = self.index.n, Q.shape[0]
        if L == 0 or n == 0:
            out = np.full(n, np.inf)
        else:
            bl = self._search._pruned
            out = bl.evaluate(np.arange(bl.nb, dtype=np.int64), Q, qq).reshape(-1)[:n]
            out[self.index.pos < L - 1] = np.inf
        out.flags.writeable = False
        return out

    def best(self, scale: np.ndarray | None = None, exclude: Sequence[tuple[int, int]] = (),
             skip_last: bool = False, limit: float = math.inf) -> tuple[int | None, float]:
        Q = self._live()
        if Q.shape[0] == 0 or self.index.n == 0:
            return None, math.inf
        bl = self._search._pruned
        if scale is not None:
            smin, sub_min, smax = bl.scale_minmax(scale)
            scale = np.ascontiguousarray(scale, dtype=np.float64)
        else:
            smin, sub_min, smax, scale = _NO_SCALE, _NO_SCALE, 1.0, _NO_SCALE
        los, his = _ranges(exclude)
        counts = self._counts
        counts[:] = 0
        i, v = bl._kernels.best_frame(self._search._lb, smin, bl.Xp, Q, bl.W, bl.B, self.index.n, bl.posp,
                                      bl.lastp, skip_last, scale, smax, los[1:], his[1:], float(limit),
                                      _REL_SLACK, _ABS_SLACK, bl.xx_max, bl.sub_lo, bl.sub_hi, bl.b, sub_min,
                                      counts)
        self.evaluated, self.searched, self.summed = int(counts[0]), int(counts[1]), int(counts[2])
        return (int(i), float(v)) if i >= 0 and math.isfinite(v) else (None, math.inf)


class WindowedSearch:
    """The windowed search (incremental or pruned, ``SearchConfig.method``); holds the training frames and the cost vector between ticks.

    Layout: ``D`` is the cost vector itself (``+inf`` where no window exists), so ``update`` returns it without
    a copy. Only the first ``W`` frames of each dataset need the truncated sums the recurrence starts from;
    they are kept on the side (``_Dh``, aligned with ``_hidx``, a few thousand entries)."""

    def __init__(self, config: SearchConfig | None = None) -> None:
        self.config = config or SearchConfig()
        self.config.check()
        self.W = self.config.window
        self.refreshes = 0          # exact refreshes done (amortised or blocking)
        self._tick = 0              # steps taken: a PrunedCosts answers only for its own tick
        self._set_arrays(np.zeros((0, 0)), DataIndex.empty())
        self.reset_live()

    # -- data -------------------------------------------------------------------------------------------------
    def _set_arrays(self, X: np.ndarray, index: DataIndex, mirror: np.ndarray | None = None) -> None:
        self.index = index
        n, f = X.shape
        self.n_features = f
        cfg = self.config
        self.method = cfg.method if cfg.method != "auto" else \
            ("pruned" if n >= max(1, cfg.pruned_from) else "incremental")
        self._pruned: _Blocks | None = None
        if self.method == "pruned":
            self._pruned = _Blocks(X, index, self.W, cfg.block, cfg.fine)
            self._ring = np.zeros((self.W, self._pruned.nb))  # h_k of each live frame, by its live ring slot
            # LB_k is the ring summed afresh each tick (a bound must not drift), by groups of g slots: the group
            # of the new slot, then the group sums (W/g + g rows instead of W)
            self._group = max(1, int(round(math.sqrt(self.W))))
            self._gsum = np.zeros((-(-self.W // self._group), self._pruned.nb))
            self._lb = np.zeros(self._pruned.nb)
            X = X[:0]                                         # the incremental arrays stay empty
            n = 0
            mirror = None
        # The data's second half may be the first seen in a mirror (``set_data``): then A holds the first half
        # only and each live frame is compared with it twice, as itself and as its image. ||q - Sx|| =
        # ||Sq - x||, so the costs are the same; the product reads half the memory, where the tick's time goes.
        self._signs = [np.ones(f)] if mirror is None else [np.ones(f), np.asarray(mirror, dtype=np.float64)]
        copies = len(self._signs)
        X = X[:n // copies]
        # A = [-2 x, 1, ||x||^2]^T, so that [q, ||q||^2, 1] @ A = ||q - x_i||^2 for all i
        A = np.empty((f + 2, X.shape[0]))
        A[:f] = -2.0 * X.T
        A[f] = 1.0
        A[f + 1] = np.einsum("ij,ij->i", X, X)
        self._A = A
        self._D = np.zeros(n)
        self._Dn = np.zeros(n)
        self._S = np.zeros(n)
        self._Sn = np.zeros(n)
        self._tmp = np.zeros(n)
        # rows of the product: the new live frame (as itself, then as its image), then the frame that left the
        # window; in C order each group of rows is one N-vector (the halves side by side)
        self._R = np.zeros((2 * copies, A.shape[1]))
        self._Q = np.zeros((2 * copies, f + 2))
        self._Q[:, f + 1] = 1.0
        # column blocks small enough that OpenBLAS runs each product on the calling thread: its worker threads
        # cost little on an idle machine but add millisecond wake-up outliers on a busy one
        block = max(1024, _BLAS_SINGLE_THREAD_MNK // (2 * copies * (f + 2)))
        self._blocks = [slice(a, min(a + block, A.shape[1])) for a in range(0, A.shape[1], block)]
        hidx = index.heads(self.W)                 # frames less than W after their dataset's start
        self._hidx = hidx
        self._hpos = index.pos[hidx]
        self._hcont = self._hpos > 0               # not a dataset's first frame: continues from hidx - 1
        self._hprev = np.maximum(np.arange(hidx.shape[0]) - 1, 0)
        self._Dh = np.zeros(hidx.shape[0])         # truncated sums at those frames
        self._inf_h = np.full(hidx.shape[0], np.inf)
        self._scratch = np.empty(n)                # selection's effective costs (VectorCosts.best)
        self._ones = OnesCache()

    def set_data(self, X: np.ndarray, index: DataIndex, now: float | None = None,
                 live: np.ndarray | None = None, mirror: np.ndarray | None = None) -> None:
        """New training frames (normalised, N×F) and their dataset index; ``D`` is recomputed exactly from
        ``live`` (L×F, oldest first: pass it renormalised when the normalisation changed) or, by default, from
        the current live window when the feature count is unchanged. ``mirror``: F signs (±1) when the second
        half of the datasets is the first half's mirror image, frame for frame ``X[N/2 + i] = mirror · X[i]``
        exactly (``SearchError`` otherwise); the incremental search then reads only the first half."""
        X = _check_frames(X, index)
        if mirror is not None:
            _check_mirror(X, index, mirror)
        if live is None:
            live = self.live_window()
        self._set_arrays(np.ascontiguousarray(X), index, mirror)
        if self._pruned is not None and index.n:
            # one tick of every compiled loop now, not in the first tick of play: on a new machine that
            # compiles them (seconds, then cached on disk), later it loads them
            self.reset_live()
            costs = self.step(X[0], 0.0)
            costs.best(np.ones(index.n), [(0, 1)], True, 1.0)
            costs.at(index.n - 1)
        if live.ndim == 2 and live.shape[1:] == (X.shape[1],):
            self.set_live(live, now)
        else:
            self.reset_live(now)

    def reset_live(self, now: float | None = None) -> None:
        """Forget the live window (start of play, a long gap in live data)."""
        f = self.n_features
        self._live = np.zeros((self.W, f))
        self._live2 = np.zeros((2 * self.W, f))
        self._n_live = 0             # live frames seen, saturating at W
        self._head = 0               # ring slot the next live frame goes to
        self._D[:] = 0.0
        self._Dh[:] = 0.0
        self._shadow_terms = -1      # -1: no amortised refresh in progress
        self._last_refresh = now
        self._tick += 1
        if self._pruned is not None:
            self._ring[:] = 0.0
            self._gsum[:] = 0.0
            self._lb[:] = 0.0

    def set_live(self, live: np.ndarray, now: float | None = None) -> None:
        """Replace the live window by ``live`` (L×F, oldest first, L ≤ W) and recompute ``D`` exactly."""
        live = np.asarray(live, dtype=np.float64)
        if live.ndim != 2 or live.shape[1] != self.n_features:
            raise SearchError(f"live: expected an L×{self.n_features} array, got shape {live.shape}")
        live = live[-self.W:] if live.shape[0] else live
        self.reset_live(now)
        for q in live:
            self._push_live(self._check_q(q))
        self.recompute(now)

    def live_window(self) -> np.ndarray:
        """The live frames of the current window, oldest first (L×F)."""
        L = self._n_live
        idx = (self._head - L + np.arange(L)) % self.W
        return self._live[idx].copy()

    def _live_rows(self) -> np.ndarray:
        """The live window as a view (L×F, oldest first), valid until the next live frame."""
        end = self._head + self.W
        return self._live2[end - self._n_live:end]

    @property
    def n_live(self) -> int:
        return self._n_live

    @property
    def n_frames(self) -> int:
        return self.index.n

    # -- per tick ---------------------------------------------------------------------------------------------
    def _push_live(self, q: np.ndarray) -> np.ndarray | None:
        """Store ``q``; returns the frame that fell out of a full window (or None)."""
        old = self._live[self._head].copy() if self._n_live == self.W else None
        self._live[self._head] = q
        self._live2[self._head] = q  # twice: the last L frames are always one slice (_live_rows)
        self._live2[self._head + self.W] = q
        self._head = (self._head + 1) % self.W
        self._n_live = min(self._n_live + 1, self.W)
        return old

    def _check_q(self, q: np.ndarray) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64).reshape(-1)
        if q.shape[0] != self.n_features:
            raise SearchError(f"q: expected {self.n_features} features, got {q.shape[0]}")
        if not np.isfinite(q).all():
            raise SearchError("q: non-finite feature")
        return q

    def step(self, q: np.ndarray, now: float) -> Costs:
        """Slide the live window by one tick with the normalised live frame ``q``; returns this tick's costs
        (valid until the next call): what selection asks of them is all a tick computes in the pruned search."""
        if self._pruned is None:
            return VectorCosts(self.update(q, now), self.index, self._scratch, self._D, self._ones)
        q = self._check_q(q)
        slot = self._head
        self._push_live(q)
        self._tick += 1
        bl = self._pruned
        bl._kernels.bound_step(*bl.bound_args, q, bl._g, self._ring, slot, self._group, self._gsum, self._lb)
        return PrunedCosts(self, self._tick)

    def _sum_ring(self) -> None:
        for g in range(self._gsum.shape[0]):
            self._pruned._kernels.ring_sum(self._ring, g * self._group, self._group, self._gsum, self._lb)

    def update(self, q: np.ndarray, now: float) -> np.ndarray:
        """Slide the live window by one tick with the normalised live frame ``q``; returns the cost vector
        (``+inf`` where no window exists) as a read-only view, valid until the next call. The pruned search
        computes the whole vector for it (``O(N·W·F)``): use ``step`` there."""
        if self._pruned is not None:
            return self.step(q, now).vector()
        q = self._check_q(q)
        old = self._push_live(q)
        n = self.index.n
        if n == 0:
            return self._view()
        c = len(self._signs)
        self._set_rows(0, q)
        if old is None:
            self._product(self._Q[:c], self._R[:c])
        else:
            self._set_rows(c, old)
            self._product(self._Q, self._R)
        e_new = self._R[:c].reshape(n)
        D, Dn = self._D, self._Dn
        if old is None:   # the window grows: add the new term
            np.add(D[:-1], e_new[1:], out=Dn[1:])
        else:             # add the new term, subtract the one that left the window
            W = self.W
            tmp = self._tmp
            np.subtract(e_new[W:], self._R[c:].reshape(n)[:-W], out=tmp[W:])
            np.add(D[:-1], tmp[1:], out=Dn[1:])
        # the first W frames of each dataset: truncated sums on the side, +inf where the window crosses the start
        h = self._hidx
        Dh = np.where(self._hcont, self._Dh[self._hprev], 0.0)
        Dh += e_new[h]
        self._Dh = Dh
        Dn[h] = np.where(self._hpos >= self._n_live - 1, Dh, self._inf_h)
        self._D, self._Dn = Dn, D
        self._refresh_step(e_new, now)
        return self._view()

    def _set_rows(self, row: int, q: np.ndarray) -> None:
        """Product rows ``row …`` for the live frame ``q``: ``[s·q, ||q||^2, 1]`` for each of ``_signs``."""
        f = self.n_features
        qq = q @ q
        for k, signs in enumerate(self._signs):
            np.multiply(q, signs, out=self._Q[row + k, :f])
            self._Q[row + k, f] = qq

    def _product(self, Q: np.ndarray, out: np.ndarray) -> None:
        """``out = Q @ A``, block by block (see ``_blocks``)."""
        A = self._A
        for b in self._blocks:
            np.matmul(Q, A[:, b], out=out[:, b])

    def _view(self) -> np.ndarray:
        v = self._D.view()
        v.flags.writeable = False
        return v

    def _accumulate(self, S: np.ndarray, out: np.ndarray, e: np.ndarray) -> None:
        """``out(i) = S(i-1) + e(i)`` inside a dataset, ``e(i)`` at its first frame (no subtraction)."""
        np.add(S[:-1], e[1:], out=out[1:])
        s = self.index.nonempty_starts
        out[s] = e[s]

    def _install(self, S: np.ndarray) -> None:
        """Make the truncated sums ``S`` (fresh, all finite; one of the shadow buffers) the cost vector."""
        h = self._hidx
        self._Dh = S[h].copy()
        S[h] = np.where(self._hpos >= self._n_live - 1, self._Dh, self._inf_h)
        if S is self._S:
            self._D, self._S = S, self._D
        else:
            self._D, self._Sn = S, self._D
        self.refreshes += 1

    def _refresh_step(self, e_new: np.ndarray, now: float) -> None:
        if self._shadow_terms >= 0:
            self._accumulate(self._S, self._Sn, e_new)
            self._S, self._Sn = self._Sn, self._S
            self._shadow_terms += 1
            if self._shadow_terms >= self.W:
                self._shadow_terms = -1
                self._install(self._S)
            return
        if self._last_refresh is None:
            self._last_refresh = now
            return
        if self._n_live < self.W or now - self._last_refresh < self.config.recompute_s:
            return  # while the window grows there is no subtraction, hence no drift
        self._last_refresh = now
        if self.config.amortised_refresh:
            self._S[:] = e_new
            self._shadow_terms = 1
            if self.W == 1:
                self._shadow_terms = -1
                self._install(self._S)
        else:
            self.recompute(now)

    def recompute(self, now: float | None = None) -> None:
        """Exact ``O(N·W·F)`` recomputation of ``D`` from the live window (the pruned search: of its bounds)."""
        self._shadow_terms = -1
        if now is not None:
            self._last_refresh = now
        live = self.live_window()
        if self._pruned is not None:
            self._tick += 1
            self._ring[:] = 0.0
            for k, q in enumerate(live):  # slots as _push_live filled them
                self._ring[(self._head - live.shape[0] + k) % self.W] = self._pruned.terms(q)
            self._sum_ring()
            self.refreshes += 1
            return
        S, Sn = self._S, self._Sn
        S[:] = 0.0
        c = len(self._signs)
        for q in live:
            self._set_rows(0, q)
            self._product(self._Q[:c], self._R[:c])
            self._accumulate(S, Sn, self._R[:c].reshape(self.index.n))
            S, Sn = Sn, S
        self._S, self._Sn = S, Sn
        if self.index.n:
            self._install(S)
        else:
            self.refreshes += 1

    def costs(self) -> np.ndarray:
        """A copy of the current cost vector (all ``+inf`` before the first live frame)."""
        if self._n_live == 0:
            return np.full(self.index.n, np.inf)
        if self._pruned is not None:
            return PrunedCosts(self, self._tick).vector().copy()
        return self._D.copy()


def naive_costs(X: np.ndarray, index: DataIndex, live: np.ndarray, window: int | None = None) -> np.ndarray:
    """Reference ``O(N·W·F)`` windowed costs: ``live`` is the L×F live window, oldest first (the last
    ``window`` rows are used). Same semantics as ``WindowedSearch`` (short window, ``+inf`` at boundaries)."""
    X = _check_frames(X, index)
    live = np.asarray(live, dtype=np.float64)
    if live.ndim != 2 or live.shape[1] != X.shape[1]:
        raise SearchError(f"live: expected an L×{X.shape[1]} array, got shape {live.shape}")
    if window is not None:
        live = live[-window:]
    L = live.shape[0]
    n = index.n
    if L == 0:
        return np.full(n, np.inf)
    acc = np.full(n, np.inf)
    if L > n:
        return acc
    # every window at once: frame i's window is X[i-L+1 .. i] against the live window, in row chunks that keep
    # the (rows × F × L) differences to a few MB
    windows = np.lib.stride_tricks.sliding_window_view(X, L, axis=0)  # (n-L+1, F, L), no copy
    q = live.T
    rows = max(1, 4_000_000 // max(1, L * X.shape[1]))
    for lo in range(0, windows.shape[0], rows):
        diff = windows[lo:lo + rows] - q
        acc[L - 1 + lo:L - 1 + lo + diff.shape[0]] = np.einsum("ijk,ijk->i", diff, diff)
    acc[index.pos < L - 1] = np.inf
    return acc


def warm_compiled() -> None:
    """Compile (or load from numba's cache) the pruned search's loops now: ``make install`` and the image run
    it, so the first hour-long training set does not stall a matcher for the ~20 s a compile takes here."""
    rng = np.random.default_rng(0)
    index = DataIndex(["warm"], [300])
    search = WindowedSearch(SearchConfig(window=4, method="pruned", block=16))
    search.set_data(np.cumsum(rng.standard_normal((index.n, 3)), axis=0), index)  # runs every loop once
