"""The run spec and its reuse key, outcome classification, recording completeness, reuse (pure:
no process is started)."""
import dataclasses
import json
import sys

import pytest

from ulpes_experiments import runner
from ulpes_experiments.runner import RunSpec, classify, recording_complete, reusable
from ulpes_experiments.variants import load_scenario, scenario_variant


@pytest.fixture
def spec(scenarios_dir):
    return RunSpec(load_scenario("case1", scenarios_dir), "uptac", 2.0, 3,
                   {"inner_loop": {"alpha": 2.0}}, None, "case1")


def test_reuse_key_changes_with_every_parameter_of_the_run(spec):
    variants = {
        "scenario": dataclasses.replace(spec, scenario=scenario_variant(
            spec.scenario, {"plant": {"strap.damping": [21.0, 20.0]}})),
        "law": dataclasses.replace(spec, law="tde_smc"),
        "duration": dataclasses.replace(spec, duration=2.5),
        "seed": dataclasses.replace(spec, seed=4),
        "no seed": dataclasses.replace(spec, seed=None),
        "overrides": dataclasses.replace(spec, overrides={"inner_loop": {"alpha": 1.0}}),
        "composition": dataclasses.replace(spec, composition="one-process"),
    }
    keys = {name: s.key() for name, s in variants.items()}
    assert spec.key() not in keys.values()
    assert len(set(keys.values())) == len(keys)
    # the label is not a parameter; equal values of another type are the same run
    assert dataclasses.replace(spec, scenario_name="other").key() == spec.key()
    assert dataclasses.replace(spec, duration=2).key() == spec.key()
    assert dataclasses.replace(spec, overrides={"inner_loop": {"alpha": 2}}).key() != spec.key()


def test_argv_passes_composition_only_when_given(spec, tmp_path):
    argv = spec.argv(tmp_path / "s.yaml", tmp_path / "run", tmp_path)
    assert argv[0] == sys.executable and argv[1].endswith("scripts/run_sim.py")
    assert "--composition" not in argv
    assert argv[argv.index("--seed") + 1] == "3" and "--quiet" in argv and "--no-plots" in argv
    argv = dataclasses.replace(spec, composition="per-node", seed=None).argv(
        tmp_path / "s.yaml", tmp_path / "run", tmp_path)
    assert argv[argv.index("--composition") + 1] == "per-node" and "--seed" not in argv


@pytest.mark.parametrize("code, summary, plant_log, output, expected", [
    (0, {"status": "ok"}, "", "", ("ok", "")),
    ("timeout", {}, "", "", ("timeout", None)),
    (130, {"status": "interrupted"}, "", "", ("interrupted", "interrupted")),
    (1, {"status": "failed"}, "[ERROR] [1.0] [plant]: plant diverged at step 840 (|θ| > 100)",
     "", ("diverged", "plant diverged at step 840 (|θ| > 100)")),
    (1, {"status": "diverged"}, "", "", ("diverged", "plant diverged")),  # the newer status
    (3, {"status": "diverged", "diverged": "plant diverged at t = 0.2 s sim: ..."}, "", "",
     ("diverged", "plant diverged at t = 0.2 s sim: ...")),  # one-process: no plant.log
    (1, {"status": "failed: inner_loop: exited with status 1 during the run"}, "", "",
     ("failed", "inner_loop: exited with status 1 during the run")),
    (1, {"status": "failed"}, "", "run_sim: scenario x\nrun_sim: node 'outer_loop' exited "
     "with status -9 during the run. Its last log lines (l):\n    boom\n",
     ("failed", "node 'outer_loop' exited with status -9 during the run")),
    (1, {}, "", "run_sim: no free ROS_DOMAIN_ID in 12-12: every one is held\n",
     ("failed", "no free ROS_DOMAIN_ID in 12-12: every one is held")),
    (-11, {}, "", "", ("failed", "run_sim exited with status -11")),
    (2, {}, "", "usage: run_sim.py [-h]\nrun_sim.py: error: argument --law: invalid choice: 'x'",
     ("failed", "argument --law: invalid choice: 'x'")),
    (2, {}, "", "pybullet build time: x\nrun_sim: 1 error in the parameters; nothing was "
     "started:\n  --law x: inner_loop: parameter 'law' = 'x' is invalid: allowed one of: ipd\n",
     ("failed", "1 error in the parameters; nothing was started; --law x: inner_loop: parameter "
      "'law' = 'x' is invalid: allowed one of: ipd")),
    (5, {"status": "incomplete: /clock: 2345 of 10000 steps"}, "", "",
     ("incomplete", "/clock: 2345 of 10000 steps")),  # a recorder killed: not a result
    (0, {"status": "ok"}, "", "", ("ok", "")),
])
def test_classify_old_and_new_statuses(code, summary, plant_log, output, expected):
    status, reason = classify(code, summary, plant_log, output)
    assert status == expected[0] and status in runner.STATUSES
    if expected[1] is not None:
        assert reason == expected[1]
    else:
        assert reason


def _summary(status="ok", n=2000, missing=0):
    topics = runner.PER_STEP_TOPICS
    return {"status": status, "metrics": {"message_counts": {t: n for t in topics},
                                          "missing_steps": {t: missing for t in topics}}}


def test_recording_complete():
    assert recording_complete(_summary(), 2.0)
    assert not recording_complete(_summary(n=1990), 2.0)        # the start of a topic missed
    assert not recording_complete(_summary(missing=3), 2.0)     # a gap
    assert not recording_complete({"status": "ok"}, 2.0)
    s = _summary("failed", n=840)
    s["metrics"]["message_counts"][runner.PER_STEP_TOPICS[0]] = 839
    assert recording_complete(s, 2.0)  # a run that stopped early: equal counts are complete


def test_reusable_only_with_the_same_key_and_a_final_status(tmp_path, spec):
    def write(**exp):
        s = _summary()
        s[runner.TAG] = dict(key=spec.key(), status="ok", recording_complete=True, **exp)
        (tmp_path / "summary.json").write_text(json.dumps(s))

    assert reusable(tmp_path, spec.key()) is None  # nothing there
    write()
    old = reusable(tmp_path, spec.key())
    assert old is not None and old[runner.TAG]["reused"] is True
    assert reusable(tmp_path, dataclasses.replace(spec, seed=9).key()) is None
    for bad in ({"status": "timeout"}, {"status": "interrupted"},
                {"recording_complete": False}):
        s = json.loads((tmp_path / "summary.json").read_text())
        s[runner.TAG].update(bad)
        (tmp_path / "summary.json").write_text(json.dumps(s))
        assert reusable(tmp_path, spec.key()) is None
        write()
    (tmp_path / "summary.json").write_text("{not json")
    assert reusable(tmp_path, spec.key()) is None
