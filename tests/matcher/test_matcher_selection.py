from __future__ import annotations

import numpy as np
import pytest

from matcher_synth import FOLLOWER_JOINTS, LEADER_JOINTS, RATE, joints_demo, joints_state
from services.matcher.engine import MatcherConfig, MatcherEngine
from services.matcher.search import DataIndex
from services.matcher.selection import (PatchSelector, Reinforcement, ReinforcementConfig, SelectionConfig,
                                        SelectionError)

DT = 1.0 / RATE


def _selector(n: int = 1000, **cfg) -> PatchSelector:
    sel = PatchSelector(SelectionConfig(**cfg))
    sel.set_data(DataIndex(["a"], [n]))
    return sel


def _costs(n: int, base: float, **frames: float) -> np.ndarray:
    c = np.full(n, base)
    for k, v in frames.items():
        c[int(k[1:])] = v
    return c


def test_sticky_patches_cut_switches_against_master():
    """The same noisy live input against the same training dance (a move repeated with small variations,
    so many places match about equally well): dancer switches patches far less often than master."""
    t, lead, fol = joints_demo(2400, seed=1)
    tl, ll, fl = joints_demo(1200, seed=9)
    noise = np.random.default_rng(7).normal(0, 0.03, (1200, 2, 4))
    rates = {}
    for alg in ("master", "dancer"):
        e = MatcherEngine(MatcherConfig(features="joints", algorithm=alg))
        e.start_recording(t[0])
        for k in range(len(t)):
            e.record_tick(t[k], joints_state(LEADER_JOINTS, lead[k]), joints_state(FOLLOWER_JOINTS, fol[k]))
        e.commit_recording()
        e.start_play(0.0)
        for k in range(1200):
            e.play_tick(k * DT, joints_state(LEADER_JOINTS, ll[k] + noise[k, 0]),
                        joints_state(FOLLOWER_JOINTS, fl[k] + noise[k, 1]))
        rates[alg] = e.patch_switches / (1200 * DT)
    print(f"patch switches per second: master {rates['master']:.2f}, dancer {rates['dancer']:.2f}")
    assert rates["master"] > 2.0
    assert rates["dancer"] < 0.25 * rates["master"]


def test_sticky_bonus_decays_linearly():
    n = 1000
    sel = _selector(n, blacklist=False)
    assert sel.choose(0.0, _costs(n, 5.0, f100=1.0), None) == 100
    switched_at = None
    for k in range(1, 40):
        # continuation costs 1.8, another frame 1.01: it wins while 1.8 / (1 + b) < 1.01, b = 1 - dt / 1.5
        c = _costs(n, 5.0, f500=1.01)
        c[100 + k] = 1.8
        got = sel.choose(k * DT, c, None)
        if got == 500:
            switched_at = k
            break
        assert got == 100 + k
    assert switched_at == 14  # b > 0.782 until 0.327 s
    plain = _selector(n, sticky=False, blacklist=False)
    plain.choose(0.0, _costs(n, 5.0, f100=1.0), None)
    assert plain.choose(DT, _costs(n, 5.0, f101=1.8, f500=1.01), None) == 500
    # a much better match elsewhere wins at once, even with the full bonus
    sel2 = _selector(n)
    sel2.choose(0.0, _costs(n, 5.0, f100=1.0), None)
    assert sel2.choose(DT, _costs(n, 5.0, f101=1.0, f700=0.3), None) == 700


def test_blacklisted_region_not_chosen_for_2_s():
    n = 1000
    sel = _selector(n)
    for k in range(20):  # play region A: frames 100..119
        assert sel.choose(k * DT, _costs(n, 5.0, **{f"f{100 + k}": 1.0}), None) == 100 + k
    t_leave = 20 * DT
    assert sel.choose(t_leave, _costs(n, 5.0, f600=0.1, f120=10.0), None) == 600  # leaves A (at frame 119)
    lo, hi, until = sel.blacklisted(t_leave)[0]
    assert (lo, hi) == (119 - 40, 119 + 41) and until == pytest.approx(t_leave + 2.0)
    chosen = []
    for k in range(1, 120):
        now = t_leave + k * DT
        c = _costs(n, 5.0, f130=0.001)  # a near-perfect match inside the region left
        c[600 + k] = 0.5
        got = sel.choose(now, c, None)
        chosen.append((now, got))
        if got == 130:
            break
    barred = [(now, f) for now, f in chosen if now < t_leave + 2.0 - 1e-9 and lo <= f < hi]
    assert barred == []
    first_back = next(now for now, f in chosen if f == 130)
    assert first_back == pytest.approx(t_leave + 2.0, abs=DT + 1e-9)


def test_blacklist_is_ignored_when_everything_is_barred_and_short_jumps_do_not_bar():
    n = 100
    sel = _selector(n, region_frames=60)
    sel.choose(0.0, _costs(n, 5.0, f10=1.0), None)
    assert sel.choose(DT, _costs(n, 5.0, f90=0.1, f11=9.0), None) == 90  # leaves [0, 71)
    c = np.full(n, np.inf)
    c[5] = 1.0
    assert sel.choose(2 * DT, c, None) == 5  # only a barred frame is finite: taken rather than stall
    sel2 = _selector(n)
    sel2.choose(0.0, _costs(n, 5.0, f10=1.0), None)
    assert sel2.choose(DT, _costs(n, 5.0, f30=0.1), None) == 30 and sel2.last_event == "jump"
    assert sel2.blacklisted(DT) == []


