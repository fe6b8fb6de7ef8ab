"""``sbd bench imitation``: the goals read the figures (FAIL on a miss) and a small run prints its JSON."""
import json

import pytest

from sbd.bench import imitate


def figures(**over):
    r = {"tracking_rmse_m": 0.002, "library": {"movements": 6, "matched": 30, "demonstrations": 30},
         "rehearsal_m": 0.0015, "latency_ms": {"p50": 15.0, "p99": 25.0}, "letters": list("esaocz")}
    r.update(over)
    return r


def test_goals_fail_on_each_miss():
    assert all(met for _, met in imitate.goals(figures()))
    for over, word in [({"tracking_rmse_m": 0.006}, "tracking"), ({"rehearsal_m": 0.003}, "rehearsal"),
                       ({"latency_ms": {"p50": 15.0, "p99": 31.0}}, "latency"),
                       ({"library": {"movements": 7, "matched": 30, "demonstrations": 30}}, "movements"),
                       ({"library": {"movements": 6, "matched": 29, "demonstrations": 30}}, "matched")]:
        missed = [what for what, met in imitate.goals(figures(**over)) if not met]
        assert len(missed) == 1 and word in missed[0]


@pytest.mark.slow
def test_a_small_run_prints_its_figures_as_json(capsys):
    rc = imitate.main(["--people", "1", "--letters", "c", "--json"])
    out = capsys.readouterr().out
    data = json.loads(out.strip().splitlines()[-1])
    assert {"tracking_rmse_m", "library", "rehearsal_m", "latency_ms"} <= set(data)
    assert data["library"] == {**data["library"], "movements": 1, "matched": 1, "demonstrations": 1}
    assert data["tracking_rmse_m"] < 0.005 and rc == (1 if data["goals_failed"] else 0)
    assert ("FAIL" in out) == bool(data["goals_failed"])


@pytest.mark.slow
def test_the_demo_writes_its_report_and_a_picture_per_movement(tmp_path, capsys):
    assert imitate.demo_main(["--imitate", "--headless", "--out", str(tmp_path), "--movements", "line"]) == 0
    report = json.loads((tmp_path / "report.json").read_text())
    (line,) = report["movements"]
    assert line["name"] == "line" and line["action"] == "add" and line["tracking_rmse_m"] < 0.005
    assert (tmp_path / "line.png").stat().st_size > 1000 and report["library"]["movements"] == ["line"]
