"""Image ↔ floor mapping for camera trackers: the calibration file, and how a pixel becomes metres on the floor.

A calibration maps image pixels to a *plane* in world metres (the floor, ``x``/``y`` of docs/WIRE.md §2.1; for body
markers it may be a vertical board in the demonstrator's plane). Two kinds:

- ``homography``: a 3×3 homography from image pixels to plane metres, fitted to four (or more) reference points
  whose plane coordinates are known (the centres of four reference ArUco markers). Needs no camera model; lens
  distortion is not modelled (fine for ordinary webcams at a few metres); maps the plane ``z = 0`` only.
- ``intrinsics``: a pinhole camera (``camera_matrix``, ``dist_coeffs``, e.g. from OpenCV's chessboard
  calibration) and its pose relative to the plane (``rvec``, ``tvec``: plane → camera, from ``solvePnP`` on the
  same reference points). Undistorts, and can map points at a height above the plane (a marker on top of a robot)
  by intersecting the pixel's ray with the plane ``z = height``.

The file is JSON (``.json``) or TOML (``.toml``) with the same keys::

    kind = "homography"              # or "intrinsics"
    image_size = [640, 480]          # the frame size it was made for (px)
    homography = [[...], [...], [...]]   # image px -> plane m (both kinds: for intrinsics, of the undistorted image)
    camera_matrix = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]   # intrinsics only
    dist_coeffs = [k1, k2, p1, p2, k3]                      # intrinsics only
    rvec = [..3..]  tvec = [..3..]                          # intrinsics only: plane -> camera (m)
    rms_m = 0.001                    # residual of the reference points after the fit (m)
    [reference]                      # what it was fitted to
    ids = [0, 1, 2, 3]
    image = [[u, v], ...]
    floor = [[x, y], ...]

No Zenoh here (docs/CONVENTIONS.md).
"""
from __future__ import annotations

import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

KINDS = ("homography", "intrinsics")


class CalibrationError(ValueError):
    """A calibration that cannot be made or read; the message names the field (and file) at fault."""


