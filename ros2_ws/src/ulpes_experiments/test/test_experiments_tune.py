"""The tuner's pure parts (no ROS, no runs): the search space from the laws' declarations, the
objective on fixed summaries (failed and diverged runs too), trial records, the overlay and
run_sim's check of it, the resume bookkeeping, a study in Optuna's storage stopped and resumed
(its runs faked), the set-up checks."""
import io
import json
import math
from pathlib import Path

import pytest

from ulpes_experiments import objective as O
from ulpes_experiments import tune
from ulpes_experiments.runner import TAG

LAWS = ("uptac", "tde_smc", "blf_smc", "ipd")


# ----- search space -----------------------------------------------------------------------------
def test_the_search_space_is_the_laws_declaration():
    from ulpes_control.laws import law_class

    space = tune.search_space("uptac")
    assert [d.key for d in space] == ["uptac.lambda0[0]", "uptac.lambda0[1]", "uptac.eta"]
    assert all(d.log for d in space) and space[0].index == 0 and space[2].index is None
    for law in LAWS:
        params = {t.name for t in law_class(law).TUNABLE}
        assert {d.param for d in tune.search_space(law)} == params
        dists = tune.distributions(tune.search_space(law))
        assert all(dist.log for dist in dists.values())
    with pytest.raises(Exception, match="law"):
        tune.search_space("no_such_law")


def test_gains_and_points_round_trip():
    space = tune.search_space("uptac")
    base = {"uptac.lambda0": [10.0, 10.0], "uptac.eta": 1.0}
    gains = tune.gains_of({"uptac.lambda0[0]": 3.0, "uptac.lambda0[1]": 40.0,
                           "uptac.eta": 0.5}, space, base)
    assert gains == {"uptac.lambda0": [3.0, 40.0], "uptac.eta": 0.5}
    assert base["uptac.lambda0"] == [10.0, 10.0]  # not changed in place
    assert tune.point_of(gains, space) == {"uptac.lambda0[0]": 3.0, "uptac.lambda0[1]": 40.0,
                                           "uptac.eta": 0.5}
    assert tune.inside(tune.point_of(base, space), space)
    assert not tune.inside({"uptac.lambda0[0]": 1e4, "uptac.lambda0[1]": 1.0,
                            "uptac.eta": 1.0}, space)


@pytest.mark.parametrize("scenario", ["case1", "case3"])
def test_the_papers_gains_are_inside_the_search_space(scenario, scenarios_dir):
    """So trial 0 of every law is the paper's gains."""
    args = tune.parser(scenarios_dir.parent).parse_args(["--scenario", scenario, "--trials", "3"])
    ctx = tune.setup(args, scenarios_dir.parent)
    for law in LAWS:
        assert tune.inside(tune.point_of(ctx.paper[law], ctx.spaces[law]), ctx.spaces[law])
    assert ctx.paper["uptac"] == {"uptac.lambda0": [10.0, 10.0], "uptac.eta": 1.0}
    assert ctx.paper["ipd"] == {"ipd.kp": 4000.0, "ipd.kd": 50.0}


# ----- objective --------------------------------------------------------------------------------
def _summary(status="ok", e=(1e-4, 2e-4), viol=(0, 100), lim=(50, 0), width=(1e-3, 2e-3),
             n=1000, reason=""):
    return {TAG: {"status": status, "reason": reason, "wall_time": 1.0},
            "run_folder": "/r",
            "metrics": {"mean_abs_tracking_error_after_settling": list(e),
                        "funnel_violations_after_settling": list(viol),
                        "max_abs_motor_torque": [5.0, 9.0], "torque_limit": [20.0, 10.0]},
            "analysis": {"steps_after_Td": n, "funnel_width_after_Td": list(width),
                         "limited_steps_after_Td": list(lim), "limited_steps": list(lim)}}


