from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from matcher_synth import planar_demo
from services.matcher.features import Normaliser, PLANAR_GROUPS, batch_features
from services.matcher.search import DataIndex, SearchConfig, SearchError, VectorCosts, WindowedSearch, naive_costs


class Checkpoints:
    """The ticks worth checking against the naive costs: the two after each refresh completes, and every third
    tick between (a wrong incremental cost is carried on into the next ticks, so it is caught there)."""

    def __init__(self, search: WindowedSearch) -> None:
        self.search, self.seen, self.since = search, search.refreshes, 0

    def due(self, t: int) -> bool:
        if self.search.refreshes != self.seen:
            self.seen, self.since = self.search.refreshes, 0
        self.since += 1
        return self.since <= 2 or t % 3 == 0


def _compare(search: WindowedSearch, X: np.ndarray, index: DataIndex, live: list, costs: np.ndarray) -> float:
    """Assert incremental == naive at this tick; return the worst relative difference on finite entries."""
    ref = naive_costs(X, index, np.array(live), search.W)
    assert np.array_equal(np.isinf(costs), np.isinf(ref)), "inf pattern differs"
    fin = np.isfinite(ref)
    if not fin.any():
        return 0.0
    assert int(np.argmin(costs)) == int(np.argmin(ref)), "best frame differs"
    rel = np.abs(costs[fin] - ref[fin]) / np.maximum(np.abs(ref[fin]), 1e-9)
    np.testing.assert_allclose(costs[fin], ref[fin], rtol=1e-6, atol=1e-9)
    return float(rel.max())


@pytest.mark.parametrize("amortised", [True, False])
@pytest.mark.slow
def test_incremental_equals_naive_on_random_data(amortised):
    rng = np.random.default_rng(1)
    lengths = [57, 200, 3, 0, 413, 40, 39, 41]  # shorter than W, empty, exactly W, W±1
    index = DataIndex([f"d{k}" for k in range(len(lengths))], lengths)
    X = rng.standard_normal((index.n, 5))
    W = 40
    search = WindowedSearch(SearchConfig(window=W, recompute_s=1.0, amortised_refresh=amortised))
    search.set_data(X, index)
    live, worst, due = [], 0.0, Checkpoints(search)
    for t in range(700):  # 17.5 s: many refreshes, and many ticks between them
        q = X[(t * 7) % index.n] + rng.standard_normal(5) * (0.01 if t % 5 else 1.0)
        live.append(q)
        costs = search.update(q, t / 40)
        if due.due(t):
            worst = max(worst, _compare(search, X, index, live[-W:], costs))
    assert search.refreshes >= 10
    print(f"random data (amortised={amortised}): worst relative difference {worst:.2e}, "
          f"{search.refreshes} refreshes")


@pytest.mark.slow
def test_incremental_equals_naive_on_realistic_recordings():
    """Planar features of several recordings of different lengths; live play replays stretches with noise,
    long enough for several refreshes (checked at every tick, so between refreshes too)."""
    demos = [planar_demo(n, seed=s) for n, s in ((900, 1), (260, 2), (1500, 3), (45, 4))]
    raws = [batch_features("planar", t, lead, fol) for t, lead, fol in demos]
    norm = Normaliser.fit(raws, PLANAR_GROUPS)
    X = np.concatenate([norm.apply(r) for r in raws])
    index = DataIndex(["a", "b", "c", "d"], [len(r) for r in raws])
    rng = np.random.default_rng(5)
    search = WindowedSearch(SearchConfig(window=40, recompute_s=2.0))
    search.set_data(X, index)
    live, worst, t, due = [], 0.0, 0, Checkpoints(search)
    for src, start, length in ((0, 100, 300), (2, 700, 400), (1, 0, 200), (2, 50, 100)):
        raw_live = raws[src][start:start + length] + rng.normal(0, 0.02, (length, X.shape[1]))
        for r in raw_live:
            q = norm.apply(r)
            live.append(q)
            costs = search.update(q, 10.0 + t / 40)
            if due.due(t):
                worst = max(worst, _compare(search, X, index, live[-40:], costs))
            t += 1
    assert search.refreshes >= 10
    print(f"realistic recordings: worst relative difference {worst:.2e} over {t} ticks")


