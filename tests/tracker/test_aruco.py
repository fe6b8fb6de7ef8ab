"""The ArUco tracker: a synthetic video (markers drawn on a floor through a known camera, moved along known paths,
written as MJPG), the pure detection and tracking functions, the calibration command, the frame grabber, and the
service over Zenoh recovering the paths within 2 cm and 3°, with a hidden marker not published."""
import math
import threading
import time

import numpy as np
import pytest

from common.bus import Bus, BusConfig
from common.config import ConfigError, parse
from services.tracker import synthetic
from services.tracker.aruco import ArucoOptions
from services.tracker.aruco_detect import (MarkerSpecError, detect, heading_from_corners, make_detector, marker_pose,
                                           parse_markers, quad_centre)
from services.tracker.calibrate import calibrate_image, camera_main
from services.tracker.camera import FrameGrabber, read_frame
from services.tracker.floor import (Calibration, CalibrationError, fit_homography, load_calibration,
                                    save_calibration)
from services.tracker.tracking import EntityTrack, TrackConfig
from support import Collector, free_port, read_frames, wait_for, wait_status

FPS = 30.0
N = 90
DICT = "DICT_4X4_50"
REFS = {0: (0.1, 0.1), 1: (1.9, 0.1), 2: (1.9, 1.4), 3: (0.1, 1.4)}
ROBOT, LEFT, RIGHT, GHOST = 12, 7, 8, 5
HIDDEN = range(30, 60)  # frames in which the ghost's marker is covered
WALK = math.radians(15)
POS_TOL, HEAD_TOL = 0.02, math.radians(3)


def robot_pose(i):
    phi = -0.5 + 0.035 * i
    return 1.45 + 0.27 * math.cos(phi), 0.95 + 0.27 * math.sin(phi), phi + math.pi / 2


def person_pose(i):
    d = 0.35 * i / FPS  # 0.35 m/s
    return 0.35 + d * math.cos(WALK), 0.3 + d * math.sin(WALK), WALK


def shoes(i):
    x, y, th = person_pose(i)
    left = (-math.sin(th) * 0.11, math.cos(th) * 0.11)
    return (x + left[0], y + left[1], th), (x - left[0], y - left[1], th)


def ghost_pose(i):
    return 0.35 + 0.002 * i, 1.05, 1.0


def angle_error(a, b):
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def render(i, cam, background):
    frame = background.copy()
    synthetic.draw_marker(frame, cam, DICT, ROBOT, robot_pose(i), side=0.14)
    left, right = shoes(i)
    synthetic.draw_marker(frame, cam, DICT, LEFT, left, side=0.12)
    synthetic.draw_marker(frame, cam, DICT, RIGHT, right, side=0.12)
    if i not in HIDDEN:
        synthetic.draw_marker(frame, cam, DICT, GHOST, ghost_pose(i), side=0.12)
    return frame


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """The video (MJPG .avi), its camera, and a calibration made from its first frame by `sbd calibrate camera`."""
    d = tmp_path_factory.mktemp("aruco")
    cam = synthetic.default_camera()
    background = synthetic.floor_image(cam.size)
    for i, (x, y) in REFS.items():
        synthetic.draw_marker(background, cam, DICT, i, (x, y, 0.0))
    video = d / "floor.avi"
    assert synthetic.write_video(video, (render(i, cam, background) for i in range(N)), FPS) == N
    cal_path = d / "floor.json"
    refs = [f"{i}:{x},{y}" for i, (x, y) in REFS.items()]
    assert camera_main(["--image", str(video), "--reference", *refs, "--out", str(cal_path)]) == 0
    frames = read_frames(video)
    return {"dir": d, "video": video, "calibration": cal_path, "camera": cam, "frames": frames,
            "background": background}


