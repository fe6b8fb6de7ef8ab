"""Seed 000's Figure 7 argument, measured: texture against localisation as the blend ratio moves.

A demonstration (leader poses and follower poses at 40 Hz) is replayed through `DiffDriveModel` in closed loop
with a simulated Create (`DiffDriveBody`, with realistic actuation error so that open-loop replay drifts). At
every tick the target is the demonstration's own frame, as a perfect matcher would pick it: ``rel`` is the
follower's pose in the leader's frame at that tick, ``delta`` its motion to the next tick; the leader replays
its demonstrated path. For each ratio of high-frequency command:

* texture retention: spectral energy of the robot's turn rate above 0.5 Hz over that of the demonstration;
* localisation error: mean distance between the robot and where it should be, ``leader ⊕ rel``.

Seed 000 expects texture to rise and localisation to worsen as the high-frequency share rises, and chose 0.7.

Run: ``python -m sbd.bench.blend [--plot out.png] [--seed N]``.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass, field, replace
from typing import Sequence

import numpy as np

from common.geometry import compose, integrate_arc, relative
from services.devices.sim.diff_drive_body import DiffDriveBody, DiffDriveBodyConfig
from services.kinematics.diff_drive import DiffDriveModel, PlanarTarget, arc_to_point, clamp_to_profile
from services.kinematics.profiles import DiffDriveProfile, load_diff_drive_profile

TEXTURE_CUTOFF_HZ = 0.5  # turn-rate energy above this counts as texture; our choice
DEFAULT_RATIOS = (0.0, 0.3, 0.5, 0.7, 0.9, 1.0)


@dataclass(frozen=True)
class Demo:
    """A demonstration: leader and follower poses ``(x, y, theta)`` per tick."""

    leader: np.ndarray  # (N, 3) leader poses, world frame
    follower: np.ndarray  # (N, 3) follower poses, world frame
    rate_hz: float = 40.0  # ticks per second (40 Hz, seeds 000 and 001: docs/ALGORITHMS.md §1.1)

    def __post_init__(self) -> None:
        lead, fol = np.asarray(self.leader, float), np.asarray(self.follower, float)
        if lead.ndim != 2 or lead.shape[1] != 3 or fol.shape != lead.shape:
            raise ValueError(f"leader/follower: expected two (N, 3) arrays, got {lead.shape} and {fol.shape}")
        if len(lead) < 3:
            raise ValueError("leader: a demonstration needs at least 3 ticks")
        object.__setattr__(self, "leader", lead)
        object.__setattr__(self, "follower", fol)


@dataclass
class BenchRow:
    """One ratio's result."""

    ratio_high: float  # share of the high-frequency command
    texture: float  # turn-rate energy above the cutoff, robot / demonstration
    loc_error_m: float  # mean distance from the leader-relative target pose, m
    max_error_m: float  # largest such distance, m
    bumps: int  # ticks during which a wall blocked the robot
    path: np.ndarray = field(repr=False)  # (N, 3) robot poses, for the plot


@dataclass(frozen=True)
class BenchConfig:
    """The simulated robot the bench drives."""

    profile: str = "create"  # kinematics profile name; seed 000's robot
    blend: str | None = None  # None: the profile's; "average": seed 000's weighted average (with AVERAGE_SETTINGS)
    wheel_scale_std: float = 0.03  # each wheel's fixed speed error, relative: a worn or mis-sized wheel; our choice
    wheel_noise: float = 0.10  # per-sub-step wheel speed noise, relative (floor, slip); our choice


# seed 000's plain weighted average needs a small deadband and a short horizon to localise at all (the settings
# the Create profile had while it used that blend)
AVERAGE_SETTINGS = {"blend": "average", "horizon_s": 0.5, "deadband_m": 0.15}


def bench_profile(config: BenchConfig) -> DiffDriveProfile:
    """The profile the bench drives: the named one, switched to the seed's average blend if asked."""
    profile = load_diff_drive_profile(config.profile)
    if config.blend is None or config.blend == profile.blend:
        return profile
    if config.blend == "average":
        return replace(profile, **AVERAGE_SETTINGS)
    return replace(profile, blend=config.blend)


# ------------------------------------------------------------------------------------------------ demo


def _band_noise(rng: np.random.Generator, n: int, rate: float, lo: float, hi: float) -> np.ndarray:
    """Unit-variance noise with its spectrum between ``lo`` and ``hi`` Hz."""
    spec = np.fft.rfft(rng.standard_normal(n))
    freqs = np.fft.rfftfreq(n, 1.0 / rate)
    spec[(freqs < lo) | (freqs > hi)] = 0.0
    out = np.fft.irfft(spec, n)
    return out / (out.std() + 1e-12)


