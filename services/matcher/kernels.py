"""Compiled loops of the pruned search (docs/ALGORITHMS.md §1.3), imported only when a search is pruned.

A tick of the pruned search is many small steps (a bound per block, a few blocks evaluated); as NumPy calls each
costs more in call overhead than in arithmetic, and a NumPy sum cannot stop early. Here each is one loop
(numba, compiled once per machine and cached beside this file).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def block_terms(lo: np.ndarray, hi: np.ndarray, q_up: np.ndarray, q_down: np.ndarray, span: int, shrink: float,
                g: np.ndarray, out: np.ndarray) -> None:
    """``out[k]``: the least squared distance from the live frame to the boxes of blocks ``k - span .. k``
    (``lo``, ``hi``: nb×F, in float32 or float64), times ``shrink``. ``q_up``/``q_down``: the live frame rounded
    up and down to the boxes' type, so that each difference is at most the exact one but for its own rounding
    (``shrink`` takes that off); ``g``: scratch (nb, float64)."""
    nb, f = lo.shape
    for k in range(nb):
        s = 0.0
        for j in range(f):
            a = lo[k, j] - q_up[j]  # in the boxes' type; the square and the sum in float64 (exact for float32)
            b = q_down[j] - hi[k, j]
            d = np.float64(a if a > b else b)
            if d > 0.0:
                s += d * d
        g[k] = s
    for k in range(nb):
        h = g[k]
        for j in range(1, span + 1):
            if k - j < 0:
                break
            if g[k - j] < h:
                h = g[k - j]
        out[k] = h * shrink


@njit(cache=True, nogil=True)
def ring_sum(ring: np.ndarray, slot: int, group: int, gsum: np.ndarray, lb: np.ndarray) -> None:
    """``lb`` = the sum of the ring's rows, afresh: the sums of ``slot``'s group of rows redone, then the group
    sums added (a bound must not drift, so nothing is subtracted)."""
    w, nb = ring.shape
    g = slot // group
    lo, hi = g * group, min(w, (g + 1) * group)
    for k in range(nb):
        s = 0.0
        for r in range(lo, hi):
            s += ring[r, k]
        gsum[g, k] = s
    for k in range(nb):
        s = 0.0
        for r in range(gsum.shape[0]):
            s += gsum[r, k]
        lb[k] = s


# the sums of squares may be reordered (vectorised): every term is at least 0, so any order stays within
# n·2^-53 relative of the exact sum, far inside the slack a pruning decision keeps (search._REL_SLACK)
@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _frame_cost(xp: np.ndarray, q: np.ndarray, row0: int, stop: float) -> float:
    """``sum_l ||q_l - xp[row0 + l]||^2``, or any value above ``stop`` once the partial sum passes it (the
    terms are never negative, so the full sum would pass it too)."""
    L, f = q.shape
    acc = 0.0
    for l in range(L - 1, -1, -1):  # newest first: after a jump the newest frames differ most
        r = row0 + l
        s = 0.0
        for j in range(f):
            d = xp[r, j] - q[l, j]
            s += d * d
        acc += s
        if acc > stop:
            return acc
    return acc


@njit(cache=True, nogil=True)
def best_frame(bound: np.ndarray, xp: np.ndarray, q: np.ndarray, W: int, B: int, n: int, posp: np.ndarray,
               lastp: np.ndarray, skip_last: bool, scale: np.ndarray, los: np.ndarray, his: np.ndarray,
               limit: float, rel: float, slack: float, counts: np.ndarray) -> tuple[int, float]:
    """The frame with the least ``D(i)·scale(i)`` (``scale`` empty: 1) outside the sorted, merged ``[los, his)``
    ranges (and dataset last frames with ``skip_last``), lowest frame on a tie; (-1, inf) when none is finite
    or, with a finite ``limit``, none is at most ``limit``. ``bound``: per block, at most every ``D·scale`` in
    it. Blocks are opened in the order of their bound until the next bound exceeds the best found by more than
    rounding could (``rel``, ``slack``); a frame's sum stops as soon as it passes that. ``counts``: blocks
    opened, frames summed to the end (the rest stopped early)."""
    nb = bound.shape[0]
    L = q.shape[0]
    row_shift = W - L  # frame i's window: xp rows i + W - L .. i + W - 1
    has_scale = scale.shape[0] > 0
    found_v, found_i = np.inf, -1
    cut = limit * (1.0 + rel) + slack
    if not np.isfinite(cut):  # nothing to start from: the block of the least bound first, in full
        k0 = int(np.argmin(bound))
        found_i, found_v = _open_block(k0, xp, q, B, n, row_shift, L, posp, lastp, skip_last, scale, has_scale,
                                       los, his, np.inf, rel, slack, found_i, found_v, counts)
        cut = found_v * (1.0 + rel) + slack
    m = 0
    cand = np.empty(nb, dtype=np.int64)
    for k in range(nb):
        if bound[k] <= cut:
            cand[m] = k
            m += 1
    cand = cand[:m]
    order = np.argsort(bound[cand], kind="mergesort")
    for t in range(m):
        k = cand[order[t]]
        cut = min(limit, found_v) * (1.0 + rel) + slack
        if bound[k] > cut:
            break  # sorted: every later bound is above it too
        found_i, found_v = _open_block(k, xp, q, B, n, row_shift, L, posp, lastp, skip_last, scale, has_scale,
                                       los, his, limit, rel, slack, found_i, found_v, counts)
    return found_i, found_v


@njit(cache=True, nogil=True)
def _open_block(k: int, xp: np.ndarray, q: np.ndarray, B: int, n: int, row_shift: int, L: int, posp: np.ndarray,
                lastp: np.ndarray, skip_last: bool, scale: np.ndarray, has_scale: bool, los: np.ndarray,
                his: np.ndarray, limit: float, rel: float, slack: float, found_i: int, found_v: float,
                counts: np.ndarray) -> tuple[int, float]:
    counts[0] += 1
    r = 0
    for i in range(k * B, min(n, (k + 1) * B)):
        if posp[i] < L - 1 or (skip_last and lastp[i]):
            continue
        while r < los.shape[0] and his[r] <= i:
            r += 1
        if r < los.shape[0] and los[r] <= i:
            continue  # excluded
        s = scale[i] if has_scale else 1.0
        cut = min(limit, found_v) * (1.0 + rel) + slack
        stop = cut / s
        c = _frame_cost(xp, q, i + row_shift, stop)
        if c > stop:
            continue  # above the cut: cannot beat the best found, nor is it needed below the limit
        counts[1] += 1
        v = c * s
        if v < found_v or (v == found_v and i < found_i):
            found_v, found_i = v, i
    return found_i, found_v
