"""The tuner on a local Ray instance, headless: a study of 2 laws × 3 trials of 1 s runs that is
interrupted with Ctrl-C (no process left), resumed with --resume (the same trials as one never
interrupted), writes every output and whose overlays run_sim takes as they are; and a study whose
every trial diverges, which still finishes with a clear table."""
import json
import os
import subprocess
import sys
import time

import pytest

from conftest import REPO
from test_studies import _study, ctrl_c

pytestmark = pytest.mark.integration
TUNE = [sys.executable, str(REPO / "scripts" / "tune.py")]
# On the graph (the trials' default is the direct engine): an interrupted batch of graphs
SMALL = ["--scenario", "case1", "--laws", "ipd,uptac", "--trials", "3", "--duration", "1",
         "--holdout-seeds", "1", "--holdout-duration", "1", "--engine", "graph"]


def _trials(out):
    try:
        return json.loads((out / "results.json").read_text())["trials"]
    except (OSError, ValueError, KeyError):
        return []


def test_a_study_interrupted_and_resumed_writes_every_output(tmp_path, processes):
    out = tmp_path / "tune"
    env = dict(os.environ)
    env.pop("RAY_ADDRESS", None)
    study = processes.start(TUNE + SMALL + ["--out", str(out)], env)
    deadline = time.monotonic() + 150
    while time.monotonic() < deadline and len(_trials(out)) < 2 and study.poll() is None:
        time.sleep(0.5)  # the first batch (2 trials, 2 graph slots) is recorded
    assert len(_trials(out)) >= 2, study.stdout.read() if study.poll() is not None else ""
    log = ctrl_c(study, min_processes=5)  # exit 130, no process left
    assert "interrupted" in log and "continue with --resume" in log
    recorded = _trials(out)
    assert 2 <= len(recorded) < 6

    code, log = _study("tune.py", *SMALL, "--out", out, "--resume")
    assert code == 0, log
    assert "resumed" in log and "tune uptac: 3/3 trials" in log
    res = json.loads((out / "results.json").read_text())
    trials = res["trials"]
    assert [(t["law"], t["number"]) for t in trials] == [(law, n) for law in ("ipd", "uptac")
                                                        for n in range(3)]
    assert trials[:len(recorded)] == recorded  # the finished batches were kept, not re-run
    assert all(t["status"] == "ok" and t["seeds"] == [0] for t in trials)
    assert [t["paper"] for t in trials] == [True, False, False] * 2
    assert trials[0]["gains"] == {"ipd.kp": 4000.0, "ipd.kd": 50.0}
    # a resumed study asks what the uninterrupted one would: the seeded sampler's points
    assert len({json.dumps(t["params"]) for t in trials}) == 6
    assert res["batch_size"] == 2 and res["status"] == "finished"
    held = res["heldout"]
    assert held["seeds"] == [1000] and set(held["laws"]) == {"ipd", "uptac"}
    assert all(r["status"] == "ok" and r["sim_time"] for r in held["runs"])
    md = (out / "results.md").read_text()
    assert "## Tuned gains" in md and "## Held out" in md and "0 (paper)" in md
    for name in ("convergence.png", "heldout.png"):
        assert (out / name).stat().st_size > 10_000
    # the overlay runs as it is
    overlay = out / "uptac.yaml"
    best = min((t for t in trials if t["law"] == "uptac"), key=lambda t: t["score"])
    p = subprocess.run([sys.executable, str(REPO / "scripts" / "run_sim.py"), "--params",
                        str(overlay), "--duration", "0.2", "--out", str(tmp_path / "run"),
                        "--quiet", "--no-plots", "--no-record"], env=env,
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=120)
    assert p.returncode == 0, p.stdout
    params = (tmp_path / "run" / "params.yaml").read_text()
    assert "law: uptac" in params and f"uptac.eta: {best['gains']['uptac.eta']!r}" in params
    assert (out / "ipd.yaml").read_text().count("ipd.k") == 2


def test_a_study_whose_every_trial_fails_finishes_with_a_clear_table(tmp_path):
    out = tmp_path / "fail"
    # the divergence guard at 0.1 rad/s stops every run within its first steps (at step 3: the
    # recording is complete, so the runner does not repeat the run): a scored result
    code, log = _study("tune.py", "--laws", "uptac", "--trials", "2", "--duration", "1",
                       "--holdout-seeds", "1", "--holdout-duration", "1", "--set",
                       "plant.physics.max_joint_speed=0.1", "--out", out)
    assert code == 1, log
    assert "tune uptac: 2/2 trials, 2 failed, best —" in log
    assert "no trial finished ok for uptac" in log
    res = json.loads((out / "results.json").read_text())
    assert [t["status"] for t in res["trials"]] == ["diverged", "diverged"]
    assert all(p["status"] == "diverged" for t in res["trials"] for p in t["per_seed"])
    assert all(t["score"] == 1000.0 and "max_joint_speed" in t["reason"] for t in res["trials"])
    assert res["heldout"]["laws"] == {}
    md = (out / "results.md").read_text()
    assert "none: no trial finished ok" in md and "not run: no trial finished ok" in md
    assert md.count("| diverged |") == 2
    assert not (out / "uptac.yaml").exists() and (out / "convergence.png").is_file()