# -- pure functions --------------------------------------------------------------------------------------------
def test_parse_markers():
    specs = parse_markers(["7+8:person", "12:robot1", "3:cat@0.25"], 50)
    assert [(s.entity, s.ids, s.height) for s in specs] == [("person", (7, 8), 0.0), ("robot1", (12,), 0.0),
                                                             ("cat", (3,), 0.25)]
    for bad, word in [("7", "expected"), ("7:Person", "entity"), ("7+7:p", "twice"), ("60:p", "dictionary"),
                      ("x:p", "expected")]:
        with pytest.raises(MarkerSpecError, match=word):
            parse_markers([bad], 50)
    with pytest.raises(MarkerSpecError, match="already"):
        parse_markers(["7:a", "7+8:b"], 50)
    with pytest.raises(MarkerSpecError, match="twice"):
        parse_markers(["7:a", "8:a"], 50)


def test_options_need_markers_and_a_calibration(scene):
    base = ["--source", "aruco", "--camera", str(scene["video"])]
    with pytest.raises(ConfigError, match="markers"):
        parse(ArucoOptions, base + ["--calibration", str(scene["calibration"])])
    with pytest.raises(ConfigError, match="calibration"):
        parse(ArucoOptions, base + ["--markers", "7:person"])
    with pytest.raises(ConfigError, match="dictionary"):
        parse(ArucoOptions, base + ["--markers", "7:person", "--calibration", "c", "--dictionary", "DICT_NOPE"])
    opts = parse(ArucoOptions, base + ["--markers", "7+8:person,12:robot1", "--calibration", "c"])
    assert opts.markers == ["7+8:person", "12:robot1"] and opts.source == "aruco"


def test_entity_names_the_markers_that_name_none():
    """``--entity E`` as every tracker source takes it: the entity of the ``--markers`` items without one."""
    base = ["--source", "aruco", "--camera", "x.avi", "--calibration", "c"]
    opts = parse(ArucoOptions, base + ["--markers", "12", "--entity", "robot1"])
    assert opts.marker_items() == ["12:robot1"]
    opts = parse(ArucoOptions, base + ["--markers", "7+8,12:robot1", "--entity", "person"])
    assert opts.marker_items() == ["7+8:person", "12:robot1"]
    assert parse(ArucoOptions, base + ["--markers", "3@0.3", "--entity", "cat"]).marker_items() == ["3:cat@0.3"]
    with pytest.raises(ConfigError, match="ID:ENTITY"):  # no --entity: every item names its entity
        parse(ArucoOptions, base + ["--markers", "12"])
    with pytest.raises(ConfigError, match="given twice"):  # 7 and 8 cannot both be the one --entity
        parse(ArucoOptions, base + ["--markers", "7,8", "--entity", "person"])


def test_heading_convention_and_mirrored_floor():
    corners = synthetic.square_corners(1.0, 2.0, 0.7, 0.1)
    assert heading_from_corners(corners) == pytest.approx(0.7)
    mirrored = corners * [1, -1]  # a floor frame with y flipped: the heading flips with it
    assert heading_from_corners(mirrored) == pytest.approx(-0.7)
    square = np.array([[0, 0], [4, 0], [4, 4], [0, 4]], float)
    assert quad_centre(square) == pytest.approx([2, 2])


def test_calibration_from_the_first_frame(scene):
    cal = load_calibration(scene["calibration"])
    assert cal.kind == "homography" and cal.image_size == (640, 480)
    assert cal.reference["ids"] == [0, 1, 2, 3]
    truth = np.linalg.inv(scene["camera"].floor_to_image_h)
    pts = np.array([[0.5, 0.5], [1.5, 1.0], [1.0, 0.3]])
    px = scene["camera"].project(pts)
    assert np.abs(cal.image_to_floor(px) - pts).max() < 0.01
    assert np.abs(cal.floor_to_image(pts) - px).max() < 2.0
    # the truth homography maps the same way (sanity of the synthetic camera)
    assert np.abs(Calibration("homography", truth).image_to_floor(px) - pts).max() < 1e-9


