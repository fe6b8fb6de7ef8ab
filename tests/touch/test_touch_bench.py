"""``sbd bench touch`` (docs/TOUCH.md §7): its JSON shape and the goals that hold."""
from __future__ import annotations

import json

import pytest

from sbd.bench import touch


@pytest.mark.slow
def test_bench_touch_quick(capsys) -> None:
    code = touch.main(["--quick", "--json"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert {"table1", "interactions", "query_ms"} <= set(out)
    assert {"touch", "slider"} <= set(out["interactions"]) and {"p50", "p99"} <= set(out["query_ms"])
    rows = out["table1"]
    assert {r["user"] for r in rows} == set(touch.KINDS) and len(rows) == 27
    assert all({"user", "train", "test", "ridge", "knn"} <= set(r) for r in rows)
    unseen = [r for r in rows if r["unseen"]]
    assert len(unseen) == 6 and out["teach"] == "direction" and out["perceive"] == "links"
    assert out["query_ms"]["p99"] <= 1.0
    assert all(x["reached"] for kind in out["by_user"].values() for x in kind.values())
    kinds = out["interactions"]["by_kind"]
    assert set(kinds) == set(touch.KINDS)
    assert abs(sum(k["touch"] for k in kinds.values()) / 3 - out["interactions"]["touch"]) < 1e-9
    # the fixed-map user presses several sensors a pattern by default, read as the sum of their meanings; the other
    # kinds one sensor a touch (docs/TOUCH.md §7.1)
    assert out["patterns"] == touch.PATTERNS > 1 and out["compose"] == "sum" and not out["ideal"]
    assert all(x["presses"] > x["touches"] for x in out["by_user"]["fixed"].values())
    assert all(x["presses"] == x["touches"] for kind in ("elastic", "primitive") for x in out["by_user"][kind].values())
    # the exit code says whether every goal held (docs/TOUCH.md §7 reports which do not)
    table_ok = all(r["knn"] < r["ridge"] for r in unseen)
    ratio_ok = out["interactions"]["touch"] <= 0.5 * out["interactions"]["slider"]
    assert code == (0 if table_ok and ratio_ok else 1)