def test_the_objective_of_a_finished_run():
    obj = O.objective("funnel")
    r = obj.run(_summary())
    # E = mean(1e-4/1e-3, 2e-4/2e-3) = 0.1, V = mean(0, 0.1) = 0.05, S = mean(0.05, 0) = 0.025
    assert r["status"] == "ok" and r["terms"]["E"] == pytest.approx(0.1)
    assert r["terms"]["V"] == pytest.approx(0.05) and r["terms"]["S"] == pytest.approx(0.025)
    assert r["score"] == pytest.approx(0.1 + 10 * 0.05 + 0.025)
    assert O.objective("error").run(_summary())["score"] == pytest.approx(0.1)
    # a run far off scores at most the cap, still better than any failure
    far = obj.run(_summary(e=(1.0, 1.0)))
    assert far["score"] == O.SCORE_CAP < O.FAILED_SCORE
    with pytest.raises(ValueError, match="unknown objective"):
        O.objective("nope")


@pytest.mark.parametrize("summary,status", [
    (_summary(status="diverged", reason="state diverged at t = 0.3 s"), "diverged"),
    (_summary(status="failed", reason="inner_loop: boom"), "failed"),
    (_summary(status="timeout"), "timeout"),
    ({TAG: {"status": "ok"}, "metrics": {}, "analysis_error": "OSError: bad bag"}, "failed"),
    (_summary(n=0), "failed"),
    ({"status": "failed: plant: x"}, "failed"),
])
def test_a_run_that_did_not_finish_ok_scores_the_worst(summary, status):
    r = O.objective("funnel").run(summary)
    assert r["score"] == O.FAILED_SCORE and r["status"] == status and r["terms"] is None
    if summary.get("analysis_error"):
        assert "bad bag" in r["reason"]


def test_the_trial_score_over_seeds():
    worst, mean = O.objective("funnel"), O.objective("funnel_mean")
    assert worst.over([0.1, 0.3]) == 0.3 and mean.over([0.1, 0.3]) == pytest.approx(0.2)
    assert worst.over([]) == O.FAILED_SCORE
    rec = tune.trial_record("ipd", 4, {"ipd.kp": 1.0, "ipd.kd": 2.0},
                            {"ipd.kp": 1.0, "ipd.kd": 2.0}, [0, 1],
                            [_summary(), _summary(status="diverged", reason="at t = 1 s")],
                            worst)
    assert rec["status"] == "diverged" and rec["score"] == O.FAILED_SCORE
    assert rec["reason"] == "seed 1: at t = 1 s" and rec["seeds"] == [0, 1]
    assert [p["status"] for p in rec["per_seed"]] == ["ok", "diverged"]
    ok = tune.trial_record("ipd", 5, {"ipd.kp": 1.0}, {"ipd.kp": 1.0}, [0, 1],
                           [_summary(), _summary(e=(2e-4, 4e-4))], worst)
    assert ok["status"] == "ok" and ok["score"] == pytest.approx(0.2 + 0.5 + 0.025)
    json.dumps(rec)  # JSON-safe


# ----- overlay ----------------------------------------------------------------------------------
@pytest.mark.parametrize("law", LAWS)
def test_the_overlay_passes_run_sims_check(law, tmp_path, scenarios_dir):
    from ulpes_bringup.scenario import effective_scenario

    space = tune.search_space(law)
    paper = effective_scenario("case1", scenarios_dir=scenarios_dir).values["inner_loop"]
    point = {d.key: math.sqrt(d.low * d.high) for d in space}  # the middle of each log range
    gains = tune.gains_of(point, space, {d.param: paper[d.param] for d in space})
    path = tune.write_overlay(tmp_path / f"{law}.yaml", law, gains, ["tuned", "run: ..."])
    text = path.read_text()
    assert text.startswith("# tuned\n# run: ...\ninner_loop:\n  ros__parameters:\n")
    assert f"    law: {law}\n" in text
    s = effective_scenario("case1", overlays=[path], scenarios_dir=scenarios_dir)
    inner = s.values["inner_loop"]
    assert inner["law"] == law
    for name, value in gains.items():
        assert inner[name] == pytest.approx(value)
    # what run_sim --params does: the overlay on another scenario, only these parameters change
    s3 = effective_scenario("case3", overlays=[path], scenarios_dir=scenarios_dir)
    assert s3.values["inner_loop"]["funnel.lower_final"] == [0.001, 0.001]


