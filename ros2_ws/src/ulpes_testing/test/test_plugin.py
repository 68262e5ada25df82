"""The plugin as its users meet it: user test files run by pytest in a subprocess (pytester),
a passing and a failing test of each kind with the failure messages checked, the golden-file
round trip, a killed test run that leaves no process behind, and two xdist workers on two
domains. Short runs (0.5-1 s of sim time)."""
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ulpes_testing import processes_of

pytest_plugins = ["pytester"]
pytestmark = pytest.mark.integration
REPO = Path(__file__).resolve().parents[4]
EXAMPLE = REPO / "examples" / "my_controller"


def _no_process_left(folder: Path, timeout: float = 30.0) -> dict:
    """Wait until no process names ``folder`` (they stop on SIGTERM, some take a moment)."""
    deadline = time.monotonic() + timeout
    left = processes_of(folder)
    while left and time.monotonic() < deadline:
        time.sleep(0.1)
        left = processes_of(folder)
    return left


ASSERTIONS = '''
import pytest
from ulpes_testing import (assert_below_limits, assert_in_funnels, assert_matches_golden,
                           assert_metrics_close, assert_ok)

TOPICS = {"/ulpes/inner/state": ["tracking_error[0]", "tracking_error[1]"]}


@pytest.fixture(scope="module")
def good(ulpes_run):
    return ulpes_run(scenario="case1", law="uptac", duration=0.7)


@pytest.fixture(scope="module")
def weak(ulpes_run):  # input limits of 1 N*m: the error leaves the funnels, torque at the limit
    return ulpes_run(scenario="case1", law="uptac", duration=0.7,
                     sets={"plant.exo.torque_limit": [1.0, 1.0],
                           "inner_loop.model.torque_limit": [1.0, 1.0]})


def test_ok_passes(good):
    assert_ok(good)


def test_ok_fails_when_refused(ulpes_run):
    assert_ok(ulpes_run(sets=["plant.exo.length=[-0.3, 0.28]"]))


def test_funnels_pass(good):
    assert_in_funnels(good, after="T_d", max_violations=0)


def test_funnels_fail(weak):
    assert_in_funnels(weak, after="T_d", max_violations=0)


def test_limits_pass(good):
    assert_below_limits(good, max_fraction=0.01, after="T_d")


def test_limits_fail(weak):
    assert_below_limits(weak, max_fraction=0.01)


def test_metrics_pass(good):  # another run of the same case: the golden file's metrics
    assert_metrics_close(good, "golden/case1.json", rtol=1e-9)


def test_metrics_fail(good, weak):
    assert_metrics_close(weak, good)


def test_golden_same(good):
    assert_matches_golden(good, "golden/case1.json", topics=TOPICS)


def test_golden_changed(weak):
    assert_matches_golden(weak, "golden/case1.json", topics=TOPICS)
'''


def test_assertions_pass_and_fail_readably_and_the_golden_file_round_trips(pytester):
    pytester.makepyfile(test_user=ASSERTIONS)
    # 1. write the golden file from a run
    res = pytester.runpytest_subprocess("--ulpes-update-golden", "-k", "golden_same",
                                        timeout=300)
    res.assert_outcomes(passed=1, deselected=9, warnings=1)
    golden = json.loads((pytester.path / "golden" / "case1.json").read_text())
    assert golden["metrics"]["funnel_violations_after_settling"] == [0, 0]
    assert len(golden["topics"]["/ulpes/inner/state"]["fields"]["tracking_error[0]"]) == 701
    assert golden["parameters"]["plant.exo.torque_limit"] == [20.0, 10.0]
    # 2. the same case passes against it, every assertion passes and fails as it should
    res = pytester.runpytest_subprocess(timeout=300)
    res.assert_outcomes(passed=5, failed=5)
    out = res.stdout.str()
    failed = set(re.findall(r"FAILED test_user.py::(\w+)", out))
    assert failed == {"test_ok_fails_when_refused", "test_funnels_fail", "test_limits_fail",
                      "test_metrics_fail", "test_golden_changed"}, out
    for expected in (
            # assert_ok: the status, and what run_sim said
            r"the run ended with status 'refused' \(exit status 2\)",
            r"plant: parameter 'exo.length' = \[-0.3, 0.28\] is invalid",
            # assert_in_funnels: counts per joint after T_d, the first violation
            r"funnel violations after T_d = 0.5 s: shoulder [1-9]\d*, elbow \d+ \(allowed at "
            r"most \[0, 0\] per joint; 201 steps checked",
            r"first: (shoulder|elbow) at t = 0\.\d+ s: e = \S+ rad, funnel \(-\S+, \S+\) rad",
            # assert_below_limits: the share per joint against the plant's limit
            r"steps at the torque limit μ_τ = \[1, 1\] N·m after t = 0 s: shoulder \d+\.\d+ % "
            r"\(\d+ of 700\)",
            # assert_metrics_close: which metric, expected against got
            r"metric value\(s\) differ from the reference",
            r"metric 'torque_limit'\[0\]: expected 20, got 1 ",
            # assert_matches_golden: metric, topic field with the first differing step, the
            # parameters that changed, how to rewrite
            r"differs from the golden run \S+case1.json in \d+ place",
            r"/ulpes/inner/state tracking_error\[0\]: \d+ of 701 steps differ; first at step "
            r"\d+ \(t = \d\.\d+ s\): expected \S+, got \S+",
            r"plant.exo.torque_limit: \[20, 10\] -> \[1, 1\]",
            r"rewrite the file: pytest --ulpes-update-golden"):
        assert re.search(expected, out), f"{expected!r} not in the output:\n{out}"
    assert not _no_process_left(pytester.path)


