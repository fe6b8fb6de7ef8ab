"""The colour-marker tracker (seed 004): HSV range syntax with hue wrap-around, blob detection on a synthetic MJPG
video of five coloured discs moving along known pixel paths (within 3 px), `sbd calibrate color`, floor mode through
a calibration, and the service over Zenoh publishing pixels/<entity> (no calibration)."""
import math
import tomllib

import cv2
import numpy as np
import pytest

from common.bus import Bus, BusConfig
from common.config import ConfigError, parse
from services.tracker import synthetic
from services.tracker.calibrate import color_main
from services.tracker.color import ColorOptions
from services.tracker.color_detect import (HsvRange, HsvRangeError, detect_colors, parse_color_markers,
                                           parse_hsv_range, sample_range)
from services.tracker.floor import Calibration
from support import Collector, free_port, read_frames, wait_for, wait_status

FPS = 30.0
N = 60
RADIUS = 9.0
HIDDEN = range(20, 30)  # frames without the wrist disc
TOL = 3.0  # px
COLORS = {"head": (30, 30, 220), "neck": (30, 220, 220), "shoulder": (40, 200, 40), "elbow": (220, 80, 30),
          "wrist": (200, 40, 200)}  # BGR: red (hue wraps), yellow, green, blue, magenta


def path(name, i):
    if name == "head":
        return 320 + 60 * math.sin(0.1 * i), 80.0
    if name == "neck":
        return 320 + 50 * math.sin(0.1 * i), 140.0
    if name == "shoulder":
        return 260 + 40 * math.cos(0.07 * i), 200.0
    if name == "elbow":  # 6 px a frame to the right: tells the frame in the service test
        return 100 + 6.0 * i, 280 + 30 * math.sin(0.15 * i)
    return 150 + 3.3 * i, 390 - 30 * math.sin(0.1 * i)


def visible(name, i):
    return not (name == "wrist" and i in HIDDEN)


def render(i, background):
    frame = background.copy()
    for name, bgr in COLORS.items():
        if visible(name, i):
            synthetic.draw_disc(frame, path(name, i), RADIUS, bgr)
    return frame


def region_inside(name, i=0):
    x, y = path(name, i)
    return f"{int(x) - 3},{int(y) - 3},6,6"


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("color")
    background = synthetic.floor_image((640, 480), seed=3)
    video = d / "arm.avi"
    assert synthetic.write_video(video, (render(i, background) for i in range(N)), FPS) == N
    frames = read_frames(video)
    return {"dir": d, "video": video, "frames": frames, "background": background}


@pytest.fixture(scope="module")
def markers_toml(scene):
    """A color tracker config whose markers were all sampled by `sbd calibrate color` from frame 0."""
    out = scene["dir"] / "markers.toml"
    for name in COLORS:
        assert color_main(["--image", str(scene["video"]), "--region", region_inside(name), "--name", name,
                           "--out", str(out)]) == 0
    return out


def test_hsv_range_syntax_and_wrap_around():
    r = parse_hsv_range("170-10/120-255/70-255")
    assert r == HsvRange(170, 10, 120, 255, 70, 255) and r.wraps and str(r) == "170-10/120-255/70-255"
    assert r.contains(175, 200, 200) and r.contains(5, 200, 200) and not r.contains(90, 200, 200)
    assert not r.contains(5, 100, 200)
    assert parse_hsv_range("40-80/*/*") == HsvRange(40, 80, 0, 255, 0, 255)
    hsv = np.array([[[175, 200, 200], [5, 200, 200], [90, 200, 200]]], np.uint8)
    assert r.mask(hsv).tolist() == [[255, 255, 0]]
    markers = parse_color_markers(["head:170-10/120-255/70-255", "neck:20-35/100-255/100-255"])
    assert list(markers) == ["head", "neck"]
    for bad, word in [("1-2/3-4", "expected"), ("0-200/0-255/0-255", "0 to 179"), ("0-10/200-100/0-255", "low > high"),
                      ("0-10/a-b/0-255", "LOW-HIGH")]:
        with pytest.raises(HsvRangeError, match=word):
            parse_hsv_range(bad)
    for bad, word in [(["head"], "NAME:"), (["Head:*/*/*"], "marker name"), (["a:*/*/*", "a:*/*/*"], "twice")]:
        with pytest.raises(HsvRangeError, match=word):
            parse_color_markers(bad)


def test_options():
    base = ["--source", "color", "--camera", "x.avi"]
    with pytest.raises(ConfigError, match="markers"):
        parse(ColorOptions, base)
    with pytest.raises(ConfigError, match="markers"):
        parse(ColorOptions, base + ["--markers", "head:1-2"])
    opts = parse(ColorOptions, base + ["--markers", "head:170-10/120-255/70-255,neck:20-35/*/*"])
    assert opts.entity == "demonstrator" and len(opts.markers) == 2


