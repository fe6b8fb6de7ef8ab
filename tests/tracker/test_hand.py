"""The hand tracker (seed 003, PRESS): a synthetic MJPG video of a green glove drawn through a pinhole camera along
a known 3-D path, opening and closing; the tracker recovers the path within 2 cm and the open/closed state of every
frame, in both depth modes and with both ways of telling a fist; the service over Zenoh publishes hand/<entity>
and, in imitate, effector targets only while the hand is closed; bad options name themselves."""
import math

import numpy as np
import pytest

from common.config import ConfigError, parse
from common.workspace import WorkspaceMap
from services.tracker.camera import Frame
from services.tracker.hand import HandOptions, HandTracker
from services.tracker.hand_detect import Pinhole
from services.tracker.hand_synthetic import PATCH_HSV, hand_path, render_hand_video
from support import Collector, read_frames, wait_for, wait_status

FPS = 30.0
N = 60
SIZE = (640, 480)
CAMERA = Pinhole.from_fov(SIZE, 60.0)  # what the tracker assumes with its default --fov 60
TOL_M = 0.02


def closed_at(i: int) -> bool:
    return (i // 15) % 2 == 1  # half a second open, half a second closed


def positions(depth_swing: float) -> list[list[float]]:
    return [hand_path(i / FPS, radius=0.12, depth_swing=depth_swing, period=3.0) for i in range(N)]


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    d = tmp_path_factory.mktemp("hand")
    out = {}
    for name, swing, patch in (("plane", 0.0, False), ("depth", 0.2, False), ("patch", 0.0, True)):
        path = d / f"{name}.avi"
        truth = positions(swing)
        assert render_hand_video(path, CAMERA, truth, [closed_at(i) for i in range(N)], FPS, patch=patch) == N
        out[name] = (path, truth)
    return out


_TRACKED: dict = {}


def track(video, *flags):
    """Every frame of ``video`` through the tracker's own observe (no bus): messages by frame (each video and
    flags tracked once per module)."""
    key = (str(video), flags)
    if key not in _TRACKED:
        tracker = HandTracker(parse(HandOptions, ["--source", "hand", "--video", str(video), *flags]))
        try:
            _TRACKED[key] = [tracker.observe(Frame(image, i / FPS, i, 0.0))
                             for i, image in enumerate(read_frames(video))]
        finally:
            tracker.grabber.stop()
    return _TRACKED[key]


@pytest.mark.parametrize("video,flags", [("plane", []), ("depth", ["--depth", "estimated"]),
                                         ("patch", ["--patch", PATCH_HSV])])
def test_recovers_the_path_and_the_fist(videos, video, flags):
    path, truth = videos[video]
    msgs = track(path, *flags)
    assert len(msgs) == N and all(m is not None for m in msgs)
    errors = [math.dist(m["position"], p) for m, p in zip(msgs, truth)]
    wrong = [i for i, m in enumerate(msgs) if m["closed"] != closed_at(i)]
    print(f"{video}: worst {max(errors) * 100:.2f} cm, rms {np.sqrt(np.mean(np.square(errors))) * 100:.2f} cm")
    assert max(errors) < TOL_M
    assert wrong == []
    assert all(set(m) == {"t", "position", "closed"} for m in msgs)


def test_fixed_depth_is_the_plane_and_estimated_depth_follows_the_hand(videos):
    assert {round(m["position"][2], 9) for m in track(videos["plane"][0])} == {-0.6}
    path, truth = videos["depth"]
    estimated = track(path, "--depth", "estimated")
    z_err = [abs(m["position"][2] - p[2]) for m, p in zip(estimated, truth)]
    assert max(z_err) < TOL_M and np.ptp([p[2] for p in truth]) > 0.15  # the swing is seen, not assumed


def test_options_name_what_is_wrong(tmp_path):
    video = tmp_path / "v.avi"
    render_hand_video(video, CAMERA, positions(0.0)[:2], [False, False], FPS)
    base = ["--source", "hand", "--video", str(video)]
    for extra, word in [(["--glove", "1-2"], "'glove'"), (["--patch", "0-10/x/0-255"], "'patch'"),
                        (["--closed-by", "patch"], "'closed_by'"), (["--model", "m.task"], "'model'"),
                        (["--calibration", "floor.json"], "'calibration'"), (["--fov", "0"], "'fov'")]:
        with pytest.raises(ConfigError, match=word):
            HandTracker(parse(HandOptions, base + extra))
    with pytest.raises(ConfigError, match="'intrinsics'"):
        HandTracker(parse(HandOptions, base + ["--intrinsics", str(tmp_path / "none.json")]))
    bad = tmp_path / "ws.toml"
    bad.write_text("hand_low = [0, 0, 0]\nhand_high = [1, 1, -1]\n")
    with pytest.raises(ConfigError, match="hand_high"):
        HandTracker(parse(HandOptions, base + ["--robot", "arm1", "--workspace", str(bad)]))
    try:
        import mediapipe  # noqa: F401
    except ImportError:
        with pytest.raises(ConfigError, match=r"sbd\[hands\]"):
            HandTracker(parse(HandOptions, base + ["--backend", "mediapipe"]))
    opts = parse(HandOptions, base)
    assert opts.camera == str(video) and opts.entity == "hand" and opts.backend == "marker"


def test_intrinsics_file_gives_the_camera(videos, tmp_path):
    path, truth = videos["plane"]
    k = [[CAMERA.fx, 0, CAMERA.cx], [0, CAMERA.fy, CAMERA.cy], [0, 0, 1]]
    (tmp_path / "cam.toml").write_text(f"camera_matrix = {k}\n")
    msgs = track(path, "--intrinsics", str(tmp_path / "cam.toml"), "--fov", "90")  # the matrix wins
    assert max(math.dist(m["position"], p) for m, p in zip(msgs, truth)) < TOL_M


def test_service_publishes_hands_and_targets_while_closed_in_imitate(serve, buses, videos):
    path, truth = videos["plane"]
    tracker = HandTracker(parse(HandOptions, ["--source", "hand", "--video", str(path), "--camera-fps", "60",
                                              "--robot", "arm1"]))
    hands, targets = Collector(), Collector()

    def listen(own):  # on the tracker's own bus: every message from the first frame on
        own.subscribe("hand", hands, "hand")
        own.subscribe("target", targets, "arm1")

    served = serve(tracker, before=listen)
    bus = buses([served.endpoint])
    mode = bus.publisher("mode")
    wait_for(lambda: mode.matched, 5, "the tracker subscribes to mode")
    mode.put({"t": 0.0, "mode": "imitate"})
    wait_for(lambda: tracker.mode == "imitate", 5, "imitate")
    status = wait_for(lambda: (s := wait_status(bus, "tracker", "hand")) and s["eof"] and
                      s["frames"] + s["dropped"] == s["grabbed"] and s, 20, "the whole video processed")
    wait_for(lambda: len(hands.items) >= status["hands"], 2, "every hand message")
    assert status["backend"] == "marker" and status["api"] == "opencv colour marker" and status["robot"] == "arm1"
    assert status["hands"] == status["frames"] and status["rejected"] == {}
    ws = WorkspaceMap()
    by_t = {}
    for m in hands.messages:
        by_t[m["t"]] = m
    wait_for(lambda: len(targets.items) >= status["targets"], 2, "every target")
    assert 0 < status["targets"] < status["hands"]
    for target in targets.messages:
        hand = by_t[target["t"]]  # each target carries its frame's capture time
        assert hand["closed"] and target["kind"] == "effector"
        assert np.allclose(target["position"], ws.to_robot(hand["position"]))
    # the mode reaches the tracker while the video plays: count the closed hands from the first target on
    closed_hands = [m for m in hands.messages if m["closed"] and m["t"] > targets.messages[0]["t"]]
    assert len(targets.messages) >= len(closed_hands) - 1 > 0