# ----- resume bookkeeping -----------------------------------------------------------------------
def test_resume_refuses_another_study():
    cfg = {"scenario": "case3", "scenario_sha256": "a", "sets": [], "duration": 40.0,
           "seeds": [0, 1], "objective": "funnel", "sampler_seed": 0,
           "composition": "one-process"}
    space = {"ipd": [{"key": "ipd.kp"}]}
    assert tune.resume_problems(cfg, dict(cfg), space, space) == []
    assert tune.resume_problems(cfg, dict(cfg), {}, space) == []  # a new law starts fresh
    other = dict(cfg, seeds=[0, 1, 2], duration=10.0)
    problems = tune.resume_problems(cfg, other, space, space)
    assert len(problems) == 2 and problems[0].startswith("duration")
    assert "search space of ipd" in tune.resume_problems(cfg, cfg, space,
                                                         {"ipd": [{"key": "x"}]})[0]


def test_save_is_atomic(tmp_path):
    path = tmp_path / "results.json"
    tune.save({"a": 1}, path)
    tune.save({"a": 2}, path)
    assert json.loads(path.read_text()) == {"a": 2}
    assert [p.name for p in tmp_path.iterdir()] == ["results.json"]


def test_finished_best_and_merged_trials():
    trials = [{"law": "ipd", "number": 1, "status": "ok", "score": 0.2},
              {"law": "uptac", "number": 0, "status": "ok", "score": 0.01},
              {"law": "ipd", "number": 0, "status": "ok", "score": 0.2},
              {"law": "ipd", "number": 2, "status": "failed", "score": O.FAILED_SCORE}]
    rec = {"trials": trials}
    assert [t["number"] for t in tune.finished_trials(rec, "ipd")] == [0, 1, 2]
    assert tune.best_trial(tune.finished_trials(rec, "ipd"))["number"] == 0  # tie: first
    assert tune.best_trial([trials[3]]) is None
    # a law's trials replaced where they were, the others' order kept
    merged = tune.merge_trials(trials[1:2] + [trials[0]], "ipd", [{"law": "ipd", "number": 5}])
    assert [(t["law"], t["number"]) for t in merged] == [("uptac", 0), ("ipd", 5)]
    assert tune.merge_trials(trials[1:2], "ipd", [trials[0]]) == [trials[1], trials[0]]


def test_the_storage_url_and_the_studies_names(tmp_path):
    assert tune.storage_url(None, tmp_path) == str(tmp_path / "optuna.log")
    assert tune.storage_url("sqlite:///rel.db", tmp_path) == "sqlite:///rel.db"
    assert tune.storage_url("j.log", tmp_path) == str(Path("j.log").resolve())
    assert tune.study_name("uptac") == "tune-uptac"
    with pytest.raises(ValueError, match="--storage nosuchdb://x"):
        tune.open_storage("nosuchdb://x")


@pytest.mark.parametrize("kind", ["journal", "sqlite"])
def test_a_told_trial_is_its_entry_in_the_storage(kind, tmp_path):
    """What results.json says of a trial is in the storage once it is told (a diverged one too:
    COMPLETE with its worst score), and read back from another storage object (a new process)
    it is the same entry."""
    url = (str(tmp_path / "optuna.log") if kind == "journal"
           else f"sqlite:///{tmp_path / 'optuna.db'}")
    space = tune.search_space("ipd")
    dists = tune.distributions(space)
    study = tune.open_study(tune.open_storage(url), "ipd", {"config": {"a": 1}})
    obj = O.objective("funnel")
    recs = []
    for status in ("ok", "diverged"):
        t = tune.ask(study, dists, 0, 2)
        s = _summary(status=status, reason="at t = 1 s" if status != "ok" else "")
        s["run_folder"] = str(tmp_path / "runs" / "ipd" / f"trial{t.number:03d}" / "seed0")
        rec = tune.trial_record("ipd", t.number, t.params, tune.gains_of(t.params, space, {}),
                                [0], [s], obj, paper=t.number == 0, root=tmp_path)
        tune.tell(study, t, rec)
        recs.append(json.loads(json.dumps(rec)))
    assert recs[0]["per_seed"][0]["run_folder"] == "runs/ipd/trial000/seed0"
    again = optuna_study(url, "tune-ipd")
    assert [t.state.name for t in again.trials] == ["COMPLETE", "COMPLETE"]
    assert again.trials[1].value == O.FAILED_SCORE
    assert again.trials[1].user_attrs["status"] == "diverged"
    assert again.trials[0].distributions == dists and again.user_attrs == {"config": {"a": 1}}
    assert tune.stored_trials(again, "ipd") == recs


