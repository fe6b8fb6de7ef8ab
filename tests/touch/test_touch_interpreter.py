"""The touch interpreter's weight function on hand-made examples, against a literal reading of the formula
(docs/TOUCH.md §3), and ridge regression against closed forms (§4)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from services.motions.touch.interpreter import (EPSILON, Context, Example, Interpreter, Ridge, TouchError,
                                                mean_error, ridge_fit)

NAMES = ("hip", "knee", "ankle")


def ctx(*joints: float, o=(0.0, 0.0, 0.0), v=(0.0, 0.0, 0.0)) -> Context:
    return Context.of(joints, o, v)


def ex(touch: dict, c: Context, mod) -> Example:
    return Example(touch, c, np.asarray(mod, float))


def literal(examples: list[Example], touch: dict, c: Context, beta: str = "normalised") -> np.ndarray:
    """The seed's formula (docs/TOUCH.md §3) example by example, sensor by sensor."""
    sensors = set(touch) | {s for e in examples for s in e.touch}
    T = {s: touch.get(s, 0.0) for s in sensors}
    kept = []
    for e in examples:
        Ti = {s: e.touch.get(s, 0.0) for s in sensors}
        if any(Ti[s] > 0 and T[s] == 0 for s in sensors):
            continue
        alpha = math.prod(T[s] / Ti[s] for s in sensors if Ti[s] > 0)
        gamma = (sum(T[s] ** 2 for s in sensors if Ti[s] == 0) + np.sum((c.joints - e.context.joints) ** 2)
                 + np.sum((c.orientation - e.context.orientation) ** 2)
                 + np.sum((c.cog_velocity - e.context.cog_velocity) ** 2))
        kept.append((alpha, 1.0 / max(gamma, EPSILON), e.modification))
    total = sum(inv for _, inv, _ in kept)
    out = np.zeros(len(NAMES))
    for alpha, inv, m in kept:
        out += alpha * (inv / total if beta == "normalised" else inv) * m
    return out


def composed(examples: list[Example], touch: dict, c: Context, beta: str = "normalised") -> np.ndarray:
    """docs/TOUCH.md §3.1 spelled out: taught whole → the seed's formula; else the greedy cover by the largest
    taught subsets (ties: more examples, then by name), each part read alone by the seed's formula, summed."""
    taught = [frozenset(e.touch) for e in examples]
    if frozenset(touch) in taught:
        return literal(examples, touch, c, beta)
    subsets = sorted({p for p in taught if p <= set(touch)},
                     key=lambda p: (-len(p), -taught.count(p), sorted(p)))
    left, out = set(touch), np.zeros(len(NAMES))
    for p in subsets:
        if p <= left:
            out += literal(examples, {s: touch[s] for s in p}, c, beta)
            left -= p
    return out


def test_no_example_pressed_here_means_no_change() -> None:
    it = Interpreter(NAMES)
    it.add(ex({"arm/back": 1.0}, ctx(0, 0, 0), [0.3, 0, 0]))
    got = it.query({"leg/front": 1.0}, ctx(0, 0, 0))
    assert not got.known and np.all(got.modification == 0)


def test_w_is_zero_when_a_sensor_of_the_example_is_not_pressed_now() -> None:
    it = Interpreter(NAMES)
    it.add(ex({"a": 1.0, "b": 1.0}, ctx(0, 0, 0), [1, 0, 0]))   # needs a and b
    it.add(ex({"a": 1.0}, ctx(5, 5, 5), [0, 1, 0]))             # far in context, but only needs a
    got = it.query({"a": 1.0}, ctx(0, 0, 0))
    assert got.used.tolist() == [1]                               # the exact context match is excluded
    assert np.allclose(got.modification, [0, 1, 0])


def test_one_example_scales_linearly_with_press_time() -> None:
    it = Interpreter(NAMES)
    it.add(ex({"thigh/front": 0.5}, ctx(0.1, 0.2, 0), [0.2, 0, 0]))
    for t, factor in ((0.25, 0.5), (0.5, 1.0), (1.0, 2.0), (2.0, 4.0)):
        got = it.query({"thigh/front": t}, ctx(0.4, -0.3, 0.2, v=(0.1, 0, 0)))   # context does not matter alone
        assert np.allclose(got.modification, [0.2 * factor, 0, 0])


