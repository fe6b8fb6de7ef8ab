"""Compiled loops of the pruned search (docs/ALGORITHMS.md §1.3), imported only when a search is pruned.

A tick of the pruned search is many small steps (a bound per block, a few blocks evaluated); as NumPy calls each
costs more in call overhead than in arithmetic, and a NumPy sum cannot stop early. Here each is one loop
(numba, compiled once per machine and cached beside this file).
"""
from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def block_terms(lo: np.ndarray, hi: np.ndarray, span: int, q: np.ndarray, g: np.ndarray, out: np.ndarray) -> None:
    """``out[k]``: the least squared distance from the live frame ``q`` to the boxes of blocks ``k - span .. k``
    (``lo``, ``hi``: F×nb); ``g``: scratch (nb)."""
    f, nb = lo.shape
    g[:] = 0.0
    for j in range(f):  # feature by feature: the loop over the blocks is one vector loop
        x = q[j]
        for k in range(nb):
            d = max(max(lo[j, k] - x, x - hi[j, k]), 0.0)
            g[k] += d * d
    for k in range(nb):
        h = g[k]
        for j in range(1, min(span, k) + 1):
            h = min(h, g[k - j])
        out[k] = h


@njit(cache=True, nogil=True)
def ring_sum(ring: np.ndarray, slot: int, group: int, gsum: np.ndarray, lb: np.ndarray) -> None:
    """``lb`` = the sum of the ring's rows, afresh: the sums of ``slot``'s group of rows redone, then the group
    sums added (a bound must not drift, so nothing is subtracted)."""
    w, nb = ring.shape
    g = slot // group
    row = gsum[g]
    row[:] = 0.0
    for r in range(g * group, min(w, (g + 1) * group)):
        for k in range(nb):
            row[k] += ring[r, k]
    lb[:] = 0.0
    for r in range(gsum.shape[0]):
        for k in range(nb):
            lb[k] += gsum[r, k]


@njit(cache=True, nogil=True)
def bound_step(lo: np.ndarray, hi: np.ndarray, span: int, q: np.ndarray, g: np.ndarray, ring: np.ndarray,
               slot: int, group: int, gsum: np.ndarray, lb: np.ndarray) -> None:
    """One tick of the block bounds: ``block_terms`` of the new live frame into its ring slot, then ``ring_sum``."""
    block_terms(lo, hi, span, q, g, ring[slot])
    ring_sum(ring, slot, group, gsum, lb)