def test_set_data_and_reset_live_recompute_exactly():
    rng = np.random.default_rng(2)
    index = DataIndex(["a", "b"], [300, 200])
    X = rng.standard_normal((500, 4))
    search = WindowedSearch(SearchConfig(window=20))
    search.set_data(X, index)
    live = []
    for t in range(50):
        live.append(rng.standard_normal(4))
        search.update(live[-1], t / 40)
    # new data (one more dataset): the live window is kept and D recomputed from it
    index2 = DataIndex(["a", "b", "c"], [300, 200, 100])
    X2 = np.concatenate([X, rng.standard_normal((100, 4))])
    search.set_data(X2, index2)
    np.testing.assert_allclose(search.costs(), naive_costs(X2, index2, np.array(live[-20:])), rtol=1e-9)
    live.append(rng.standard_normal(4))
    _compare(search, X2, index2, live[-20:], search.update(live[-1], 2.0))
    search.reset_live()
    assert np.all(np.isinf(search.costs()))
    q = rng.standard_normal(4)
    _compare(search, X2, index2, [q], search.update(q, 3.0))


def test_short_window_and_boundaries():
    index = DataIndex(["a", "b"], [5, 3])
    X = np.arange(16, dtype=float).reshape(8, 2)
    search = WindowedSearch(SearchConfig(window=4))
    search.set_data(X, index)
    c = search.update(X[0], 0.0)
    assert np.all(np.isfinite(c)) and c[0] == 0.0           # one live frame: every frame has a window
    c = search.update(X[1], 0.025)
    assert np.isinf(c[0]) and np.isinf(c[5]) and c[1] == 0.0  # the first frame of each dataset drops out
    for k in (2, 3, 4):
        c = search.update(X[k], 0.025 * k)
    assert np.isinf(c[:3]).all() and np.isinf(c[5:]).all()   # dataset b (3 frames) is shorter than W = 4
    assert c[4] == 0.0 and c[3] > 0


def test_window_of_one_and_errors():
    index = DataIndex(["a"], [10])
    X = np.random.default_rng(0).standard_normal((10, 3))
    search = WindowedSearch(SearchConfig(window=1, recompute_s=0.01))
    search.set_data(X, index)
    for t in range(30):
        q = X[t % 10]
        c = search.update(q, t * 0.025)
        assert int(np.argmin(c)) == t % 10
    with pytest.raises(SearchError, match="q"):
        search.update(np.zeros(2), 1.0)
    with pytest.raises(SearchError, match="X"):
        search.set_data(np.zeros((9, 3)), index)
    with pytest.raises(SearchError, match="window"):
        WindowedSearch(SearchConfig(window=0))
    with pytest.raises(SearchError, match="X"):
        search.set_data(np.full((10, 3), np.nan), index)


def _slide_against_naive(search: WindowedSearch, X: np.ndarray, index: DataIndex, W: int, ticks: int,
                         rng: np.random.Generator) -> None:
    """``ticks`` random live frames: after each the search's costs are the naive costs of the same window."""
    live = []
    for t in range(ticks):
        live.append(rng.standard_normal(X.shape[1]))
        c = search.update(live[-1], t * 0.025)
        ref = naive_costs(X, index, np.array(live[-W:]))
        assert np.array_equal(np.isinf(c), np.isinf(ref))
        fin = np.isfinite(ref)
        np.testing.assert_allclose(c[fin], ref[fin], rtol=1e-6, atol=1e-9)


@settings(max_examples=25, deadline=None)
@given(lengths=st.lists(st.integers(0, 30), min_size=1, max_size=5), W=st.integers(1, 8),
       F=st.integers(1, 4), ticks=st.integers(1, 40), seed=st.integers(0, 1000))