def test_sampled_range_of_red_wraps(scene):
    image = scene["frames"][0]
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    x, y = (int(v) for v in path("head", 0))
    r = sample_range(hsv[y - 3:y + 3, x - 3:x + 3])
    assert r.wraps, r
    blue = sample_range(hsv[int(path("elbow", 0)[1]) - 3:, int(path("elbow", 0)[0]) - 3:][:6, :6])
    hue = int(cv2.cvtColor(np.array([[COLORS["elbow"]]], np.uint8), cv2.COLOR_BGR2HSV)[0, 0, 0])
    assert not blue.wraps and blue.h0 < hue < blue.h1


def test_calibrate_color_prints_and_writes(scene, markers_toml, capsys):
    assert color_main(["--image", str(scene["video"]), "--region", region_inside("head"), "--name", "head"]) == 0
    out = capsys.readouterr()
    spec = out.out.strip()
    assert spec.startswith("head:") and parse_hsv_range(spec.split(":", 1)[1]).wraps
    assert "of the region" in out.err
    config = tomllib.loads(markers_toml.read_text())
    assert config["source"] == "color" and [m.split(":")[0] for m in config["markers"]] == list(COLORS)
    assert color_main(["--image", str(scene["video"]), "--region", "630,470,20,20", "--name", "head"]) == 2


@pytest.mark.slow
def test_detection_recovers_the_paths(scene, markers_toml):
    ranges = parse_color_markers(tomllib.loads(markers_toml.read_text())["markers"])
    worst = 0.0
    for i, frame in enumerate(scene["frames"]):
        found = detect_colors(frame, ranges)
        for name in COLORS:
            if not visible(name, i):
                assert name not in found, f"{name} in frame {i}"
                continue
            assert name in found, f"{name} missing in frame {i}"
            worst = max(worst, math.dist(found[name], path(name, i)))
    print(f"colour markers from MJPG video: worst error {worst:.2f} px")
    assert worst < TOL


def test_floor_mode_through_a_calibration():
    cam = synthetic.default_camera()
    cal = Calibration("homography", np.linalg.inv(cam.floor_to_image_h))
    frame = synthetic.floor_image(cam.size)
    truth = {"head": (0.6, 0.7), "wrist": (1.4, 0.4)}
    for name, xy in truth.items():
        synthetic.draw_disc(frame, tuple(cam.project([xy])[0]), RADIUS, COLORS[name])
    ranges = parse_color_markers(["head:170-10/120-255/70-255", "wrist:140-160/100-255/70-255"])
    found = detect_colors(frame, ranges)
    floor = cal.image_to_floor(np.array([found[n] for n in truth]))
    assert np.abs(floor - np.array(list(truth.values()))).max() < 0.01


@pytest.mark.slow
def test_service_publishes_uncalibrated_points_on_pixels_never_on_points(spawn, scene, markers_toml):
    """Without a calibration the points are pixels: they go on pixels/<entity>, since points/<entity> is metres."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    bus = Bus(BusConfig(listen=[endpoint]))
    try:
        points, metres = Collector(), Collector()
        bus.subscribe("pixels", points, "demonstrator")
        bus.subscribe("points", metres, "demonstrator")
        spawn.service("tracker", "--source", "color", "--config", str(markers_toml), "--camera", str(scene["video"]),
                      "--entity", "demonstrator", "--connect", endpoint)
        status = wait_for(lambda: (s := wait_status(bus, "tracker", "demonstrator")) and s["eof"] and
                          s["frames"] + s["dropped"] == s["grabbed"] and s, 20, "the whole video processed")
        try:
            wait_for(lambda: len(points.items) >= status["published_frames"], 1.0)
        except AssertionError:
            pass
        msgs = points.messages
        # every frame processed or dropped (a tracker that falls behind drops frames, never publishes late ones)
        assert status["frames"] + status["dropped"] == status["grabbed"] == N and status["frames"] >= N / 2
        assert len(msgs) >= 0.9 * status["published_frames"] and status["units"] == "px"
        assert status["channel"] == "pixels" and metres.items == []
        frames = set()
        for msg in msgs:
            i = int(round((msg["points"]["elbow"][0] - 100) / 6.0))
            frames.add(i)
            assert msg["points"].keys() == {n for n in COLORS if visible(n, i)}, f"frame {i}"
            for name, (x, y, z) in msg["points"].items():
                assert math.dist((x, y), path(name, i)) < TOL and z == 0.0
        assert len(frames) == len(msgs)  # one message per frame
        assert any(i in HIDDEN for i in frames) and any(i not in HIDDEN for i in frames)
        assert status["seen"]["wrist"] < status["seen"]["head"] == status["frames"]
        assert [m["t"] for m in msgs] == sorted(m["t"] for m in msgs)
        assert status["fps"] > 0 and status["latency"]["p50_ms"] > 0
    finally:
        bus.close()