# the sums of squares may be reordered (vectorised): every term is at least 0, so any order stays within
# n·2^-53 relative of the exact sum, far inside the slack a pruning decision keeps (search._REL_SLACK)
@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def frame_cost(xp: np.ndarray, q: np.ndarray, row0: int, stop: float) -> float:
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
def best_frame(lb: np.ndarray, block_scale: np.ndarray, xp: np.ndarray, q: np.ndarray, W: int, B: int, n: int,
               posp: np.ndarray, lastp: np.ndarray, skip_last: bool, scale: np.ndarray, scale_max: float,
               los: np.ndarray, his: np.ndarray, limit: float, rel: float, abs_slack: float, xx_max: float,
               sub_lo: np.ndarray, sub_hi: np.ndarray, b: int, sub_scale: np.ndarray,
               counts: np.ndarray) -> tuple[int, float]:
    """The frame with the least ``D(i)·scale(i)`` (``scale`` empty: 1) outside the sorted, merged ``[los, his)``
    ranges (and dataset last frames with ``skip_last``), lowest frame on a tie; (-1, inf) when none is finite
    or, with a finite ``limit``, none is at most ``limit``. ``bound``: per block, at most every ``D·scale`` in
    it: ``lb`` times the least scale in the block (``block_scale``). Blocks are opened in the order of their
    bound until the next bound exceeds the best found by more than rounding could (``rel``, and
    ``abs_slack·L·(xx_max + max ||q||^2)·scale_max``: the rounding of a sum). In an opened block, each
    sub-block of ``b`` frames (boxes ``sub_lo``, ``sub_hi``; ``sub_scale`` the least scale in each) gets its
    own, tighter bound (``_sub_bounds``) and is skipped past the best; its frames are summed side by side and
    given up together once none can beat the best (``_sub_sums``). ``counts``: blocks opened, sub-blocks
    searched, frames summed to the end."""
    nb = lb.shape[0]
    L, f = q.shape
    bound = lb.copy()
    if scale.shape[0] > 0:
        for k in range(nb):
            bound[k] *= block_scale[k]
    qq_max = 0.0
    for l in range(L):
        s = 0.0
        for j in range(f):
            s += q[l, j] * q[l, j]
        qq_max = max(qq_max, s)
    slack = abs_slack * L * (xx_max + qq_max) * scale_max
    m = B // b
    sf = (L - 2 + b) // b if L > 1 else 0  # sub-blocks a window reaches back: ceil((L-1)/b)
    g = np.empty((L, m + sf))
    sub = np.empty(m)
    state = np.empty(2)  # the best value found, and its frame
    state[0], state[1] = np.inf, -1.0
    cut = limit * (1.0 + rel) + slack
    if not np.isfinite(cut):  # nothing to start from: the block of the least bound first
        k0 = int(np.argmin(bound))
        _open_block(k0, xp, q, W, B, n, posp, lastp, skip_last, scale, los, his, np.inf, rel, slack,
                    sub_lo, sub_hi, b, sub_scale, g, sub, state, counts)
        cut = state[0] * (1.0 + rel) + slack
    c = 0
    cand = np.empty(nb, dtype=np.int64)
    for k in range(nb):
        if bound[k] <= cut:
            cand[c] = k
            c += 1
    _heap_sort(bound, cand, c)
    for t in range(c):
        k = cand[t]
        if bound[k] > min(limit, state[0]) * (1.0 + rel) + slack:
            break  # sorted: every later bound is above it too
        _open_block(k, xp, q, W, B, n, posp, lastp, skip_last, scale, los, his, limit, rel, slack,
                    sub_lo, sub_hi, b, sub_scale, g, sub, state, counts)
    return int(state[1]), state[0]