GRAPHS = '''
import os, signal, sys
from pathlib import Path
import pytest
from ulpes_testing import processes_of

sys.path.insert(0, {example!r})
from my_controller import MyController  # the worked example's node, here in the test process

HERE = Path(__file__).parent


def test_an_in_process_node_drives_the_one_process_plant(ulpes_graph):
    with ulpes_graph(nodes=["plant", "recorder"], duration=0.5, composition="one-process") as g:
        g.add_node(MyController(context=g.context))
        assert "ulpes" in g.wait_for_topic("/robot_description").data
        assert g.wait_for_step(100) >= 100
        assert "publishing step 0" in g.wait_for_log("plant", "start-up condition met")
        g.wait_for_end()
    run = g.run
    assert run.ok and run.metrics["deadline_misses"] == 0, run.status
    assert run.metrics["commands_not_accepted"] == 0
    # the hosted recorder keeps step with the plant: every command of my node is in the bag
    assert run.metrics["missing_steps"]["/ulpes/exo/torque_command"] == 0
    assert len(run.columns("/ulpes/exo/torque_command")["header.stamp"]) >= 500
    assert set(run.logs) >= {{"plant", "recorder"}} and "my_controller" not in run.logs
    assert "run finished (duration reached)" in run.log("plant")
    assert not processes_of(g.folder)


def test_my_process_dies(ulpes_graph):
    with ulpes_graph(nodes=["plant", "recorder"], duration=5.0) as g:
        g.start_process([sys.executable, str(HERE / "crashing_controller.py")])
        g.wait_for_end()


def test_a_graph_node_dies(ulpes_graph):
    with ulpes_graph(nodes=["plant", "recorder"], duration=5.0, wait_for=[]) as g:
        g.wait_for_log("plant", "plant ready")
        os.kill(g.processes["plant"].proc.pid, signal.SIGKILL)
        g.wait_for_step(10, timeout=20)


def test_a_wait_times_out(ulpes_graph):
    with ulpes_graph(nodes=["plant"], duration=5.0, wait_for=[]) as g:  # nobody answers
        g.wait_for_log("plant", "start-up condition met", timeout=120)  # not a race: started
        g.wait_for_step(100, timeout=1)
'''

CRASHING = '''
"""Answers 50 steps with zero torque, then raises."""
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState
from ulpes_msgs.msg import JointTorqueCommand


class Crashing(Node):
    def __init__(self):
        super().__init__("crashing_controller")
        self.n = 0
        self.create_subscription(JointState, "/ulpes/exo/joint_states", self.on_exo, 10)
        self.pub = self.create_publisher(JointTorqueCommand, "/ulpes/exo/torque_command", 10)

    def on_exo(self, msg):
        self.n += 1
        if self.n > 50:
            raise ZeroDivisionError("my control law divided by zero at step 50")
        self.pub.publish(JointTorqueCommand(header=msg.header, effort=[0.0, 0.0]))


rclpy.init()
rclpy.spin(Crashing())
'''


