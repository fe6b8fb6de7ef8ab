"""The correspondence on hand-made bodies (seed 004; docs/IMITATION.md §2): the shoulder is the origin, the arm's
length scales to the robot's reach, the mirror, a person stepping back or pointing at the camera keeps the mapping,
lost markers give no target."""
import numpy as np
import pytest

from services.kinematics.imitation.correspondence import (Correspondence, CorrespondenceConfig,
                                                          CorrespondenceError)
from services.tracker.body_synthetic import Person

ORIGIN = (0.22, 0.0, 0.12)
REACH = 0.2
UPPER, FORE, HEAD_NECK = 0.30, 0.26, 0.22


def body(wrist, shoulder=(-0.2, 0.0), elbow=None, depth=1.0, axis=(0.0, 0.0), drop=()):
    """A planar person's five markers, the arm reaching ``wrist``; seen ``depth`` times farther (about ``axis``)."""
    s, w = np.array(shoulder, float), np.array(wrist, float)
    if elbow is None:  # the arm's own elbow (the segments keep their lengths)
        elbow = Person(shoulder=tuple(s), upper_arm=UPPER, forearm=FORE).elbow(w)
    neck = s + [0.2, 0.04]
    pts = {"head": neck + [0.0, HEAD_NECK], "neck": neck, "shoulder": s, "elbow": np.array(elbow, float), "wrist": w}
    a = np.array(axis)
    return {n: [*(a + (p - a) / depth), 0.0] for n, p in pts.items() if n not in drop}


def stretched(direction, shoulder=(-0.2, 0.0)):
    d = np.array(direction, float) / np.linalg.norm(direction)
    return np.array(shoulder) + d * (UPPER + FORE)


def learnt(config=None, frames=30):
    """A correspondence that watched the person move for a second (the body's proportion is known)."""
    c = Correspondence(config or CorrespondenceConfig(origin=ORIGIN, reach=REACH))
    for k in range(frames):
        a = -0.5 + k / frames
        c.update(k / 30, body(stretched((np.cos(a), np.sin(a)))))
    return c


def test_the_shoulder_is_the_origin_and_the_stretched_arm_reaches_the_robots_reach():
    c = learnt()
    at_shoulder = c.map(np.zeros(2), UPPER + FORE)
    assert np.allclose(at_shoulder.position, ORIGIN)
    m = c.update(1.0, body(stretched((0.0, 1.0))))        # arm straight up
    assert np.allclose(m.position, np.array(ORIGIN) + [0, 0, REACH], atol=1e-6)
    assert m.arm_length == pytest.approx(UPPER + FORE, abs=1e-5)
    assert m.scale == pytest.approx(REACH / (UPPER + FORE), abs=1e-5)
    # a bent arm: only the wrist's offset counts, scaled by the same arm length
    wrist = np.array([-0.05, -0.10])
    m = c.update(1.1, body(wrist))
    assert np.allclose(m.position, np.array(ORIGIN) + np.array([0, -0.15, -0.10]) * REACH / (UPPER + FORE),
                       atol=1e-6)


def test_mirror_by_default_and_the_double_when_off():
    right = body(stretched((1.0, 0.0)))   # the hand to the camera's right
    mirror = learnt().update(1.0, right)
    double = learnt(CorrespondenceConfig(origin=ORIGIN, reach=REACH, mirror=False)).update(1.0, right)
    # the robot faces the person: the camera's right is the robot's right (-y); a mirror image goes there too
    assert mirror.position[1] == pytest.approx(-REACH, abs=1e-5)
    assert double.position[1] == pytest.approx(REACH, abs=1e-5)
    assert mirror.position[0] == double.position[0] == ORIGIN[0] and mirror.position[2] == double.position[2]


