"""Scenario overlays, --set, pre-start validation and run_sim's command line (no processes)."""
import json
import time
from pathlib import Path

import pytest
import yaml

from ulpes_bringup import run, validate
from ulpes_bringup.nodes import NODE_ORDER, qualify_overrides
from ulpes_bringup.scenario import ScenarioError, effective_scenario, parse_set

REPO = Path(__file__).resolve().parents[4]
SCENARIOS = REPO / "scenarios"


def _write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def _errors(*args, **kw):
    with pytest.raises(ScenarioError) as err:
        effective_scenario(*args, scenarios_dir=SCENARIOS, **kw)
    return err.value.errors


# ----- failure 1: a partial file keeps run_sim's settings for every section --------------------
def test_a_partial_file_is_completed_and_keeps_run_sims_own_settings(tmp_path):
    part = _write(tmp_path, "plant_only.yaml",
                  "plant:\n  ros__parameters:\n    exo.armature: [0.5, 0.5]\n")
    args = run.parse_args(["--scenario", str(part), "--duration", "2"])
    s = run.build_scenario(args, REPO)
    out = tmp_path / "run"
    run.apply_run_settings(s.values, args, out, s.name)
    rec = s.values["recorder"]
    assert rec["bag.output_dir"] == str(out / "bag")      # inside the run folder, never the cwd
    assert rec["run.scenario_file"] == str(out / "params.yaml")
    assert s.values["inner_loop"]["startup.wait_for_publishers"] == [
        "/ulpes/outer/assist_reference"]
    assert s.values["plant"]["exo.armature"] == [0.5, 0.5]
    assert s.values["plant"]["duration"] == 2.0
    # complete: every declared parameter of every node, defaults where nothing was set
    for node in NODE_ORDER:
        specs, _ = validate.node_schema(node, s.values[node])
        missing = [sp.name for sp in specs if sp.name not in s.values[node]]
        assert not missing, (node, missing)
    assert s.values["inner_loop"]["law"] == "uptac"
    assert s.values["inner_loop"]["tde.alpha"] == 1.0
    # what run_sim writes is a ROS 2 parameter file with every section
    doc = yaml.safe_load(s.dump())
    assert set(doc) == {"/**", *NODE_ORDER}
    assert all(set(sec) == {"ros__parameters"} for sec in doc.values())


def test_a_partial_graph_waits_only_for_publishers_that_will_exist(tmp_path):
    """ulpes_testing's live graph: the plant and the recorder, driven by a user's controller
    (it publishes the torque command); no outer loop, so nobody waits for its reference."""
    args = run.parse_args(["--duration", "1"])
    s = run.build_scenario(args, REPO)
    default_ready = list(s.values["recorder"]["ready.wait_for_topics"])
    run.apply_run_settings(s.values, args, tmp_path, s.name, nodes=["plant", "recorder"],
                           wait_for=["/ulpes/exo/torque_command"])
    assert s.values["plant"]["startup.wait_for_publishers"] == [
        "/ulpes/exo/torque_command", "/ulpes/recorder/ready"]
    ready = s.values["recorder"]["ready.wait_for_topics"]
    assert set(ready) == {"/clock", "/ulpes/exo/joint_states", "/ulpes/patient/joint_states",
                          "/ulpes/plant/interaction", "/diagnostics", "/robot_description",
                          "/tf_static", "/tf", "/ulpes/visualization/markers",
                          "/ulpes/exo/torque_command"}
    assert ready == [t for t in default_ready if t in ready]  # the recorder's own order
    # without a recorder nothing waits for its ready topic; the inner loop alone waits for none
    s = run.build_scenario(args, REPO)
    run.apply_run_settings(s.values, args, tmp_path, s.name, nodes=["inner_loop", "plant"])
    assert s.values["plant"]["startup.wait_for_publishers"] == ["/ulpes/exo/torque_command"]
    assert s.values["inner_loop"]["startup.wait_for_publishers"] == []
    # the whole graph (run_sim): what it always was
    s = run.build_scenario(args, REPO)
    run.apply_run_settings(s.values, args, tmp_path, s.name)
    assert s.values["plant"]["startup.wait_for_publishers"] == [
        "/ulpes/exo/torque_command", "/ulpes/outer/assist_reference", "/ulpes/recorder/ready"]
    assert s.values["recorder"]["ready.wait_for_topics"] == default_ready


