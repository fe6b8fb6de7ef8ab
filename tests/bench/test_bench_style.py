"""`sbd bench style`: the demo's record and play on simulated time — reproducible, and it tells styles apart."""
from __future__ import annotations

import json
import math

import pytest

from sbd.bench.style import main, play, record, run_style, score

pytestmark = pytest.mark.slow  # runs a bench


def test_the_bench_prints_its_table_and_writes_reproducible_figures(tmp_path, capsys):
    out = tmp_path / "style.json"
    argv = ["--style", "happy", "--seeds", "1", "--record-s", "20", "--play-s", "20", "--json", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "baseline: pursuit" in text and "blend 'correction'" in text and "happy" in text
    first = json.loads(out.read_text())
    fid = first["fidelity"]["happy"]
    assert set(fid) == {"dancer", "master", "random-patches", "pursuit"}
    assert all(len(v) == 1 and math.isfinite(v[0]) and v[0] > 0 for v in fid.values())
    # happy circles and wiggles: the matcher's generation is far closer to it than following at 1 m
    assert fid["dancer"][0] < fid["pursuit"][0] and fid["dancer"][0] < fid["random-patches"][0]
    assert main(argv) == 0  # same seeds, same figures: nothing depends on wall time
    assert json.loads(out.read_text()) == first


def test_a_generation_is_closer_to_its_own_style_than_to_another():
    scores, happy_demo, happy_gen = run_style("happy", 2, 30, 30, algorithms=("dancer",))
    stalker_demo = record("stalker", 2, 30)
    assert score(happy_demo, happy_gen) == scores["dancer"]
    assert score(happy_demo, happy_gen) < score(stalker_demo, happy_gen)


def test_the_seed_blend_and_an_inexact_body_run_too():
    from sbd.bench.blend import BenchConfig, bench_profile

    average = bench_profile(BenchConfig(blend="average"))
    assert average.blend == "average" and average.deadband_m < 1.0
    walk = play(None, 7, 5, "pursuit", profile=average, wheel_error=0.05)
    assert walk.leader.shape == walk.follower.shape == (200, 3)
    exact = play(None, 7, 5, "pursuit", profile=average)
    assert not (walk.follower == exact.follower).all()  # the wheel error changed the path


def test_a_profile_file_is_used_and_a_bad_one_is_named(tmp_path, capsys):
    import pytest

    from bodies import body_path

    own = tmp_path / "no_look.toml"
    own.write_text(body_path("create").read_text() + "\n[kinematics]\nlook_gain = 0.0\n")
    out = tmp_path / "f.json"
    args = ["--style", "polite", "--seeds", "3", "--record-s", "15", "--play-s", "15", "--json", str(out)]
    assert main([*args, "--profile", str(own)]) == 0
    without_look = json.loads(out.read_text())["fidelity"]["polite"]["dancer"]
    assert main(args) == 0
    assert json.loads(out.read_text())["fidelity"]["polite"]["dancer"] != without_look
    capsys.readouterr()
    bad = tmp_path / "bad.toml"
    bad.write_text(body_path("create").read_text() + "\n[kinematics]\nlook_gain = -1\n")
    with pytest.raises(SystemExit) as exc:
        main(["--profile", str(bad)])
    assert exc.value.code == 2 and "look_gain" in capsys.readouterr().err
