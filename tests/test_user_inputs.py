"""Inputs as users write them, end to end: partial scenarios, a user's law, start-up failures,
a -p that must win over the file, and the run's status as data (issue 11)."""
import json

import pytest

from conftest import REPO

pytestmark = pytest.mark.integration


def test_a_partial_scenario_runs_on_defaults_and_writes_only_into_the_run_folder(ulpes_run,
                                                                                 tmp_path):
    part = tmp_path / "plant_only.yaml"
    part.write_text("plant:\n  ros__parameters:\n    exo.armature: [0.8, 0.8]\n")
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    run = tmp_path / "run"
    result = ulpes_run(scenario=part, duration=1, out=run, cwd=cwd, timeout=180)
    assert result.exit_code == 0, result.output
    assert result.wall_time < 60, result.output  # never the recorder's 60 s start-up time-out
    assert list(cwd.iterdir()) == [], "something was written outside the run folder"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "ok"
    assert summary["metrics"]["steps"] >= 1000
    import yaml
    params = yaml.safe_load((run / "params.yaml").read_text())
    assert params["plant"]["ros__parameters"]["exo.armature"] == [0.8, 0.8]
    assert params["inner_loop"]["ros__parameters"]["law"] == "uptac"   # the default
    assert params["recorder"]["ros__parameters"]["bag.output_dir"] == str(run / "bag")


def test_a_partial_scenario_with_a_bad_value_stops_at_once_naming_it(ulpes_run, tmp_path):
    part = tmp_path / "bad_plant.yaml"
    part.write_text("plant:\n  ros__parameters:\n    exo.length: [-0.3, 0.28]\n")
    result = ulpes_run(scenario=part, out=tmp_path / "run", cwd=tmp_path, timeout=180)
    code, log = result.exit_code, result.output
    assert code == 2, log
    assert result.wall_time < 10, log
    assert result.status == "refused"
    assert f"{part}:3: plant: parameter 'exo.length' = [-0.3, 0.28]" in log
    assert "recorder" not in log and "Traceback" not in log
    assert not (tmp_path / "run").exists() and not list(tmp_path.glob("ulpes_bag_*"))


def test_a_misspelt_parameter_in_a_copy_of_case1_is_refused(ulpes_run, tmp_path):
    text = (REPO / "scenarios" / "case1.yaml").read_text().replace(
        "strap.stiffness: [200.0, 200.0]", "strap.stifness: [150.0, 150.0]")
    assert "strap.stifness" in text
    copy = tmp_path / "mine.yaml"
    copy.write_text(text)
    result = ulpes_run(scenario=copy, cwd=tmp_path, timeout=180)
    code, log = result.exit_code, result.output
    assert code == 2, log
    assert "unknown parameter 'strap.stifness' (did you mean strap.stiffness?)" in log


USER_LAW = '''
import math
from ulpes_common.paramspec import ParamSpec
from ulpes_control.laws import ControlLaw, register_law


@register_law("my_pd")
class MyPd(ControlLaw):
    """A PD in the ultra-local model, written to the documented ControlLaw interface."""
    PARAMS = (ParamSpec("my_pd.kp", 400.0, "stiffness", "1/s^2", 0.0, math.inf),
              ParamSpec("my_pd.kd", 40.0, "damping", "1/s", 0.0, math.inf))

    def update(self, inputs):
        kp, kd = self.params["my_pd.kp"], self.params["my_pd.kd"]
        tau = [-(inputs.lumped_estimate[j] - inputs.reference_acceleration[j]
                 + kp * (inputs.exo_position[j] - inputs.reference_position[j])
                 + kd * (inputs.exo_velocity[j] - inputs.reference_velocity[j]))
               / self.context.alpha for j in range(self.joints)]
        return self.output(inputs, tau)
'''


def test_a_law_from_a_module_outside_the_repository_runs_and_is_recorded(ulpes_run, tmp_path):
    law_file = tmp_path / "user_laws" / "my_pd.py"
    law_file.parent.mkdir()
    law_file.write_text(USER_LAW)
    run = tmp_path / "run"
    result = ulpes_run(duration=1, law="my_pd", sets=[f"inner_loop.laws.modules=['{law_file}']",
                                                     "inner_loop.my_pd.kp=900",
                                                     "inner_loop.model.strap_stiffness=[150, 150]"],
                       out=run, cwd=tmp_path, timeout=180)
    code, log = result.exit_code, result.output
    assert code == 0, log
    difference = "inner_loop.model.strap_stiffness [150, 150] != plant.strap.stiffness [200, 200]"
    assert f"notice: the controllers' model differs from the plant: {difference}" in log
    laws = {m.law for _, m in result.messages("/ulpes/inner/state")}
    assert laws == {"my_pd"}
    summary = json.loads((run / "summary.json").read_text())
    assert summary["law"] == "my_pd" and summary["model_differences"] == [difference]


FAILING_LAW = '''
import os
from ulpes_common.paramspec import ParameterError
from ulpes_control.laws import ControlLaw, register_law


@register_law("fails_in_node")
class FailsInNode(ControlLaw):
    """Passes run_sim's pre-start check, refuses to start inside the node process."""

    def __init__(self, params, common):
        super().__init__(params, common)
        if os.environ.get("ULPES_OUTCOME_DIR"):
            raise ParameterError("law", "fails_in_node", "a law that starts (this one refuses)")

    def update(self, inputs):
        return self.output(inputs, (0.0, 0.0))
'''


def test_a_node_that_exits_at_start_ends_run_sim_at_once_with_its_message(ulpes_run,
                                                                          tmp_path):
    law_file = tmp_path / "failing_law.py"
    law_file.write_text(FAILING_LAW)
    run = tmp_path / "run"
    result = ulpes_run(duration=5, law="fails_in_node",
                       sets=[f"inner_loop.laws.modules=['{law_file}']"], out=run, cwd=tmp_path,
                       timeout=180)
    code, log = result.exit_code, result.output
    assert code == 1, log
    assert result.wall_time < 30, log  # not the 60 s start-up time-out
    assert "node 'inner_loop' failed" in log and "this one refuses" in log
    assert "did not create its bag" not in log
    status = json.loads((run / "summary.json").read_text())["status"]
    assert status.startswith("failed: inner_loop: parameter error:") and "refuses" in status


def test_a_diverged_run_has_status_diverged(ulpes_run, tmp_path):
    run = tmp_path / "run"
    result = ulpes_run(duration=3, record=False, sets=["plant.physics.max_joint_speed=0.3"],
                       out=run, cwd=tmp_path, timeout=180)
    code, log = result.exit_code, result.output
    assert code == 3, log
    summary = json.loads((run / "summary.json").read_text())
    assert summary["status"] == "diverged"
    assert "physics.max_joint_speed" in summary["diverged"]


def test_a_command_line_override_wins_over_the_params_file(ulpes_graph):
    """The inner loop alone (ulpes_testing's live graph), started as start_node.py starts it:
    the effective parameter file (law: uptac, from case1) and a -p after it."""
    with ulpes_graph(nodes=["inner_loop"], scenario=REPO / "scenarios" / "case1.yaml",
                     ros_args={"inner_loop": ["--ros-args", "-p", "law:=ipd"]}) as g:
        assert g.scenario.values["inner_loop"]["law"] == "uptac"  # what the file says
        line = g.wait_for_log("inner_loop", "inner loop ready", timeout=30)
    assert "inner loop ready: law = ipd" in line, g.run.log("inner_loop")