def test_run_status_and_exit_codes():
    assert run.run_status(None, None, False) == "ok"
    assert run.run_status(None, "diverged: |θ̇| > 0.3", False) == "diverged"
    assert run.run_status(("inner_loop", "exited: killed"), None, False) == \
        "failed: inner_loop: exited: killed"
    assert run.run_status(("inner_loop", "x"), "d", True) == "interrupted"
    assert run.run_status(None, None, False, gaps=["/clock: 10 of 20 steps"]) == \
        "incomplete: /clock: 10 of 20 steps"
    assert run.run_status(None, "d", False, gaps=["/clock: 1 of 20 steps"]) == "diverged"
    assert run.EXIT_STATUS == {"ok": 0, "failed": 1, "diverged": 3, "incomplete": 5,
                               "interrupted": 130}


def test_a_partial_file_with_a_bad_value_is_refused_naming_it(tmp_path):
    part = _write(tmp_path, "plant_only.yaml",
                  "plant:\n  ros__parameters:\n    exo.length: [-0.3, 0.28]\n")
    errors = _errors(str(part))
    assert len(errors) == 1
    assert errors[0].startswith(f"{part}:3: plant: parameter 'exo.length' = [-0.3, 0.28]")
    assert "(0, 5] m" in errors[0]
    inner = _write(tmp_path, "inner_only.yaml",
                   "inner_loop:\n  ros__parameters:\n    law: pid_magic\n")
    (msg,) = _errors(str(inner))
    assert "inner_loop: parameter 'law' = 'pid_magic'" in msg and "uptac" in msg


# ----- overlays and --set -------------------------------------------------------------------
def test_overlays_later_wins_and_set_is_applied_last(tmp_path):
    a = _write(tmp_path, "a.yaml", "plant:\n  ros__parameters:\n    exo.armature: [0.5, 0.5]\n"
               "    seed: 3\n")
    b = _write(tmp_path, "b.yaml", "plant:\n  ros__parameters:\n    exo.armature: [0.7, 0.7]\n")
    s = effective_scenario("case3", overlays=[a, b], sets=["plant.seed=9"],
                           scenarios_dir=SCENARIOS)
    assert s.values["plant"]["exo.armature"] == [0.7, 0.7]          # b over a
    assert s.values["plant"]["seed"] == 9                            # --set over both
    case3 = yaml.safe_load((SCENARIOS / "case3.yaml").read_text())
    want = case3["plant"]["ros__parameters"]["tremor.amplitude"]
    assert s.values["plant"]["tremor.amplitude"] == [float(v) for v in want]  # the scenario's
    assert s.origin[("plant", "exo.armature")] == f"{b}:3"
    assert s.origin[("plant", "seed")] == "--set plant.seed=9"
    # a study's variant, built the same way, from dicts
    v = effective_scenario("case1", overlays=[{"inner_loop": {"tde.alpha": 0.5}}],
                           sets=[("plant", "exo.armature", [2.0, 2.0])], scenarios_dir=SCENARIOS)
    assert v.values["inner_loop"]["tde.alpha"] == 0.5
    assert v.values["plant"]["exo.armature"] == [2.0, 2.0]


def test_run_sim_options_sit_between_the_files_and_set(tmp_path):
    args = run.parse_args(["--law", "ipd", "--duration", "5", "--set", "inner_loop.law=tde_smc",
                           "--set", "plant.duration=1"])
    s = run.build_scenario(args, REPO)
    assert s.values["inner_loop"]["law"] == "tde_smc"   # --set is the last word
    assert s.values["plant"]["duration"] == 1.0
    s = run.build_scenario(run.parse_args(["--law", "ipd"]), REPO)
    assert s.values["inner_loop"]["law"] == "ipd"       # over the scenario's uptac