def test_incremental_equals_naive_property(lengths, W, F, ticks, seed):
    rng = np.random.default_rng(seed)
    index = DataIndex([f"d{k}" for k in range(len(lengths))], lengths)
    X = rng.standard_normal((index.n, F))
    search = WindowedSearch(SearchConfig(window=W, recompute_s=0.1))
    search.set_data(X, index)
    _slide_against_naive(search, X, index, W, ticks, rng)


@pytest.mark.parametrize("W", [1, 7, pytest.param(256, marks=pytest.mark.slow),  # long windows: seconds each
                               pytest.param(300, marks=pytest.mark.slow)])
@pytest.mark.parametrize("amortised", [True, False])
def test_long_windows_and_dataset_edges(W, amortised):
    """Datasets just under, at and over a window, one frame long, and a window longer than some datasets give
    the naive costs, through refreshes (each mode's refresh completes at least once)."""
    rng = np.random.default_rng(W)
    lengths = [255, 256, 257, 1, 773]
    index = DataIndex([f"d{k}" for k in range(len(lengths))], lengths)
    X = rng.standard_normal((index.n, 3))
    search = WindowedSearch(SearchConfig(window=W, recompute_s=0.2, amortised_refresh=amortised))
    search.set_data(X, index)
    live = []
    for t in range(2 * W + 30):
        live.append(X[(t * 13) % index.n] + rng.standard_normal(3) * 0.05)
        costs = search.update(live[-1], t / 40)
        # every tick where the window fills, then every third (a wrong cost stays wrong: it is carried on)
        if W - 2 <= t <= W + 2 or t % 3 == 0:
            _compare(search, X, index, live[-W:], costs)
    assert search.refreshes >= 1


def _reference_best(ref: np.ndarray, index: DataIndex, scale, exclude, skip_last: bool):
    """What selection computes over a cost vector: argmin of cost × scale outside the excluded frames."""
    eff = ref * (scale if scale is not None else 1.0)
    if skip_last:
        eff[index.last_frames] = np.inf
    for lo, hi in exclude:
        eff[lo:hi] = np.inf
    i = int(np.argmin(eff)) if eff.size else 0
    return (i, float(eff[i])) if eff.size and np.isfinite(eff[i]) else (None, np.inf)


@settings(max_examples=40, deadline=None)
@given(lengths=st.lists(st.integers(0, 120), min_size=1, max_size=6), W=st.integers(1, 12),
       F=st.integers(1, 4), B=st.integers(1, 20), ticks=st.integers(1, 50), seed=st.integers(0, 10_000),
       walk=st.booleans())
def test_pruned_equals_naive_property(lengths, W, F, B, ticks, seed, walk):
    """The pruned search gives the naive costs (vector, single frames) and the naive best under selection's
    questions (scale, excluded ranges, last frames), through a short window, set_data and reset_live."""
    rng = np.random.default_rng(seed)
    index = DataIndex([f"d{k}" for k in range(len(lengths))], lengths)
    X = rng.standard_normal((index.n, F))
    if walk:  # smooth data: tight boxes, so most blocks are pruned
        X = np.cumsum(X * 0.1, axis=0)
    search = WindowedSearch(SearchConfig(window=W, method="pruned", block=B))
    search.set_data(X, index)
    live = []
    for t in range(ticks):
        if t == ticks // 2 and index.n:  # new data mid-way: a dataset more, the live window kept
            index = DataIndex(index.names + ("new",), list(index.lengths) + [17])
            X = np.concatenate([X, rng.standard_normal((17, F))])
            search.set_data(X, index)
        if t == 2 * ticks // 3:
            search.reset_live()
            live = []
        src = X[rng.integers(index.n)] if index.n and t % 4 else rng.standard_normal(F)
        live.append(src + rng.standard_normal(F) * 0.05)
        costs = search.step(live[-1], t * 0.025)
        ref = naive_costs(X, index, np.array(live[-W:]))
        vec = costs.vector()
        assert np.array_equal(np.isinf(vec), np.isinf(ref))
        fin = np.isfinite(ref)
        np.testing.assert_allclose(vec[fin], ref[fin], rtol=1e-6, atol=1e-9)
        if index.n:
            i = int(rng.integers(index.n))
            assert costs.at(i) == pytest.approx(ref[i], rel=1e-9, abs=1e-9) if fin[i] else np.isinf(costs.at(i))
        scale = rng.uniform(0.2, 3.0, index.n) if t % 2 else None
        exclude = [(int(a), int(a) + int(rng.integers(0, 30))) for a in rng.integers(0, max(1, index.n), 2)]
        for args in ((None, (), False), (scale, exclude, True)):
            want = _reference_best(ref, index, *args)
            got = costs.best(*args)
            assert got[0] == want[0]
            if want[0] is not None:
                assert got[1] == pytest.approx(want[1], rel=1e-9, abs=1e-9)
                # a limit at or above the best changes nothing; below it, nothing at or below it is found
                assert costs.best(*args, limit=want[1] * 1.01 + 1e-12)[0] == want[0]
                low = costs.best(*args, limit=want[1] * 0.5 - 1e-9)
                assert low[0] is None or low[1] > want[1] * 0.5 - 1e-9