def test_longer_press_larger_change_with_several_examples() -> None:
    it = Interpreter(NAMES)
    it.add(ex({"s": 0.4}, ctx(0, 0, 0), [0.1, 0.05, 0]))
    it.add(ex({"s": 1.0}, ctx(0.3, 0, 0), [0.3, 0.0, 0.1]))
    sizes = [np.linalg.norm(it.query({"s": t}, ctx(0.1, 0, 0)).modification) for t in (0.2, 0.5, 1.0, 1.5)]
    assert sizes == sorted(sizes) and sizes[0] < sizes[-1] / 5


def test_context_decides_between_two_examples_of_one_sensor() -> None:
    """Seed 002's figure: pressing the upper leg while standing bends the leg back (hip); while squatting it
    means go lower (knees)."""
    standing, squatting = ctx(0.0, 0.0, 0.0), ctx(-0.9, 1.6, -0.8)
    it = Interpreter(NAMES)
    it.add(ex({"thigh/front": 1.0}, standing, [-0.3, 0.0, 0.0]))
    it.add(ex({"thigh/front": 1.0}, squatting, [-0.15, 0.3, -0.15]))
    near_stand = it.query({"thigh/front": 1.0}, ctx(0.05, 0.1, 0.0)).modification
    near_squat = it.query({"thigh/front": 1.0}, ctx(-0.85, 1.5, -0.75)).modification
    assert abs(near_stand[0] + 0.3) < 0.01 and abs(near_stand[1]) < 0.01
    assert abs(near_squat[1] - 0.3) < 0.01 and abs(near_squat[0] + 0.15) < 0.01


def test_exact_context_match_takes_all_the_weight() -> None:
    it = Interpreter(NAMES)
    it.add(ex({"s": 1.0}, ctx(0, 0, 0), [1, 0, 0]))
    it.add(ex({"s": 1.0}, ctx(0.2, 0, 0), [0, 1, 0]))
    got = it.query({"s": 1.0}, ctx(0.2, 0, 0)).modification
    assert np.allclose(got, [0, 1, 0], atol=1e-6)


def test_examples_covering_more_of_the_pattern_weigh_more() -> None:
    it = Interpreter(NAMES)
    it.add(ex({"a": 1.0}, ctx(0, 0, 0), [1, 0, 0]))
    it.add(ex({"a": 1.0, "b": 1.0}, ctx(0, 0, 0.1), [0, 1, 0]))
    got = it.query({"a": 1.0, "b": 1.0}, ctx(0, 0, 0)).modification
    assert got[1] > 0.95 and got[0] < 0.05   # the a-only example pays b's press time squared in γ


@pytest.mark.parametrize("compose", ["sum", "none"])
@pytest.mark.parametrize("beta", ["normalised", "literal"])
def test_vectorised_query_matches_the_formula(beta: str, compose: str) -> None:
    rng = np.random.default_rng(2)
    sensors = [f"l{k}/front" for k in range(6)]
    examples = []
    for _ in range(60):
        pressed = rng.choice(sensors, size=rng.integers(1, 3), replace=False)
        examples.append(ex({s: float(rng.uniform(0.1, 2)) for s in pressed},
                           Context.of(rng.normal(0, 0.5, 3), rng.normal(0, 0.1, 3), rng.normal(0, 0.1, 3)),
                           rng.normal(0, 0.3, 3)))
    it = Interpreter(NAMES, beta=beta, compose=compose)
    it.extend(examples)
    reference = composed if compose == "sum" else literal
    for _ in range(40):
        pressed = rng.choice(sensors + ["new/top"], size=rng.integers(1, 4), replace=False)
        touch = {s: float(rng.uniform(0.1, 2)) for s in pressed}
        c = Context.of(rng.normal(0, 0.5, 3), rng.normal(0, 0.1, 3), rng.normal(0, 0.1, 3))
        assert np.allclose(it.query(touch, c).modification, reference(examples, touch, c, beta), rtol=1e-9,
                           atol=1e-12)