@pytest.mark.parametrize("text,expected", [
    ("plant.exo.armature=[0.5,0.5]", ("plant", "exo.armature", [0.5, 0.5])),
    ("plant.seed=7", ("plant", "seed", 7)),
    ("plant.gui=true", ("plant", "gui", True)),
    ("inner_loop.law=ipd", ("inner_loop", "law", "ipd")),
    ("plant.physics.dt=1e-3", ("plant", "physics.dt", 1e-3)),
    ("outer_loop.trajectory.name='circle'", ("outer_loop", "trajectory.name", "circle")),
])
def test_set_values_are_yaml_typed(text, expected):
    assert parse_set(text) == expected


@pytest.mark.parametrize("text", ["plant", "plant=3", "exo.armature", "plant.x=[1,"])
def test_malformed_set_is_an_error(text):
    with pytest.raises(ScenarioError) as err:
        parse_set(text)
    assert text in str(err.value)


def test_nested_mappings_are_dotted_names_and_all_nodes_section_applies(tmp_path):
    f = _write(tmp_path, "nested.yaml", "/**:\n  ros__parameters:\n    use_sim_time: true\n"
               "/plant:\n  ros__parameters:\n    exo:\n      armature: [0.25, 0.25]\n")
    s = effective_scenario(str(f), scenarios_dir=SCENARIOS)
    assert s.values["plant"]["exo.armature"] == [0.25, 0.25]
    assert s.values["inner_loop"]["use_sim_time"] is True


# ----- validation: every mistake at once, named -----------------------------------------------
def test_a_partial_file_with_three_mistakes_reports_all_three(tmp_path):
    f = _write(tmp_path, "three.yaml", "plant:\n  ros__parameters:\n"
               "    strap.stifness: [200, 200]\n"      # line 3: misspelt
               "    exo.length: [0.3]\n"               # line 4: wrong length
               "inner_loop:\n  ros__parameters:\n"
               "    alpha: 2.0\n")                     # line 7: an old name
    t0 = time.monotonic()
    errors = _errors(str(f))
    assert time.monotonic() - t0 < 1.0
    assert len(errors) == 3, errors
    text = "\n".join(errors)
    assert f"{f}:3: plant: unknown parameter 'strap.stifness'" in text
    assert "did you mean strap.stiffness" in text
    assert f"{f}:4: plant: parameter 'exo.length' = [0.3]" in text and "2 values" in text
    assert f"{f}:7: inner_loop: unknown parameter 'alpha' (renamed to tde.alpha)" in text


def test_types_ranges_sections_and_all_nodes_keys_are_checked(tmp_path):
    f = _write(tmp_path, "bad.yaml", "plnt:\n  ros__parameters:\n    seed: 1\n"
               "plant:\n  ros__parameters:\n    seed: -1\n    gui: 'yes'\n"
               "    physics.dt: fast\n"
               "/**:\n  ros__parameters:\n    exo.mass: [1.0, 1.0]\n")
    text = "\n".join(_errors(str(f)))
    assert "unknown node section 'plnt'" in text and "did you mean plant?" in text
    assert "parameter 'seed' = -1" in text
    assert "parameter 'gui' = 'yes'" in text and "true or false" in text
    assert "parameter 'physics.dt' = 'fast'" in text
    assert "/**: 'exo.mass' applies to every node, but recorder does not declare it" in text


def test_cross_parameter_checks_run_before_start(tmp_path):
    (msg,) = _errors("case1", sets=["outer_loop.task.k_min=7.0"])
    assert "outer_loop" in msg and "task.k_min" in msg and "less than task.k_max" in msg
    (msg,) = _errors("case1", sets=["plant.initial.endpoint=[0.9, 0.0]"])
    assert "plant" in msg and "initial.endpoint" in msg


def test_broken_yaml_names_file_and_line_without_a_traceback(tmp_path, capsys):
    f = _write(tmp_path, "broken.yaml", "plant:\n  ros__parameters:\n    seed: 1\n"
               "    exo.mass: [1.0, 2.0\n    gui: false\n")
    code = run.main(["--scenario", str(f), "--out", str(tmp_path / "run")], repo=REPO)
    err = capsys.readouterr().err
    assert code == 2
    assert f"{f}:" in err and "invalid YAML" in err and "Traceback" not in err
    line = int(err.split(f"{f}:")[1].split(":")[0])
    assert 4 <= line <= 6
    assert not (tmp_path / "run").exists()  # nothing written, nothing started