def test_calibration_files_json_and_toml(tmp_path, scene):
    cal = load_calibration(scene["calibration"])
    for name in ("c.toml", "c.json"):
        save_calibration(cal, tmp_path / name)
        back = load_calibration(tmp_path / name)
        assert back.kind == cal.kind and np.allclose(back.homography, cal.homography)
        assert back.reference["ids"] == cal.reference["ids"]
    (tmp_path / "bad.json").write_text('{"kind": "homography", "homography": [[1, 0], [0, 1]]}')
    with pytest.raises(CalibrationError, match="homography"):
        load_calibration(tmp_path / "bad.json")
    with pytest.raises(CalibrationError, match="one line"):
        fit_homography([[0, 0], [1, 1], [2, 2], [0, 5]], [[0, 0], [1, 0], [0, 1], [1, 1]])


def test_calibrate_camera_reports_missing_markers(tmp_path, scene, capsys):
    out = tmp_path / "c.json"
    code = camera_main(["--image", str(scene["video"]), "--reference", "0:0,0", "1:2,0", "2:2,1.5", "9:0,1.5",
                        "--out", str(out)])
    assert code == 2 and "[9] not found" in capsys.readouterr().err and not out.exists()


def test_detection_recovers_the_paths_from_the_video(scene):
    cal = load_calibration(scene["calibration"])
    det = make_detector(DICT)
    pos, head, seen = [], [], 0
    for i, frame in enumerate(scene["frames"]):
        found = detect(det, frame)
        truths = [(ROBOT, robot_pose(i)), (LEFT, shoes(i)[0]), (RIGHT, shoes(i)[1])]
        if i not in HIDDEN:
            truths.append((GHOST, ghost_pose(i)))
        else:
            assert GHOST not in found
        for marker, (x, y, th) in truths:
            if marker not in found:
                continue
            seen += 1
            mx, my, mth = marker_pose(found[marker], cal)
            pos.append(math.hypot(mx - x, my - y))
            head.append(angle_error(mth, th))
    assert seen >= 0.97 * (3 * N + N - len(HIDDEN))
    print(f"ArUco markers from MJPG video: {seen} detections, position error max {max(pos) * 1000:.1f} mm "
          f"(median {np.median(pos) * 1000:.1f}), heading error max {math.degrees(max(head)):.2f}° "
          f"(median {math.degrees(np.median(head)):.2f}°)")
    assert max(pos) < POS_TOL and max(head) < HEAD_TOL


def test_entity_tracks_follow_the_person_and_lose_the_ghost(scene):
    cal = load_calibration(scene["calibration"])
    det = make_detector(DICT)
    config = TrackConfig(max_gap=0.11)
    person = EntityTrack("person", (LEFT, RIGHT), config)
    ghost = EntityTrack("ghost", (GHOST,), config)
    ghost_poses = {}
    errors = []
    for i, frame in enumerate(scene["frames"]):
        t = 1000.0 + i / FPS
        found = detect(det, frame)
        obs = {m: marker_pose(c, cal) for m, c in found.items()}
        p = person.step(t, obs)
        x, y, th = person_pose(i)
        errors.append((math.hypot(p[0] - x, p[1] - y), angle_error(p[2], th)))
        ghost_poses[i] = ghost.step(t, obs)
    assert max(e[0] for e in errors) < POS_TOL and max(e[1] for e in errors) < HEAD_TOL
    # the gap: predicted for max_gap (3 frames at 30 fps), then nothing until the marker is back
    assert all(ghost_poses[i] is not None for i in range(0, 33))
    assert all(ghost_poses[i] is None for i in range(33, 60))
    assert ghost_poses[60] is not None and ghost.lost_count == 1 and ghost.predicted == 3


