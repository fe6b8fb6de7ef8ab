"""The workspace mapping (common/workspace.py): the hand's box scaled into the arm's reachable box, axes and signs,
one scale (shapes keep their proportions) or one per axis, clamping, the inverse, a box fitted from a sweep, the
TOML file `sbd calibrate hand` writes; errors name the field."""
import math

import numpy as np
import pytest

from common.workspace import (WorkspaceConfig, WorkspaceError, WorkspaceMap, fit_box, load_workspace,
                              parse_axes)
from services.tracker.floor import dump_toml
from services.tracker.hand import calibrate_main


def test_the_hand_box_centre_lands_on_the_robot_box_centre_and_axes_follow_the_mirror():
    ws = WorkspaceMap()
    c = ws.config
    centre = (np.array(c.hand_low) + c.hand_high) / 2
    assert np.allclose(ws.to_robot(centre), (np.array(c.robot_low) + c.robot_high) / 2)
    base = np.array(ws.to_robot(centre))
    # default axes -z,-x,y: toward the camera is back, image right is robot right (-y), up is up
    assert ws.to_robot(centre + [0, 0, 0.05])[0] < base[0]
    assert ws.to_robot(centre + [0.05, 0, 0])[1] < base[1]
    assert ws.to_robot(centre + [0, 0.05, 0])[2] > base[2]


def test_uniform_scale_keeps_a_circle_round_and_per_axis_fills_the_box():
    ws = WorkspaceMap()
    centre = np.array([0.0, 0.0, -0.6])
    circle = [centre + 0.1 * np.array([math.cos(a), math.sin(a), 0]) for a in np.linspace(0, 2 * math.pi, 36, endpoint=False)]
    out = np.array([ws.to_robot(p) for p in circle])
    radii = np.linalg.norm(out[:, 1:] - out[:, 1:].mean(axis=0), axis=1)
    assert np.ptp(radii) < 1e-9 and np.ptp(out[:, 0]) < 1e-12
    stretched = WorkspaceMap(WorkspaceConfig(uniform=False))
    corners = [stretched.to_robot(p) for p in (stretched.config.hand_low, stretched.config.hand_high)]
    assert np.allclose(np.sort(corners, axis=0), [stretched.config.robot_low, stretched.config.robot_high])


def test_outside_the_box_is_clamped_and_the_inverse_inverts():
    ws = WorkspaceMap()
    far = ws.to_robot([5.0, -5.0, 3.0])
    assert np.all(np.array(far) >= ws.robot_low) and np.all(np.array(far) <= ws.robot_high)
    assert ws.to_robot([5.0, -5.0, 3.0], clamp=False)[1] < ws.robot_low[1]
    p = [0.03, -0.07, -0.55]
    assert np.allclose(ws.to_camera(ws.to_robot(p)), p)


def test_errors_name_the_field():
    for kwargs, word in [({"axes": ("x", "y")}, "three axes"), ({"axes": ("x", "x", "z")}, "twice"),
                         ({"axes": ("x", "w", "z")}, "'w'"), ({"hand_low": (0, 0, 0), "hand_high": (1, 1, 0)},
                                                              "hand_high"),
                         ({"robot_low": (0, 0)}, "robot_low")]:
        with pytest.raises(WorkspaceError, match=word):
            WorkspaceConfig(**kwargs)
    assert parse_axes(["-z", "+x", "Y"]) == ((2, -1.0), (0, 1.0), (1, 1.0))
    with pytest.raises(WorkspaceError, match="at least 10"):
        fit_box([[0, 0, 0]] * 3)


def test_fit_box_leaves_outliers_out_and_the_file_round_trips(tmp_path):
    rng = np.random.default_rng(1)
    sweep = rng.uniform([-0.2, -0.1, -0.7], [0.2, 0.1, -0.5], (500, 3))
    sweep[0] = [3, 3, 3]  # one wild detection
    low, high = fit_box(sweep, quantile=0.01, margin=0.0)
    assert np.allclose(low, [-0.2, -0.1, -0.7], atol=0.01) and np.allclose(high, [0.2, 0.1, -0.5], atol=0.01)
    path = tmp_path / "ws.toml"
    path.write_text(dump_toml({"hand_low": low, "hand_high": high, "axes": ["-z", "-x", "y"]}))
    ws = load_workspace(str(path))
    assert np.allclose(ws.config.hand_low, low)
    path.write_text("hand_low = [0, 0, 0]\nspeed = 3\n")
    with pytest.raises(WorkspaceError, match="speed"):
        load_workspace(str(path))


def test_calibrate_hand_fits_the_box_from_a_video(tmp_path, capsys):
    from services.tracker.hand_detect import Pinhole
    from services.tracker.hand_synthetic import hand_path, render_hand_video

    cam = Pinhole.from_fov((640, 480), 60.0)
    truth = [hand_path(i / 30, radius=0.1, period=1.0) for i in range(30)]
    video = tmp_path / "sweep.avi"
    render_hand_video(video, cam, truth, [True] * len(truth))
    out = tmp_path / "ws.toml"
    out.write_text('axes = ["-z", "x", "y"]\n')  # kept: only the hand's box is calibrated
    assert calibrate_main(["--video", str(video), "--out", str(out), "--margin", "0.01"]) == 0
    ws = load_workspace(str(out))
    assert np.allclose(ws.config.hand_low[:2], [-0.11, -0.11], atol=0.01)
    assert np.allclose(ws.config.hand_high[:2], [0.11, 0.11], atol=0.01)
    # the fixed depth spans nothing: that axis keeps the default span (40 cm), centred on the plane
    assert np.allclose([ws.config.hand_low[2], ws.config.hand_high[2]], [-0.8, -0.4])
    assert ws.config.axes == ("-z", "x", "y")
    assert "30 positions" in capsys.readouterr().out
    assert calibrate_main(["--video", str(tmp_path / "none.avi"), "--out", str(out)]) == 2