@dataclass
class Calibration:
    """How image pixels map to plane metres (see the module docstring)."""

    kind: str                                  # "homography" | "intrinsics"
    homography: np.ndarray                     # 3×3, image px (undistorted for intrinsics) -> plane m
    image_size: tuple[int, int] | None = None  # (width, height) px it was made for
    camera_matrix: np.ndarray | None = None    # 3×3, intrinsics only
    dist_coeffs: np.ndarray | None = None      # (n,), intrinsics only
    rvec: np.ndarray | None = None             # (3,), plane -> camera rotation (Rodrigues), intrinsics only
    tvec: np.ndarray | None = None             # (3,), plane -> camera translation (m), intrinsics only
    rms_m: float = float("nan")                # residual of the reference points after the fit, m
    reference: dict[str, Any] = field(default_factory=dict)  # ids, image, floor points it was fitted to

    # -- mapping ---------------------------------------------------------------------------------------------
    @property
    def supports_height(self) -> bool:
        """Whether points above the plane can be mapped (needs a camera model)."""
        return self.kind == "intrinsics"

    def image_to_floor(self, points: np.ndarray | Sequence, height: float = 0.0) -> np.ndarray:
        """Pixels ``(N, 2)`` → plane metres ``(N, 2)``; ``height``: the points lie ``height`` m above the plane
        (intrinsics only)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if self.kind == "homography":
            if height != 0.0:
                raise CalibrationError("height: a homography calibration maps the plane z = 0 only; points "
                                       "above it need an intrinsics calibration")
            return cv2.perspectiveTransform(pts.reshape(-1, 1, 2), self.homography).reshape(-1, 2)
        assert self.camera_matrix is not None and self.rvec is not None and self.tvec is not None
        norm = cv2.undistortPoints(pts.reshape(-1, 1, 2), self.camera_matrix, self.dist_coeffs).reshape(-1, 2)
        R, _ = cv2.Rodrigues(self.rvec)
        centre = -R.T @ self.tvec.reshape(3)                            # camera centre in plane coordinates
        rays = (R.T @ np.column_stack([norm, np.ones(len(norm))]).T).T  # ray directions in plane coordinates
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (height - centre[2]) / rays[:, 2]
        out = centre[:2] + rays[:, :2] * s[:, None]
        out[~(s > 0)] = np.nan  # a ray that never meets the plane in front of the camera
        return out

    def floor_to_image(self, points: np.ndarray | Sequence, height: float = 0.0) -> np.ndarray:
        """Plane metres ``(N, 2)`` → pixels ``(N, 2)`` (the inverse of ``image_to_floor``)."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        if self.kind == "homography":
            if height != 0.0:
                raise CalibrationError("height: a homography calibration maps the plane z = 0 only")
            return cv2.perspectiveTransform(pts.reshape(-1, 1, 2), np.linalg.inv(self.homography)).reshape(-1, 2)
        obj = np.column_stack([pts, np.full(len(pts), height)])
        img, _ = cv2.projectPoints(obj, self.rvec, self.tvec, self.camera_matrix, self.dist_coeffs)
        return img.reshape(-1, 2)

    # -- files -----------------------------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"kind": self.kind}
        if self.image_size is not None:
            out["image_size"] = [int(v) for v in self.image_size]
        out["homography"] = _floats(self.homography)
        if self.kind == "intrinsics":
            out["camera_matrix"] = _floats(self.camera_matrix)
            out["dist_coeffs"] = _floats(np.asarray(self.dist_coeffs).reshape(-1))
            out["rvec"] = _floats(np.asarray(self.rvec).reshape(-1))
            out["tvec"] = _floats(np.asarray(self.tvec).reshape(-1))
        if math.isfinite(self.rms_m):
            out["rms_m"] = float(self.rms_m)
        if self.reference:
            out["reference"] = self.reference
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "calibration") -> "Calibration":
        kind = data.get("kind", "homography")
        if kind not in KINDS:
            raise CalibrationError(f"{source}: field 'kind': expected one of {', '.join(KINDS)}, got {kind!r}")
        size = data.get("image_size")
        if size is not None:
            size_arr = _array(source, "image_size", size, (2,))
            size = (int(size_arr[0]), int(size_arr[1]))
        H = _array(source, "homography", data.get("homography"), (3, 3))
        if abs(np.linalg.det(H)) < 1e-12:
            raise CalibrationError(f"{source}: field 'homography': singular matrix")
        cal = cls(kind=kind, homography=H, image_size=size, rms_m=float(data.get("rms_m", float("nan"))),
                  reference=dict(data.get("reference", {})))
        if kind == "intrinsics":
            cal.camera_matrix = _array(source, "camera_matrix", data.get("camera_matrix"), (3, 3))
            cal.dist_coeffs = _array(source, "dist_coeffs", data.get("dist_coeffs", []), None).reshape(-1)
            cal.rvec = _array(source, "rvec", data.get("rvec"), (3,))
            cal.tvec = _array(source, "tvec", data.get("tvec"), (3,))
        return cal


def _floats(a: Any) -> Any:
    return np.asarray(a, dtype=float).tolist()


