"""Learning an imitated movement (seed 004; docs/IMITATION.md §4) with the motions service's own pieces: the
``smooth`` edit (a cubic smoothing spline over time) keeps a demonstration's shape and removes injected noise
(measured), the library's features (the default strokes and the seed's grid) match a letter drawn 1.5 times bigger
with itself, the default ones a slanted letter too, and a movement at the threshold updates its match while one
beyond it is added."""
import numpy as np
import pytest

from services.kinematics.imitation.correspondence import Correspondence
from scipy.interpolate import make_smoothing_spline

from common.smoothing import noise_rms, oversmoothed, residual_rms, smoothing_spline
from services.kinematics.imitation.rehearse import path_distance
from services.motions.library import FEATURES, Library
from services.motions.program import apply_edit, parse_program
from services.tracker import body_synthetic as bs

NOISE_M = 0.0005   # the mapped markers' noise in the bench (0.7 px at 600 px/m, scaled by about 0.35)


def mapped(letter, fps=30.0, **kw):
    """The true mapped path of a letter written by the simulated demonstrator: (t, points)."""
    demo = bs.Demonstration(letter, **kw)
    corr = Correspondence()
    t = np.arange(0.0, demo.total, 1 / fps)
    pts = np.array([corr.map((m := demo.markers(s))["wrist"] - m["shoulder"], demo.person.arm_length).position
                    for s in t])
    return t, pts


def smoothed(t, pts):
    prog = parse_program({"name": "demo", "kind": "effector", "t": t.tolist(), "points": pts.tolist()})
    return apply_edit(prog, "smooth").points


@pytest.mark.parametrize("letter", ["e", "o", "z"])
def test_the_spline_keeps_the_shape_and_removes_injected_noise(letter):
    t, truth = mapped(letter)
    noisy = truth + np.random.default_rng(7).normal(0.0, NOISE_M, truth.shape) * [0, 1, 1]
    smooth = smoothed(t, noisy)
    assert not oversmoothed(noisy, smooth)                          # the guard lets a good smoothing be
    before = np.sqrt(np.mean(np.sum((noisy - truth) ** 2, axis=1)))
    after = np.sqrt(np.mean(np.sum((smooth - truth) ** 2, axis=1)))
    assert after < 0.75 * before                                    # measured: the noise is reduced ...
    assert path_distance(smooth, truth).max() < 3 * NOISE_M          # ... and the letter keeps its shape
    assert np.allclose(smooth[:, 0], truth[:, 0], atol=1e-9)        # the plane it is drawn in stays put


def test_the_spline_keeps_an_s():
    # cross-validation alone smooths this s's sideways axis far too hard (6.6 mm RMS off the true path, 15 mm at
    # worst: docs/IMITATION.md §4); the edit holds its residual to the noise the path shows
    t, truth = mapped("s", size=0.17, slant=0.18, duration=2.5)
    noisy = truth + np.random.default_rng(7).normal(0.0, NOISE_M, truth.shape) * [0, 1, 1]
    cross_validated = np.column_stack([make_smoothing_spline(t, noisy[:, j], lam=None)(t) for j in range(3)])
    assert oversmoothed(noisy, cross_validated)                      # the case: the guard sees it
    smooth = smoothed(t, noisy)
    assert not oversmoothed(noisy, smooth)
    assert path_distance(smooth, truth).max() < 3 * NOISE_M
    assert np.allclose(noise_rms(noisy)[1:], NOISE_M, rtol=0.25)    # the noise, measured from the path alone


def test_held_to_the_noise_a_spline_takes_no_more_than_the_noise():
    # the discrepancy branch on its own: a path whose cross-validated fit is overridden leaves residuals at or
    # just under the noise on that axis, and an axis cross-validation handled is left as it chose
    t = np.linspace(0.0, 2.0, 120)
    rng = np.random.default_rng(3)
    truth = np.column_stack([np.sin(2 * np.pi * 2.5 * t) * 0.01, 0.02 * t])
    noisy = truth + rng.normal(0.0, 0.0005, truth.shape)
    smooth = smoothing_spline(t, noisy, factor=0.5)                  # every axis overridden
    residual, noise = residual_rms(noisy, smooth), noise_rms(noisy)
    assert np.all(residual <= noise * 1.0001) and np.all(residual > 0.9 * noise)
    kept = smoothing_spline(t, noisy, factor=1e9)                    # none overridden: cross-validation's
    assert np.allclose(kept[:, 1], make_smoothing_spline(t, noisy[:, 1], lam=None)(t))


@pytest.mark.parametrize("kind", FEATURES.names())
def test_a_letter_drawn_bigger_or_elsewhere_matches_itself(kind):
    library = Library(threshold=0.005, features=kind)   # fixed: this is about the features, not the threshold
    for letter in bs.LETTERS:
        library.learn(letter, mapped(letter)[1])
    assert [m.name for m in library.movements] == list(bs.LETTERS)
    for letter in bs.LETTERS:
        t, pts = mapped(letter, size=0.30, centre=(0.12, -0.05))    # 1.5 times bigger, lower and nearer the side
        m = library.match(pts)
        assert library.movements[m.index].name == letter and m.distance < 0.003


def test_the_default_features_match_a_slanted_letter_with_itself_and_the_grid_does_not():
    library = Library()             # the default features, the threshold the library chooses
    grid = Library(threshold=0.005, features="grid")
    for letter in bs.LETTERS:
        for lib in (library, grid):
            lib.learn(letter, mapped(letter)[1])
    assert len(library.movements) == len(grid.movements) == len(bs.LETTERS)
    slanted = {lib.features: [] for lib in (library, grid)}   # each slanted letter's distance to itself
    for k, letter in enumerate(bs.LETTERS):
        for slant in (-0.2, 0.2):   # the bench's person-to-person slant at its extremes
            pts = mapped(letter, slant=slant)[1]
            m = library.match(pts)
            assert library.movements[m.index].name == letter and m.same
            for lib in (library, grid):
                slanted[lib.features].append(lib.distances(pts)[k])

    def closest_pair(lib):
        return min(np.delete(lib.distances(mv.points), i).min() for i, mv in enumerate(lib.movements))

    # no threshold separates a slanted letter from another letter in the grid; the strokes leave a factor of 10
    assert max(slanted["grid"]) > closest_pair(grid)
    assert max(slanted["strokes"]) < 0.1 * closest_pair(library)


def test_at_the_threshold_a_movement_updates_its_match_beyond_it_is_added():
    e = mapped("e")[1]
    o = mapped("o")[1]
    probe = Library(threshold=1.0)
    probe.learn("e", e)
    d = probe.match(o).distance
    assert d > 0
    at = Library(threshold=d)
    at.learn("e", e)
    action, movement, match = at.learn("o", o)
    assert (action, movement.name, movement.count) == ("update", "e", 2) and match.distance == pytest.approx(d)
    # the update is the average of the two, resampled along their length
    assert len(at.movements) == 1 and not np.allclose(at.movements[0].points, Library(movements=[]).learn(
        "e", e)[1].points)
    beyond = Library(threshold=d * 0.999)
    beyond.learn("e", e)
    action, movement, _ = beyond.learn("o", o)
    assert (action, movement.name, len(beyond.movements)) == ("add", "o", 2)