def test_literal_beta_grows_without_bound_at_an_exact_match() -> None:
    """Why normalised is the default: the literal 1/γ makes a near-exact context match explode."""
    lit, norm = Interpreter(NAMES, beta="literal"), Interpreter(NAMES)
    for it in (lit, norm):
        it.add(ex({"s": 1.0}, ctx(0, 0, 0), [0.1, 0, 0]))
    assert np.linalg.norm(lit.query({"s": 1.0}, ctx(1e-4, 0, 0)).modification) > 1e5
    assert np.allclose(norm.query({"s": 1.0}, ctx(1e-4, 0, 0)).modification, [0.1, 0, 0])


def test_bad_inputs_name_their_field() -> None:
    it = Interpreter(NAMES)
    with pytest.raises(TouchError, match="example.touch"):
        it.add(ex({}, ctx(0, 0, 0), [0, 0, 0]))
    with pytest.raises(TouchError, match="context.joints"):
        it.add(ex({"s": 1.0}, Context.of([0, 0]), [0, 0, 0]))
    with pytest.raises(TouchError, match="modification"):
        it.add(ex({"s": 1.0}, ctx(0, 0, 0), [0, 0]))
    with pytest.raises(TouchError, match=r"touch\['s'\]"):
        it.query({"s": -1.0}, ctx(0, 0, 0))
    with pytest.raises(TouchError, match="beta"):
        Interpreter(NAMES, beta="cosine")
    with pytest.raises(TouchError, match="compose"):
        Interpreter(NAMES, compose="product")


def test_many_examples_grow_the_tables() -> None:
    it = Interpreter(NAMES)
    for k in range(300):
        it.add(ex({f"s{k % 40}": 1.0}, ctx(k / 300, 0, 0), [k, 0, 0]))
    assert len(it) == 300 and len(it.sensors) == 40
    got = it.query({"s7": 1.0}, ctx(47 / 300, 0, 0))
    assert np.isclose(got.modification[0], 47, atol=1e-3)   # the exact match among the s7 examples


# -- ridge regression ----------------------------------------------------------------------------------------
def test_ridge_one_dimension_closed_form() -> None:
    x, y = np.array([1.0, 2.0, 3.0]), np.array([2.0, 3.9, 6.2])
    A = ridge_fit(x[:, None], y[:, None], rho=0.1)
    assert np.isclose(A[0, 0], (x @ y) / (x @ x + 0.1))


def test_ridge_equals_least_squares_on_the_augmented_system() -> None:
    """(XᵀX + ρI)⁻¹XᵀY is the least-squares solution of [X; √ρ I] A = [Y; 0]."""
    rng = np.random.default_rng(0)
    X, Y = rng.normal(size=(30, 8)), rng.normal(size=(30, 4))
    aug_x = np.vstack([X, math.sqrt(0.1) * np.eye(8)])
    aug_y = np.vstack([Y, np.zeros((8, 4))])
    expected = np.linalg.lstsq(aug_x, aug_y, rcond=None)[0]
    assert np.allclose(ridge_fit(X, Y), expected, atol=1e-12)


def test_ridge_model_and_table_one_error() -> None:
    examples = [ex({"s": t}, ctx(0, 0, 0), [0.2 * t, 0, 0]) for t in (0.5, 1.0, 1.5, 2.0)]
    model = Ridge(examples)
    assert model.sensors == ["s"]
    # the shrinkage: the fitted slope is Σt·0.2t / (Σt² + ρ)
    ts = np.array([0.5, 1.0, 1.5, 2.0])
    slope = 0.2 * (ts @ ts) / (ts @ ts + 0.1)
    assert np.allclose(model.predict({"s": 1.0}, ctx(0, 0, 0)), [slope, 0, 0])
    assert np.isclose(mean_error(model.predict, examples), np.mean(np.abs(ts * (0.2 - slope))))
    it = Interpreter(NAMES)
    it.extend(examples)
    assert mean_error(lambda t, c: it.query(t, c).modification, examples) < 1e-12


