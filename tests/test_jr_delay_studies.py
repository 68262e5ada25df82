"""The J_r and loop-delay studies (issue 14) headless on a local Ray instance: two points each,
short runs; their files, tables and measured thresholds come from the runs."""
import json
import os
import subprocess
import sys

import pytest

from conftest import REPO

pytestmark = pytest.mark.integration


def _study(script, *args, timeout=240):
    env = dict(os.environ)
    env.pop("RAY_ADDRESS", None)
    p = subprocess.run([sys.executable, str(REPO / "scripts" / script), *map(str, args)],
                       env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                       timeout=timeout)
    return p.returncode, p.stdout


def test_jr_study_two_points(tmp_path):
    out = tmp_path / "jr"
    code, log = _study("jr_study.py", "--jr", "0.5,1.0", "--laws", "uptac", "--seeds", 1,
                       "--duration", 1, "--out", out)
    assert code == 0, log
    assert "jr_study: 2/2 done, 0 failed" in log
    res = json.loads((out / "results.json").read_text())
    runs = res["runs"]
    assert [(r["J_r"], r["law"], r["status"]) for r in runs] == [(0.5, "uptac", "ok"),
                                                                 (1.0, "uptac", "ok")]
    for r in runs:  # the plant really ran with that J_r
        scen = (out / "runs" / f"Jr{r['J_r']:g}" / "uptac" / "seed0" / "case3.yaml").read_text()
        assert f"exo.armature:\n    - {r['J_r']}\n    - {r['J_r']}" in scen
        assert r["violations_by_cycle"] is not None and r["saturated_steps"][0] is not None
    assert runs[0]["mean_abs_e_after_Td"] != runs[1]["mean_abs_e_after_Td"]
    assert res["tde_margin"]["0.5"]["nominal"] > res["tde_margin"]["1"]["nominal"]
    assert [c["J_r"] for c in res["verdict"]["claims"]] == [0.5, 1.0]
    md = (out / "results.md").read_text()
    assert "## Per J_r and law" in md and "claims hold" in md
    assert (out / "jr_case3.png").stat().st_size > 10_000


def test_delay_study_two_points(tmp_path):
    out = tmp_path / "delay"
    code, log = _study("delay_study.py", "--delays", "0,3", "--laws", "ipd", "--duration", 1,
                       "--out", out)
    assert code == 0, log
    assert "delay_study: 2/2 done, 0 failed" in log
    res = json.loads((out / "results.json").read_text())
    d0, d3 = res["runs"]
    assert (d0["delay_steps"], d3["delay_steps"]) == (0, 3)
    assert d0["summary"]["metrics"]["commands_not_accepted"] == 0
    assert d3["summary"]["metrics"]["commands_not_accepted"] == 3  # the first d steps
    assert d0["mean_abs_e_after_Td"] != d3["mean_abs_e_after_Td"]
    assert set(res["thresholds"]["ipd"]) == {"leaves_funnels", "fails", "diverges"}
    assert "## Thresholds" in (out / "results.md").read_text()
    assert (out / "loop_delay.png").stat().st_size > 10_000