def optuna_study(url, name):
    import optuna

    return optuna.load_study(study_name=name, storage=tune.open_storage(url))


def _toy_summary(gains, seed=0):
    """A run's summary from its gains (a toy bowl in log space, scaled per seed; kd above 300
    diverges)."""
    err = (1e-4 * (1 + (math.log10(gains["ipd.kp"]) - 3) ** 2
                   + (math.log10(gains["ipd.kd"]) - 1) ** 2)
           * (1 + 0.5 * ((3 * (seed or 0)) % 4)))
    return (_summary(status="diverged", reason="toy") if gains["ipd.kd"] > 300
            else _summary(e=(err, err)))


def _fake_runs(stop=None, calls=None):
    """engine.run_jobs without runs (:func:`_toy_summary`); KeyboardInterrupt at call ``stop``
    (Ctrl-C during that batch, or round). ``calls`` collects each call's job names."""
    calls = [] if calls is None else calls

    def run_jobs(study, jobs, repo, **kw):
        calls.append([job.name for job in jobs])
        if len(calls) == stop:
            raise KeyboardInterrupt
        out = []
        for job in jobs:
            s = _toy_summary(job.spec.overrides["inner_loop"], job.spec.seed)
            s["run_folder"] = str(job.run_dir)
            out.append(s)
        return out
    return run_jobs


def _tune(scenarios_dir, monkeypatch, out, *argv, stop=None, calls=None):
    """tune.py's set-up and one law's study (ipd, batches of 2, the runs faked) into ``out``,
    with a new storage object (as a new process has); a KeyboardInterrupt ends it early. Returns
    the record, the study (read from yet another storage object) and the progress text. With
    ``--prune``, rounds of one seed."""
    repo = scenarios_dir.parent
    args = tune.parser(repo).parse_args(["--laws", "ipd", "--out", str(out), *argv])
    ctx = tune.setup(args, repo)
    ctx.out.mkdir(parents=True, exist_ok=True)
    path = ctx.out / tune.RESULTS
    record = tune.open_record(ctx, args, path)
    tune.check_storage(ctx, args, record)
    ctx.batch, ctx.startup, ctx.stream = 2, 2, io.StringIO()
    ctx.round_seeds = 1
    monkeypatch.setattr(tune.engine, "run_jobs", _fake_runs(stop, calls))
    try:
        tune.tune_law(ctx, "ipd", record, path)
    except KeyboardInterrupt:
        pass
    assert json.loads(path.read_text())["trials"] == json.loads(json.dumps(record["trials"]))
    return record, optuna_study(ctx.storage_url, "tune-ipd"), ctx.stream.getvalue()