def test_tracking_gaps_offsets_and_motion_heading():
    cfg = TrackConfig(max_gap=0.2, heading_window=0.5, heading_min_distance=0.05)
    track = EntityTrack("r", (1,), cfg)
    assert track.step(0.0, {}) is None and track.state == "lost"
    for k in range(5):
        assert track.step(0.1 * k, {1: (0.1 * k, 0.0, 0.3)}) == pytest.approx((0.1 * k, 0.0, 0.3))
    # predicted at constant velocity (1 m/s along x) for up to 0.2 s, then lost
    assert track.step(0.5, {}) == pytest.approx((0.5, 0.0, 0.3)) and track.state == "predicted"
    assert track.step(0.6, {}) == pytest.approx((0.6, 0.0, 0.3))
    assert track.step(0.61, {}) is None and track.state == "lost" and track.lost_count == 1
    assert track.step(2.0, {1: (5.0, 5.0, 0.0)}) == (5.0, 5.0, 0.0)
    assert track.velocity() == (0.0, 0.0)  # history starts afresh after a loss
    # a person: midpoint, shoe-orientation heading until they move, then heading from motion
    person = EntityTrack("p", (7, 8), cfg)
    assert person.step(0.0, {7: (0.0, 0.1, 1.0), 8: (0.0, -0.1, 1.2)}) == pytest.approx((0.0, 0.0, 1.1))
    pose = None
    for k in range(1, 8):  # walking along -y at 0.5 m/s
        y = -0.05 * k
        pose = person.step(0.1 * k, {7: (0.0, y + 0.1, 1.0), 8: (0.0, y - 0.1, 1.2)})
    assert pose == pytest.approx((0.0, -0.35, -math.pi / 2))
    # one shoe hidden: the other one plus its last offset
    assert person.step(0.8, {8: (0.0, -0.5, 0.0)})[:2] == pytest.approx((0.0, -0.4))
    with pytest.raises(ValueError, match="max_gap"):
        EntityTrack("x", (1,), TrackConfig(max_gap=-1))


def test_markers_above_the_floor_need_intrinsics(scene):
    cam = scene["camera"]
    frame = scene["background"].copy()
    truth = (0.9, 0.8, 0.4)
    synthetic.draw_marker(frame, cam, DICT, ROBOT, truth, side=0.14, height=0.3)
    with_k = calibrate_image(frame, REFS, intrinsics={"camera_matrix": cam.K.tolist(), "dist_coeffs": [0] * 5})
    found = detect(make_detector(DICT), frame)
    x, y, th = marker_pose(found[ROBOT], with_k, height=0.3)
    assert math.hypot(x - truth[0], y - truth[1]) < POS_TOL and angle_error(th, truth[2]) < HEAD_TOL
    flat = load_calibration(scene["calibration"])
    x, y, _ = marker_pose(found[ROBOT], flat)
    assert math.hypot(x - truth[0], y - truth[1]) > 0.1  # parallax: why a homography is not enough
    with pytest.raises(CalibrationError, match="height"):
        marker_pose(found[ROBOT], flat, height=0.3)


# -- the frame grabber -----------------------------------------------------------------------------------------
class FastCapture:
    """A camera that delivers frames faster than the consumer takes them."""

    def __init__(self, n):
        self.n, self.i = n, 0

    def grab(self):
        time.sleep(0.001)
        self.i += 1
        return self.i <= self.n

    def retrieve(self):
        return True, np.full((2, 2, 3), self.i - 1, np.uint8)

    def get(self, prop):
        return 0.0

    def set(self, prop, value):
        return True

    def release(self):
        pass


def test_grabber_keeps_only_the_newest_frame():
    woke = threading.Event()
    grabber = FrameGrabber(FastCapture(100), on_frame=woke.set).start()
    taken = []
    while not grabber.eof or grabber._frame is not None:
        frame = grabber.take(timeout=0.5)
        if frame is not None:
            taken.append(frame.index)
        time.sleep(0.01)  # a slow tracker
    grabber.stop()
    stats = grabber.stats()
    assert stats["grabbed"] == 100 and woke.is_set()
    assert stats["dropped"] == 100 - len(taken) > 0
    assert taken == sorted(taken) and taken[-1] == 99


def test_read_frame_from_a_video(scene):
    assert read_frame(str(scene["video"]), 5).shape == (480, 640, 3)


