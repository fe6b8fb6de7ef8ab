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
"""
from __future__ import annotations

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


class WindowedSearch:
    """The incremental windowed search; holds the training frames and the cost vector between ticks.

    Layout: ``D`` is the cost vector itself (``+inf`` where no window exists), so ``update`` returns it without
    a copy. Only the first ``W`` frames of each dataset need the truncated sums the recurrence starts from;
    they are kept on the side (``_Dh``, aligned with ``_hidx``, a few thousand entries)."""

    def __init__(self, config: SearchConfig | None = None) -> None:
        self.config = config or SearchConfig()
        self.config.check()
        self.W = self.config.window
        self.refreshes = 0          # exact refreshes done (amortised or blocking)
        self._set_arrays(np.zeros((0, 0)), DataIndex.empty())
        self.reset_live()

    # -- data -------------------------------------------------------------------------------------------------
    def _set_arrays(self, X: np.ndarray, index: DataIndex) -> None:
        self.index = index
        n, f = X.shape
        self.n_features = f
        # A = [-2 x, 1, ||x||^2]^T, so that [q, ||q||^2, 1] @ A = ||q - x_i||^2 for all i
        A = np.empty((f + 2, n))
        A[:f] = -2.0 * X.T
        A[f] = 1.0
        A[f + 1] = np.einsum("ij,ij->i", X, X)
        self._A = A
        self._D = np.zeros(n)
        self._Dn = np.zeros(n)
        self._S = np.zeros(n)
        self._Sn = np.zeros(n)
        self._tmp = np.zeros(n)
        self._R = np.zeros((2, n))
        self._Q = np.zeros((2, f + 2))
        self._Q[:, f + 1] = 1.0
        # column blocks small enough that OpenBLAS runs each product on the calling thread: its worker threads
        # cost little on an idle machine but add millisecond wake-up outliers on a busy one
        block = max(1024, _BLAS_SINGLE_THREAD_MNK // (2 * (f + 2)))
        self._blocks = [slice(a, min(a + block, n)) for a in range(0, n, block)]
        hidx = index.heads(self.W)                 # frames less than W after their dataset's start
        self._hidx = hidx
        self._hpos = index.pos[hidx]
        self._hcont = self._hpos > 0               # not a dataset's first frame: continues from hidx - 1
        self._hprev = np.maximum(np.arange(hidx.shape[0]) - 1, 0)
        self._Dh = np.zeros(hidx.shape[0])         # truncated sums at those frames
        self._inf_h = np.full(hidx.shape[0], np.inf)

    def set_data(self, X: np.ndarray, index: DataIndex, now: float | None = None,
                 live: np.ndarray | None = None) -> None:
        """New training frames (normalised, N×F) and their dataset index; ``D`` is recomputed exactly from
        ``live`` (L×F, oldest first: pass it renormalised when the normalisation changed) or, by default, from
        the current live window when the feature count is unchanged."""
        X = _check_frames(X, index)
        if live is None:
            live = self.live_window()
        self._set_arrays(np.ascontiguousarray(X), index)
        if live.ndim == 2 and live.shape[1:] == (X.shape[1],):
            self.set_live(live, now)
        else:
            self.reset_live(now)

    def reset_live(self, now: float | None = None) -> None:
        """Forget the live window (start of play, a long gap in live data)."""
        f = self.n_features
        self._live = np.zeros((self.W, f))
        self._n_live = 0             # live frames seen, saturating at W
        self._head = 0               # ring slot the next live frame goes to
        self._D[:] = 0.0
        self._Dh[:] = 0.0
        self._shadow_terms = -1      # -1: no amortised refresh in progress
        self._last_refresh = now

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

    def update(self, q: np.ndarray, now: float) -> np.ndarray:
        """Slide the live window by one tick with the normalised live frame ``q``; returns the cost vector
        (``+inf`` where no window exists) as a read-only view, valid until the next call."""
        q = self._check_q(q)
        old = self._push_live(q)
        n = self.index.n
        if n == 0:
            return self._view()
        f = self.n_features
        Q = self._Q
        Q[0, :f] = q
        Q[0, f] = q @ q
        if old is None:
            self._product(Q[:1], self._R[:1])
        else:
            Q[1, :f] = old
            Q[1, f] = old @ old
            self._product(Q, self._R)
        e_new = self._R[0]
        D, Dn = self._D, self._Dn
        if old is None:   # the window grows: add the new term
            np.add(D[:-1], e_new[1:], out=Dn[1:])
        else:             # add the new term, subtract the one that left the window
            W = self.W
            tmp = self._tmp
            np.subtract(e_new[W:], self._R[1, :-W], out=tmp[W:])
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
        """Exact ``O(N·W·F)`` recomputation of ``D`` from the live window."""
        self._shadow_terms = -1
        if now is not None:
            self._last_refresh = now
        live = self.live_window()
        f = self.n_features
        S, Sn = self._S, self._Sn
        S[:] = 0.0
        Q = self._Q
        for q in live:
            Q[0, :f] = q
            Q[0, f] = q @ q
            self._product(Q[:1], self._R[:1])
            self._accumulate(S, Sn, self._R[0])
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
    acc = np.zeros(n)
    for w in range(min(L, n)):  # term w of every window: live frame t-w against training frame i-w
        diff = X[:n - w] - live[L - 1 - w]
        acc[w:] += np.einsum("ij,ij->i", diff, diff)
    acc[index.pos < L - 1] = np.inf
    return acc
