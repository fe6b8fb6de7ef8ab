from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.motions.program import (Program, ProgramError, apply_edit, from_csv, parse_program, sample,
                                      to_csv)


def effector(n: int = 50, seed: int = 0, name: str = "wave") -> Program:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.01, 0.05, n))
    t -= t[0]
    return parse_program({"name": name, "kind": "effector", "frame": "base", "t": t.tolist(),
                          "points": rng.normal(0.2, 0.1, (n, 3)).tolist(), "created": 1.0, "edits": []})


def shape(p: Program) -> np.ndarray:
    """Pairwise distances: what translate and rotate keep."""
    d = p.points[:, None, :] - p.points[None, :, :]
    return np.sqrt((d * d).sum(-1))


@pytest.mark.parametrize("field,data", [
    ("kind", {"kind": "dance"}),
    ("t[0]", {"t": [0.5, 1.0]}),
    ("t[2]", {"t": [0.0, 1.0, 1.0]}),
    ("points[1]", {"points": [[0, 0, 0], [0, 0]]}),
    ("points[0][2]", {"points": [[0, 0, float("nan")], [0, 0, 0]]}),
    ("names", {"names": ["a"]}),
    ("name", {"name": "Bad Name"}),
])
def test_malformed_programs_name_the_field(field, data):
    base = {"name": "ok", "kind": "effector", "t": [0.0, 1.0], "points": [[0, 0, 0], [1, 1, 1]]}
    with pytest.raises(ProgramError, match=field.replace("[", r"\[").replace("]", r"\]")):
        parse_program({**base, **data})


def test_joints_need_names_and_rows_of_their_size():
    with pytest.raises(ProgramError, match="names"):
        parse_program({"name": "j", "kind": "joints", "t": [0.0], "points": [[1.0]]})
    with pytest.raises(ProgramError, match=r"points\[0\]"):
        parse_program({"name": "j", "kind": "joints", "names": ["a", "b"], "t": [0.0], "points": [[1.0]]})


def test_edits_keep_the_input_and_are_listed():
    p = effector()
    before = p.points.copy()
    q = apply_edit(p, "up")
    assert np.array_equal(p.points, before)
    assert np.allclose(q.points - p.points, [0, 0, 0.05], atol=1e-12)
    assert q.edits[-1] == {"edit": "up"}
    assert np.allclose(apply_edit(p, "left", ["0.2"]).points - p.points, [0, 0.2, 0], atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), edit=st.sampled_from(["bigger", "smaller", "roll", "pitch", "yaw", "forward"]))
def test_spatial_edits_keep_centroid_and_shape(seed, edit):
    p = effector(30, seed)
    q = apply_edit(p, edit)
    shift = {"forward": [0.05, 0, 0]}.get(edit, [0, 0, 0])
    assert np.max(np.abs(q.centroid() - p.centroid() - shift)) <= 1e-9
    factor = {"bigger": 1.1, "smaller": 0.9}.get(edit, 1.0)
    assert np.max(np.abs(shape(q) - factor * shape(p))) <= 1e-9
    assert np.array_equal(q.t, p.t)


def test_rotations_are_right_handed_45_degrees():
    p = parse_program({"name": "r", "kind": "effector", "t": [0.0, 1.0], "points": [[1, 0, 0], [-1, 0, 0]]})
    q = apply_edit(p, "yaw")
    assert np.allclose(q.points[0], [math.sqrt(0.5), math.sqrt(0.5), 0], atol=1e-12)


def test_faster_and_slower_change_the_duration():   # PRESS: faster/slower changed nothing
    p = effector()
    assert apply_edit(p, "faster").duration == pytest.approx(p.duration * 0.8)
    assert apply_edit(p, "slower").duration == pytest.approx(p.duration * 1.25)
    assert apply_edit(p, "faster", 0.5).duration == pytest.approx(p.duration * 0.5)


def test_smooth_reduces_noise_by_cross_validation():
    t = np.linspace(0, 2, 200)
    clean = np.column_stack([np.sin(t), np.cos(t), t * 0.1])
    noisy = clean + np.random.default_rng(1).normal(0, 0.01, clean.shape)
    p = parse_program({"name": "n", "kind": "effector", "t": t.tolist(), "points": noisy.tolist()})
    q = apply_edit(p, "smooth")
    assert np.sqrt(np.mean((q.points - clean) ** 2)) < 0.5 * np.sqrt(np.mean((noisy - clean) ** 2))
    with pytest.raises(ProgramError, match="5 points"):
        apply_edit(parse_program({"name": "s", "kind": "effector", "t": [0.0, 1.0], "points": [[0] * 3] * 2}),
                   "smooth")


def test_resample_fixed_rate_keeps_the_end():
    p = effector()
    q = apply_edit(p, "resample", 20)
    assert np.allclose(np.diff(q.t)[:-1], 0.05)
    assert q.duration == p.duration
    assert np.allclose(q.points[-1], p.points[-1])


def test_keyframes_eased_and_set_keyframe():
    k = parse_program({"name": "k", "kind": "keyframes", "names": ["a", "b"], "t": [0.0, 1.0],
                       "points": [[0.0, 0.0], [1.0, 2.0]]})
    mid = sample(k, [0.5, 0.01])
    assert np.allclose(mid[0], [0.5, 1.0])
    assert mid[1][0] < 0.01 * 0.1  # eased: starts slower than linear
    k2 = apply_edit(k, "set_keyframe", {"t": 0.5, "name": ["b"], "position": [3.0]})
    assert list(k2.t) == [0.0, 0.5, 1.0]
    assert k2.points[1].tolist() == [0.5, 3.0]
    with pytest.raises(ProgramError, match="args.name"):
        apply_edit(k, "set_keyframe", {"t": 0.5, "name": ["zz"], "position": [3.0]})
    with pytest.raises(ProgramError, match="joint positions"):
        apply_edit(k, "up")


def test_csv_round_trip_exact():
    p = effector()
    q = from_csv(to_csv(p))
    assert q.same(p)
    j = parse_program({"name": "j", "kind": "joints", "names": ["a", "b"], "t": [0.0, 0.1],
                       "points": [[0.1, 0.2], [0.3, 1 / 3]]})
    assert from_csv(to_csv(j)).same(j)
