"""The bench's simulated eye (docs/TOUCH.md §7.1): what a user sees of the OP3, how each joint moves it, and where a
slider dragged alone looks best — exact, checked against finite differences and a sweep."""
from __future__ import annotations

import numpy as np

from bodies import load_body
from sbd.bench.touch import RATE, TOL, Eye, MapReading, User, View, _fold, _posture
from services.motions.touch.interpreter import Context


def test_the_eye_s_jacobian_and_best_turns_are_exact() -> None:
    body = load_body("op3")
    eye = Eye(body)
    rng = np.random.default_rng(3)
    q = np.clip(rng.normal(0, 0.3, len(body.names)), eye.lower, eye.upper)
    goal = eye.image(q + rng.normal(0, 0.4, q.size))
    e, J, turns, drops = eye.look(q, goal)
    assert np.allclose(e, eye.image(q) - goal)
    h = 1e-6
    numeric = np.array([(eye.image(q + h * np.eye(q.size)[j]) - eye.image(q)) / h for j in range(q.size)]).T
    assert np.abs(J - numeric).max() < 1e-4
    for j in (3, 11, 13):   # a shoulder, a hip, a knee: the best turn alone is the sweep's, within the limits
        sweep = np.linspace(eye.lower[j] - q[j], eye.upper[j] - q[j], 801)
        seen = [np.sum((eye.image(q + a * np.eye(q.size)[j]) - goal) ** 2) for a in sweep]
        assert abs(sweep[int(np.argmin(seen))] - turns[j]) < 6e-3
        assert abs(drops[j] - (np.sum(e ** 2) - min(seen))) < 1e-3


def test_a_folded_leg_takes_a_slider_user_rounds_and_a_fold_gesture_one_move() -> None:
    body = load_body("op3")
    names = tuple(body.names)
    eye = Eye(body)
    target = _posture(names, _fold(0.6))
    goal = eye.image(target)
    q, drags = np.zeros(len(names)), 0
    while np.any(np.abs(q - target) > TOL) and drags < 100:   # the slider user, without judgement noise
        j, turn = View(eye, q.copy(), goal).slider()
        q[j] += turn
        drags += 1
    assert not np.any(np.abs(q - target) > TOL) and drags > 6   # 6 joints move; hip, knee, ankle take rounds
    fold = next(g for g in User("primitive", names).gestures(np.zeros(len(names)))[0]
                if g.sensor == "l_ank_roll/back")
    left = _posture(names, _fold(0.6), {})   # the left leg folded, the right straight
    along = eye.best_along(np.zeros(len(names)), fold.direction, eye.image(left))
    assert np.allclose(along * fold.direction, left, atol=0.01)   # one touch's meaning: the whole left fold


def test_a_fixed_map_user_presses_both_knees_in_one_pattern_each_for_its_own_joint() -> None:
    body = load_body("op3")
    names = tuple(body.names)
    eye = Eye(body)
    target = _posture(names, _fold(0.6))   # both legs folded alike
    view = View(eye, np.zeros(len(names)), eye.image(target))
    seen = lambda m: float(np.sum((eye.image(m) - view.goal) ** 2))   # noqa: E731
    single, c1 = User("fixed", names).choose(target, view.q, view)
    assert not single.parts and single.sensor == "l_knee/front"
    user = User("fixed", names, patterns=3)
    assert not user.choose(target, view.q, view)[0].parts   # sensors the robot never read alone: one at a time
    user.known.update({"l_knee/front", "r_knee/back"})
    pattern, c = user.choose(target, view.q, view)
    # the mirror knee helps as much, the other joints alone far less: two sensors, one for each knee
    assert pattern.parts == (("l_knee/front", 11), ("r_knee/back", 17)) and pattern.limb == "l_leg+r_leg"
    m = c * pattern.direction
    assert np.flatnonzero(m).tolist() == [11, 17] and np.isclose(m[11], -m[17])
    assert seen(m) < seen(c1 * single.direction)
    # read by the user's own map (--ideal), each press time turns its own joint
    press = {s: abs(m[j]) / RATE for s, j in pattern.parts}
    assert np.allclose(MapReading(names).query(press, Context(np.zeros(len(names)))).modification, m)