@njit(cache=True, nogil=True)
def _heap_sort(key: np.ndarray, idx: np.ndarray, c: int) -> None:
    """Sort ``idx[:c]`` by ``key[idx]``, ascending (a heap sort: plain loops, quick to compile)."""
    for start in range(c // 2 - 1, -1, -1):
        _sift(key, idx, start, c)
    for end in range(c - 1, 0, -1):
        idx[0], idx[end] = idx[end], idx[0]
        _sift(key, idx, 0, end)


@njit(cache=True, nogil=True)
def _sift(key: np.ndarray, idx: np.ndarray, root: int, end: int) -> None:
    while True:
        child = 2 * root + 1
        if child >= end:
            return
        if child + 1 < end and key[idx[child + 1]] > key[idx[child]]:
            child += 1
        if key[idx[root]] >= key[idx[child]]:
            return
        idx[root], idx[child] = idx[child], idx[root]
        root = child


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _sub_bounds(k: int, q: np.ndarray, sub_lo: np.ndarray, sub_hi: np.ndarray, b: int, m: int, sf: int,
                g: np.ndarray, out: np.ndarray) -> None:
    """``out[jj]``: at most every cost in sub-block ``k·m + jj``: per lag ``w`` the squared distance from its
    live frame to the nearer of the (one or two) sub-block boxes holding the frames ``i - w`` of that sub-block,
    summed over the lags (boxes before the first frame hold no window: left out). ``g``: L × (m + sf) scratch."""
    L, f = q.shape
    base = k * m - sf  # the sub-block of g's column 0
    for l in range(L):
        for u in range(m + sf):
            j = base + u
            if j < 0:
                g[l, u] = np.inf
                continue
            s = 0.0
            for e in range(f):
                d = max(max(sub_lo[j, e] - q[l, e], q[l, e] - sub_hi[j, e]), 0.0)
                s += d * d
            g[l, u] = s
    for jj in range(m):
        acc = 0.0
        for l in range(L):
            w = L - 1 - l
            u0 = sf + jj - (w + b - 1) // b
            u1 = sf + jj - w // b
            v = g[l, u0] if g[l, u0] < g[l, u1] else g[l, u1]
            if v < np.inf:  # both before the first frame: no window of this sub-block reaches there
                acc += v
        out[jj] = acc


@njit(cache=True, nogil=True)
def _open_block(k: int, xp: np.ndarray, q: np.ndarray, W: int, B: int, n: int, posp: np.ndarray,
                lastp: np.ndarray, skip_last: bool, scale: np.ndarray, los: np.ndarray, his: np.ndarray,
                limit: float, rel: float, slack: float, sub_lo: np.ndarray, sub_hi: np.ndarray, b: int,
                sub_scale: np.ndarray, g: np.ndarray, sub: np.ndarray, state: np.ndarray,
                counts: np.ndarray) -> None:
    """Search block ``k``: its sub-blocks in the order of their bound, the frames of each summed side by side
    until none can beat the best (``state``: the best value and frame so far, updated)."""
    counts[0] += 1
    L = q.shape[0]
    m = B // b
    sf = g.shape[1] - m
    has_scale = scale.shape[0] > 0
    row_shift = W - L  # frame i's window: xp rows i + W - L .. i + W - 1
    acc = np.empty(b)
    sc = np.empty(b)
    _sub_bounds(k, q, sub_lo, sub_hi, b, m, sf, g, sub)
    if has_scale:
        for jj in range(m):
            sub[jj] *= sub_scale[k * m + jj]
    order = np.arange(m)
    _heap_sort(sub, order, m)
    for t in range(m):
        jj = order[t]
        if sub[jj] > min(limit, state[0]) * (1.0 + rel) + slack:
            break  # sorted
        counts[1] += 1
        first = (k * m + jj) * b
        cnt = min(n, first + b) - first
        cut = min(limit, state[0]) * (1.0 + rel) + slack
        ok = 0
        r = 0  # the first excluded range not wholly before the frame
        for ii in range(cnt):  # the frames that may be chosen, and each one's scale (-1: not to be chosen)
            i = first + ii
            while r < los.shape[0] and his[r] <= i:
                r += 1
            good = posp[i] >= L - 1 and not (skip_last and lastp[i]) and not (r < los.shape[0] and los[r] <= i)
            sc[ii] = (scale[i] if has_scale else 1.0) if good else -1.0
            ok += good
        if ok == 0 or not _sub_sums(xp, q, first + row_shift, cnt, sc, cut, acc):
            continue
        for ii in range(cnt):
            if sc[ii] >= 0.0:
                counts[2] += 1
                v = acc[ii] * sc[ii]
                i = first + ii
                if v < state[0] or (v == state[0] and i < state[1]):
                    state[0], state[1] = v, i


@njit(cache=True, nogil=True, fastmath={"reassoc", "contract"})
def _sub_sums(xp: np.ndarray, q: np.ndarray, row0: int, cnt: int, sc: np.ndarray, cut: float,
              acc: np.ndarray) -> bool:
    """The window sums of ``cnt`` consecutive frames (the first's window at xp rows ``row0 ..``) into ``acc``,
    all frames side by side, lag by lag (newest first); False, and the sums left unfinished, once every frame's
    partial sum times its scale ``sc`` (-1: a frame not to be chosen, left out) is past ``cut`` (looked at every 8
    lags: then none of them can be chosen)."""
    L, f = q.shape
    acc[:cnt] = 0.0
    for t in range(L):
        l = L - 1 - t
        r0 = row0 + l
        for ii in range(cnt):
            s = 0.0
            for e in range(f):
                d = xp[r0 + ii, e] - q[l, e]
                s += d * d
            acc[ii] += s
        if t % 8 == 7 and t < L - 1:
            low = np.inf
            for ii in range(cnt):
                if sc[ii] >= 0.0:
                    low = min(low, acc[ii] * sc[ii])
            if low > cut:
                return False
    return True
