"""The arm model alone (resolved motion rate control on MuJoCo's Jacobian) and the joints pass-through of arms
and humanoids: Jacobian against finite differences, convergence and joint ranges on random targets, unreachable
targets flagged, speed limits keeping the step's direction, bad targets rejected with nothing commanded."""
from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from bodies import load_body
from bodies.mjcf import build_model
from common.config import ConfigError
from services.kinematics.arm import ArmModel, ArmProfile, ArmTargetError, HumanoidModel, HumanoidProfile
from services.kinematics.profiles import MODELS, load_profile, profile_for

TICK = 1.0 / 40.0
START = np.array([0.0, -0.5, 0.5, 0.5, 0.0, 0.0])  # a bent, well-conditioned SO-101 pose


@pytest.fixture(scope="module")
def arm() -> ArmModel:
    return ArmModel(ArmProfile())


def effector(position, **over) -> dict:
    return {"t": 0.0, "kind": "effector", "position": [float(v) for v in position], **over}


def run(model: ArmModel, target: dict, q: np.ndarray, ticks: int) -> np.ndarray:
    model.reset()
    for _ in range(ticks):
        q = np.array(model.command(target, q, TICK).position)
    return q


def test_the_kind_picks_the_model():
    assert isinstance(MODELS.get("arm")(load_profile("so101")), ArmModel)
    assert isinstance(MODELS.get("humanoid")(load_profile("op3")), HumanoidModel)
    assert isinstance(profile_for(load_body("so101")), ArmProfile)


def test_fk_is_mujocos_own_site(arm):
    # the model's FK on its own MjData against a separately built model's tcp site, at random poses
    m = build_model(load_body("so101"))
    d = mujoco.MjData(m)
    rng = np.random.default_rng(1)
    for _ in range(20):
        q = rng.uniform(arm.lower, arm.upper)
        d.qpos[:] = q
        mujoco.mj_forward(m, d)
        x, rot = arm.fk(q)
        assert np.abs(x - d.site("tcp").xpos).max() < 1e-6
        assert np.abs(rot - d.site("tcp").xmat.reshape(3, 3)).max() < 1e-6


def test_jacobian_matches_finite_differences(arm):
    rng = np.random.default_rng(2)
    h = 1e-6
    for _ in range(20):
        q = rng.uniform(arm.lower + 0.01, arm.upper - 0.01)
        jp, _ = arm.jacobian(q)
        fd = np.empty_like(jp)
        for i in range(len(q)):
            dq = np.zeros(len(q))
            dq[i] = h
            fd[:, i] = (arm.fk(q + dq)[0] - arm.fk(q - dq)[0]) / (2 * h)
        assert np.abs(jp - fd).max() < 1e-6
    # the gripper's jaw does not move the TCP: its column is zero
    assert np.abs(jp[:, arm.gripper]).max() == 0.0


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-0.6, 0.6), min_size=6, max_size=6))
@example([0, -0.5625, -0.5625, -0.5625, 0, 0])
def test_converges_to_a_reachable_target_and_never_leaves_a_range(arm, offsets):
    # a target the arm reaches at a pose near its start: RMRC is local, so it should get there (10 µm: near a
    # joint limit the rest-pose pull makes the arm settle a few µm off, e.g. offsets [0, -0.5625, -0.5625,
    # -0.5625, 0, 0] end 2.8 µm away)
    goal_q = np.clip(START + np.array(offsets), arm.lower, arm.upper)
    target = effector(arm.fk(goal_q)[0])
    arm.reset()
    q = START.copy()
    for _ in range(160):
        cmd = arm.command(target, q, TICK)
        new = np.array(cmd.position)
        assert np.all(new >= arm.lower) and np.all(new <= arm.upper)
        assert np.all(np.abs(new - q) <= arm.max_speed * TICK + 1e-12)
        assert cmd.name == arm.names
        q = new
    assert arm.distance_m < 1e-5 and not arm.unreachable
    assert np.linalg.norm(arm.fk(q)[0] - target["position"]) < 1e-5