def synthesise_demo(
    seed: int = 0, duration_s: float = 45.0, rate_hz: float = 40.0, profile: DiffDriveProfile | None = None
) -> Demo:
    """A leader walking a figure of eight and a follower with a wiggly, textured follow behaviour.

    The leader walks a Lissajous figure of eight (about 3.6 m × 2.4 m, up to ~0.35 m/s), starting from rest.
    The follower is what a broomsticked Create would record: a unicycle that keeps to a spot behind and to the
    left of the leader (an arc controller with a slow 1.5 s horizon) while weaving: its turn rate carries a
    1.2 Hz sway and band-limited (0.6–3 Hz) jitter, its speed a 0.7 Hz surge; every command is clamped to the
    Create's wheel speeds and acceleration, so the demonstration is performable.
    """
    prof = profile or load_diff_drive_profile("create")
    rng = np.random.default_rng(seed)
    n = int(round(duration_s * rate_hz))
    dt = 1.0 / rate_hz
    t = np.arange(n) * dt
    ramp = 2.0  # s from standing to walking
    # time warp: s(t) grows from 0 with zero speed, then at rate 1
    s = np.where(t < ramp, t * t / (2.0 * ramp), t - ramp / 2.0)
    w = 2.0 * math.pi / 40.0
    lx, ly = 1.8 * np.sin(w * s), 1.2 * np.sin(2.0 * w * s)
    heading = np.unwrap(np.arctan2(2.0 * w * 1.2 * np.cos(2.0 * w * s), w * 1.8 * np.cos(w * s)))
    leader = np.stack([lx, ly, (heading + math.pi) % (2 * math.pi) - math.pi], axis=1)

    spot = (-0.7, 0.35, 0.0)  # where the follower likes to be, in the leader's frame
    sway = 1.0 * np.sin(2.0 * math.pi * 1.2 * t + rng.uniform(0, 2 * math.pi))
    jitter = 0.6 * _band_noise(rng, n, rate_hz, 0.6, 3.0)
    surge = 0.06 * np.sin(2.0 * math.pi * 0.7 * t + rng.uniform(0, 2 * math.pi))
    fade = np.clip(t / ramp, 0.0, 1.0)  # no texture while standing at the start
    follower = np.zeros((n, 3))
    pose = compose(leader[0], spot)
    prev = (0.0, 0.0)
    for k in range(n):
        follower[k] = pose
        gx, gy, _ = relative(pose, compose(leader[k], spot))
        v, om = arc_to_point(gx, gy, 1.5, allow_reverse=False)
        v += surge[k] * fade[k]
        om += (sway[k] + jitter[k]) * fade[k]
        prev = clamp_to_profile(v, om, prof, prev, dt)
        pose = integrate_arc(pose, prev[0], prev[1], dt)
    return Demo(leader=leader, follower=follower, rate_hz=rate_hz)


# ------------------------------------------------------------------------------------------------ metrics


def turn_rate(poses: np.ndarray, rate_hz: float) -> np.ndarray:
    """Turning rate per tick (rad/s) by finite difference of the unwrapped heading."""
    return np.diff(np.unwrap(np.asarray(poses)[:, 2])) * rate_hz


def high_band_energy(signal: np.ndarray, rate_hz: float, cutoff_hz: float = TEXTURE_CUTOFF_HZ) -> float:
    """Energy of ``signal`` above ``cutoff_hz`` (mean removed, Hann window)."""
    x = np.asarray(signal, float)
    x = (x - x.mean()) * np.hanning(len(x))
    spec = np.abs(np.fft.rfft(x)) ** 2
    freqs = np.fft.rfftfreq(len(x), 1.0 / rate_hz)
    return float(spec[freqs > cutoff_hz].sum())


# ------------------------------------------------------------------------------------------------ bench


def _run_one(demo: Demo, ratio: float, profile: DiffDriveProfile, body_cfg: DiffDriveBodyConfig) -> BenchRow:
    dt = 1.0 / demo.rate_hz
    body = DiffDriveBody(replace(body_cfg, initial_pose=tuple(demo.follower[0])))
    model = DiffDriveModel(profile, ratio_high=ratio)
    n = len(demo.leader)
    path = np.zeros((n, 3))
    errors = np.zeros(n - 1)
    bumps = 0
    body.step(0.0)
    for k in range(n - 1):
        now = k * dt
        body.step(now)
        bumps += int(body.bump)
        robot = body.pose
        path[k] = robot
        leader = tuple(demo.leader[k])
        rel = relative(leader, demo.follower[k])
        goal = compose(leader, rel)
        errors[k] = math.hypot(robot[0] - goal[0], robot[1] - goal[1])
        target = PlanarTarget(rel=rel, delta=relative(demo.follower[k], demo.follower[k + 1]), dt=dt)
        v, omega = model.command(target, robot, leader, now)
        body.command(v, omega, now)
    body.step((n - 1) * dt)
    path[n - 1] = body.pose
    demo_energy = high_band_energy(turn_rate(demo.follower, demo.rate_hz), demo.rate_hz)
    robot_energy = high_band_energy(turn_rate(path, demo.rate_hz), demo.rate_hz)
    return BenchRow(
        ratio_high=ratio,
        texture=robot_energy / demo_energy if demo_energy > 0 else float("nan"),
        loc_error_m=float(errors.mean()),
        max_error_m=float(errors.max()),
        bumps=bumps,
        path=path,
    )


