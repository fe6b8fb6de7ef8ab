"""Style signature and fidelity: how much a generated locomotion looks like a demonstrated one.

A *signature* is a set of per-tick features computed from a leader's and a robot's poses sampled at a fixed rate
(seed 000's Puppet Master features: velocity, turning, relative look direction, relative position):

    distance   m      distance from the robot to the leader
    bearing    rad    direction of the leader in the robot's frame, wrapped to (-pi, pi]; 0 = straight ahead,
                      positive = to the robot's left
    speed      m/s    the robot's signed forward speed (negative when it drives backwards)
    turn_rate  rad/s  the robot's turn rate, counter-clockwise positive (wrap-aware heading differences)
    facing     1      how directly the leader faces the robot: cos of the angle between the leader's heading
                      and the leader->robot direction (1 = looks straight at it, -1 = back turned)

From N poses a signature has N-1 samples per feature: sample k (k = 1..N-1) takes the positions of tick k and the
motion over the interval from tick k-1 to tick k. The forward speed projects the displacement on the mid-interval
heading, so a tracker's sideways noise does not count as speed.

*Fidelity* compares two signatures feature by feature, ignoring time order: the 1-D Wasserstein distance between
the demonstration's and the generation's value distributions, divided by the demonstration's standard deviation
(floored by ``SCALE_FLOOR`` so a constant feature does not divide by zero), averaged over the features. 0 means
identical distributions; 1 means "off by one demonstration standard deviation" on average. Lower is better.
Multiplying both signatures by one factor leaves the fidelity unchanged while the demonstration's spreads stay above
the floors.

Mirror invariance (``mirror=True``, the default): a style seen in a mirror is the same style, but the features in
``MIRRORED`` (bearing, turn rate) change sign under a left-right mirror, and in a one-minute demonstration their
signed distributions mostly record which way the person happened to walk around (the confusion counts with and
without: docs/ALGORITHMS.md §4.1).
So each of those features is compared as the distribution of the samples together with their mirror image (x and
-x): exactly the Wasserstein distance between |x| distributions, divided by the demonstration's root-mean-square
value (the standard deviation of the mirrored set).
``mirror=False`` compares the signed values as they are.

The bearing is compared as a plain number in (-pi, pi]: a follower usually has its leader ahead (bearing near 0),
far from the wrap; a style that keeps its leader straight behind splits over both ends and scores worse than it
should.
"""

from __future__ import annotations

import math
from typing import Mapping

import numpy as np

from common.geometry import wrap_angle

FEATURES: tuple[str, ...] = ("distance", "bearing", "speed", "turn_rate", "facing")
MIRRORED: tuple[str, ...] = ("bearing", "turn_rate")  # features that change sign under a left-right mirror

# Smallest standard deviation a fidelity divides by, per feature (units of the feature); our choice: well below
# what a tracker can resolve, so it only matters for a (nearly) constant demonstration feature.
SCALE_FLOOR: dict[str, float] = {
    "distance": 0.01,
    "bearing": 0.01,
    "speed": 0.01,
    "turn_rate": 0.01,
    "facing": 0.01,
}
DEFAULT_FLOOR = 1e-9  # floor for a feature not in SCALE_FLOOR; our choice

STILL_SPEED = 0.05  # m/s; |speed| below this counts as standing still in `summary` (our choice)

Signature = dict[str, np.ndarray]


class SignatureError(ValueError):
    """Bad input to a signature or fidelity function; the message names the argument or feature at fault."""


