"""``sbd bench tracker``: frames per second of ArUco detection on 640×480 frames, for each corner refinement,
beside the bare ``ArucoDetector.detectMarkers`` call on the same frames (the baseline: what OpenCV alone costs).

Frames: ``services.tracker.synthetic`` scenes — a textured floor seen at about 50°, four reference markers and
``markers`` moving markers of 12 cm at random poses — JPEG-compressed and decoded once (like a webcam's MJPG
stream), then processed in a loop for ``seconds`` each: grey conversion + detection + floor poses of every marker
(the tracker's per-frame work, without the bus). One thread, so the figure is per core. Each refinement's largest
position and heading error against the true poses is printed beside its rate.
"""
from __future__ import annotations

import argparse
import json
import math
import time
from typing import Sequence

import cv2
import numpy as np

from services.tracker import synthetic
from services.tracker.aruco_detect import DEFAULT_DICTIONARY, REFINEMENTS, detect, make_detector, marker_pose
from services.tracker.floor import Calibration


def make_frames(n: int = 30, markers: int = 4, seed: int = 0, size: tuple[int, int] = (640, 480)) \
        -> tuple[list[np.ndarray], list[dict[int, tuple[float, float, float]]]]:
    """JPEG-compressed frames and, for each, the true floor pose of every moving marker."""
    rng = np.random.default_rng(seed)
    cam = synthetic.default_camera(size)
    frames, truths = [], []
    for k in range(n):
        frame = synthetic.floor_image(size, seed=k)
        for i, (x, y) in enumerate([(0.1, 0.1), (1.9, 0.1), (1.9, 1.4), (0.1, 1.4)]):
            synthetic.draw_marker(frame, cam, DEFAULT_DICTIONARY, i, (x, y, 0.0))
        truth = {}
        for j in range(markers):
            pose = (0.3 + 1.4 * (j + rng.uniform(0.2, 0.8)) / markers, rng.uniform(0.3, 1.2), rng.uniform(-3, 3))
            synthetic.draw_marker(frame, cam, DEFAULT_DICTIONARY, 10 + j, pose)
            truth[10 + j] = pose
        ok, buf = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, 90])
        frames.append(cv2.imdecode(buf, cv2.IMREAD_COLOR))
        truths.append(truth)
    return frames, truths


def _loop(fn, frames: list[np.ndarray], seconds: float) -> float:
    n, start = 0, time.perf_counter()
    while True:
        fn(frames[n % len(frames)])
        n += 1
        elapsed = time.perf_counter() - start
        if elapsed >= seconds and n >= len(frames):
            return n / elapsed


def run_bench(seconds: float = 2.0, markers: int = 4, seed: int = 0) -> dict:
    cv2.setNumThreads(1)
    frames, truths = make_frames(markers=markers, seed=seed)
    cam = synthetic.default_camera()
    cal = Calibration("homography", np.linalg.inv(cam.floor_to_image_h))
    out: dict = {"size": [640, 480], "markers": markers + 4, "seconds": seconds, "refine": {}}
    bare = make_detector(DEFAULT_DICTIONARY, "none")
    greys = [cv2.cvtColor(f, cv2.COLOR_BGR2GRAY) for f in frames]
    out["baseline_fps"] = round(_loop(lambda g: bare.detectMarkers(g), greys, seconds), 1)
    for refine in REFINEMENTS:
        det = make_detector(DEFAULT_DICTIONARY, refine)
        found_counts = []

        def work(frame: np.ndarray) -> None:
            found = detect(det, frame)
            found_counts.append(len(found))
            for corners in found.values():
                marker_pose(corners, cal)

        fps = _loop(work, frames, seconds)
        pos, head = [], []
        for frame, truth in zip(frames, truths):
            found = detect(det, frame)
            for i, (x, y, theta) in truth.items():
                if i in found:
                    mx, my, mth = marker_pose(found[i], cal)
                    pos.append(math.hypot(mx - x, my - y))
                    head.append(abs((mth - theta + math.pi) % (2 * math.pi) - math.pi))
        out["refine"][refine] = {"fps": round(fps, 1), "found": round(float(np.mean(found_counts)), 2),
                                 "pos_max_mm": round(max(pos) * 1000, 1),
                                 "heading_max_deg": round(math.degrees(max(head)), 2)}
    return out


def format_report(r: dict) -> str:
    lines = [f"ArUco tracking, {r['size'][0]}x{r['size'][1]}, {r['markers']} markers per frame, one thread:",
             f"  baseline detectMarkers (grey, no refinement): {r['baseline_fps']:8.1f} fps"]
    for refine, v in r["refine"].items():
        lines.append(f"  detect + floor poses, refine={refine:<9} {v['fps']:8.1f} fps  "
                     f"({v['found']:.1f} of {r['markers']} markers found; moving markers: position error max "
                     f"{v['pos_max_mm']:.1f} mm, heading error max {v['heading_max_deg']:.2f}°)")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="sbd bench tracker", description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=2.0, help="seconds per measurement (default 2)")
    p.add_argument("--markers", type=int, default=4, help="moving markers besides the 4 reference ones (default 4)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="print the figures as JSON")
    a = p.parse_args(list(argv or []))
    result = run_bench(a.seconds, a.markers, a.seed)
    print(json.dumps(result) if a.json else format_report(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