def test_speed_limit_scales_the_whole_step_and_keeps_its_direction(arm):
    far = arm.fk(np.array([0.8, 0.3, -0.4, 0.9, 0.0, 0.0]))[0]
    arm.reset()
    unlimited = ArmModel(arm.profile)  # the same settings; only the time step differs
    big = np.array(unlimited.command(effector(far), START, 10.0).position) - START  # dt long: no speed limit
    step = np.array(arm.command(effector(far), START, TICK).position) - START
    chain = arm.chain
    assert arm.last_limited
    assert np.max(np.abs(step[chain]) / (arm.max_speed[chain] * TICK)) == pytest.approx(1.0)
    cos = step[chain] @ big[chain] / (np.linalg.norm(step[chain]) * np.linalg.norm(big[chain]))
    assert cos == pytest.approx(1.0, abs=1e-9)


def test_unreachable_target_is_approached_and_flagged(arm):
    # 2 m above the base: far out of reach; the arm stretches toward it, no error
    target = effector([0.0, 0.0, 2.0])
    q = run(arm, target, START.copy(), 200)
    assert arm.unreachable
    status = arm.status()
    assert status["unreachable"] and status["unreachable_ticks"] > 0 and status["distance_m"] == pytest.approx(arm.distance_m)
    reach = np.linalg.norm(arm.fk(q)[0] - np.array([0.0, 0.0, 2.0]))
    assert reach == pytest.approx(arm.distance_m)
    start_distance = np.linalg.norm(arm.fk(START)[0] - np.array([0.0, 0.0, 2.0]))
    assert reach < start_distance - 0.1  # it did approach
    assert np.all(q >= arm.lower) and np.all(q <= arm.upper)
    # a reachable target afterwards clears the flag
    run(arm, effector(arm.fk(START)[0]), q, 200)
    assert not arm.unreachable and arm.distance_m < 1e-6


def test_a_target_behind_a_joint_limit_is_flagged_not_raised(arm):
    # straight behind the base, low: the pan joint cannot turn that far
    target = effector([-0.25, 0.0, 0.05])
    q = run(arm, target, START.copy(), 300)
    assert arm.unreachable and arm.distance_m > 0.01
    assert np.all(q >= arm.lower) and np.all(q <= arm.upper)


def test_gripper_maps_zero_one_onto_its_range(arm):
    g = arm.gripper
    assert arm.names[g] == "gripper"
    x = arm.fk(START)[0]
    arm.reset()
    for value in (0.0, 1.0, 0.5):
        q = START.copy()
        for _ in range(40):  # the jaw moves at its speed limit
            q = np.array(arm.command(effector(x, gripper=value), q, TICK).position)
        assert q[g] == pytest.approx(arm.lower[g] + value * (arm.upper[g] - arm.lower[g]))
    # no gripper field: the jaw holds
    q = START.copy()
    q[g] = 0.3
    arm.reset()
    assert arm.command(effector(x), q, TICK).position[g] == pytest.approx(0.3)


def test_orientation_is_a_low_weight_task(arm):
    # a target pose of the arm itself (position and orientation both reachable): both are met
    goal_q = START + np.array([0.3, 0.2, -0.2, 0.3, 0.5, 0.0])
    x, rot = arm.fk(goal_q)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, rot.reshape(-1))
    q = run(arm, effector(x, orientation=quat.tolist()), START.copy(), 400)
    x2, rot2 = arm.fk(q)
    assert np.linalg.norm(x2 - x) < 1e-5
    angle = math.acos(min(1.0, (np.trace(rot.T @ rot2) - 1) / 2))
    assert angle < 0.01
    # an orientation 5 DOF cannot also give: the position still wins, to the tolerance
    flipped = [0.0, 1.0, 0.0, 0.0]
    q = run(arm, effector(x, orientation=flipped), START.copy(), 400)
    assert np.linalg.norm(arm.fk(q)[0] - x) < ArmProfile().tolerance_m


def test_dt_spreads_the_approach(arm):
    x = arm.fk(START + np.array([0.02, 0.01, 0.0, 0.0, 0.0, 0.0]))[0]  # one step within the speed limits
    arm.reset()
    quick = np.array(arm.command(effector(x), START, TICK).position)
    arm.reset()
    slow = np.array(arm.command(effector(x, dt=10 * TICK), START, TICK).position)
    assert np.linalg.norm(slow - START) == pytest.approx(0.1 * np.linalg.norm(quick - START), rel=1e-6)