def test_the_seeds_rule_blends_two_sensors_taught_alone_and_scales_a_whole_pattern_by_the_product() -> None:
    # a fixed-map user's two sensors, each taught alone in one context; pressing both at once (docs/TOUCH.md §7.2)
    it = Interpreter(NAMES, compose="none")
    c = ctx(0.2, 0.4, 0.2)
    it.add(ex({"hip/back": 0.2}, c, [-0.2, 0, 0]))
    it.add(ex({"knee/front": 0.4}, c, [0, 0.4, 0]))
    both = it.query({"hip/back": 0.2, "knee/front": 0.4}, c).modification
    assert np.allclose(both, literal(it.examples, {"hip/back": 0.2, "knee/front": 0.4}, c))
    # the normalised β sums to 1 over the examples kept, so known meanings are averaged: γ of each is the other
    # sensor's press time², 0.16 and 0.04 — the hip's change comes out at 0.2 of what it means, the knee's at 0.8
    assert np.allclose(both, [-0.2 * 0.2, 0.4 * 0.8, 0])
    # taught as a pattern, a two-sensor example scales with the product of the press ratios: half of each press
    # is a quarter of the change
    it.add(ex({"hip/back": 0.2, "knee/front": 0.4}, c, [-0.2, 0.4, 0]))
    half = it.query({"hip/back": 0.1, "knee/front": 0.2}, c).modification
    assert np.allclose(half, [-0.05, 0.1, 0])


# -- composition (compose="sum", docs/TOUCH.md §3.1) -----------------------------------------------------------
def test_two_sensors_taught_alone_pressed_together_read_as_the_sum() -> None:
    it = Interpreter(NAMES)
    assert it.compose == "sum"   # the default
    c = ctx(0.2, 0.4, 0.2)
    it.add(ex({"hip/back": 0.2}, ctx(0, 0, 0), [-0.2, 0, 0]))
    it.add(ex({"hip/back": 0.2}, ctx(0.3, 0.5, 0.2), [-0.1, 0, 0.05]))   # blended by context within its part
    it.add(ex({"knee/front": 0.4}, c, [0, 0.4, 0]))
    press = {"hip/back": 0.3, "knee/front": 0.2}
    got = it.query(press, c)
    hip = it.query({"hip/back": 0.3}, c).modification
    knee = it.query({"knee/front": 0.2}, c).modification
    assert np.allclose(knee, [0, 0.2, 0]) and hip[0] < -0.15   # each read alone by the seed's rule
    assert np.allclose(got.modification, hip + knee)
    assert got.parts == (("hip/back",), ("knee/front",)) and sorted(got.used.tolist()) == [0, 1, 2]


def test_a_pair_taught_whole_is_read_by_the_seeds_rule_not_the_sum() -> None:
    c = ctx(0.2, 0.4, 0.2)
    examples = [ex({"hip/back": 0.2}, c, [-0.2, 0, 0]), ex({"knee/front": 0.4}, c, [0, 0.4, 0]),
                ex({"hip/back": 0.2, "knee/front": 0.4}, ctx(0.1, 0.3, 0.2), [-0.1, 0.1, 0.1])]
    it = Interpreter(NAMES)
    it.extend(examples)
    press = {"hip/back": 0.1, "knee/front": 0.2}
    got = it.query(press, c)
    assert got.parts == () and np.allclose(got.modification, literal(examples, press, c))
    seed = Interpreter(NAMES, compose="none")
    seed.extend(examples)
    assert np.allclose(got.modification, seed.query(press, c).modification)
    assert not np.allclose(got.modification, [-0.1, 0.2, 0])   # not the sum of the parts taught alone


def test_the_largest_taught_subset_is_one_part_and_untaught_sensors_add_nothing() -> None:
    c = ctx(0, 0, 0)
    examples = [ex({"a": 1.0, "b": 1.0}, c, [1, 1, 0]), ex({"a": 1.0}, c, [1, 0, 0]),
                ex({"c": 0.5}, c, [0, 0, 0.5])]
    it = Interpreter(NAMES)
    it.extend(examples)
    got = it.query({"a": 1.0, "b": 1.0, "c": 1.0, "never/taught": 2.0}, c)
    assert got.parts == (("a", "b"), ("c",))
    assert np.allclose(got.modification, literal(examples, {"a": 1.0, "b": 1.0}, c) + [0, 0, 1.0])
    # the w = 0 rule still holds: a sensor never taught is no knowledge, alone or beside a known one
    assert not it.query({"never/taught": 1.0}, c).known
    assert np.allclose(it.query({"c": 1.0, "never/taught": 1.0}, c).modification, [0, 0, 1.0])
    # b was only taught beside a: pressed with c (a never pressed), b's examples do not apply
    assert np.allclose(it.query({"b": 1.0, "c": 1.0}, c).modification, [0, 0, 1.0])