# -- the service over Zenoh ------------------------------------------------------------------------------------
def settle(collector, expected, timeout=1.0):
    """Wait (up to ``timeout``) until ``expected`` messages have arrived; returns how many did."""
    try:
        wait_for(lambda: len(collector.items) >= expected, timeout, f"{expected} messages")
    except AssertionError:
        pass
    return len(collector.items)


@pytest.mark.slow
def test_service_publishes_floor_poses_and_stops_publishing_a_hidden_marker(spawn, scene):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = Bus(BusConfig(listen=[endpoint]))  # listening first: the tracker connects to us, nothing is missed
    try:
        poses = Collector()
        bus.subscribe("pose", poses, "*")
        spawn.service("tracker", "--source", "aruco", "--camera", str(scene["video"]), "--calibration",
                      str(scene["calibration"]), "--markers", f"{LEFT}+{RIGHT}:person,{ROBOT}:robot1,{GHOST}:ghost",
                      "--max-gap", "0.1", "--connect", endpoint)
        status = wait_for(lambda: (s := wait_status(bus, "tracker", "aruco")) and s["eof"] and
                          s["frames"] + s["dropped"] == s["grabbed"] and s, 20, "the whole video processed")
        published = sum(e["observed"] + e["predicted"] for e in status["entities"].values())
        received = settle(poses, published)
        # pose/* is a DROP stream (common/bus.py QOS): under load Zenoh may drop one of a frame's back-to-back puts
        assert received >= 0.95 * published, f"received {received} of {published} poses"
        # one frame's messages share its capture time; the robot's place on its circle tells the frame
        by_t = {}
        for _, key, msg in poses.items:
            by_t.setdefault(msg["t"], {})[key.rsplit("/", 1)[1]] = msg
        robot_path = np.array([robot_pose(i)[:2] for i in range(N)])
        frames = {}
        for t, group in by_t.items():
            r = group.get("robot1")
            if r is None:
                continue
            d = np.hypot(*(robot_path - [r["x"], r["y"]]).T)
            i = int(np.argmin(d))
            assert d[i] < POS_TOL and angle_error(r["theta"], robot_pose(i)[2]) < HEAD_TOL
            frames[i] = (t, group)
        # every frame processed or dropped (a tracker that falls behind drops frames, never publishes late ones)
        assert status["frames"] + status["dropped"] == status["grabbed"] == N
        assert len(frames) >= N / 2, f"only {len(frames)} of {N} frames published"
        order = sorted(frames)
        assert [frames[i][0] for i in order] == sorted(frames[i][0] for i in order)  # t follows the video
        visible_ghosts = 0
        for i, (t, group) in frames.items():
            if "person" not in group:
                continue
            p = group["person"]
            x, y, th = person_pose(i)
            assert math.hypot(p["x"] - x, p["y"] - y) < POS_TOL and angle_error(p["theta"], th) < HEAD_TOL
            if i in range(HIDDEN.start + 4, HIDDEN.stop):
                assert "ghost" not in group, f"a pose of the hidden marker in frame {i}"
            elif i not in HIDDEN and "ghost" in group:
                g = group["ghost"]
                visible_ghosts += 1
                assert math.hypot(g["x"] - ghost_pose(i)[0], g["y"] - ghost_pose(i)[1]) < POS_TOL
        assert any(i in range(HIDDEN.start + 4, HIDDEN.stop) for i in frames)
        assert visible_ghosts >= 0.9 * len([i for i in frames if i not in HIDDEN])
        assert status["entities"]["ghost"]["lost"] >= 1 and status["lost"] == [] and status["fps"] > 0
        assert 0 < status["latency"]["p50_ms"] < 200
        print(f"aruco service: {len(frames)} of {N} frames, {status['fps']} fps, latency p50 "
              f"{status['latency']['p50_ms']:.1f} ms, processing p50 {status['processing']['p50_ms']:.1f} ms")
    finally:
        bus.close()