def test_live_graphs_name_the_node_that_died_and_never_hang(pytester):
    pytester.makepyfile(test_graphs=GRAPHS.format(example=str(EXAMPLE)),
                        crashing_controller=CRASHING)
    res = pytester.runpytest_subprocess(timeout=300)
    res.assert_outcomes(passed=1, failed=3)
    out = res.stdout.str()
    for expected in (
            r"your process 'crashing_controller' died: exited: failed \(exit status 1\)\. Its "
            r"last log lines \(\S+crashing_controller.log\)",
            r"ZeroDivisionError: my control law divided by zero at step 50",
            r"node 'plant' died: exited: killed by signal SIGKILL\. Its last log lines "
            r"\(\S+plant.log\)",
            r"no step 100 \(t = 0.1 s\) within 1 s \(graph in \S+\); the plant's last log lines",
            r"start-up condition met: publishing step 0"):
        assert re.search(expected, out), f"{expected!r} not in the output:\n{out}"
    assert not _no_process_left(pytester.path)


KILLED = '''
import sys, threading
from pathlib import Path


def test_runs_until_killed(ulpes_graph, ulpes_run):
    with ulpes_graph(nodes=["plant", "recorder"], duration=60.0) as g:
        g.start_process([sys.executable, {controller!r}])
        g.wait_for_step(50)
        running = ulpes_run.start(duration=60.0, composition="per-node")
        running.wait_for_log("plant", "start-up condition met")
        Path("ready").write_text("\\n".join([str(g.folder), str(running.folder)]))
        threading.Event().wait(120)  # killed here
'''


def test_a_test_killed_mid_run_leaves_no_process_behind(pytester):
    pytester.makepyfile(test_killed=KILLED.format(controller=str(EXAMPLE / "my_controller.py")))
    ready = pytester.path / "ready"
    proc = subprocess.Popen([sys.executable, "-m", "pytest", "-q", "-s",
                             f"--basetemp={pytester.path / 'basetemp'}"], cwd=pytester.path,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while not ready.exists() and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)
        assert ready.exists(), proc.communicate(timeout=30)[0] if proc.poll() is not None \
            else "the graph and the run never came up"
        folders = ready.read_text().split("\n")
        assert all(processes_of(f) for f in folders), "the graph and the run are running"
        os.kill(proc.pid, signal.SIGKILL)  # as a CI runner's timeout would
        proc.wait(timeout=10)
        left = _no_process_left(pytester.path)
        assert not left, f"left behind: {left}"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


XDIST = '''
import os, time
from pathlib import Path
from ulpes_bringup import domains


def test_each_worker_holds_its_own_domain(ulpes_domain):
    worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
    shared = Path({shared!r})
    (shared / worker).write_text(str(ulpes_domain.id))
    assert domains.try_reserve(ulpes_domain.id) is None, "not reserved"
    assert ulpes_domain.env["ROS_DOMAIN_ID"] == str(ulpes_domain.id)
    deadline = time.monotonic() + 60  # hold it until the other worker holds its own
    while len(list(shared.iterdir())) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert len(list(shared.iterdir())) == 2
'''


def test_two_xdist_workers_get_two_domains(pytester, tmp_path):
    shared = tmp_path / "domains"
    shared.mkdir()
    pytester.makepyfile(test_xdist=XDIST.format(shared=str(shared)))
    res = pytester.runpytest_subprocess("-n", "2", "--dist", "each", timeout=120)
    res.assert_outcomes(passed=2)
    held = {f.name: int(f.read_text()) for f in shared.iterdir()}
    assert set(held) == {"gw0", "gw1"} and len(set(held.values())) == 2, held


def test_the_worked_example_runs_from_a_folder_outside_the_repository(tmp_path):
    """What a user's CI does: run_tests.py on their own folder, XUnit report for the CI."""
    import shutil
    import xml.etree.ElementTree as ET

    user = tmp_path / "my_controller"
    shutil.copytree(EXAMPLE, user, ignore=shutil.ignore_patterns("__pycache__"))
    res = subprocess.run([sys.executable, str(REPO / "scripts" / "run_tests.py"), ".",
                          "--junitxml=report.xml", f"--basetemp={tmp_path / 'basetemp'}"],
                         cwd=user, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stdout + res.stderr
    suite = ET.parse(user / "report.xml").getroot().find("testsuite")
    assert (suite.get("tests"), suite.get("failures"), suite.get("errors")) == ("1", "0", "0")
    case = suite.find("testcase")
    assert case.get("name") == "test_my_controller_drives_the_plant_in_lockstep"
    assert f"rootdir: {user}" in res.stdout  # the user's folder, not the repository
    assert not _no_process_left(tmp_path)
