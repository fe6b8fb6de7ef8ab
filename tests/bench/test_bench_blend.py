from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from sbd.bench.blend import (
    BenchConfig,
    Demo,
    format_table,
    high_band_energy,
    plot,
    run_blend_bench,
    synthesise_demo,
    turn_rate,
)
from common.geometry import relative

pytestmark = pytest.mark.slow  # runs a bench


@pytest.fixture(scope="module")
def demo() -> Demo:
    return synthesise_demo(seed=0)


@pytest.fixture(scope="module")
def rows(demo):
    return run_blend_bench(demo, seed=0, config=BenchConfig(blend="average"))


@pytest.fixture(scope="module")
def shipped_rows(demo):
    return run_blend_bench(demo, seed=0)


def test_synthetic_demo_is_a_textured_performable_follow(demo):
    assert demo.leader.shape == demo.follower.shape and demo.rate_hz == 40.0
    assert np.all(np.abs(demo.follower[:, :2]) < 2.8)  # inside the arena
    w = turn_rate(demo.follower, demo.rate_hz)
    total = high_band_energy(w, demo.rate_hz, cutoff_hz=0.0)
    assert high_band_energy(w, demo.rate_hz) > 0.5 * total  # most turning is texture
    # never sideways: every delta is (nearly) a unicycle motion
    lateral = [abs(relative(a, b)[1]) for a, b in zip(demo.follower, demo.follower[1:])]
    assert max(lateral) < 1e-3


def test_blend_trade_off(rows):
    by = {r.ratio_high: r for r in rows}
    assert list(by) == [0.0, 0.3, 0.5, 0.7, 0.9, 1.0]
    assert by[1.0].texture > by[0.0].texture
    assert by[0.0].loc_error_m < by[1.0].loc_error_m
    textures = [r.texture for r in rows]
    assert textures == sorted(textures)  # texture rises with the high-frequency share
    assert by[0.7].loc_error_m < by[1.0].loc_error_m  # the seed's choice keeps the robot localised


def test_correction_blend_keeps_the_texture_at_the_seed_ratio(rows, shipped_rows):
    average, shipped = {r.ratio_high: r for r in rows}, {r.ratio_high: r for r in shipped_rows}
    # the texture survives whole (within the body's noise), where the average keeps only part of it
    assert shipped[0.7].texture > 0.9 and shipped[0.7].texture > average[0.7].texture
    # and it stays nearer its goal than the average does: the look correction keeps the pair's geometry
    assert shipped[0.7].loc_error_m < average[0.7].loc_error_m and shipped[0.7].max_error_m < 0.3


def test_format_table(rows):
    table = format_table(rows)
    assert "ratio_high" in table and "loc_err_m" in table
    assert len(table.splitlines()) == len(rows) + 1


def test_plot(rows, demo, tmp_path: Path):
    out = tmp_path / "blend.png"
    wrote = plot(rows, str(out), demo)
    if importlib.util.find_spec("matplotlib") is None:
        assert wrote is False and not out.exists()
    else:
        assert wrote and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demo_validation():
    with pytest.raises(ValueError, match="leader"):
        Demo(leader=np.zeros((5, 2)), follower=np.zeros((5, 2)))


def test_json_is_the_last_line_and_matches_the_table(capsys, monkeypatch, demo, rows, shipped_rows):
    from sbd.bench import blend
    from services.kinematics.profiles import load_diff_drive_profile

    # main runs the module's two benches again on the same demonstration and seed: hand it their rows (the same
    # figures, seconds each to compute) and run anything else for real
    done = {"average": rows, load_diff_drive_profile("create").blend: shipped_rows}
    real = blend.run_blend_bench

    def run_once(d, ratios=blend.DEFAULT_RATIOS, seed=0, config=None):
        cfg = config or BenchConfig()
        same = (seed == 0 and tuple(ratios) == tuple(blend.DEFAULT_RATIOS) and cfg.profile == "create"
                and cfg == BenchConfig(blend=cfg.blend) and np.array_equal(d.leader, demo.leader)
                and np.array_equal(d.follower, demo.follower) and d.rate_hz == demo.rate_hz)
        key = cfg.blend or load_diff_drive_profile("create").blend
        return done[key] if same and key in done else real(d, ratios, seed, cfg)

    monkeypatch.setattr(blend, "run_blend_bench", run_once)
    assert blend.main(["--json"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    figures = json.loads(out[-1])
    assert set(figures["blends"]) == {"average", "correction"}
    assert [r["texture"] for r in figures["blends"]["average"]] == [r.texture for r in rows]  # the table's figures
    shipped = {r["ratio_high"]: r for r in figures["blends"]["correction"]}
    assert shipped[0.7]["texture"] > figures["blends"]["average"][3]["texture"]  # the shipped blend keeps texture