def test_a_study_stopped_mid_batch_resumes_to_the_uninterrupted_trials(tmp_path, monkeypatch,
                                                                       scenarios_dir):
    """Stopped while its third batch runs (trials 4 and 5 asked, never told) and resumed from
    the storage: the told trials are kept, 4 and 5 run again, and the study is the one never
    interrupted: the same points, scores and entries, whose runs' folders are relative."""
    whole, wstudy, _ = _tune(scenarios_dir, monkeypatch, tmp_path / "whole", "--trials", "7")
    assert [t.number for t in wstudy.trials] == list(range(7))
    assert whole["trials"][0]["paper"] and whole["trials"][0]["params"] == {"ipd.kp": 4000.0,
                                                                          "ipd.kd": 50.0}
    assert len({json.dumps(t["params"]) for t in whole["trials"]}) == 7
    _, part, _ = _tune(scenarios_dir, monkeypatch, tmp_path / "part", "--trials", "7", stop=3)
    assert [t.state.name for t in part.trials] == ["COMPLETE"] * 4 + ["RUNNING"] * 2
    asked = [t.params for t in part.trials]
    with pytest.raises(ValueError, match="--resume continues it"):
        _tune(scenarios_dir, monkeypatch, tmp_path / "part", "--trials", "7")
    resumed, rstudy, log = _tune(scenarios_dir, monkeypatch, tmp_path / "part", "--trials", "7",
                                 "--resume")
    assert "resumed from" in log and "interrupted trials 4, 5 run again" in log
    assert [t.params for t in rstudy.trials[:6]] == asked
    assert [t.state.name for t in rstudy.trials] == ["COMPLETE"] * 7
    assert resumed["trials"] == whole["trials"]
    assert whole["trials"][5]["per_seed"][0]["run_folder"] == "runs/ipd/trial005/seed0"
    # more trials on resume: the first ones kept, the study goes on
    longer, _, _ = _tune(scenarios_dir, monkeypatch, tmp_path / "whole", "--trials", "9",
                         "--resume")
    assert longer["trials"][:7] == whole["trials"] and len(longer["trials"]) == 9


def test_resuming_marks_a_trial_without_its_point_failed(tmp_path, monkeypatch, scenarios_dir):
    _, study, _ = _tune(scenarios_dir, monkeypatch, tmp_path, "--trials", "3", stop=1)
    study.ask()  # trial 2: asked, stopped before its point was stored
    record, study, log = _tune(scenarios_dir, monkeypatch, tmp_path, "--trials", "3",
                               "--resume")
    assert "trial 2 stopped before its point was stored: marked failed" in log
    assert [(t.number, t.state.name) for t in study.trials] == [
        (0, "COMPLETE"), (1, "COMPLETE"), (2, "FAIL"), (3, "COMPLETE")]
    assert [t["number"] for t in record["trials"]] == [0, 1, 3]


def test_a_recorded_study_without_its_storage_is_added_to_it(tmp_path, monkeypatch,
                                                             scenarios_dir):
    """results.json's trials (a study recorded before the storage, or another --storage) are
    added to the storage as recorded, and the study goes on."""
    whole, _, _ = _tune(scenarios_dir, monkeypatch, tmp_path / "whole", "--trials", "4")
    old = tmp_path / "old"
    old.mkdir()
    rec = json.loads((tmp_path / "whole" / tune.RESULTS).read_text())
    rec["trials"] = rec["trials"][:3]
    tune.save(rec, old / tune.RESULTS)
    record, study, log = _tune(scenarios_dir, monkeypatch, old, "--trials", "4", "--resume")
    assert "3 trials of results.json added to the storage" in log
    assert record["trials"][:3] == whole["trials"][:3] and len(study.trials) == 4


def test_a_storage_holding_another_study_is_refused(tmp_path, monkeypatch, scenarios_dir):
    _tune(scenarios_dir, monkeypatch, tmp_path / "a", "--trials", "2")
    shared = ["--storage", str(tmp_path / "a" / "optuna.log")]
    with pytest.raises(ValueError, match="already holds the study tune-ipd: --resume"):
        _tune(scenarios_dir, monkeypatch, tmp_path / "b", "--trials", "2", *shared)
    with pytest.raises(ValueError, match="cannot use the storage .*tune-ipd: duration"):
        _tune(scenarios_dir, monkeypatch, tmp_path / "b", "--trials", "2", "--duration", "5",
              "--resume", *shared)
    # the same study through another --out: its stored batch size and start-up count
    record, study, _ = _tune(scenarios_dir, monkeypatch, tmp_path / "b", "--trials", "3",
                             "--resume", *shared)
    assert record["batch_size"] == 2 and len(study.trials) == 3
    assert tune.storage_problems({"tune-ipd": {}}, ["ipd"], {}, {"ipd": []}, True) == []


