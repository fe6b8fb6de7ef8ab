"""The arm and humanoid bodies: their files, their MuJoCo models, and that the models behave like the robots
(the arm holds a pose, the humanoid stands)."""
from __future__ import annotations

import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from bodies import ArmBody, ArticulatedBody, HumanoidBody, load_body
from bodies.articulated import FACES
from bodies.mjcf import build_model, to_mjcf
from common.config import ConfigError, load_toml

BODY_DIR = Path(__file__).resolve().parents[2] / "bodies"

PLANAR = """
kind = "arm"
tcp_link = "l3"
tcp_pos = [0.1, 0.0, 0.0]
[servo]
kp = 50.0
kv = 1.0
forcerange = 10.0
damping = 0.1
[[links]]
name = "base"
mass = 0.5
size = [0.03, 0.03, 0.01]
[[links]]
name = "l1"
parent = "base"
pos = [0.0, 0.0, 0.02]
joint = "j1"
lower = -2.0
upper = 2.0
max_speed = 3.0
mass = 0.1
size = [0.05, 0.01, 0.01]
geom_pos = [0.05, 0.0, 0.0]
[[links]]
name = "l2"
parent = "l1"
pos = [0.1, 0.0, 0.0]
joint = "j2"
lower = -2.0
upper = 2.0
max_speed = 3.0
mass = 0.1
size = [0.05, 0.01, 0.01]
geom_pos = [0.05, 0.0, 0.0]
[[links]]
name = "l3"
parent = "l2"
pos = [0.1, 0.0, 0.0]
joint = "j3"
lower = -2.0
upper = 2.0
max_speed = 3.0
mass = 0.1
"""


def _rot(q: tuple[float, ...]) -> np.ndarray:
    """Rotation matrix of a unit quaternion w x y z, written out (not MuJoCo's)."""
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _site(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> np.ndarray:
    return data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)].copy()


def _qpos_addr(model: mujoco.MjModel, joint: str) -> int:
    return model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)]


@pytest.mark.parametrize("name, cls, n", [("so101", ArmBody, 6), ("op3", HumanoidBody, 20)])
def test_shipped_bodies_compile_with_the_files_joints(name: str, cls: type, n: int) -> None:
    body = load_body(name)
    assert isinstance(body, cls) and isinstance(body, ArticulatedBody) and body.kind == cls.kind
    raw = [t for t in load_toml(str(BODY_DIR / f"{name}.toml"))["links"] if "joint" in t]
    assert body.names == tuple(t["joint"] for t in raw) and len(body.names) == n
    assert [(j.lower, j.upper) for j in body.joints] == [(t["lower"], t["upper"]) for t in raw]
    model = build_model(body)
    assert model.nu == n and model.opt.timestep == body.timestep == 0.002
    for j in body.joints:  # joints and actuators named as the joints, ranges enforced both ways
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j.name)
        aid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, j.name)
        assert jid >= 0 and aid >= 0 and model.actuator_trnid[aid, 0] == jid
        assert tuple(model.jnt_range[jid]) == tuple(model.actuator_ctrlrange[aid]) == (j.lower, j.upper)
    for link in body.links:  # quaternions normalised on load
        assert math.isclose(sum(q * q for q in link.quat), 1.0, rel_tol=1e-12)
    assert (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "root") >= 0) == body.floating
    assert (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp") >= 0) == (body.tcp is not None)
    assert body.rest == dict.fromkeys(body.names, 0.0)


def test_so101_tcp_at_zero_pose_matches_the_chain_composed_by_hand() -> None:
    body = load_body("so101")
    model = build_model(body)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    frames = {"": (np.zeros(3), np.eye(3))}
    for link in body.links:
        p, r = frames[link.parent]
        frames[link.name] = (p + r @ np.array(link.pos), r @ _rot(link.quat))
    assert body.tcp is not None
    p, r = frames[body.tcp[0]]
    expected = p + r @ np.array(body.tcp[1])
    assert np.max(np.abs(_site(model, data, "tcp") - expected)) < 1e-6
    assert 0.1 < np.linalg.norm(expected) < 0.5  # a plausible arm, not a collapsed chain


def test_a_third_body_loads_and_compiles(tmp_path: Path) -> None:
    path = tmp_path / "planar3.toml"
    path.write_text(PLANAR)
    body = load_body(path)
    assert body.kind == "arm" and body.names == ("j1", "j2", "j3") and body.name == "planar3"
    assert body.touch_faces() == [f"{n}/{f}" for n in ("base", "l1", "l2") for f in FACES]  # l3 has no box
    model = build_model(body)
    data = mujoco.MjData(model)
    data.qpos[:] = [0.0, math.pi / 2, 0.0]
    mujoco.mj_kinematics(model, data)
    # the elbow at 90°: l3's origin 0.1 m along x then 0.1 m along y, the TCP 0.1 m further along y
    assert np.allclose(_site(model, data, "tcp"), [0.1, 0.2, 0.02], atol=1e-9)


@pytest.mark.parametrize("name", ["so101", "op3"])
def test_one_touch_sensor_per_face(name: str) -> None:
    body = load_body(name)
    faces = body.touch_faces()
    assert len(faces) == 6 * sum(link.size is not None for link in body.links) == len(set(faces))
    model = build_model(body)
    assert model.nsensor == len(faces)
    for face in faces:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, face)
        assert sid >= 0 and model.sensor_type[sid] == mujoco.mjtSensor.mjSENS_TOUCH
        assert model.sensor_objid[sid] == mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, face)
    assert build_model(body, touch=False).nsensor == 0