def _array(source: str, name: str, value: Any, shape: tuple[int, ...] | None) -> np.ndarray:
    if value is None:
        raise CalibrationError(f"{source}: field {name!r}: missing")
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{source}: field {name!r}: expected numbers") from None
    if shape is not None and arr.shape != shape:
        raise CalibrationError(f"{source}: field {name!r}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise CalibrationError(f"{source}: field {name!r}: non-finite number")
    return arr


# -- fitting --------------------------------------------------------------------------------------------------
def _check_points(image_points: Any, floor_points: Any) -> tuple[np.ndarray, np.ndarray]:
    img = np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
    flr = np.asarray(floor_points, dtype=np.float64).reshape(-1, 2)
    if len(img) != len(flr):
        raise CalibrationError(f"reference: {len(img)} image points but {len(flr)} floor points")
    if len(img) < 4:
        raise CalibrationError(f"reference: need at least 4 points, got {len(img)}")
    if len(img) == 4:  # four points: no three of them on one line (a degenerate homography)
        for pts, what in ((img, "image"), (flr, "floor")):
            span = float(np.ptp(pts, axis=0).max())
            for i, j, k in itertools.combinations(range(4), 3):
                a, b = pts[j] - pts[i], pts[k] - pts[i]
                if abs(a[0] * b[1] - a[1] * b[0]) < 1e-6 * span * span:
                    raise CalibrationError(f"reference: {what} points {i}, {j}, {k} are on one line")
    return img, flr


def fit_homography(image_points: Any, floor_points: Any,
                   image_size: tuple[int, int] | None = None) -> Calibration:
    """A ``homography`` calibration from ≥ 4 pixel ↔ plane-metre correspondences (least squares for more)."""
    img, flr = _check_points(image_points, floor_points)
    H, _ = cv2.findHomography(img, flr, 0)
    if H is None:
        raise CalibrationError("reference: the points give no homography (degenerate layout)")
    cal = Calibration(kind="homography", homography=H, image_size=image_size)
    cal.rms_m = _rms(cal.image_to_floor(img) - flr)
    return cal


def fit_intrinsics(image_points: Any, floor_points: Any, camera_matrix: Any, dist_coeffs: Any = (),
                   image_size: tuple[int, int] | None = None) -> Calibration:
    """An ``intrinsics`` calibration: the camera's pose relative to the plane by ``solvePnP`` (IPPE, for planar
    points) on ≥ 4 correspondences, with known intrinsics."""
    img, flr = _check_points(image_points, floor_points)
    K = _array("intrinsics", "camera_matrix", camera_matrix, (3, 3))
    dist = np.asarray(dist_coeffs, dtype=np.float64).reshape(-1)
    obj = np.column_stack([flr, np.zeros(len(flr))])
    ok, rvec, tvec = cv2.solvePnP(obj, img.reshape(-1, 1, 2), K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        raise CalibrationError("reference: solvePnP found no camera pose")
    ok, rvec, tvec = cv2.solvePnP(obj, img.reshape(-1, 1, 2), K, dist, rvec, tvec, useExtrinsicGuess=True,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    R, _ = cv2.Rodrigues(rvec)
    # plane -> undistorted pixels is K [r1 r2 t]; its inverse maps undistorted pixels to the plane
    H_plane_to_img = K @ np.column_stack([R[:, 0], R[:, 1], tvec.reshape(3)])
    H = np.linalg.inv(H_plane_to_img)
    cal = Calibration(kind="intrinsics", homography=H / H[2, 2], image_size=image_size, camera_matrix=K,
                      dist_coeffs=dist, rvec=rvec.reshape(3), tvec=tvec.reshape(3))
    cal.rms_m = _rms(cal.image_to_floor(img) - flr)
    return cal


def _rms(residuals: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(residuals ** 2, axis=1))))


# -- files ----------------------------------------------------------------------------------------------------
def load_calibration(path: str | Path) -> Calibration:
    """Read a calibration file (JSON or TOML by its suffix; anything else is tried as JSON, then TOML)."""
    p = Path(path)
    try:
        text = p.read_bytes()
    except FileNotFoundError:
        raise CalibrationError(f"calibration file {str(p)!r} not found") from None
    data = None
    errors = []
    parsers = [("toml", lambda b: tomllib.loads(b.decode())), ("json", json.loads)]
    if p.suffix.lower() != ".toml":
        parsers.reverse()
    for what, parse in parsers:
        try:
            data = parse(text)
            break
        except (ValueError, UnicodeDecodeError) as exc:
            errors.append(f"{what}: {exc}")
    if not isinstance(data, dict):
        raise CalibrationError(f"calibration file {str(p)!r}: not JSON or TOML ({'; '.join(errors)})")
    return Calibration.from_dict(data, f"calibration file {str(p)!r}")


def save_calibration(calibration: Calibration, path: str | Path) -> None:
    """Write a calibration file: TOML for a ``.toml`` suffix, JSON otherwise."""
    p = Path(path)
    data = calibration.to_dict()
    if p.suffix.lower() == ".toml":
        p.write_text(dump_toml(data))
    else:
        p.write_text(json.dumps(data, indent=2) + "\n")


def dump_toml(data: dict[str, Any]) -> str:
    """TOML text of a map of scalars, (nested) lists of scalars, and one level of sub-tables."""
    lines = []
    tables = []
    for key, value in data.items():
        if isinstance(value, dict):
            tables.append((key, value))
        else:
            lines.append(f"{key} = {_toml_value(value)}")
    for name, table in tables:
        lines.append(f"\n[{name}]")
        for key, value in table.items():
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    if isinstance(value, (float, np.floating)):
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"TOML: cannot write {v}")
        return repr(v)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, (list, tuple, np.ndarray)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"TOML: cannot write a {type(value).__name__}")