def test_pruning_skips_far_blocks_but_not_the_one_holding_the_best():
    """Decoy blocks whose boxes contain the query (bound 0) but whose frames all cost 1, the best frame in a
    block with a larger bound (0.01), and far blocks (bound 100): the search must evaluate past the decoys to
    the best, and prunes the far blocks. Stopping at the first blocks, or skipping a block whose bound is below
    the best found so far, gives a decoy."""
    B, decoys = 4, 40
    values = [[-1.0, 1.0, -1.0, 1.0]] * decoys + [[0.1, 5.0, 5.0, 5.0]] + [[10.0] * 4] * 60
    X = np.array(values).reshape(-1, 1)
    index = DataIndex(["a"], [X.shape[0]])
    search = WindowedSearch(SearchConfig(window=1, method="pruned", block=B))
    search.set_data(X, index)
    costs = search.step(np.zeros(1), 0.0)
    assert costs.best() == (decoys * B, pytest.approx(0.01))
    assert decoys + 1 <= costs.evaluated < X.shape[0] // B
    assert int(np.argmin(naive_costs(X, index, np.zeros((1, 1))))) == decoys * B


def test_auto_method_by_size_and_stale_costs():
    rng = np.random.default_rng(3)
    small, large = DataIndex(["a"], [50]), DataIndex(["a"], [500])
    search = WindowedSearch(SearchConfig(window=5, pruned_from=400))
    search.set_data(rng.standard_normal((50, 2)), small)
    assert search.method == "incremental"
    search.set_data(rng.standard_normal((500, 2)), large)
    assert search.method == "pruned"
    costs = search.step(np.zeros(2), 0.0)
    search.step(np.ones(2), 0.025)
    with pytest.raises(SearchError, match="stale"):
        costs.best()


@settings(max_examples=30, deadline=None)
@given(lengths=st.lists(st.integers(0, 60), min_size=1, max_size=4), W=st.integers(1, 10),
       B=st.integers(1, 16), L=st.integers(1, 10), seed=st.integers(0, 10_000))
