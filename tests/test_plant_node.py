"""The plant node in a ROS graph with a stand-in controller: lock-step, determinism, bad input."""
import json
import math
import re
import subprocess
import sys
import time

import pytest

from conftest import REPO
from start_node import node_command

pytestmark = pytest.mark.integration
STANDIN = str(REPO / "tests" / "standin_controller.py")


def _plant(processes, env, *params):
    args = node_command("plant", ros_args=[x for kv in params for x in ("-p", kv)])
    return processes.start(args, env)


def _run(processes, env, tmp_path, name, plant_params, fault="", qos="graph"):
    out = tmp_path / f"{name}.json"
    ctrl = processes.start([sys.executable, STANDIN, str(out), "--fault", fault, "--qos", qos],
                           env)
    plant = _plant(processes, env, *plant_params)
    plant_log, _ = plant.communicate(timeout=120)
    assert plant.returncode == 0, plant_log
    ctrl_log, _ = ctrl.communicate(timeout=30)
    assert ctrl.returncode == 0, ctrl_log
    return json.loads(out.read_text()), plant_log


def _counter(log: str, name: str) -> int:
    found = re.findall(rf"{name}[ =]+(\d+)", log)
    assert found, f"no '{name}' in the plant's log:\n{log}"
    return int(found[-1])


def test_lockstep_runs_are_deterministic_and_complete(processes, ros_env, tmp_path):
    params = ["duration:=0.5"]
    a, log_a = _run(processes, ros_env, tmp_path, "a", params)
    b, log_b = _run(processes, ros_env, tmp_path, "b", params)
    assert len(a["exo"]) == 501 and len(a["patient"]) == 501  # states 0..500
    stamps = [row[0] for row in a["exo"]]
    assert stamps == [k * 1_000_000 for k in range(501)]
    assert a == b, "two lock-step runs with the same parameters differ"
    moved = abs(a["exo"][-1][1] - a["exo"][0][1]) + abs(a["exo"][-1][2] - a["exo"][0][2])
    assert moved > 1e-3, "the stand-in controller's torque did not move the exoskeleton"
    for log in (log_a, log_b):
        assert _counter(log, "deadline_misses") == 0
        assert _counter(log, "rejected_commands") == 0


def test_bad_commands_are_rejected_counted_and_states_stay_finite(processes, ros_env, tmp_path):
    data, log = _run(processes, ros_env, tmp_path, "faults",
                     ["duration:=0.1", "command.timeout:=0.2"],
                     fault="nan@10,stale@20,silent@30")
    assert len(data["exo"]) == 101
    assert all(math.isfinite(v) for row in data["exo"] + data["patient"] for v in row)
    assert _counter(log, "rejected_commands") == 2  # the NaN and the stale stamp
    assert _counter(log, "deadline_misses") == 1    # the silent step
    assert "must be 2 finite values" in log and "answers no pending step" in log
    assert "deadline miss at step 30" in log


def test_a_tutorial_qos_controller_drives_the_plant_in_lockstep(processes, ros_env, tmp_path):
    """A controller written like the rclpy tutorials (create_publisher(T, topic, 10): reliable,
    volatile, depth 10; subscriptions with depth 10) is heard: 1 500 steps in lock-step, every
    step answered, its NaN/Inf/stale/huge commands rejected and counted."""
    faults = "nan@100,inf@400,stale@700,huge@1000"
    data, log = _run(processes, ros_env, tmp_path, "tutorial",
                     ["duration:=1.5", "command.timeout:=5.0"], fault=faults, qos="tutorial")
    assert [row[0] for row in data["exo"]] == [k * 1_000_000 for k in range(1501)]
    assert len(data["patient"]) == 1501
    assert _counter(log, "deadline_misses") == 0  # every step answered in time: no lost step
    assert _counter(log, "rejected_commands") == 4
    assert "must be 2 finite values" in log and "answers no pending step" in log
    assert all(math.isfinite(v) for row in data["exo"] + data["patient"] for v in row)
    again, _ = _run(processes, ros_env, tmp_path, "tutorial_again",
                    ["duration:=1.5", "command.timeout:=5.0"], fault=faults, qos="tutorial")
    assert again == data, "two lock-step runs with a tutorial-QoS controller differ"


def test_missing_controller_gives_timeouts_not_a_hang(processes, ros_env):
    plant = _plant(processes, ros_env, "duration:=0.02", "command.timeout:=0.05",
                   "startup.wait_for_publishers:=['']")
    t0 = time.monotonic()
    log, _ = plant.communicate(timeout=60)
    assert plant.returncode == 0, log
    assert _counter(log, "deadline_misses") == 20
    assert time.monotonic() - t0 < 30


def test_bad_parameter_stops_the_node_naming_it(ros_env):
    args = node_command("plant", ros_args=["-p", "command.timeout:=-1.0"])
    out = subprocess.run(args, env=ros_env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    text = out.stdout + out.stderr
    assert "command.timeout" in text and "(0, inf)" in text and "-1.0" in text


def test_realtime_mode_paces_to_the_wall_clock_with_the_latest_command(processes, ros_env,
                                                                      tmp_path):
    data, log = _run(processes, ros_env, tmp_path, "realtime",
                     ["mode:=realtime", "duration:=0.5"])
    assert "run finished (duration reached): 500 steps" in log
    rtf = float(re.findall(r"real-time factor ([0-9.]+)", log)[-1])
    assert rtf <= 1.1, f"real-time mode ran faster than the wall clock ({rtf})"
    assert len(data["exo"]) >= 100  # the stand-in saw the states and answered some
    assert all(math.isfinite(v) for row in data["exo"] for v in row)
    # What pacing cost is counted (how much depends on the machine's load), consistently:
    late, stale, none = (_counter(log, k) for k in ("late_steps", "stale_command_steps",
                                                    "no_command_steps"))
    age_max = _counter(log, "command_age_max")
    age_mean = float(re.findall(r"command_age_mean = ([0-9.]+)", log)[-1])
    assert 0 <= late <= 500 and 0 <= stale + none <= 500
    assert (stale > 0) == (age_max >= 1) and age_mean <= age_max
