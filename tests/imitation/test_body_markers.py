"""Body markers (seed 004; docs/IMITATION.md §1): a synthetic video of the simulated demonstrator written with
OpenCV, tracked by ``--source color --body ...`` into ``points/<entity>`` in metres on the calibrated plane; a
marker hidden for some frames is left out of them, never guessed; the windowed search finds what the whole frame
does; the options name what is wrong."""
import numpy as np
import pytest

from common.config import ConfigError, parse
from sbd.registry import resolve
from services.tracker import body_synthetic as bs
from services.tracker.body_markers import (BODY_PARTS, DEFAULT_HSV, BodyColorOptions, BodyColorTracker,
                                           track_markers)
from services.tracker.camera import open_capture
from services.tracker.color_detect import detect_colors, parse_color_markers
from services.tracker.floor import save_calibration
from services.tracker.synthetic import write_video
from support import Collector, wait_for, wait_status

HIDDEN = range(12, 18)   # frames without the wrist
TOL_M = 0.004            # 2.4 px at 600 px/m, through MJPG


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("body")
    camera = bs.PlaneCamera()
    demo = bs.Demonstration("s", duration=1.0, hold=0.1)
    shots = list(bs.frames(demo, camera, 30.0, seed=4, noise_px=0.0,
                           hidden=lambda i: ("wrist",) if i in HIDDEN else ()))
    video = d / "demo.avi"
    assert write_video(video, (f for _, f, _ in shots), 30.0) == len(shots)
    cal = d / "plane.json"
    save_calibration(camera.calibration(), cal)
    cap = open_capture(str(video))
    frames = []
    while (got := cap.read())[0]:
        frames.append(got[1])
    cap.release()
    return {"video": video, "calibration": cal, "truth": [m for _, _, m in shots], "frames": frames,
            "camera": camera}


def options(scene, *extra):
    return parse(BodyColorOptions, ["--source", "color", "--camera", str(scene["video"]), "--calibration",
                                    str(scene["calibration"]), "--body", ",".join(BODY_PARTS), *extra])


def test_the_windowed_search_finds_what_the_whole_frame_finds(scene):
    ranges = parse_color_markers([f"{k}:{v}" for k, v in DEFAULT_HSV.items()])
    last: dict = {}
    windowed = 0
    for i, frame in enumerate(scene["frames"]):
        found = track_markers(frame, ranges, last, 64)
        windowed += sum(n in last for n in found)
        last = found
        assert set(found) == set(BODY_PARTS) - ({"wrist"} if i in HIDDEN else set())
        if i % 3 == 0 or i == HIDDEN.stop:   # the whole frame's search, for a third of them (it is the slow one)
            whole = detect_colors(frame, ranges)
            assert set(whole) == set(found) and all(np.allclose(found[n], whole[n], atol=1e-6) for n in found)
    assert windowed > 0.9 * 5 * len(scene["frames"])   # most searches were in a window


def test_a_decoy_of_a_markers_colour_far_away_does_not_steal_a_tracked_marker(scene):
    ranges = parse_color_markers([f"{k}:{v}" for k, v in DEFAULT_HSV.items()])
    frame = scene["frames"][0].copy()
    last = track_markers(frame, ranges, {}, 64)
    bs.draw_disc(frame, (600.0, 440.0), 14.0, bs.MARKER_BGR["wrist"])   # bigger than the real wrist marker
    assert detect_colors(frame, ranges)["wrist"][0] > 590               # the whole frame takes the largest
    assert np.allclose(track_markers(frame, ranges, last, 64)["wrist"], last["wrist"], atol=0.05)


def test_body_options_fill_default_colours_and_name_what_is_wrong(scene):
    o = options(scene, "--markers", "wrist:140-160/100-255/80-255")
    assert sorted(m.split(":")[0] for m in o.markers) == sorted(BODY_PARTS)
    assert "wrist:140-160/100-255/80-255" in o.markers
    base = ["--source", "color", "--camera", str(scene["video"])]
    with pytest.raises(ConfigError, match="'calibration'"):
        parse(BodyColorOptions, [*base, "--body", "head,wrist"])
    cal = ["--calibration", str(scene["calibration"])]
    with pytest.raises(ConfigError, match="'body': unknown part 'knee'"):
        parse(BodyColorOptions, [*base, *cal, "--body", "head,knee"])
    with pytest.raises(ConfigError, match="'markers': 'hat'"):
        parse(BodyColorOptions, [*base, *cal, "--body", "head", "--markers", "hat:1-2/3-4/5-6"])
    with pytest.raises(ConfigError, match="'body'"):
        parse(BodyColorOptions, [*base, *cal, "--body", "head,head"])
    assert resolve("tracker", "color") is BodyColorTracker   # what sbd run tracker --source color runs


def test_service_publishes_the_body_in_metres_and_leaves_lost_markers_out(serve, buses, scene):
    tracker = BodyColorTracker(options(scene, "--camera-fps", "30"))
    points = Collector()
    # on the tracker's own bus, so that it hears every frame from the first (a peer's subscription declared after
    # the start may miss the first frames: make test once waited for them in vain)
    served = serve(tracker, before=lambda own: own.subscribe("points", points, "demonstrator"))
    bus = buses([served.endpoint])
    status = wait_for(lambda: (s := wait_status(bus, "tracker", "demonstrator")) and s["eof"] and
                      s["frames"] + s["dropped"] == s["grabbed"] and s, 20, "the whole video processed")
    wait_for(lambda: len(points.items) >= status["published_frames"], 2, "every points message")
    assert status["units"] == "m" and status["channel"] == "points" and status["body"] == list(BODY_PARTS)
    truth = scene["truth"]
    elbows = np.array([m["elbow"] for m in truth])
    lost = 0
    for msg in points.messages:
        # which frame: the one whose true elbow (it moves every frame) is nearest
        i = int(np.argmin(np.linalg.norm(elbows - msg["points"]["elbow"][:2], axis=1)))
        pts = msg["points"]
        assert ("wrist" in pts) == (i not in HIDDEN)
        lost += "wrist" not in pts
        for name, p in pts.items():
            assert p[2] == 0.0 and np.linalg.norm(np.subtract(p[:2], truth[i][name])) < TOL_M, (i, name)
    assert lost == status["body_lost"]["wrist"] > 0 and sum(status["body_lost"].values()) == lost
