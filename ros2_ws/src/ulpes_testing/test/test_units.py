"""The plugin's pieces that need no graph: a run folder read as a Run, the one-process log split
by node, value comparison, golden files, run_sim's command line (runs in well under a second)."""
import json
import warnings
from pathlib import Path

import pytest
import yaml

from ulpes_testing import GoldenWritten, Run, assert_matches_golden, assert_metrics_close, golden
from ulpes_testing.checks import compare_values
from ulpes_testing.runs import run_sim_argv, split_tagged_log, write_params_files

GRAPH_LOG = """[INFO] [1797480936.95] [recorder]: recording 16 topics
pybullet build time: Jan 29 2025 23:17:20
[INFO] [1797480937.13] [plant]: plant ready: lockstep
[FATAL] [1797480938.00] [graph]: node 'inner_loop' failed: ZeroDivisionError
Traceback (most recent call last):
ZeroDivisionError: division by zero
[INFO] [1797480938.10] [plant]: run finished (duration reached)
"""


def _folder(tmp_path: Path, metrics: dict, params: dict, status="ok", log=GRAPH_LOG) -> Path:
    """A run folder as run_sim leaves it (no bag: what these tests read needs none)."""
    folder = tmp_path / "run"
    (folder / "logs").mkdir(parents=True)
    (folder / "summary.json").write_text(json.dumps({"status": status, "metrics": metrics}))
    (folder / "params.yaml").write_text(yaml.safe_dump(
        {node: {"ros__parameters": p} for node, p in params.items()}))
    (folder / "logs" / "graph.log").write_text(log)
    return folder


METRICS = {"steps": 700, "torque_limit": [20.0, 10.0], "real_time_factor": 1.3,
           "funnel_violations_after_settling": [0, 0],
           "mean_abs_tracking_error": [1.0754e-4, 6.49e-6]}
PARAMS = {"plant": {"exo.torque_limit": [20.0, 10.0], "duration": 0.7},
          "recorder": {"bag.output_dir": "/tmp/x/bag"}}


def test_a_run_folder_reads_as_a_run(tmp_path):
    run = Run.from_folder(_folder(tmp_path, METRICS, PARAMS))
    assert run.ok and run.status == "ok" and run.exit_code == 0
    assert run.metrics["steps"] == 700
    assert run.param("plant", "exo.torque_limit") == [20.0, 10.0]
    assert run.param("plant", "nothing", 5) == 5
    assert "plant ready" in run.log("plant") and "run finished" in run.log("plant")
    assert "pybullet" in run.log("recorder")          # an untagged line goes with the one before
    assert "Traceback" in run.log("graph") and "ZeroDivisionError" in run.log("graph")
    assert run.bag is None
    failed = Run.from_folder(_folder(tmp_path / "f", {}, PARAMS, status="failed: plant: x"))
    assert failed.exit_code == 1 and not failed.ok
    refused = Run(tmp_path / "nothing", 2)
    assert refused.status == "refused" and refused.summary == {} and refused.params == {}


def test_assert_ok_fails_on_an_incomplete_recording_naming_what_is_missing(tmp_path):
    from ulpes_testing import assert_ok

    gaps = ["/clock: 2345 of 10000 steps", "/ulpes/plant/interaction: 2344 of 10000 steps"]
    folder = _folder(tmp_path, METRICS, PARAMS, status="incomplete: " + "; ".join(gaps))
    summary = json.loads((folder / "summary.json").read_text())
    summary.update(recording_gaps=gaps, recorder_lost="exited: killed by signal SIGKILL")
    (folder / "summary.json").write_text(json.dumps(summary))
    run = Run.from_folder(folder)
    assert run.exit_code == 5 and not run.ok  # run_sim's status of its own
    with pytest.raises(AssertionError) as info:
        assert_ok(run)
    text = str(info.value)
    assert "status 'incomplete: /clock: 2345 of 10000 steps;" in text and "exit status 5" in text
    assert "the recording is incomplete: " + "; ".join(gaps) in text
    assert "killed by signal SIGKILL" in text
    assert "recording 16 topics" in text  # the recorder's last lines


def test_the_one_process_log_is_split_by_node():
    parts = split_tagged_log(GRAPH_LOG)
    assert set(parts) == {"recorder", "plant", "graph"}
    assert parts["plant"].count("\n") == 2
    assert split_tagged_log("untagged first\n[INFO] [1.0] [plant]: x\n")[""] == "untagged first\n"


