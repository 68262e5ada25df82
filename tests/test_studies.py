"""Studies on a local Ray instance, headless: a Monte-Carlo of two 1 s runs (results, figures,
reuse by key), a failed run that is a result, and Ctrl-C that leaves no process behind."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import REPO

pytestmark = pytest.mark.integration
SCRIPTS = REPO / "scripts"


def _study(script, *args, timeout=300):
    env = dict(os.environ)
    env.pop("RAY_ADDRESS", None)
    p = subprocess.run([sys.executable, str(SCRIPTS / script), *map(str, args)], env=env,
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                       timeout=timeout)
    return p.returncode, p.stdout


def test_montecarlo_on_local_ray_writes_results_and_reuses_by_key(tmp_path):
    out = tmp_path / "mc"
    code, log = _study("montecarlo.py", "--laws", "uptac", "--seeds", 2, "--duration", 1,
                       "--cross-check", 1, "--out", out)
    assert code == 0, log
    assert "montecarlo: 2/2 done, 0 failed" in log
    res = json.loads((out / "results.json").read_text())
    assert [(r["law"], r["seed"], r["status"]) for r in res["runs"]] == [("uptac", 0, "ok"),
                                                                       ("uptac", 1, "ok")]
    s0, s1 = (r["summary"] for r in res["runs"])
    assert s0["experiment"]["seed"] == 0 and s0["experiment"]["recording_complete"]
    e0 = s0["metrics"]["mean_abs_tracking_error_after_settling"]
    e1 = s1["metrics"]["mean_abs_tracking_error_after_settling"]
    assert e0 != e1  # the seed draws the Table-4 masses and the noise
    st = res["statistics"]["uptac"]["metrics"]["mean_abs_e_after_Td_shoulder"]
    assert st["n"] == 2 and st["median"] == pytest.approx((e0[0] + e1[0]) / 2)
    assert st["worst"] == max(e0[0], e1[0])
    assert "UPTAC median" in (out / "results.md").read_text()
    assert (out / "boxplots.png").stat().st_size > 10_000
    # the direct engine's runs keep no bag: the analysis comes from the run's columns
    assert not (out / "runs" / "uptac" / "seed1" / "bag").exists()
    assert "max_ratio_after_Td" in res["runs"][1]["summary"]["analysis"]
    # --cross-check: a run made again on the graph, its metrics equal bit for bit
    assert res["cross_check"] == {"engine": "graph", "runs": 1, "equal": 1, "unequal": []}, log
    assert ("Checked on the graph: 1 of the study's runs" in (out / "results.md").read_text()
            and "bit for bit in 1 of 1." in log)
    graph = json.loads((out / "runs" / "uptac" / "seed0-graph" / "summary.json").read_text())
    assert graph["experiment"]["engine"] == "graph"
    # same parameters: nothing runs again; another duration is another run (not run here)
    code, log = _study("montecarlo.py", "--laws", "uptac", "--seeds", 2, "--duration", 1,
                       "--out", out, "--reuse")
    assert code == 0 and "2/2 done (2 reused)" in log, log
    again = json.loads((out / "results.json").read_text())
    assert again["statistics"] == res["statistics"]


def test_a_failed_run_is_a_row_of_the_study(tmp_path):
    out = tmp_path / "cmp"
    # 'nolaw' is refused by run_sim before a node starts: a failed run with its reason (run_sim
    # names the parameter and the allowed values)
    code, log = _study("compare.py", "--scenario", "case1", "--laws", "uptac,nolaw",
                       "--duration", 1, "--out", out)
    assert code == 1, log
    res = json.loads((out / "results.json").read_text())
    assert res["runs"]["uptac"]["status"] == "ok"
    assert res["runs"]["nolaw"]["status"] == "failed"
    assert "'nolaw' is invalid" in res["runs"]["nolaw"]["reason"]
    md = (out / "results.md").read_text()
    assert "failed: " in md and "'nolaw' is invalid" in md


def _descendants(pid: int) -> set[int]:
    children: dict[int, list[int]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(d.name))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), []):
            if c not in out:
                out.add(c)
                todo.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def ctrl_c(study, min_processes: int = 1) -> str:
    """Ctrl-C to a running study (its process group, as a terminal does): it exits with 130 and
    every process it had started is gone within 20 s. Returns its output."""
    seen = _descendants(study.pid)
    assert len(seen) > min_processes
    os.killpg(study.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
    log, _ = study.communicate(timeout=120)
    assert study.returncode == 130, log
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and any(_alive(p) for p in seen):
        time.sleep(0.5)
    left = [p for p in seen if _alive(p)]
    assert not left, [Path(f"/proc/{p}/cmdline").read_bytes()[:200] for p in left]
    return log


def test_ctrl_c_cancels_the_runs_and_leaves_no_process(tmp_path, processes):
    out = tmp_path / "mc"
    env = dict(os.environ)
    env.pop("RAY_ADDRESS", None)
    # graphs: what a Ctrl-C must stop in order (the Monte-Carlo's default is the direct engine)
    study = processes.start([sys.executable, str(SCRIPTS / "montecarlo.py"), "--laws",
                             "uptac", "--seeds", "3", "--duration", "30", "--engine", "graph",
                             "--out", str(out)], env)
    deadline = time.monotonic() + 120
    plant_logs = []
    while time.monotonic() < deadline and len(plant_logs) < 2:  # two graphs are running
        # plant.log per node, graph.log when the graph runs in one process (the default)
        plant_logs = [p for p in out.glob("runs/uptac/seed*/logs/*.log")
                      if p.stem in ("plant", "graph") and "step 0" in p.read_text(errors="replace")]
        time.sleep(0.5)
    assert len(plant_logs) == 2
    log = ctrl_c(study, min_processes=10)  # Ray's processes, its workers, run_sim, the nodes
    assert "cancelling" in log and "interrupted" in log
    for p in plant_logs:  # the graphs were stopped, not killed: run_sim wrote its summary
        summary = json.loads((p.parent.parent / "summary.json").read_text())
        assert summary["status"] == "interrupted"