def test_reinforcement_uses_the_last_second_of_frames():
    r = Reinforcement()
    r.set_data(DataIndex(["a", "b"], [300, 300]))
    for k in range(100):
        r.note_used(10.0 + k * DT, 230 + k)  # crosses from dataset a into b at frame 300
    assert r.approve(10.0 + 99 * DT) == ["a", "b"]
    changed = np.flatnonzero(r.weights != 1.0)
    assert changed.tolist() == list(range(290, 330))  # exactly the last 40 ticks
    assert np.allclose(r.weights[changed], 1.3)
    assert np.allclose(r.weights_of("b")[:30], 1.3) and np.all(r.weights_of("b")[30:] == 1.0)


def test_approve_disapprove_undo_move_the_choice_and_undo_is_exact():
    """The live input replays one stretch; region A matches it a little better than region B."""
    n = 1000
    sel = _selector(n, sticky=False, blacklist=False)  # weights only, so each effect is visible alone
    r = Reinforcement()
    r.set_data(sel.index)
    initial = r.weights.copy()
    clock = iter(range(10_000))

    def replay() -> list[int]:
        """One 1 s pass over the stretch: the frames chosen."""
        got = []
        for j in range(40):
            now = next(clock) * DT
            c = _costs(n, 5.0)
            c[100 + j] = 1.0   # region A
            c[600 + j] = 1.2   # region B
            f = sel.choose(now, c, r.inv_weights)
            r.note_used(now, f)
            got.append(f)
        return got

    def now() -> float:
        return (next(clock) - 1) * DT

    in_a = [100 + j for j in range(40)]
    in_b = [600 + j for j in range(40)]
    assert replay() == in_a
    r.disapprove(now())                 # A ×0.7: 1.0 / 0.7 = 1.43 > 1.2, so B
    assert replay() == in_b
    r.undo()                            # A back to 1 exactly
    assert np.array_equal(r.weights, initial) and np.array_equal(r.inv_weights, 1.0 / initial)
    assert replay() == in_a
    r.disapprove(now())
    assert replay() == in_b
    r.approve(now())                    # B ×1.3: 1.2 / 1.3 = 0.92, B stays even with A undone
    r.undo()                            # takes back the approve only
    assert replay() == in_b
    r.approve(now())
    snapshot = r.weights.copy()
    r.undo()                            # approve of B
    r.undo()                            # disapprove of A
    assert np.array_equal(r.weights, initial)
    assert replay() == in_a
    assert r.undo() == []               # nothing left to undo
    assert not np.array_equal(snapshot, initial)


@pytest.mark.parametrize("press", [None, "disapprove"])
def test_dancer_defaults_disapprove_moves_the_next_pass_away(press):
    """Dancer defaults (sticky, blacklist, weights): after a disapprove the next pass over the same stretch
    starts in region B instead of A; without the press it starts in A again."""
    n = 1000
    sel = _selector(n)
    r = Reinforcement()
    r.set_data(sel.index)

    def tick(now: float, j: int) -> int:
        c = _costs(n, 5.0)
        c[140 + j], c[640 + j] = 1.0, 1.2
        f = sel.choose(now, c, r.inv_weights)
        r.note_used(now, f)
        return f

    first = [tick(j * DT, j) for j in range(40)]
    assert first == [140 + j for j in range(40)]
    if press:
        getattr(r, press)(39 * DT)
    assert tick(3.0, 0) == (640 if press else 140)


def test_config_errors_name_the_field():
    with pytest.raises(SelectionError, match="sticky_s"):
        PatchSelector(SelectionConfig(sticky_s=0))
    with pytest.raises(SelectionError, match="approve_factor"):
        Reinforcement(ReinforcementConfig(approve_factor=-1))
    sel = _selector(10)
    with pytest.raises(SelectionError, match="costs"):
        sel.choose(0.0, np.zeros(5), None)


@pytest.mark.parametrize("sticky", [True, False])
def test_pruned_search_gives_the_same_choices_as_the_cost_vector(sticky):
    """Dancer selection over the pruned search's ``Costs`` and over the incremental search's cost vector
    choose the same frame at every tick: sticky patches, blacklist (regions left), weights after presses."""
    from services.matcher.search import SearchConfig, WindowedSearch
    rng = np.random.default_rng(11)
    lengths = [700, 90, 1200, 41, 500]
    index = DataIndex([f"d{k}" for k in range(len(lengths))], lengths)
    X = np.cumsum(rng.standard_normal((index.n, 4)) * 0.1, axis=0)
    searches = [WindowedSearch(SearchConfig(window=20, method=m, block=16)) for m in ("incremental", "pruned")]
    sels = [PatchSelector(SelectionConfig(sticky=sticky, region_frames=20)) for _ in searches]
    r = Reinforcement()
    r.set_data(index)
    for s, sel in zip(searches, sels):
        s.set_data(X, index)
        sel.set_data(index)
    src, events = 100, set()
    for k in range(600):
        now = k * DT
        if k % 120 == 0:
            src = int(rng.integers(index.n - 60))
        q = X[src + k % 120] + rng.standard_normal(4) * 0.05
        got = [sel.choose(now, s.step(q, now), r.inv_weights) for s, sel in zip(searches, sels)]
        assert got[0] == got[1], f"tick {k}"
        events.add(sels[0].last_event)
        r.note_used(now, got[0])
        if k % 90 == 45:
            (r.approve if k % 180 == 45 else r.disapprove)(now)
    assert {"continue", "leave"} <= events