def test_block_evaluation_equals_naive(lengths, W, B, L, seed):
    """One batched product for any set of blocks, in any order, gives the naive costs of their frames; with a
    full window the masks folded into the window sums (dataset starts, and last frames) match the naive ones."""
    from services.matcher.search import _Blocks
    L = min(L, W)
    rng = np.random.default_rng(seed)
    index = DataIndex([f"d{k}" for k in range(len(lengths))], lengths)
    if index.n == 0:
        return
    X = rng.standard_normal((index.n, 3))
    Q = rng.standard_normal((L, 3))
    blocks = _Blocks(X, index, W, B)
    ks = rng.permutation(blocks.nb)[:int(rng.integers(1, blocks.nb + 1))]
    frames = ks[:, None] * B + np.arange(B)
    real = frames < index.n
    ref = naive_costs(X, index, Q)
    qq = float(np.einsum("ij,ij->", Q, Q))
    got = blocks.evaluate(ks, Q, qq)
    fin = real & np.isfinite(ref[np.minimum(frames, index.n - 1)])
    np.testing.assert_allclose(got[fin], ref[frames[fin]], rtol=1e-9, atol=1e-9)
    if L == W:
        for skip_last in (False, True):
            want = ref.copy()
            if skip_last:
                want[index.last_frames] = np.inf
            masked = blocks.evaluate(ks, Q, qq, masked=skip_last)
            assert np.array_equal(np.isinf(masked[real]), np.isinf(want[frames[real]]))
            assert np.isinf(masked[~real]).all()  # the padding of the last block is never a window


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 300), W=st.integers(1, 12), B=st.integers(1, 40), F=st.integers(1, 5),
       magnitude=st.sampled_from([1e-30, 1.0, 1e6, 1e20]), seed=st.integers(0, 10_000))
def test_block_bounds_never_exceed_a_cost_term(n, W, B, F, magnitude, seed):
    """The per-tick bound ``h_k(q)`` is at most ``||q - x||^2`` for every frame a window ending in block ``k``
    touches, also for a live frame on a box's edge or copied from a frame (where rounding up would show), and at
    any magnitude."""
    from services.matcher.search import _Blocks
    rng = np.random.default_rng(seed)
    X = (1.0 + np.cumsum(rng.standard_normal((n, F)) * 1e-3, axis=0)) * magnitude  # tight boxes: rounding shows
    blocks = _Blocks(X, DataIndex(["a"], [n]), W, B)
    for q in (X[int(rng.integers(n))], blocks.lo[:, int(rng.integers(blocks.nb))],
              X[int(rng.integers(n))] * (1 + 1e-7), rng.standard_normal(F) * magnitude):
        h = blocks.terms(q)
        d = np.einsum("ij,ij->i", X - q, X - q)
        for k in range(blocks.nb):  # frames k·B - (W-1) .. k·B + B - 1
            touched = d[max(0, k * B - (W - 1)):min(n, (k + 1) * B)]
            assert h[k] <= touched.min() * (1 + 1e-12), (k, h[k], touched.min())  # float64 rounding only


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 300), W=st.integers(1, 12), B=st.integers(1, 40), fine=st.integers(1, 20),
       F=st.integers(1, 4), L=st.integers(1, 12), seed=st.integers(0, 10_000))