def test_a_person_stepping_back_keeps_the_mapping():
    c = learnt()
    wrist, elbow = np.array([-0.02, 0.12]), None
    near = c.update(2.0, body(wrist, elbow=elbow))
    # a step back to 1.6 times the distance in one second: the person looks ever smaller about the camera's axis
    during = []
    for k in range(1, 31):
        during.append(c.update(2.0 + k / 30, body(wrist, elbow=elbow, depth=1 + 0.6 * k / 30, axis=(0.1, 0.2))))
    for k in range(1, 7):
        far = c.update(3.0 + k / 30, body(wrist, elbow=elbow, depth=1.6, axis=(0.1, 0.2)))
    drift = max(np.linalg.norm(np.subtract(m.position, near.position)) for m in during)
    assert drift < 0.003                                   # the head-neck median's two frames of lag
    assert np.allclose(far.position, near.position, atol=1e-6)
    assert far.arm_length == pytest.approx(near.arm_length / 1.6, abs=1e-5)
    # without the correspondence following the person, the same pose would shrink to 1/1.6 of its offset
    fixed = c.map(np.subtract(*[np.array(body(wrist, elbow=elbow, depth=1.6, axis=(0.1, 0.2))[n][:2])
                                for n in ("wrist", "shoulder")]), near.arm_length)
    assert np.linalg.norm(np.subtract(fixed.position, near.position)) > 0.02


def test_head_and_neck_keep_the_scale_when_the_arm_points_at_the_camera():
    """The arm pointing toward the camera looks short; its own length would blow the scale up, the body's
    proportion times the head–neck length does not."""
    c = learnt()
    short_elbow = (-0.2 + 0.15, 0.0)                  # the upper arm foreshortened to half
    wrist = np.array([-0.2 + 0.28, 0.0])              # the forearm too
    m = c.update(2.0, body(wrist, elbow=short_elbow))
    assert m.arm_length == pytest.approx(UPPER + FORE, abs=1e-5)
    assert m.position[1] == pytest.approx(-0.28 * REACH / (UPPER + FORE), abs=1e-5)
    # without head and neck the arm's own (short) length is all there is: the scale doubles
    alone = Correspondence(CorrespondenceConfig(origin=ORIGIN, reach=REACH))
    m2 = alone.update(0.0, body(wrist, elbow=short_elbow, drop=("head", "neck")))
    assert m2.arm_length == pytest.approx(0.28) and m2.head_neck is None


def test_lost_markers_give_no_target_and_are_never_guessed():
    c = learnt()
    assert c.update(2.0, body(stretched((1, 0)), drop=("wrist",))) is None
    assert c.update(2.1, body(stretched((1, 0)), drop=("shoulder",))) is None
    assert c.counts["no_wrist"] == 1 and c.counts["no_shoulder"] == 1
    # the elbow lost: the wrist is still mapped, with the length the head and neck give
    m = c.update(2.2, body(stretched((0, 1)), drop=("elbow",)))
    assert np.allclose(m.position, np.array(ORIGIN) + [0, 0, REACH], atol=1e-6)
    # a new person with no length seen yet: no target until one is
    fresh = Correspondence()
    assert fresh.update(0.0, body(stretched((0, 1)), drop=("elbow", "head"))) is None
    assert fresh.counts["no_length"] == 1
    assert fresh.update(0.0, {"shoulder": [0, 0, 0], "wrist": [float("nan"), 0, 0]}) is None


def test_a_new_person_after_reset_is_measured_afresh():
    c = learnt()
    c.reset()
    tall = 1.25
    wrist = np.array([-0.2, 0.0]) + [0.0, (UPPER + FORE) * tall]
    pts = body(wrist, elbow=(-0.2, UPPER * tall))
    m = c.update(5.0, pts)
    assert m.arm_length == pytest.approx((UPPER + FORE) * tall, abs=1e-5)
    assert m.position[2] == pytest.approx(ORIGIN[2] + REACH, abs=1e-5)


@pytest.mark.parametrize("kwargs, field", [({"origin": (0.1, 0.2)}, "'origin'"), ({"reach": 0.0}, "'reach'"),
                                           ({"window": 0}, "'window'"),
                                           ({"origin": (0, float("nan"), 0)}, "'origin'")])
def test_bad_settings_name_the_field(kwargs, field):
    with pytest.raises(CorrespondenceError, match=field):
        CorrespondenceConfig(**kwargs)
