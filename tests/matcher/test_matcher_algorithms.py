from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

import common.plugins
from services.matcher import algorithms
from services.matcher.algorithms import (AlgorithmError, CrossfadeOutput, Dancer, ExponentialOutput,
                                         MatcherAlgorithm, RandomPatches)
from services.matcher.search import DataIndex

DT = 0.025


class FirstFinite(MatcherAlgorithm):
    """A third-party algorithm for the registry tests: the first frame with a finite cost."""

    def choose(self, now, costs, inv_weights):
        finite = np.flatnonzero(np.isfinite(costs))
        return int(finite[0]) if finite.size else None


def test_builtin_names_default_and_options():
    assert {"dancer", "master", "random-patches"} <= set(algorithms.names())
    assert isinstance(algorithms.create(algorithms.DEFAULT), Dancer)
    d = algorithms.create("dancer", {"selection": {"sticky_s": 1.0, "blacklist": False}})
    assert d.config.selection.sticky_s == 1.0 and d.config.selection.blacklist is False
    assert d.config.selection.blacklist_s == 2.0
    m = algorithms.create("master")
    assert not m.config.selection.sticky and not m.config.selection.blacklist
    with pytest.raises(AlgorithmError, match="nope"):
        algorithms.create("nope")
    with pytest.raises(AlgorithmError, match="stickyness"):
        algorithms.create("dancer", {"stickyness": 3})
    with pytest.raises(AlgorithmError, match="output_alpha"):
        algorithms.create("master", {"output_alpha": 0.0})


def test_third_party_by_register_and_by_entry_point(monkeypatch):
    algorithms.register("first-finite", FirstFinite)
    try:
        algo = algorithms.create("first-finite")
        algo.set_data(DataIndex(["a"], [5]))
        assert algo.choose(0.0, np.array([np.inf, np.inf, 3.0, 1.0, 2.0]), np.ones(5)) == 2
        assert algo.status() == {"algorithm": "first-finite"}  # the name it was registered under
    finally:
        algorithms.ALGORITHMS.remove("first-finite")
    assert "first-finite" not in algorithms.names()
    ep = SimpleNamespace(name="from-package", value=f"{__name__}:FirstFinite")
    monkeypatch.setattr(common.plugins, "entry_points",
                        lambda group: [ep] if group == "sbd.algorithms" else [])
    assert "from-package" in algorithms.names()
    assert algorithms.get("from-package") is FirstFinite
    bad = SimpleNamespace(name="broken", value="no.such.module:Thing")
    monkeypatch.setattr(common.plugins, "entry_points", lambda group: [bad])
    with pytest.raises(AlgorithmError, match="broken"):
        algorithms.get("broken")
    with pytest.raises(AlgorithmError):
        algorithms.register("x", object)


def test_random_patches_are_2_s_long_seeded_and_ignore_the_leader():
    index = DataIndex(["a", "b"], [500, 300])
    runs = []
    for seed in (3, 3, 4):
        algo = algorithms.create("random-patches", rng=seed)
        algo.set_data(index)
        costs = np.full(800, np.inf)  # no match anywhere: it does not care
        runs.append([algo.choose(k * DT, costs, np.ones(800)) for k in range(400)])
    assert runs[0] == runs[1] and runs[0] != runs[2]
    seq = np.array(runs[0])
    assert not np.isin(seq, index.last_frames).any()
    jumps = np.flatnonzero(np.diff(seq) != 1) + 1
    lengths = np.diff(np.concatenate([[0], jumps, [len(seq)]]))
    # patches run 2 s (80 ticks) unless they reach the end of their dataset
    assert all(n == 80 or index.pos[seq[s + n - 1]] == index.lengths[index.dataset[seq[s]]] - 2
               for s, n in zip(np.concatenate([[0], jumps]), lengths[:-1]))
    assert max(lengths) == 80


def test_crossfade_blends_a_jump_linearly():
    blend = CrossfadeOutput(0.25)
    angles = np.array([False, True])
    assert blend(0.0, np.array([0.0, 3.0]), angles, False).tolist() == [0.0, 3.0]
    # jump to 1.0 and (across the wrap) -3.0: starts from the last output, reaches the new value in 0.25 s
    y0 = blend(DT, np.array([1.0, -3.0]), angles, True)
    assert y0 == pytest.approx([0.0, 3.0])
    y = blend(DT + 0.125, np.array([1.0, -3.0]), angles, False)
    assert y[0] == pytest.approx(0.5)
    assert abs(abs(y[1]) - np.pi) < 1e-9  # half way from 3.0 to -3.0 the short way round: through pi
    assert blend(DT + 0.25, np.array([1.0, -3.0]), angles, False) == pytest.approx([1.0, -3.0])


def test_exponential_output_smooths_with_angle_wrap():
    f = ExponentialOutput(0.5)
    angles = np.array([False, True])
    assert f(np.array([0.0, 3.1]), angles).tolist() == [0.0, 3.1]
    y = f(np.array([2.0, -3.1]), angles)
    assert y[0] == 1.0 and abs(abs(y[1]) - np.pi) < 0.01  # half way the short way round, not through 0


def test_random_patches_uses_no_costs():
    algo = RandomPatches(rng=0)
    algo.set_data(DataIndex(["a"], [1]))
    assert algo.choose(0.0, np.zeros(1), np.ones(1)) is None  # one frame: nothing playable