def test_sub_block_bounds_never_exceed_a_cost(n, W, B, fine, F, L, seed):
    """The second bound (per sub-block, per lag the nearer of the sub-block boxes that lag meets) is at most
    every cost of a window ending in the sub-block, for short windows too, also for live frames copied from
    the data (a bound on the edge); and far from the data it is nearly the cost itself."""
    from services.matcher import kernels
    from services.matcher.search import _Blocks
    L = min(L, W)
    rng = np.random.default_rng(seed)
    X = np.cumsum(rng.standard_normal((n, F)) * 0.1, axis=0)  # a walk: tight boxes
    index = DataIndex(["a"], [n])
    blocks = _Blocks(X, index, W, B, fine)
    assert B % blocks.b == 0 and blocks.b <= max(1, min(fine, B))
    start = int(rng.integers(0, n))
    Q = np.array([X[(start + l) % n] for l in range(L)]) + rng.standard_normal((L, F)) * rng.choice([0.0, 0.05])
    ref = naive_costs(X, index, Q)
    sf = -(-(L - 1) // blocks.b)
    g = np.empty((L, blocks.m + sf))
    out = np.empty(blocks.m)
    far = Q + 100.0  # far from every box: the bound is nearly the cost itself
    ref_far = naive_costs(X, index, far)
    for k in range(blocks.nb):
        for live, want, tight in ((Q, ref, 0.0), (far, ref_far, 0.9)):
            kernels._sub_bounds(k, live, blocks.sub_lo, blocks.sub_hi, blocks.b, blocks.m, sf, g, out)
            for jj in range(blocks.m):
                lo = (k * blocks.m + jj) * blocks.b
                costs = want[lo:min(n, lo + blocks.b)]
                costs = costs[np.isfinite(costs)]
                if costs.size:
                    assert tight * costs.min() <= out[jj] <= costs.min() * (1 + 1e-12) + 1e-12, (k, jj)


@settings(max_examples=25, deadline=None)
@given(lengths=st.lists(st.integers(0, 30), min_size=1, max_size=4), W=st.integers(1, 8), F=st.integers(1, 4),
       ticks=st.integers(1, 40), seed=st.integers(0, 1000), amortised=st.booleans())
def test_a_mirrored_half_searched_from_the_first_equals_naive_property(lengths, W, F, ticks, seed, amortised):
    """With ``mirror`` the search keeps only the first half of the frames and compares each live frame with it
    twice (as itself and in the mirror): the costs of all the frames, images included, are the naive ones."""
    rng = np.random.default_rng(seed)
    signs = rng.choice([-1.0, 1.0], F)
    index = DataIndex([f"d{k}" for k in range(len(lengths))] + [f"d{k}~m" for k in range(len(lengths))],
                      lengths + lengths)
    half = rng.standard_normal((sum(lengths), F))
    X = np.concatenate([half, half * signs])
    search = WindowedSearch(SearchConfig(window=W, recompute_s=0.1, amortised_refresh=amortised))
    search.set_data(X, index, mirror=signs)
    assert search._A.shape[1] == half.shape[0]  # the images are not stored twice
    _slide_against_naive(search, X, index, W, ticks, rng)


def test_a_mirror_that_is_not_one_is_refused():
    rng = np.random.default_rng(3)
    half = rng.standard_normal((20, 3))
    signs = np.array([1.0, -1.0, 1.0])
    search = WindowedSearch(SearchConfig(window=4))
    two = DataIndex(["a", "a~m"], [20, 20])
    with pytest.raises(SearchError, match="second half"):
        search.set_data(np.concatenate([half, half]), two, mirror=signs)
    with pytest.raises(SearchError, match="original half"):
        search.set_data(np.concatenate([half, half * signs]), DataIndex(["a", "b", "c"], [10, 10, 20]), mirror=signs)
    with pytest.raises(SearchError, match="signs"):
        search.set_data(np.concatenate([half, half * signs]), two, mirror=np.array([1.0, 0.5, 1.0]))
    search.set_data(np.concatenate([half, half * signs]), two, mirror=signs)  # and the real one is taken


@settings(max_examples=60, deadline=None)
@given(lengths=st.lists(st.integers(1, 20), min_size=1, max_size=4), seed=st.integers(0, 1000),
       n_exclude=st.integers(0, 3), skip_last=st.booleans(), ties=st.booleans())
def test_best_in_place_equals_best_on_a_copy_property(lengths, seed, n_exclude, skip_last, ties):
    """``best`` over the search's own buffer (bars written as +inf, then put back) picks what it picks over a
    copy, ties to the lowest frame included, and leaves the buffer as it found it; an all-ones scale is no scale."""
    rng = np.random.default_rng(seed)
    index = DataIndex([f"d{k}" for k in range(len(lengths))], lengths)
    costs = rng.integers(0, 3, index.n).astype(float) if ties else rng.random(index.n)
    costs[rng.random(index.n) < 0.1] = np.inf
    exclude = [tuple(sorted(rng.integers(0, index.n + 1, 2))) for _ in range(n_exclude)]
    ones = np.ones(index.n)
    ones.flags.writeable = False
    buffer = costs.copy()
    on_copy = VectorCosts(costs.copy(), index).best(None, exclude, skip_last)
    assert VectorCosts(buffer, index, buffer=buffer).best(ones, exclude, skip_last) == on_copy
    assert np.array_equal(buffer, costs)
    assert VectorCosts(costs.copy(), index).best(ones, exclude, skip_last) == on_copy