PRUNED = ("--scenario", "case3", "--seeds", "4", "--prune")


def test_a_pruned_trial_could_not_have_been_the_best(tmp_path, monkeypatch, scenarios_dir):
    """--prune: seeds in rounds; a trial stops only when its worst score so far is already not
    below the best told trial's, so on all its seeds it would not have been the best either;
    it is PRUNED in the storage with its lower bound as its last intermediate value, and its
    entry keeps the runs it made."""
    calls: list = []
    record, study, log = _tune(scenarios_dir, monkeypatch, tmp_path, "--trials", "16", *PRUNED,
                               calls=calls)
    obj = O.objective("funnel")
    trials = record["trials"]
    pruned = [t for t in trials if t.get("stopped")]
    assert len(trials) == 16 and pruned and len(pruned) < 16
    assert all(len(c) <= 2 for c in calls)  # a round: one seed of each live trial of the batch
    assert sum(map(len, calls)) == sum(len(t["seeds"]) for t in trials) < 16 * 4
    states = {t.number: t for t in study.trials}
    for t in trials:
        full = obj.over([obj.run(_toy_summary(t["gains"], k))["score"] for k in range(4)])
        if not t.get("stopped"):
            assert t["seeds"] == [0, 1, 2, 3] and t["score"] == pytest.approx(full)
            assert states[t["number"]].state.name == "COMPLETE"
            continue
        st = t["stopped"]
        assert t["status"] in ("pruned", "diverged")
        assert t["seeds"] == sorted(set(t["seeds"])) and set(t["seeds"]) < {0, 1, 2, 3}
        assert len(t["per_seed"]) == len(t["seeds"]) < 4 and st["of"] == 4
        assert t["score"] == st["bound"] == max(p["score"] for p in t["per_seed"]) <= full
        assert st["bound"] >= st["best"] and full >= st["best"]
        best = next(b for b in trials if b["number"] == st["best_trial"])
        assert not best.get("stopped") and best["number"] < t["number"]
        frozen = states[t["number"]]
        assert frozen.state.name == "PRUNED" and frozen.value == t["score"]
        assert frozen.intermediate_values[len(t["seeds"])] == t["score"]
    # the toy's worst seed is 1 (then 2, 3, 0): once a trial has run every seed, it goes first
    assert all(1 in t["seeds"] for t in pruned)
    assert tune.best_trial(trials)["score"] == min(
        t["score"] for t in trials if not t.get("stopped") and t["status"] == "ok")
    # a stopped trial whose run diverged counts as failed, as without --prune
    n = sum(t["status"] == "pruned" for t in trials)
    assert f"{n} pruned, {len(trials) - n - sum(t['status'] == 'ok' for t in trials)} failed" \
        in log.splitlines()[-1]


def test_a_pruned_study_stopped_mid_round_resumes_to_the_uninterrupted_one(
        tmp_path, monkeypatch, scenarios_dir):
    whole, wstudy, _ = _tune(scenarios_dir, monkeypatch, tmp_path / "whole", "--trials", "10",
                             *PRUNED)
    for stop in (9, 14):
        part = tmp_path / f"part{stop}"
        _tune(scenarios_dir, monkeypatch, part, "--trials", "10", *PRUNED, stop=stop)
        resumed, rstudy, _ = _tune(scenarios_dir, monkeypatch, part, "--trials", "10", *PRUNED,
                                   "--resume")
        assert resumed["trials"] == whole["trials"]
        assert ([(t.state, t.intermediate_values) for t in rstudy.trials]
                == [(t.state, t.intermediate_values) for t in wstudy.trials])
    # a study made without --prune does not resume with it
    _tune(scenarios_dir, monkeypatch, tmp_path / "plain", "--trials", "2", *PRUNED[:4])
    with pytest.raises(ValueError, match="prune"):
        _tune(scenarios_dir, monkeypatch, tmp_path / "plain", "--trials", "3", *PRUNED,
              "--resume")