def run_blend_bench(
    demo: Demo | None = None,
    ratios: Sequence[float] = DEFAULT_RATIOS,
    seed: int = 0,
    config: BenchConfig | None = None,
) -> list[BenchRow]:
    """One row per ratio; the same demonstration and the same body noise (``seed``) for every ratio."""
    cfg = config or BenchConfig()
    profile = bench_profile(cfg)
    if demo is None:
        demo = synthesise_demo(seed=seed, profile=profile)
    body_cfg = DiffDriveBodyConfig(
        wheel_base=profile.wheel_base,
        max_wheel_speed=profile.max_wheel_speed,
        max_accel=profile.max_accel,
        wheel_scale_std=cfg.wheel_scale_std,
        wheel_noise=cfg.wheel_noise,
        seed=seed,
    )
    return [_run_one(demo, float(r), profile, body_cfg) for r in ratios]


def format_table(rows: Sequence[BenchRow]) -> str:
    """The rows as a fixed-width text table."""
    lines = [
        f"{'ratio_high':>10}  {'texture':>8}  {'loc_err_m':>9}  {'max_err_m':>9}  {'bumps':>5}",
    ]
    for r in rows:
        lines.append(
            f"{r.ratio_high:>10.2f}  {r.texture:>8.3f}  {r.loc_error_m:>9.3f}  {r.max_error_m:>9.3f}  {r.bumps:>5d}"
        )
    return "\n".join(lines)


def plot(rows: Sequence[BenchRow], path: str, demo: Demo | None = None) -> bool:
    """Write a PNG: the trade-off curves, and the robot's paths (with the demonstration's, if given).

    Returns ``False``, after printing why, when matplotlib is not installed.
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("blend_bench: matplotlib is not installed; no plot written")
        return False
    fig, (ax1, ax3) = plt.subplots(1, 2, figsize=(12, 5))
    ratios = [r.ratio_high for r in rows]
    ax1.plot(ratios, [r.texture for r in rows], "o-", color="tab:blue", label="texture retention")
    ax1.set_xlabel("ratio_high (share of the high-frequency command)")
    ax1.set_ylabel("texture retention (turn-rate energy > 0.5 Hz, robot / demo)", color="tab:blue")
    ax2 = ax1.twinx()
    ax2.plot(ratios, [r.loc_error_m for r in rows], "s-", color="tab:red", label="localisation error")
    ax2.set_ylabel("mean localisation error (m)", color="tab:red")
    ax1.set_title("Texture vs localisation (seed 000, Figure 7)")
    ax1.grid(True, alpha=0.3)
    if demo is not None:
        ax3.plot(demo.leader[:, 0], demo.leader[:, 1], color="0.6", lw=1, label="leader")
        ax3.plot(demo.follower[:, 0], demo.follower[:, 1], color="k", lw=1.5, label="demo follower")
    for r in rows:
        ax3.plot(r.path[:, 0], r.path[:, 1], lw=0.8, label=f"robot, ratio {r.ratio_high:.1f}")
    ax3.set_aspect("equal")
    ax3.set_xlim(-3, 3)
    ax3.set_ylim(-3, 3)
    ax3.set_title("Paths (arena 6 m × 6 m)")
    ax3.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="demonstration and body-noise seed")
    parser.add_argument("--plot", metavar="PNG", help="write the trade-off plot here")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON (the last line)")
    args = parser.parse_args(argv)
    profile = load_diff_drive_profile("create")
    demo = synthesise_demo(seed=args.seed, profile=profile)
    print(f"blend bench: a {len(demo.leader) / demo.rate_hz:.0f} s synthetic demonstration (seed {args.seed}) "
          "replayed through the Create model with a perfect matcher, in closed loop with a noisy simulated body")
    print("texture: turn-rate energy above 0.5 Hz relative to the demonstration (baseline = 1.0); "
          "loc_err: mean distance from leader ⊕ rel; seed 000 chose ratio_high 0.7")
    rows = []
    figures: dict[str, list[dict]] = {}
    for blend, label in (("average", f"seed 000's weighted average ({AVERAGE_SETTINGS})"),
                         (profile.blend, f"the shipped profile: blend {profile.blend!r}, horizon "
                                         f"{profile.horizon_s} s, deadband {profile.deadband_m} m")):
        rows = run_blend_bench(demo, seed=args.seed, config=BenchConfig(blend=blend))
        print(f"\n{label}")
        print(format_table(rows))
        figures[blend] = [{"ratio_high": r.ratio_high, "texture": r.texture, "loc_error_m": r.loc_error_m,
                           "max_error_m": r.max_error_m, "bumps": r.bumps} for r in rows]
    if args.plot:
        plot(rows, args.plot, demo)
    if args.json:
        print(json.dumps({"seed": args.seed, "blends": figures}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