def test_run_sim_exits_2_before_starting_anything(tmp_path, capsys):
    f = _write(tmp_path, "typo.yaml", "plant:\n  ros__parameters:\n    strap.stifness: [1, 1]\n")
    t0 = time.monotonic()
    code = run.main(["--scenario", str(f), "--out", str(tmp_path / "run")], repo=REPO)
    assert time.monotonic() - t0 < 2.0
    err = capsys.readouterr().err
    assert code == 2 and "did you mean strap.stiffness?" in err and "nothing was started" in err
    assert not (tmp_path / "run").exists()


def test_every_shipped_scenario_is_valid():
    for f in sorted(SCENARIOS.glob("*.yaml")):
        effective_scenario(f.stem, scenarios_dir=SCENARIOS)


# ----- one naming scheme --------------------------------------------------------------------
RUN_LEVEL = {"mode", "duration", "seed", "gui", "law", "use_sim_time", "executor"}


def test_every_parameter_is_group_dot_name_except_run_level_ones():
    for node in NODE_ORDER:
        specs, renamed = validate.node_schema(node)
        flat = [s.name for s in specs if "." not in s.name and s.name not in RUN_LEVEL]
        assert not flat, (node, flat)
        names = {s.name for s in specs}
        assert set(renamed.values()) <= names, (node, set(renamed.values()) - names)
        assert not set(renamed) & names


def test_metrics_read_declared_parameters_only():
    from ulpes_record import metrics
    for node, name in metrics.SETTLING_TIME_PARAMETERS + metrics.TORQUE_LIMIT_PARAMETERS:
        assert name in {s.name for s in validate.node_schema(node)[0]}, (node, name)


def test_model_copies_that_differ_from_the_plant_are_noticed():
    s = effective_scenario("case1", sets=["inner_loop.model.torque_limit=[15, 10]"],
                           scenarios_dir=SCENARIOS)
    assert validate.model_differences(s.values) == [
        "inner_loop.model.torque_limit [15, 10] != plant.exo.torque_limit [20, 10]"]
    same = effective_scenario("case1", scenarios_dir=SCENARIOS)
    assert validate.model_differences(same.values) == []


# ----- failure 6: a -p on the command line wins over the file ---------------------------------
def test_bare_overrides_are_qualified_with_the_node_name():
    assert qualify_overrides("inner_loop", ["-p", "law:=ipd", "--param", "a.b:=1"]) == [
        "-p", "inner_loop:law:=ipd", "--param", "inner_loop:a.b:=1"]
    assert qualify_overrides("plant", ["-p", "other:x:=1", "-r", "a:=b"]) == [
        "-p", "other:x:=1", "-r", "a:=b"]


# ----- status as data ------------------------------------------------------------------------
def test_exit_codes_describe_themselves(tmp_path, monkeypatch):
    from ulpes_common import outcome
    assert outcome.describe_exit(2) == "parameter error (exit status 2)"
    assert outcome.describe_exit(3) == "diverged (exit status 3)"
    assert outcome.describe_exit(-9) == "killed by signal SIGKILL"
    monkeypatch.setenv(outcome.OUTCOME_DIR_ENV, str(tmp_path))
    outcome.report("plant", 3, "plant diverged at t = 1 s")
    outcome.report("plant", 1, "what followed")  # the first report is the root cause
    assert outcome.read_outcome(tmp_path, "plant") == {
        "node": "plant", "code": 3, "status": "diverged", "message": "plant diverged at t = 1 s"}
    assert json.loads((tmp_path / "plant.outcome.json").read_text())["code"] == 3


def test_run_sim_reads_the_plants_step_count_from_its_last_line():
    from ulpes_bringup.run import _parse_rtf, _parse_steps

    line = ("[INFO] [1.5] [plant]: run finished (duration reached): 30000 steps = 30.000 s sim "
            "in 15.7 s wall (real-time factor 1.91); deadline_misses = 0, stalls = 0")
    assert _parse_steps(line) == 30000 and _parse_rtf(line) == 1.91
    assert _parse_steps("[plant]: sim_time=2.000 steps=2000 deadline_misses=0") is None
    assert _parse_steps("") is None
