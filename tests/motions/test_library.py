from __future__ import annotations

import numpy as np
import pytest

from common.plugins import UnknownName
from services.motions.features import MAX_SHEAR
from services.motions.library import DEFAULT_FEATURES, FEATURES, Library, features, resample_path
from services.motions.store import ProgramStore


def circle(n=100, r=0.1, noise=0.0, seed=0):
    a = np.linspace(0, 2 * np.pi, n)
    p = np.column_stack([np.full(n, 0.3), r * np.cos(a), 0.3 + r * np.sin(a)])
    return p + np.random.default_rng(seed).normal(0, noise, p.shape)


def line(n=100, vertical=False):
    s = np.linspace(-0.1, 0.1, n)
    z = np.zeros(n)
    return np.column_stack([z + 0.3, z if vertical else s, 0.3 + (s if vertical else z)])


def test_features_are_shares_at_a_common_scale():
    f = features(circle())
    assert f.sum() == pytest.approx(1.0) and f.shape == (64,)
    assert ((features(circle(r=0.1)) - features(circle(r=0.3))) ** 2).sum() < 1e-3   # common scale
    assert not np.allclose(features(line()), features(line(vertical=True)))
    assert np.allclose(resample_path(line())[[0, -1]], line()[[0, -1]])


def test_a_repeated_movement_updates_and_a_new_one_is_added(tmp_path):
    lib = Library()
    assert lib.learn("circle", circle())[0] == "add"
    assert lib.learn("hline", line())[0] == "add"
    assert lib.learn("vline", line(vertical=True))[0] == "add"
    action, mv, m = lib.learn("again", circle(noise=0.002, seed=3))
    assert action == "update" and mv.name == "circle" and mv.count == 2 and m.distance < m.threshold
    before = resample_path(circle())
    assert np.max(np.abs(mv.points - before)) < 0.01          # the average of the two
    s = np.linspace(-0.1, 0.1, 100)
    diagonal = np.column_stack([np.full(100, 0.3), s, 0.3 + s])
    assert lib.learn("diagonal", diagonal)[0] == "add"
    assert len(lib.movements) == 4
    store = ProgramStore(tmp_path)
    for mv in lib.movements:
        store.save_movement(mv)
    loaded, report = store.load_library()
    assert [m.name for m in loaded] == [m.name for m in lib.movements] and not report.problems
    assert loaded[0].count == 2


def test_leave_one_out_threshold_and_a_set_one():
    lib = Library()
    for name, p in (("c", circle()), ("h", line()), ("v", line(vertical=True))):
        lib.learn(name, p)
    loo = lib.chosen_threshold()
    assert 0 < loo < lib.match(line()).threshold + 1
    assert lib.match(circle()).distance < loo
    assert Library(lib.movements, threshold=1e-12).match(circle(noise=0.01)).same is False


def shear(p, k):
    """``p`` slanted: its sideways axis (y) moved by ``k`` times its height above the middle (z)."""
    out = p.copy()
    out[:, 1] += k * (p[:, 2] - p[:, 2].mean())
    return out


def test_features_are_chosen_by_name():
    assert {"grid", "strokes"} <= set(FEATURES.names()) and DEFAULT_FEATURES in FEATURES
    assert Library().features == DEFAULT_FEATURES
    assert Library(features="grid").distances(circle()).shape == (0,)
    with pytest.raises(UnknownName, match="grid"):
        Library(features="nope")


def test_stroke_features_keep_the_order_and_forgive_a_slant_within_bounds():
    strokes = FEATURES.get("strokes")
    f = strokes.of(circle())
    assert f.shape == (strokes.size,)
    assert strokes.distances(f[None], strokes.of(circle(r=0.3)))[0] < 1e-9     # a common scale
    s = np.linspace(-0.1, 0.1, 100)
    diagonal = np.column_stack([np.full(100, 0.3), 0.3 * s, 0.3 + s])
    upright = line(vertical=True)
    lib = Library(features="strokes")
    # a slant is removed (up to MAX_SHEAR); beyond it, the rest counts
    assert lib._kind.distances(strokes.of(upright)[None], strokes.of(diagonal))[0] < 1e-9
    too_far = np.column_stack([np.full(100, 0.3), (MAX_SHEAR + 0.5) * s, 0.3 + s])
    assert lib._kind.distances(strokes.of(upright)[None], strokes.of(too_far))[0] > 0.05
    # the same points in the other order are another movement; the grid cannot tell them apart
    reverse = circle()[::-1]
    assert strokes.distances(f[None], strokes.of(reverse))[0] > 0.5
    grid = FEATURES.get("grid")
    assert grid.distances(grid.of(circle())[None], grid.of(reverse))[0] < 1e-9


def test_a_slanted_repeat_updates_its_movement_with_the_stroke_features():
    lib = Library()
    for name, p in (("c", circle()), ("h", line()), ("v", line(vertical=True))):
        lib.learn(name, p)
    action, mv, m = lib.learn("again", shear(circle(noise=0.002, seed=3), 0.35))
    assert (action, mv.name, mv.count) == ("update", "c", 2) and m.distance < m.threshold
    assert lib.learn("s", np.column_stack([np.full(100, 0.3), 0.08 * np.sin(np.linspace(0, 3 * np.pi, 100)),
                                           np.linspace(0.2, 0.4, 100)]))[0] == "add"


def test_stroke_distance_is_the_sheared_rescaled_point_distance():
    # the expanded form the library computes against the definition, on random paths
    strokes = FEATURES.get("strokes")
    rng = np.random.default_rng(5)
    paths = [np.cumsum(rng.normal(0, 0.01, (50, 3)), axis=0) for _ in range(6)]
    stored = np.array([strokes.of(p) for p in paths[1:]])
    b = strokes.of(paths[0]).reshape(2, -1)                  # sideways, up
    want = []
    for a in stored.reshape(len(stored), 2, -1):
        k = np.clip((a[0] - b[0]) @ b[1] / (b[1] @ b[1]), -MAX_SHEAR, MAX_SHEAR)
        sheared = np.array([b[0] + k * b[1], b[1]])
        sheared /= np.sqrt((sheared ** 2).sum() / sheared.shape[1])
        want.append(((a - sheared) ** 2).sum() / sheared.shape[1])
    assert np.allclose(strokes.distances(stored, strokes.of(paths[0])), want)
    for kind in (strokes, FEATURES.get("grid")):     # several at once: each row as if alone
        f = np.array([kind.of(p) for p in paths])
        assert np.allclose(kind.distances(f, f)[2], kind.distances(f, f[2]))
