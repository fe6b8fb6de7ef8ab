"""BodySim alone: an arm and a humanoid in MuJoCo, on simulated time (the bodies' own standing and holding tests,
on raw MuJoCo, are tests/bodies/test_articulated.py's)."""
import math

import mujoco
import numpy as np
import pytest

from bodies import load_body
from services.devices.sim.mujoco_sim import BodySim, UnknownJoints, UnknownSensor

POSE = {"shoulder_pan": 0.4, "shoulder_lift": -0.6, "elbow_flex": 0.8, "wrist_flex": 0.5, "wrist_roll": -0.3,
        "gripper": 0.5}


@pytest.fixture(scope="module")
def so101():
    return load_body("so101")


@pytest.fixture(scope="module")
def op3():
    return load_body("op3")


def track(sim: BodySim, seconds: float) -> np.ndarray:
    """Step one timestep at a time for ``seconds``; returns the positions, one row per step."""
    rows = []
    for _ in range(round(seconds / sim.timestep)):
        sim.step(sim.timestep)
        rows.append(sim.positions())
    return np.array(rows)


def test_starts_at_rest_in_wire_order(so101, op3) -> None:
    for body in (so101, op3):
        sim = BodySim(body)
        assert sim.names == body.names and sim.time == 0.0
        assert sim.positions() == pytest.approx([body.rest[n] for n in body.names])


def test_commands_are_clamped_to_the_joint_range(so101) -> None:
    sim = BodySim(so101)
    lift = so101.joint("shoulder_lift")
    assert sim.command({"shoulder_lift": 5.0, "shoulder_pan": 0.2}) == ["shoulder_lift"]
    q = track(sim, 2.0)
    assert q[:, 1].max() <= lift.upper + 0.01   # MuJoCo's range and the clamped goal both hold it
    assert q[-1, 1] == pytest.approx(lift.upper, abs=0.02)
    assert q[-1, 0] == pytest.approx(0.2, abs=0.02)


@pytest.mark.parametrize("velocity", [None, 1.0])
def test_joints_never_move_faster_than_their_speed_limit(so101, velocity) -> None:
    sim = BodySim(so101)
    goal = {n: 0.5 * (so101.joint(n).lower + so101.joint(n).upper) + 0.8 for n in so101.names}
    sim.command(goal, None if velocity is None else dict.fromkeys(goal, velocity))
    q = track(sim, 2.0)
    speed = np.abs(np.diff(q, axis=0)).max(axis=0) / sim.timestep
    limit = sim.max_speed if velocity is None else np.full(len(goal), velocity)
    assert np.all(speed <= limit + 0.25), speed         # the servo's lag overshoots the ramp a little
    assert np.all(speed >= limit * 0.9), speed          # ... and the ramp does run at the limit
    assert q[-1] == pytest.approx([goal[n] for n in so101.names], abs=0.02)


def test_limp_lets_gravity_move_a_joint_and_a_command_engages_it_again(so101) -> None:
    sim = BodySim(so101)
    sim.command({"shoulder_lift": 0.8})  # the upper arm leans out: gravity pulls on it
    sim.step(1.5)
    held = sim.positions()[1]
    sim.limp(["shoulder_lift"])
    assert sim.limp_joints == ("shoulder_lift",)
    sim.step(0.5)
    fell = sim.positions()[1]
    assert abs(fell - held) > 0.2, (held, fell)          # nothing holds it any more
    assert sim.command({"shoulder_lift": 0.8}) == [] and sim.limp_joints == ()
    sim.step(2.0)
    assert sim.positions()[1] == pytest.approx(0.8, abs=0.02)


def test_an_unknown_joint_raises_and_changes_nothing(so101) -> None:
    sim = BodySim(so101)
    goal, ctrl = sim.goal.copy(), sim.data.ctrl.copy()
    with pytest.raises(UnknownJoints, match="'elbow'") as info:
        sim.command({"shoulder_pan": 1.0, "elbow": 0.3})
    assert info.value.names == ["elbow"]
    with pytest.raises(UnknownJoints):
        sim.limp(["shoulder_pan", "elbow"])
    assert np.array_equal(sim.goal, goal) and np.array_equal(sim.data.ctrl, ctrl) and sim.limp_joints == ()