def test_op3_stands_for_30_s_holding_its_rest_pose() -> None:
    body = load_body("op3")
    model = build_model(body)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    hits = {tuple(sorted((model.geom(c.geom1).name, model.geom(c.geom2).name))) for c in data.contact[:data.ncon]}
    assert all("floor" in pair for pair in hits)  # no link touches another in the neutral pose
    data.ctrl[:] = [body.rest[n] for n in body.names]
    start = data.qpos[:3].copy()
    worst_tilt = 0.0
    sole = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, "l_ank_roll/bottom")
    for _ in range(round(30.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
        w, x, y, z = data.qpos[3:7]
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        worst_tilt = max(worst_tilt, abs(roll), abs(pitch))
    assert abs(data.qpos[2] - start[2]) < 0.03 and np.linalg.norm(data.qpos[:2] - start[:2]) < 0.03
    assert worst_tilt < 0.05
    assert data.sensordata[model.sensor_adr[sole]] > 1.0  # the sole carries the robot (~half its weight)
    assert np.max(np.abs(data.qpos[7:])) < 0.05


def test_fixed_base_hangs_the_trunk_at_its_start_height() -> None:
    body = load_body("op3")
    model = build_model(body, fixed_base=True)
    data = mujoco.MjData(model)
    assert model.nq == len(body.names) and mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, "root") < 0
    for _ in range(500):
        mujoco.mj_step(model, data)
    assert data.xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "body_link"), 2] == body.start_height


def test_so101_holds_a_reachable_pose() -> None:
    body = load_body("so101")
    model = build_model(body)
    data = mujoco.MjData(model)
    pose = {"shoulder_pan": 0.4, "shoulder_lift": -0.6, "elbow_flex": 0.8, "wrist_flex": 0.5,
            "wrist_roll": -0.3, "gripper": 0.5}
    data.ctrl[:] = [pose[n] for n in body.names]
    for _ in range(round(2.0 / model.opt.timestep)):
        mujoco.mj_step(model, data)
    got = {n: data.qpos[_qpos_addr(model, n)] for n in body.names}
    assert all(abs(got[n] - pose[n]) < 0.02 for n in body.names), got
    assert np.max(np.abs(data.qvel)) < 0.01  # settled, not passing through


def _bad(tmp_path: Path, text: str, match: str) -> None:
    path = tmp_path / "bad_arm.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_body(path)


@pytest.mark.parametrize("old, new, match", [
    ('parent = "l1"', 'parent = "nowhere"', r"option 'links\[2\]\.parent' in bad_arm\.toml: unknown parent 'nowhere'"),
    ('name = "l2"', 'name = "l1"', r"option 'links\[2\]\.name' in bad_arm\.toml: duplicate link name 'l1'"),
    ('joint = "j2"', 'joint = "j1"', r"option 'links\[2\]\.joint' in bad_arm\.toml: duplicate joint name 'j1'"),
    ("mass = 0.5", "mass = nan", r"option 'links\[0\]\.mass' in bad_arm\.toml: must be finite"),
    ("pos = [0.0, 0.0, 0.02]", "pos = [0.0, inf, 0.02]", r"option 'links\[1\]\.pos' in bad_arm\.toml: must be finite"),
    ("lower = -2.0\nupper = 2.0", "lower = 2.0\nupper = 2.0",
     r"option 'links\[1\]\.upper' in bad_arm\.toml: must be above lower"),
    ('tcp_link = "l3"', 'tcp_link = "hand"', r"option 'tcp_link' in bad_arm\.toml: no link named 'hand'"),
    ("kp = 50.0", "kp = -1.0", r"option 'servo\.kp' in bad_arm\.toml: must be > 0"),
    ("size = [0.03, 0.03, 0.01]", "size = [0.03, 0.03]", r"option 'links\[0\]\.size' in bad_arm\.toml: expected 3"),
    ("mass = 0.5", "mass = 0.5\nwheels = 4", r"unknown option 'links\[0\]\.wheels' in bad_arm\.toml"),
])
def test_bad_files_name_the_field(tmp_path: Path, old: str, new: str, match: str) -> None:
    assert old in PLANAR
    _bad(tmp_path, PLANAR.replace(old, new, 1), match)


def test_mjcf_is_a_complete_document() -> None:
    text = to_mjcf(load_body("op3"))
    assert text.startswith("<mujoco") and text.rstrip().endswith("</mujoco>")
    assert '<geom name="floor"' in text and '<freejoint name="root"/>' in text
    assert '<exclude body1="l_hip_yaw" body2="l_hip_pitch"/>' in text
    assert '<freejoint' not in to_mjcf(load_body("op3"), fixed_base=True)