def test_values_compare_with_readable_differences():
    assert compare_values([1.0, {"a": 2}], [1.0 + 1e-12, {"a": 2}], 1e-9, 0.0, "m") == []
    (diff,) = compare_values([1.0, 2.0], [1.0, 2.5], 1e-6, 0.0, "metric 'x'")
    assert diff.startswith("metric 'x'[1]: expected 2, got 2.5 (|diff| 0.5, relative 0.25;")
    (diff,) = compare_values([1, 2], [1], 0, 0, "m")
    assert diff == "m: expected 2 values [1, 2], got 1 [1]"
    assert compare_values({"a": 1}, {"b": 1}, 0, 0, "m") == [
        "m['a']: expected 1, missing", "m['b']: not expected, got 1"]
    assert compare_values(True, 1, 0, 0, "m") == []    # bool == 1, compared exactly
    assert compare_values(None, 0.0, 0, 0, "m") == ["m: expected None, got 0"]
    assert compare_values(0.0, 1e-13, 0.0, 1e-12, "m") == []


def test_metrics_close_against_a_mapping_or_a_summary_file(tmp_path):
    run = Run.from_folder(_folder(tmp_path, METRICS, PARAMS))
    assert_metrics_close(run, {"steps": 700, "torque_limit": [20, 10]})
    assert_metrics_close(run, run.folder / "summary.json", rtol=0)
    with pytest.raises(AssertionError) as err:
        assert_metrics_close(run, {"steps": 701, "torque_limit": [20, 10], "cycles": 1})
    text = str(err.value)
    assert text.startswith("2 metric value(s) differ from the reference")
    assert "metric 'steps': expected 701, got 700" in text
    assert "metric 'cycles': expected 1, missing from the run" in text


def test_a_golden_file_round_trips_and_names_what_changed(tmp_path, monkeypatch):
    path = tmp_path / "golden" / "g.json"
    run = Run.from_folder(_folder(tmp_path / "a", METRICS, PARAMS))
    with pytest.raises(AssertionError, match="does not exist: run pytest with "
                                             "--ulpes-update-golden"):
        assert_matches_golden(run, path)
    monkeypatch.setitem(golden.STATE, "update", True)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert_matches_golden(run, path)
    assert [w.category for w in caught] == [GoldenWritten]
    stored = json.loads(path.read_text())
    assert "real_time_factor" not in stored["metrics"]            # volatile
    assert "recorder.bag.output_dir" not in stored["parameters"]  # names the run folder
    assert stored["parameters"]["plant.exo.torque_limit"] == [20.0, 10.0]
    monkeypatch.setitem(golden.STATE, "update", False)
    assert_matches_golden(run, path)
    changed = Run.from_folder(_folder(
        tmp_path / "b", {**METRICS, "torque_limit": [1.0, 1.0], "real_time_factor": 9.0},
        {**PARAMS, "plant": {"exo.torque_limit": [1.0, 1.0], "duration": 0.7}}))
    with pytest.raises(AssertionError) as err:
        assert_matches_golden(changed, path)
    text = str(err.value)
    assert "differs from the golden run" in text and "in 2 place(s)" in text
    assert "metric 'torque_limit'[0]: expected 20, got 1" in text
    assert "plant.exo.torque_limit: [20, 10] -> [1, 1]" in text
    assert text.endswith("rewrite the file: pytest --ulpes-update-golden")
    # relative to the running test's file
    monkeypatch.setitem(golden.STATE, "test_file", str(tmp_path / "tests" / "test_x.py"))
    assert golden.golden_path("golden/g.json") == tmp_path / "tests" / "golden" / "g.json"


def test_run_sim_command_line_of_a_test_run(tmp_path):
    files = write_params_files([{"plant": {"seed": 3}}, tmp_path / "mine.yaml"], tmp_path, "r")
    assert files == [tmp_path / "r.params1.yaml", tmp_path / "mine.yaml"]
    assert yaml.safe_load(files[0].read_text()) == {"plant": {"ros__parameters": {"seed": 3}}}
    argv = run_sim_argv(Path("/repo"), tmp_path / "out", scenario="case3", law="ipd",
                        duration=0.5, params_files=files[:1],
                        sets={"plant.exo.armature": [0.5, 0.5]}, record=False)
    assert argv[1:] == ["/repo/scripts/run_sim.py", "--out", str(tmp_path / "out"), "--quiet",
                        "--no-plots", "--no-record", "--scenario", "case3", "--law", "ipd",
                        "--duration", "0.5", "--params", str(files[0]),
                        "--set", "plant.exo.armature=[0.5, 0.5]"]


def test_pytest_finds_the_plugin_through_its_entry_point(pytestconfig):
    """Registered under pytest11 (setup.py); the colcon build's egg-info is on the workspace's
    PYTHONPATH, so every pytest run in the environment loads it, this one included."""
    from importlib.metadata import entry_points

    found = {e.name: e.value for e in entry_points(group="pytest11")}
    assert found.get("ulpes") == "ulpes_testing.plugin"
    assert pytestconfig.pluginmanager.has_plugin("ulpes")
    assert pytestconfig.getoption("--ulpes-update-golden") is False
