"""``bench.py overhead`` for a moment: its table has a row per run and every figure was measured
(a number, not a placeholder); their values are the bench's business, not a test's."""
import json
import math
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[4]

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_bench_run_overhead_measures_every_column(tmp_path, capsys):
    from ulpes_bench.overhead import COLUMNS, main

    out = tmp_path / "bench.json"
    assert main(["--duration", "1.5", "--repeat", "1", "--json", str(out)], repo=REPO) == 0
    printed = capsys.readouterr().out
    assert all(c in printed for c in COLUMNS) and "load average" in printed
    doc = json.loads(out.read_text())
    assert [r["plots"] for r in doc["runs"]] == [True, False]
    for r in doc["runs"]:
        assert r["exit_code"] == 0 and r["status"] == "ok", r
        for c in COLUMNS:
            if c == "figures" and not r["plots"]:
                assert r[c] is None
                continue
            assert isinstance(r[c], float) and math.isfinite(r[c]) and r[c] >= 0, (c, r)
        assert 0 < r["step 0"] < r["1st line"] < r["whole"]
        assert r["graph"] < r["whole"]
    for what in ("compute_metrics", "write_plots"):
        assert doc["in_process"][what]["median_s"] > 0
    assert doc["bench"] == "overhead" and doc["commit"] and doc["date"]
    assert doc["load_average"]["start"] and doc["load_average"]["end"]