def test_a_pruned_trial_in_results_json_is_added_to_the_storage_as_pruned(
        tmp_path, monkeypatch, scenarios_dir):
    whole, wstudy, _ = _tune(scenarios_dir, monkeypatch, tmp_path / "whole", "--trials", "10",
                             *PRUNED)
    old = tmp_path / "old"
    old.mkdir()
    tune.save(json.loads((tmp_path / "whole" / tune.RESULTS).read_text()), old / tune.RESULTS)
    record, study, log = _tune(scenarios_dir, monkeypatch, old, "--trials", "10", *PRUNED,
                               "--resume")
    assert "10 trials of results.json added" in log and record["trials"] == whole["trials"]
    assert [(t.state, t.value) for t in study.trials] == [(t.state, t.value)
                                                           for t in wstudy.trials]


def test_the_lower_bound_of_a_trials_score():
    for name in ("funnel", "funnel_mean", "error"):
        obj = O.objective(name)
        full = [0.4, 2.0, 0.1, 1.0]
        for k in range(1, 4):
            assert obj.lower_bound(full[:k], 4) <= obj.over(full)
        assert obj.lower_bound(full, 4) == obj.over(full)
    assert O.objective("funnel").lower_bound([0.4, 2.0], 4) == 2.0
    assert O.objective("funnel_mean").lower_bound([0.4, 2.0], 4) == pytest.approx(0.6)
    with pytest.raises(ValueError):
        O.objective("funnel").lower_bound([], 4)
    assert tune.seed_rounds(range(5), 2) == [[0, 1], [2, 3], [4]]
    # worst first: by mean rank over the trials that ran every seed (ties in seed order)
    told = [{"per_seed": [{"seed": k, "score": s} for k, s in enumerate(scores)]}
            for scores in ([1.0, 3.0, 2.0, 0.5], [1.0, 2.0, 4.0, 0.1], [9.0])]
    assert tune.seed_order([0, 1, 2, 3], told) == [1, 2, 0, 3]
    assert tune.seed_order([0, 1, 2, 3], told[2:]) == [0, 1, 2, 3]
    assert tune.seed_rounds(range(3), 0) == [[0, 1, 2]]


def test_the_progress_line():
    stream = io.StringIO()
    p = tune.TrialProgress("uptac", 4, stream, now=lambda: 10.0)
    p.t0 = 0.0
    p.trial({"number": 0, "status": "ok", "score": 0.5, "reason": ""}, resumed=True, show=False)
    p.trial({"number": 1, "status": "diverged", "score": O.FAILED_SCORE, "reason": "x"})
    p.trial({"number": 2, "status": "ok", "score": 0.25, "reason": ""})
    line = stream.getvalue().strip().splitlines()[-1]
    assert line.startswith("tune uptac: 3/4 trials (1 resumed), 1 failed, best 0.25 (trial 2), "
                           "10 s, ETA 5 s")


# ----- set-up -----------------------------------------------------------------------------------
def _ctx(scenarios_dir, *argv):
    repo = scenarios_dir.parent
    return tune.setup(tune.parser(repo).parse_args(list(argv)), repo)


def test_the_seeds_follow_the_scenarios_random_draws(scenarios_dir):
    c3 = _ctx(scenarios_dir, "--scenario", "case3", "--seeds", "3", "--duration", "2")
    assert c3.random_draws and c3.seeds == [0, 1, 2] and c3.duration == 2.0
    assert c3.holdout_seeds == list(range(1000, 1008)) and c3.holdout_duration == 40.0
    c1 = _ctx(scenarios_dir, "--scenario", "case1", "--seeds", "3", "--holdout-seeds", "4")
    assert not c1.random_draws and c1.seeds == [0] and c1.holdout_seeds == [1000]
    assert c1.composition == "one-process"
    none = _ctx(scenarios_dir, "--holdout-seeds", "0")
    assert none.holdout_seeds == []
    spec = c3.spec("ipd", {"ipd.kp": 7.0, "ipd.kd": 8.0}, 1001, 40.0)
    assert spec.overrides == {"inner_loop": {"ipd.kp": 7.0, "ipd.kd": 8.0}}
    assert spec.seed == 1001 and spec.law == "ipd" and spec.composition == "one-process"


