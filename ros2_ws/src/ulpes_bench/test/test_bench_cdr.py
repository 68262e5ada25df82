"""``bench.py cdr`` runs and prints its table (figures only: a benchmark, no timing is asserted)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[4]

pytestmark = pytest.mark.integration


def test_bench_cdr_prints_and_writes_every_message(tmp_path, ulpes_domain):
    out = tmp_path / "bench_cdr.json"
    res = subprocess.run([sys.executable, str(REPO / "scripts" / "bench.py"), "cdr", "--count",
                          "20", "--repeat", "1", "--json", str(out)],
                         env=ulpes_domain.env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    table = json.loads(out.read_text())
    assert [r["message"] for r in table["rows"]] == [
        "Clock", "JointState", "Interaction", "AssistReference", "JointTorqueCommand",
        "InnerLoopState", "CycleReport"]
    for r in table["rows"]:
        assert r["bytes"] > 0 and all(r[c] > 0 for c in ("encode", "fill", "msg/none"))
    assert set(table["step"]) >= {"encode", "saved"}
    assert table["bench"] == "cdr" and table["commit"] and table["load_average"]["end"]
    for word in ("one step", "bytes/1 raw", "load average"):
        assert word in res.stdout