def test_a_poke_presses_a_face_for_its_duration(so101) -> None:
    sim = BodySim(so101)
    assert not any(sim.touches().values())
    sim.poke("gripper/top", 0.3)
    sim.step(0.29)
    assert [s for s, p in sim.touches().items() if p] == ["gripper/top"]
    sim.step(0.02)
    assert not sim.touches()["gripper/top"]
    with pytest.raises(UnknownSensor, match="'gripper/inside'"):
        sim.poke("gripper/inside", 0.1)


def test_the_arm_holds_a_reachable_pose_and_reports_its_tcp(so101) -> None:
    sim = BodySim(so101)
    sim.command(POSE)
    sim.step(3.0)
    assert sim.positions() == pytest.approx([POSE[n] for n in so101.names], abs=0.02)
    assert np.abs(sim.velocities()).max() < 0.01
    tcp = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_SITE, "tcp")
    assert sim.effector() == pytest.approx(tuple(sim.data.site_xpos[tcp]), abs=1e-9)  # the base is the world
    sim.hold()  # a stop where it already is moves nothing
    sim.step(1.0)
    assert sim.positions() == pytest.approx([POSE[n] for n in so101.names], abs=0.02)


def test_hold_stops_a_ramp_where_it_is(so101) -> None:
    sim = BodySim(so101)
    sim.command({"shoulder_pan": 1.5})
    sim.step(0.3)
    sim.hold()
    stopped = sim.goal[0]
    assert 0.3 < stopped < 1.2
    sim.step(1.0)
    assert sim.positions()[0] == pytest.approx(stopped, abs=0.02)


def test_the_humanoid_stands_on_its_soles_level_and_still(op3) -> None:
    sim = BodySim(op3)
    sim.step(5.0)
    roll, pitch, yaw = sim.orientation()
    assert max(abs(roll), abs(pitch), abs(yaw)) < 0.05
    assert np.linalg.norm(sim.cog_velocity()) < 0.01
    pressed = {s for s, p in sim.touches().items() if p}
    assert pressed == {"l_ank_roll/bottom", "r_ank_roll/bottom"}  # the soles, not the sides their corners touch


def test_cog_velocity_is_the_rate_of_the_centre_of_mass(op3) -> None:
    sim = BodySim(op3)
    sim.command({"l_knee": 1.2, "r_knee": -1.2, "l_hip_pitch": -0.6, "r_hip_pitch": 0.6})  # a crouch
    root = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, "body_link")
    worst, fastest = 0.0, 0.0
    for _ in range(100):
        before = sim.data.subtree_com[root].copy()
        sim.step(sim.timestep)
        rate = (sim.data.subtree_com[root] - before) / sim.timestep  # subtree_com: of the step's start state
        v = np.array(sim.cog_velocity())
        worst, fastest = max(worst, float(np.linalg.norm(v - rate))), max(fastest, float(np.linalg.norm(v)))
    assert fastest > 0.05          # it does move
    assert worst < 0.1 * fastest   # and cog_velocity says how fast (to within one step's change)


def test_fixed_base_hangs_the_trunk(op3) -> None:
    sim = BodySim(op3, fixed_base=True)
    sim.limp()
    sim.step(1.0)
    assert sim.orientation() == pytest.approx((0.0, 0.0, 0.0), abs=1e-9)
    assert np.linalg.norm(sim.cog_velocity()) < 0.5 and not math.isnan(sim.cog_velocity()[0])


def test_whole_timesteps_and_the_remainder_carried(so101) -> None:
    sim = BodySim(so101)
    sim.step(0.0015)
    assert sim.time == 0.0          # under one timestep: nothing yet
    sim.step(0.0015)
    assert sim.time == pytest.approx(0.002)
    sim.step(0.998)                 # the 0.001 s carried makes it 0.999: 499 more steps
    assert sim.time == pytest.approx(1.0)