@pytest.mark.parametrize("argv,message", [
    (["--set", "inner_loop.ipd.kp=5"], "a gain the study tunes"),
    (["--set", "inner_loop.law=ipd"], "the study sets inner_loop.law"),
    (["--set", "plant.seed=3"], "the study sets plant.seed"),
    (["--set", "plant.exo.armature=[-1,1]"], "the parameters are refused"),
    (["--duration", "0.5"], "must exceed the funnel's T_d"),
    (["--holdout-duration", "0.2"], "must exceed the funnel's T_d"),
    (["--scenario", "case3", "--holdout-first-seed", "1"], "overlap the tuning seeds"),
    (["--laws", "uptac,nolaw"], "'nolaw' is invalid"),
    (["--trials", "0"], "at least 1"),
])
def test_a_command_that_cannot_make_a_study_is_refused(argv, message, scenarios_dir):
    with pytest.raises(ValueError, match=message):
        _ctx(scenarios_dir, *argv)


def test_a_set_reaches_every_run(scenarios_dir):
    c = _ctx(scenarios_dir, "--set", "plant.physics.max_joint_speed=0.001")
    spec = c.spec("uptac", c.paper["uptac"], 0, 1.0)
    assert spec.overrides["plant"] == {"physics.max_joint_speed": 0.001}
    assert spec.overrides["inner_loop"] == {"uptac.lambda0": [10.0, 10.0], "uptac.eta": 1.0}


def test_an_existing_study_needs_resume(tmp_path, scenarios_dir):
    out = tmp_path / "t"
    c = _ctx(scenarios_dir, "--out", str(out))
    args = tune.parser(scenarios_dir.parent).parse_args(["--out", str(out)])
    out.mkdir()
    rec = tune.open_record(c, args, out / tune.RESULTS)
    assert rec["trials"] == [] and set(rec["spaces"]) == set(LAWS)
    tune.save(rec, out / tune.RESULTS)
    with pytest.raises(ValueError, match="--resume continues it"):
        tune.open_record(c, args, out / tune.RESULTS)
    resumed = tune.parser(scenarios_dir.parent).parse_args(["--out", str(out), "--resume"])
    assert tune.open_record(c, resumed, out / tune.RESULTS)["config"] == rec["config"]
    c2 = _ctx(scenarios_dir, "--out", str(out), "--duration", "5")
    with pytest.raises(ValueError, match="cannot resume.*duration"):
        tune.open_record(c2, resumed, out / tune.RESULTS)
    assert Path(out / tune.RESULTS).is_file()


def test_the_heldout_summary_has_the_inputs_smoothness_per_joint():
    obj = O.objective("funnel")
    rows = []
    for seed, dtau in ((1000, [0.01, 0.004]), (1001, [0.03, 0.002])):
        s = _summary()
        s["metrics"]["mean_abs_motor_torque_step_after_settling"] = dtau
        rows.append(tune.heldout_row(s, obj, law="uptac", variant="tuned", seed=seed))
    gains = {"uptac": {"paper": {}, "tuned": {}}}
    held = tune.heldout_summary(rows, obj, [1000, 1001], 40.0, gains)
    m = held["laws"]["uptac"]["tuned"]["metrics"]
    assert m["mean_abs_dtau_m_after_Td[0]"] == {"n": 2, "median": 0.02, "min": 0.01, "max": 0.03}
    assert m["mean_abs_dtau_m_after_Td[1]"]["median"] == pytest.approx(0.003)
