"""The studies' --engine: a direct run through the one runner (in this process: run folder, bag,
summary, our record of it), the engine outside the reuse key, and which engine may reuse whose
run folder (no ROS graph is started)."""
import argparse
import dataclasses
import json

import pytest

from ulpes_experiments import engine, grid
from ulpes_experiments.runner import TAG, RunSpec, reusable, run_graph
from ulpes_experiments.variants import load_scenario


@pytest.fixture
def spec(scenarios_dir):
    return RunSpec(load_scenario("case1", scenarios_dir), "uptac", 0.2, 3, {}, None, "case1",
                   engine="direct")


def test_the_engine_is_not_part_of_the_reuse_key(spec):
    assert dataclasses.replace(spec, engine="graph").key() == spec.key()
    assert "engine" not in spec.key_fields()


def test_a_direct_run_through_the_runner(spec, tmp_path, scenarios_dir):
    repo = scenarios_dir.parent
    summary = run_graph(spec, tmp_path / "run", repo, analyse=grid.run_analysis)
    exp = summary[TAG]
    assert (exp["status"], exp["engine"], exp["attempts"]) == ("ok", "direct", 1), \
        (tmp_path / "run" / "run_sim.out").read_text()
    assert exp["recording_complete"] and exp["key"] == spec.key()
    assert summary["metrics"]["inner_loop_steps"] == 201
    # no bag: the metrics and the analysis from the run's columns in memory, kept for a reuse
    assert not (tmp_path / "run" / "bag").exists()
    stored = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert stored[TAG]["engine"] == "direct"
    assert stored["analysis"] == summary["analysis"] and "limited_steps" in summary["analysis"]
    # the same run keeping its bag: the same metrics, and the bag's analysis is the same
    kept = run_graph(dataclasses.replace(spec, record=True), tmp_path / "kept", repo)
    assert (tmp_path / "kept" / "bag" / "metadata.yaml").is_file()
    assert kept["metrics"] == summary["metrics"]
    assert grid.run_analysis(kept) == summary["analysis"]
    # a direct run reuses it; the graph never reuses a direct run (it is what the direct
    # engine is checked against); a run that is to keep its bag reuses only one that has it
    assert reusable(tmp_path / "run", spec.key(), "direct") is not None
    assert reusable(tmp_path / "run", spec.key(), "graph") is None
    assert reusable(tmp_path / "run", spec.key(), "direct", record=True) is None
    assert reusable(tmp_path / "kept", spec.key(), "direct", record=True) is not None
    again = run_graph(spec, tmp_path / "run", repo, reuse=True)
    assert again[TAG]["reused"] is True and again["analysis"] == summary["analysis"]


def test_a_graph_run_may_be_reused_by_a_direct_one(spec, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "summary.json").write_text(json.dumps({TAG: {
        "key": spec.key(), "status": "ok", "recording_complete": True}}))  # before --engine
    assert reusable(run, spec.key(), "direct") is not None
    assert reusable(run, spec.key(), "graph") is not None


def test_a_refused_direct_run_is_a_failed_result(spec, tmp_path, scenarios_dir):
    realtime = dataclasses.replace(spec, overrides={"plant": {"mode": "realtime"}})
    summary = run_graph(realtime, tmp_path / "run", scenarios_dir.parent)
    assert summary[TAG]["status"] == "failed"
    assert "plant.mode is realtime" in summary[TAG]["reason"]


def test_engine_option_and_what_it_does_to_the_jobs(spec, tmp_path):
    ap = argparse.ArgumentParser()
    engine.add_arguments(ap)
    assert ap.parse_args([]).engine == engine.DEFAULT_ENGINE
    assert ap.parse_args(["--engine", "direct"]).engine == "direct"
    searching = argparse.ArgumentParser()
    engine.add_arguments(searching, engine="direct")
    assert searching.parse_args([]).engine == "direct"
    with pytest.raises(SystemExit):
        ap.parse_args(["--engine", "fast"])
    job = engine.Job("a", dataclasses.replace(spec, engine="graph"), tmp_path)
    assert engine.with_engine(job, "direct").spec.engine == "direct"
    assert engine.with_engine(job, "direct").spec.key() == job.spec.key()
    with pytest.raises(ValueError, match="engine 'fast'"):
        engine.with_engine(job, "fast")


def test_a_cross_check_picks_ok_runs_spread_over_the_study_for_the_other_engine(spec, tmp_path):
    jobs = [engine.Job(f"r{i}", dataclasses.replace(spec, seed=i), tmp_path / f"r{i}")
            for i in range(7)]
    summaries = [{TAG: {"status": "diverged" if i == 6 else "ok"}, "metrics": {"m": i}}
                 for i in range(7)]
    picked, checks = engine.cross_check_jobs(jobs, summaries, 3)
    assert picked == [0, 2, 5]  # the ok ones 0..5, first, middle, last
    assert [c.spec.engine for c in checks] == ["graph"] * 3
    assert [c.run_dir.name for c in checks] == ["r0-graph", "r2-graph", "r5-graph"]
    assert all(c.spec.key() == jobs[i].spec.key() for c, i in zip(checks, picked, strict=True))
    same = [{TAG: {"status": "ok"}, "metrics": {"m": i}} for i in picked]
    result = engine.cross_check_result(jobs, summaries, picked, same)
    assert (result["engine"], result["runs"], result["equal"], result["unequal"]) == \
        ("graph", 3, 3, [])
    assert "equal the direct engine's bit for bit in 3 of 3." in engine.cross_check_line(result)
    other = [dict(same[0]), {TAG: {"status": "ok"}, "metrics": {"m": -1}}, dict(same[2])]
    result = engine.cross_check_result(jobs, summaries, picked, other)
    assert result["equal"] == 2 and result["unequal"] == ["r2"]
    assert "in 2 of 3 (not: r2)." in engine.cross_check_line(result)
    assert engine.cross_check_jobs(jobs, summaries, 0) == ([], [])


def test_the_shares_after_t_d_are_over_the_steps_they_count(spec, tmp_path, scenarios_dir):
    """The violation and limit counts after T_d are over the inner loop's steps (it answers the
    final state too): so is ``steps_after_Td``, and no share exceeds 1."""
    from ulpes_experiments import objective

    short = dataclasses.replace(spec, overrides={"inner_loop": {"funnel.predefined_time": 0.1,
                                                              "shifting.time": 0.1}})
    summary = run_graph(short, tmp_path / "run", scenarios_dir.parent, analyse=grid.run_analysis)
    a = summary["analysis"]
    assert a["steps_after_Td"] == 101  # t = 0.1 ... 0.2 s, both ends
    assert max(a["limited_steps_after_Td"]) <= a["steps_after_Td"]
    assert max(summary["metrics"]["funnel_violations_after_settling"]) <= a["steps_after_Td"]
    t, _ = objective.terms(summary)
    assert max(t["violation_share"] + t["limit_share"]) <= 1.0