@pytest.mark.parametrize("target, field", [
    (effector([0.2, float("nan"), 0.1]), "position"),
    (effector([0.2, 0.0]), "position"),
    ({"kind": "effector"}, "position"),
    (effector([0.2, 0.0, 0.1], orientation=[0.0, 0.0, 0.0, 0.0]), "orientation"),
    (effector([0.2, 0.0, 0.1], gripper=1.5), "gripper"),
    (effector([0.2, 0.0, 0.1], dt=-1.0), "dt"),
    ({"kind": "effector", "position": ["a", 0.0, 0.1]}, "position"),
    ({"kind": "planar", "rel": [0, 0, 0]}, "kind"),
    ({"kind": "joints", "name": ["elbow"], "position": [0.0], "delta": [0.0], "dt": TICK}, "name"),
])
def test_bad_targets_are_rejected_naming_the_field_and_nothing_is_commanded(arm, target, field):
    arm.reset()
    before = dict(arm.counts)
    with pytest.raises(ArmTargetError, match=f"^{field}: "):
        arm.command(target, START, TICK)
    assert arm.q is None and arm.counts == before  # no command was made


def test_joints_targets_pass_through_with_speed_limits(arm):
    target = {"kind": "joints", "name": ["elbow_flex", "gripper"], "position": [1.0, 9.0], "delta": [0.0, 0.0],
              "dt": TICK}
    arm.reset()
    cmd = arm.command(target, START, TICK)
    step = np.array(cmd.position) - START
    # the gripper's goal is clamped to its range first; then the two joints' step scaled as one
    assert step[[0, 1, 3, 4]] == pytest.approx(0.0)
    wanted = np.array([1.0 - START[2], arm.upper[5] - START[5]])
    scale = np.max(np.abs(wanted) / (arm.max_speed[[2, 5]] * TICK))
    assert step[[2, 5]] == pytest.approx(wanted / scale)
    assert all(0.01 <= v <= s for v, s in zip(cmd.velocity, arm.max_speed))


def test_a_humanoid_passes_joints_and_refuses_effector_targets():
    model = HumanoidModel(HumanoidProfile())
    names = model.names
    current = {n: 0.0 for n in names}
    first = names[0]
    cmd = model.command({"kind": "joints", "name": [first], "position": [0.01], "delta": [0.0], "dt": TICK},
                        current, TICK)
    assert cmd.name == names and cmd.position[0] == pytest.approx(0.01) and max(map(abs, cmd.position[1:])) == 0
    with pytest.raises(ArmTargetError, match="^kind: a humanoid model takes joints targets"):
        model.command(effector([0.1, 0.0, 0.2]), current, TICK)
    with pytest.raises(ArmTargetError, match="^current: no position for joint"):
        model.command({"kind": "joints", "name": [first], "position": [0.0], "delta": [0.0], "dt": TICK}, {},
                      TICK)


def test_a_joint_moved_by_hand_restarts_the_integration(arm):
    x = arm.fk(START)[0]
    arm.reset()
    arm.command(effector(x), START, TICK)
    moved = START.copy()
    moved[0] += 0.5  # a person turned the pan joint on a limp arm
    resyncs = arm.counts["resyncs"]
    cmd = arm.command(effector(x), moved, TICK)
    assert arm.counts["resyncs"] == resyncs + 1
    assert abs(cmd.position[0] - moved[0]) <= arm.max_speed[0] * TICK + 1e-12


def test_an_arm_body_without_a_tcp_is_a_clear_error():
    body = load_body("so101")
    bare = dataclasses.replace(body, tcp_link="")
    with pytest.raises(ConfigError, match="tcp_link"):
        ArmModel(dataclasses.replace(ArmProfile(), body=bare))


def test_with_the_simulated_arm_a_target_is_reached_within_2_mm_in_1_s(arm):
    from services.devices.sim.mujoco_sim import BodySim

    body = load_body("so101")
    sim = BodySim(body, touch=False)
    sim.command(dict(zip(arm.names, START.tolist())))
    sim.step(2.0)
    goal = arm.fk(START + np.array([0.5, 0.3, -0.4, 0.3, 0.0, 0.0]))[0]
    start_distance = np.linalg.norm(np.array(sim.effector()) - goal)
    arm.reset()
    for _ in range(40):  # 1 s at 40 Hz, simulated
        cmd = arm.command(effector(goal), sim.positions(), TICK)
        sim.command(dict(zip(cmd.name, cmd.position)), dict(zip(cmd.name, cmd.velocity)))
        sim.step(TICK)
    assert start_distance > 0.05
    assert np.linalg.norm(np.array(sim.effector()) - goal) < 0.002
