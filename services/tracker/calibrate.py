"""``sbd calibrate camera`` (the image → floor calibration of the camera trackers) and ``sbd calibrate color``
(a body marker's HSV range sampled from an image region). See docs/TRACKERS.md.

    sbd calibrate camera --image FRAME.png --reference 0:0,0 1:2,0 2:2,1.5 3:0,1.5 --out floor.json
    sbd calibrate camera --image session.avi --frame 10 --reference ... --intrinsics camera.toml --out floor.toml
    sbd calibrate color --image FRAME.png --region 300,200,12,12 --name head [--out tracker.toml]
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import tomllib
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from services.tracker.aruco_detect import (DEFAULT_DICTIONARY, DEFAULT_REFINE, DICTIONARIES, REFINEMENTS, detect,
                                           make_detector, quad_centre)
from services.tracker.camera import CameraError, read_frame
from services.tracker.color_detect import HsvRangeError, parse_color_markers, sample_range
from services.tracker.floor import (Calibration, CalibrationError, dump_toml, fit_homography, fit_intrinsics,
                                    load_calibration, save_calibration)

_REF = re.compile(r"^(\d+):([-+0-9.eE]+),([-+0-9.eE]+)$")


def parse_reference(items: list[str]) -> dict[int, tuple[float, float]]:
    """``["0:0,0", "1:2,0", ...]`` → ``{0: (0.0, 0.0), 1: (2.0, 0.0), ...}`` (marker id → floor x, y in m)."""
    out: dict[int, tuple[float, float]] = {}
    for item in items:
        m = _REF.match(item.strip())
        if m is None:
            raise CalibrationError(f"reference {item!r}: expected ID:X,Y (metres), e.g. 0:0,0")
        try:
            i, x, y = int(m[1]), float(m[2]), float(m[3])
        except ValueError:
            raise CalibrationError(f"reference {item!r}: expected ID:X,Y (metres)") from None
        if i in out:
            raise CalibrationError(f"reference {item!r}: marker {i} given twice")
        out[i] = (x, y)
    if len(out) < 4:
        raise CalibrationError(f"reference: need at least 4 markers, got {len(out)}")
    return out


def calibrate_image(image: np.ndarray, reference: dict[int, tuple[float, float]],
                    dictionary: str = DEFAULT_DICTIONARY, refine: str = DEFAULT_REFINE,
                    intrinsics: dict[str, Any] | None = None) -> Calibration:
    """The calibration from one image in which the reference markers lie at known floor coordinates (their
    centres). ``intrinsics``: ``{camera_matrix, dist_coeffs}`` for an intrinsics calibration."""
    found = detect(make_detector(dictionary, refine), image)
    missing = sorted(set(reference) - set(found))
    if missing:
        raise CalibrationError(f"reference markers {missing} not found in the image (found: {sorted(found) or 'none'})")
    ids = sorted(reference)
    img = np.array([quad_centre(found[i]) for i in ids])
    flr = np.array([reference[i] for i in ids], dtype=np.float64)
    size = (int(image.shape[1]), int(image.shape[0]))
    if intrinsics is None:
        cal = fit_homography(img, flr, size)
    else:
        if "camera_matrix" not in intrinsics:
            raise CalibrationError("intrinsics: field 'camera_matrix': missing")
        cal = fit_intrinsics(img, flr, intrinsics["camera_matrix"], intrinsics.get("dist_coeffs", []), size)
    cal.reference = {"ids": ids, "image": img.tolist(), "floor": flr.tolist(), "dictionary": dictionary}
    return cal


def _load_map(path: str) -> dict[str, Any]:
    try:
        text = Path(path).read_bytes()
    except FileNotFoundError:
        raise CalibrationError(f"{path!r}: no such file") from None
    try:
        return tomllib.loads(text.decode()) if path.endswith(".toml") else json.loads(text)
    except (ValueError, UnicodeDecodeError) as exc:
        raise CalibrationError(f"{path!r}: {exc}") from None


def camera_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="sbd calibrate camera",
                                description="Make the image -> floor calibration of a camera tracker from one frame "
                                            "showing four (or more) reference ArUco markers at known floor positions.")
    p.add_argument("--image", required=True, help="an image, a video file (see --frame) or a camera index")
    p.add_argument("--frame", type=int, default=0, help="frame number of a video (frames to skip on a camera)")
    p.add_argument("--reference", nargs="+", action="extend", required=True, metavar="ID:X,Y",
                   help="reference marker ids and the floor position (m) of their centres, "
                        "e.g. 0:0,0 1:2,0 2:2,1.5 3:0,1.5")
    p.add_argument("--dictionary", default=DEFAULT_DICTIONARY, choices=DICTIONARIES, metavar="DICT_...")
    p.add_argument("--refine", default=DEFAULT_REFINE, choices=tuple(REFINEMENTS), help="corner refinement")
    p.add_argument("--intrinsics", metavar="FILE",
                   help="JSON/TOML with camera_matrix (3x3) and dist_coeffs: make an intrinsics calibration "
                        "(camera pose by solvePnP) instead of a homography")
    p.add_argument("--out", required=True, help="calibration file to write (.json or .toml)")
    a = p.parse_args(argv)
    try:
        reference = parse_reference(a.reference)
        image = read_frame(a.image, a.frame)
        intrinsics = _load_map(a.intrinsics) if a.intrinsics else None
        cal = calibrate_image(image, reference, a.dictionary, a.refine, intrinsics)
        save_calibration(cal, a.out)
        load_calibration(a.out)  # what we wrote reads back
    except (CalibrationError, CameraError, FileNotFoundError) as exc:
        print(f"sbd calibrate camera: error: {exc}", file=sys.stderr)
        return 2
    print(f"{cal.kind} calibration from {len(reference)} markers, {cal.image_size[0]}x{cal.image_size[1]} px, "
          f"residual {cal.rms_m * 1000:.2f} mm -> {a.out}")
    return 0


def region_pixels(image: np.ndarray, region: str) -> np.ndarray:
    """HSV pixels ``(N, 3)`` of ``region`` ``"x,y,w,h"`` (px) of a BGR image."""
    try:
        x, y, w, h = (int(v) for v in region.split(","))
    except ValueError:
        raise HsvRangeError(f"region {region!r}: expected x,y,w,h (pixels)") from None
    H, W = image.shape[:2]
    if w <= 0 or h <= 0 or x < 0 or y < 0 or x + w > W or y + h > H:
        raise HsvRangeError(f"region {region!r}: outside the {W}x{H} image")
    hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
    return hsv[y:y + h, x:x + w].reshape(-1, 3)


def update_markers_file(path: str, name: str, spec: str) -> None:
    """Set marker ``name`` to ``spec`` in the ``markers`` list of a tracker's TOML config (created if missing;
    other keys and markers are kept)."""
    p = Path(path)
    data: dict[str, Any] = tomllib.loads(p.read_text()) if p.exists() else {}
    markers = [m for m in data.get("markers", []) if m.partition(":")[0] != name]
    data["markers"] = markers + [f"{name}:{spec}"]
    data.setdefault("source", "color")
    parse_color_markers(data["markers"])
    p.write_text(dump_toml(data))


def color_main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="sbd calibrate color",
                                description="Sample a coloured marker's HSV range from a region of an image that lies "
                                            "inside the marker; prints NAME:H0-H1/S0-S1/V0-V1.")
    p.add_argument("--image", required=True, help="an image, a video file (see --frame) or a camera index")
    p.add_argument("--frame", type=int, default=0, help="frame number of a video (frames to skip on a camera)")
    p.add_argument("--region", required=True, metavar="X,Y,W,H", help="pixels inside the marker")
    p.add_argument("--name", required=True, help="marker name, e.g. head")
    p.add_argument("--trim", type=float, default=0.02, help="fraction of outliers left out at each end (default 0.02)")
    p.add_argument("--margin", default="4,30,30", metavar="H,S,V",
                   help="widen the range by this much (default 4,30,30)")
    p.add_argument("--out", metavar="FILE", help="also set the marker in this TOML config of the color tracker")
    a = p.parse_args(argv)
    try:
        margin = tuple(int(v) for v in a.margin.split(","))
        if len(margin) != 3:
            raise ValueError
    except ValueError:
        print(f"sbd calibrate color: error: --margin {a.margin!r}: expected H,S,V", file=sys.stderr)
        return 2
    try:
        parse_color_markers([f"{a.name}:*/*/*"])
        image = read_frame(a.image, a.frame)
        pixels = region_pixels(image, a.region)
        r = sample_range(pixels, a.trim, margin)  # type: ignore[arg-type]
        hsv = cv2.cvtColor(image, cv2.COLOR_BGR2HSV)
        inside = float(np.mean(r.mask(pixels.reshape(-1, 1, 3)) > 0))
        whole = float(np.mean(r.mask(hsv) > 0))
        if a.out:
            update_markers_file(a.out, a.name, str(r))
    except (HsvRangeError, CameraError, tomllib.TOMLDecodeError) as exc:
        print(f"sbd calibrate color: error: {exc}", file=sys.stderr)
        return 2
    print(f"{a.name}:{r}")
    print(f"# matches {inside:.0%} of the region and {whole:.2%} of the whole image", file=sys.stderr)
    return 0
