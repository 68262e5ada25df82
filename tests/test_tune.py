"""The tuner on a local Ray instance, headless: a study of 2 laws × 3 trials of 1 s runs that is
interrupted with Ctrl-C (no process left), resumed with --resume (the same trials as one never
interrupted), writes every output and whose overlays run_sim takes as they are; and a study whose
every trial diverges, which still finishes with a clear table; a study killed (SIGKILL) and
resumed from Optuna's storage, and one in SQLite."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import REPO
from test_studies import _alive, _descendants, _study, ctrl_c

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
    # the held-out runs (the graph's) made again on the direct engine: the same metrics
    check = held["cross_check"]
    assert (check["engine"], check["unequal"]) == ("direct", []) and check["equal"] >= 2
    md = (out / "results.md").read_text()
    assert "made again there; their metrics equal the graph's bit for bit in" in md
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


# The storage's tests: one law, 0.2 s runs on the direct engine (T_d 0.1 s so that the objective
# scores the steps after it), no held-out runs
TINY = ["--scenario", "case1", "--laws", "uptac", "--duration", "0.2", "--set",
        "inner_loop.funnel.predefined_time=0.1", "--set", "inner_loop.shifting.time=0.1",
        "--holdout-seeds", "0", "--engine", "direct"]


def _stored(url: str, law: str = "uptac") -> list:
    """The trials of ``law``'s study in the tuner's storage (none before the tuner made it)."""
    import optuna

    from ulpes_experiments import tune

    if "://" not in url and not os.path.exists(url):
        return []
    try:
        return optuna.load_study(study_name=tune.study_name(law),
                                 storage=tune.open_storage(url)).trials
    except KeyError:
        return []


def _reap(pids, timeout: float = 10.0) -> None:
    """Kill what is left of the processes a killed study had started (Ray's follow their driver,
    some only after many seconds) and wait until they are gone."""
    for p in pids:
        if _alive(p):
            try:
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.1)
    assert not any(_alive(p) for p in pids)


def _asked_batch(trials, told: int, batch: int = 2) -> bool:
    """At least ``told`` trials told and a whole batch asked, its points stored (its runs run)."""
    running = [t for t in trials if t.state.name == "RUNNING"]
    return (sum(t.state.name == "COMPLETE" for t in trials) >= told and len(running) == batch
            and all(len(t.params) == 3 for t in running))


def test_a_killed_study_is_resumed_from_optunas_storage(tmp_path, processes):
    """SIGKILL while a batch runs, once 2 trials are told: --resume keeps the told trials, runs
    the RUNNING ones again with their points (one killed before its point was stored whole:
    FAIL), finishes to --trials and writes the report from the storage; a resume with another
    configuration is refused."""
    out = tmp_path / "tune"
    log = str(out / "optuna.log")
    env = dict(os.environ)
    env.pop("RAY_ADDRESS", None)
    study = processes.start(TUNE + TINY + ["--trials", "8", "--out", str(out)], env)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and study.poll() is None and not _asked_batch(
            _stored(log), told=2):
        time.sleep(0.05)
    seen = _descendants(study.pid)
    os.kill(study.pid, signal.SIGKILL)
    study.wait(timeout=10)
    _reap(seen)
    trials = _stored(log)
    told = {t.number: (t.params, t.value) for t in trials if t.state.name == "COMPLETE"}
    assert 2 <= len(told) < 8, study.stdout.read()
    running = {t.number: t.params for t in trials if t.state.name == "RUNNING"}
    assert running, "killed between two batches"  # the poll saw a batch running
    # the kill can still land after the batch, in the next ask (a few ms): that trial fails
    lost = {n for n, params in running.items() if len(params) < 3}

    code, text = _study("tune.py", *TINY, "--trials", "8", "--out", out, "--resume")
    assert code == 0, text
    assert "resumed from" in text and "tune uptac: 8/8 trials" in text
    after = _stored(log)
    assert [t.number for t in after] == list(range(8 + len(lost)))
    assert {t.number for t in after if t.state.name == "FAIL"} == lost
    ok = [t for t in after if t.state.name == "COMPLETE"]
    assert len(ok) == 8 and all(after[n].params == p for n, p in running.items() if n not in lost)
    assert {n: (after[n].params, after[n].value) for n in told} == told
    res = json.loads((out / "results.json").read_text())
    assert res["status"] == "finished" and res["storage"]["studies"] == {"uptac": "tune-uptac"}
    assert [(t["number"], t["params"], t["score"]) for t in res["trials"]] == [
        (t.number, t.params, t.value) for t in ok]
    assert [t["paper"] for t in res["trials"]] == [True] + [False] * 7
    assert all(t.user_attrs["per_seed"][0]["run_folder"] == f"runs/uptac/trial{t.number:03d}/seed0"
               for t in ok)
    md = (out / "results.md").read_text()
    assert "## Tuned gains" in md and "## Every trial" in md and "optuna-dashboard " in md
    assert md.count("\n| UPTAC | ") == 1 + 8  # the tuned gains' row, one per trial
    code, text = _study("tune.py", *TINY, "--trials", "8", "--duration", "0.3", "--out", out,
                        "--resume")
    assert code == 2 and "cannot resume" in text and "duration" in text, text


def test_a_study_in_sqlite_and_a_second_one_refused(tmp_path):
    url = f"sqlite:///{tmp_path / 'studies.db'}"
    code, text = _study("tune.py", *TINY, "--trials", "2", "--storage", url, "--out",
                        tmp_path / "a")
    assert code == 0, text
    trials = _stored(url)
    assert [(t.number, t.state.name) for t in trials] == [(0, "COMPLETE"), (1, "COMPLETE")]
    assert all(t.user_attrs["status"] == "ok" and t.user_attrs["seeds"] == [0] for t in trials)
    res = json.loads((tmp_path / "a" / "results.json").read_text())
    assert [t["score"] for t in res["trials"]] == [t.value for t in trials]
    assert not (tmp_path / "a" / "optuna.log").exists()
    code, text = _study("tune.py", *TINY, "--trials", "2", "--storage", url, "--out",
                        tmp_path / "b")
    assert code == 2 and "already holds the study tune-uptac" in text, text


def test_a_pruned_study_on_real_runs(tmp_path):
    """--prune on Case 3 (4 seeds, rounds of the 2 slots): the trials it stops are PRUNED in the
    storage with their bound after each round, the others ran every seed, and the report says
    how many runs each law made."""
    out = tmp_path / "prune"
    argv = [a if a != "case1" else "case3" for a in TINY]
    code, text = _study("tune.py", *argv, "--trials", "6", "--seeds", "4", "--prune",
                        "--out", out)
    assert code == 0, text
    res = json.loads((out / "results.json").read_text())
    assert res["config"]["prune"] is True and res["round_seeds"] == 2
    stored = {t.number: t for t in _stored(str(out / "optuna.log"))}
    made = 0
    for t in res["trials"]:
        frozen = stored[t["number"]]
        made += len(t["seeds"])
        assert sorted(frozen.intermediate_values) == list(range(2, len(t["seeds"]) + 1, 2))
        if t.get("stopped"):
            assert frozen.state.name == "PRUNED" and len(t["seeds"]) < 4
            assert t["score"] == frozen.value >= t["stopped"]["best"]
        else:
            assert frozen.state.name == "COMPLETE" and t["seeds"] == [0, 1, 2, 3]
            assert frozen.value == t["score"] == frozen.intermediate_values[4]
    assert any(t.get("stopped") for t in res["trials"]), "nothing pruned: pick another study"
    md = (out / "results.md").read_text()
    assert f"Runs made: UPTAC {made} of 24" in md