def _poses(name: str, value: object) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise SignatureError(f"{name}: expected an N×3 array of (x, y, theta), got shape {arr.shape}")
    if arr.shape[0] < 2:
        raise SignatureError(f"{name}: need at least 2 poses, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        row = int(np.argwhere(~np.isfinite(arr))[0][0])
        raise SignatureError(f"{name}: non-finite value in row {row}")
    return arr


def signature(leader: np.ndarray, robot: np.ndarray, rate: float) -> Signature:
    """Per-tick features (see the module docstring) from N×3 leader and robot poses sampled at ``rate`` Hz.

    Returns ``{feature: array of N-1 floats}`` for every name in ``FEATURES``.
    """
    lead = _poses("leader", leader)
    rob = _poses("robot", robot)
    if lead.shape[0] != rob.shape[0]:
        raise SignatureError(f"robot: {rob.shape[0]} poses but leader has {lead.shape[0]}")
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate <= 0:
        raise SignatureError(f"rate: expected a positive finite number of Hz, got {rate!r}")
    rate = float(rate)

    lx, ly, lth = lead[1:, 0], lead[1:, 1], lead[1:, 2]
    rx, ry, rth = rob[1:, 0], rob[1:, 1], rob[1:, 2]
    dx, dy = lx - rx, ly - ry  # robot -> leader
    distance = np.hypot(dx, dy)
    bearing = wrap_angle(np.arctan2(dy, dx) - rth)

    dth = wrap_angle(np.diff(rob[:, 2]))
    mid = rob[:-1, 2] + 0.5 * dth
    disp = np.diff(rob[:, :2], axis=0)
    speed = (disp[:, 0] * np.cos(mid) + disp[:, 1] * np.sin(mid)) * rate
    turn_rate = dth * rate

    with np.errstate(invalid="ignore", divide="ignore"):
        facing = np.where(distance > 1e-9, (-dx * np.cos(lth) - dy * np.sin(lth)) / distance, 0.0)
    facing = np.clip(facing, -1.0, 1.0)
    return {"distance": distance, "bearing": bearing, "speed": speed, "turn_rate": turn_rate, "facing": facing}


def _samples(name: str, value: object) -> np.ndarray:
    arr = np.asarray(value, dtype=float).ravel()
    if arr.size == 0:
        raise SignatureError(f"{name}: no samples")
    if not np.all(np.isfinite(arr)):
        raise SignatureError(f"{name}: non-finite sample at index {int(np.argwhere(~np.isfinite(arr))[0][0])}")
    return arr


def wasserstein_1d(a: np.ndarray, b: np.ndarray) -> float:
    """1-D Wasserstein-1 (earth mover's) distance between two empirical distributions.

    Exact for unequal sample counts: the integral over u in (0, 1) of |Qa(u) - Qb(u)|, where Qa, Qb are the
    step quantile functions of the sorted samples, evaluated on the union of both step grids.
    """
    xa = np.sort(_samples("a", a))
    xb = np.sort(_samples("b", b))
    n, m = xa.size, xb.size
    if n == m:
        return float(np.mean(np.abs(xa - xb)))
    # Breakpoints of both step quantile functions; on each interval both are constant.
    u = np.union1d(np.arange(1, n + 1) / n, np.arange(1, m + 1) / m)
    u[-1] = 1.0
    lo = np.concatenate(([0.0], u[:-1]))
    width = u - lo
    mid = 0.5 * (lo + u)
    ia = np.minimum((mid * n).astype(np.int64), n - 1)
    ib = np.minimum((mid * m).astype(np.int64), m - 1)
    return float(np.sum(width * np.abs(xa[ia] - xb[ib])))


def _common_features(demo_sig: Mapping[str, object], gen_sig: Mapping[str, object],
                     features: tuple[str, ...] | list[str] | None) -> list[str]:
    names = list(demo_sig.keys()) if features is None else list(features)
    if not names:
        raise SignatureError("features: nothing to compare")
    for name in names:
        if name not in demo_sig:
            raise SignatureError(f"{name}: feature missing from the demonstration signature")
        if name not in gen_sig:
            raise SignatureError(f"{name}: feature missing from the generation signature")
    return names


def fidelity_by_feature(demo_sig: Mapping[str, object], gen_sig: Mapping[str, object],
                        features: tuple[str, ...] | list[str] | None = None,
                        mirror: bool = True) -> dict[str, float]:
    """Per feature: Wasserstein distance between demo and generation divided by the demo's std (floored);
    ``MIRRORED`` features mirror-invariant unless ``mirror`` is False (see the module docstring)."""
    out: dict[str, float] = {}
    for name in _common_features(demo_sig, gen_sig, features):
        demo = _samples(f"{name} (demonstration)", demo_sig[name])
        gen = _samples(f"{name} (generation)", gen_sig[name])
        floor = SCALE_FLOOR.get(name, DEFAULT_FLOOR)
        if mirror and name in MIRRORED:
            scale = max(float(np.sqrt(np.mean(demo * demo))), floor)
            out[name] = wasserstein_1d(np.abs(demo), np.abs(gen)) / scale
        else:
            scale = max(float(np.std(demo)), floor)
            out[name] = wasserstein_1d(demo, gen) / scale
    return out


def fidelity(demo_sig: Mapping[str, object], gen_sig: Mapping[str, object],
             features: tuple[str, ...] | list[str] | None = None, mirror: bool = True) -> float:
    """Mean over features (default: all of the demonstration's) of the normalised Wasserstein distance.

    Lower is better; 0 for identical distributions. Signatures may have different sample counts.
    """
    per = fidelity_by_feature(demo_sig, gen_sig, features, mirror)
    return float(np.mean(list(per.values())))


def summary(sig: Mapping[str, object]) -> dict[str, float]:
    """Headline figures of a signature: mean distance (m), mean |speed| (m/s), share of samples with
    |speed| < ``STILL_SPEED`` (0..1) and mean |turn rate| (rad/s)."""
    for name in ("distance", "speed", "turn_rate"):
        if name not in sig:
            raise SignatureError(f"{name}: feature missing from the signature")
    distance = _samples("distance", sig["distance"])
    speed = np.abs(_samples("speed", sig["speed"]))
    turn = np.abs(_samples("turn_rate", sig["turn_rate"]))
    return {
        "mean_distance": float(np.mean(distance)),
        "mean_speed": float(np.mean(speed)),
        "still_share": float(np.mean(speed < STILL_SPEED)),
        "mean_turn_rate": float(np.mean(turn)),
    }


def confusion(generations: Mapping[str, Mapping[str, object]],
              demos: Mapping[str, Mapping[str, object]],
              features: tuple[str, ...] | list[str] | None = None,
              mirror: bool = True) -> dict[str, dict[str, float]]:
    """``result[gen_style][demo_style] = fidelity(demos[demo_style], generations[gen_style])``.

    A good generator of style s has its row minimum at column s.
    """
    if not generations:
        raise SignatureError("generations: empty")
    if not demos:
        raise SignatureError("demos: empty")
    return {g: {d: fidelity(demo, gen, features, mirror) for d, demo in demos.items()}
            for g, gen in generations.items()}


def joints_signature(leader: np.ndarray, follower: np.ndarray, rate: float,
                     names: tuple[str, ...] | list[str]) -> Signature:
    """The dance's style signature (seed 001), per tick, from leader and follower joint positions (N×J each):
    per joint the follower's position, its speed, and where it stands relative to the leader's same joint
    (``follower − leader``: a mirror dancer has it at twice the leader's roll, a copying one at zero)."""
    leader, follower = np.asarray(leader, dtype=float), np.asarray(follower, dtype=float)
    if leader.shape != follower.shape or leader.ndim != 2 or leader.shape[1] != len(names) or len(leader) < 2:
        raise SignatureError(f"joints: expected two N×{len(names)} arrays with N >= 2, got "
                             f"{leader.shape} and {follower.shape}")
    speed = np.abs(np.diff(follower, axis=0)) * rate
    sig: dict[str, np.ndarray] = {}
    for j, name in enumerate(names):
        sig[f"{name}"] = follower[1:, j]
        sig[f"{name}_speed"] = speed[:, j]
        sig[f"{name}_rel"] = follower[1:, j] - leader[1:, j]
    return sig
