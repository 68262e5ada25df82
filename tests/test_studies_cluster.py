"""A study submitted by address to a two-node Ray cluster started on this machine (ray start
--head + ray start --address, through scripts/ray_node.py, each node with one graph slot): the
runs spread over both nodes and their results equal a local (serial) run's. Only the processes
this test started are stopped (never `ray stop`, which would stop every Ray process of the user)."""
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

import pytest

from conftest import REPO
from test_studies import _alive, _descendants

pytestmark = [pytest.mark.integration, pytest.mark.slow]
SCRIPTS = REPO / "scripts"
COMPARED = ("mean_abs_tracking_error", "mean_abs_tracking_error_after_settling",
            "mean_abs_assist_torque_error", "mean_abs_endpoint_error", "max_abs_motor_torque",
            "funnel_violations_after_settling", "inner_loop_steps")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start_node(processes, env, *args):
    p = processes.start([sys.executable, str(SCRIPTS / "ray_node.py"), *args, "--num-cpus", "1",
                         "--slots", "1", "--block", "--disable-usage-stats"], env)
    lines = []
    deadline = time.monotonic() + 90
    while time.monotonic() < deadline:
        line = p.stdout.readline()
        if not line:
            break
        lines.append(line)
        if "Ray runtime started" in line:
            return p
    pytest.fail("ray start did not come up:\n" + "".join(lines[-30:]))


def _montecarlo(env, out, *extra):
    p = subprocess.run([sys.executable, str(SCRIPTS / "montecarlo.py"), "--laws", "uptac",
                        "--seeds", "2", "--duration", "1", "--out", str(out), *extra], env=env,
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=300)
    assert p.returncode == 0, p.stdout
    return json.loads((out / "results.json").read_text())


def test_two_node_cluster_runs_spread_and_equal_a_local_run(tmp_path, processes):
    env = dict(os.environ)
    env.pop("RAY_ADDRESS", None)
    port = _free_port()
    address = f"127.0.0.1:{port}"
    # own temp dir: `ray start` records its address there, not in /tmp/ray where a plain
    # ray.init() of anyone on this machine would pick it up (short: socket paths < 108 chars)
    temp = tempfile.mkdtemp(prefix="ulray", dir="/tmp")
    head = _start_node(processes, env, "--head", "--port", str(port), "--temp-dir", temp)
    worker = _start_node(processes, env, "--address", address)
    started = [head, worker]
    try:
        time.sleep(2.0)  # the second node registers with the head
        on_cluster = _montecarlo(env, tmp_path / "cluster", "--ray-address", address)
    finally:
        ours = set().union(*(_descendants(p.pid) for p in started))
        for p in started:  # ray start --block stops the processes it started on SIGTERM
            os.killpg(p.pid, signal.SIGTERM)
        for p in started:
            p.wait(timeout=60)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and any(_alive(p) for p in ours):
        time.sleep(0.5)
    assert not [p for p in ours if _alive(p)], "processes of the cluster left behind"
    shutil.rmtree(temp, ignore_errors=True)
    nodes = {r["ray_node"] for r in on_cluster["runs"]}
    assert len(nodes) == 2, on_cluster["runs"]  # one slot per node: the runs spread over both
    local = _montecarlo(env, tmp_path / "local", "--serial")
    for a, b in zip(on_cluster["runs"], local["runs"], strict=True):
        assert (a["seed"], a["status"]) == (b["seed"], b["status"]) == (a["seed"], "ok")
        for key in COMPARED:
            assert a["summary"]["metrics"][key] == b["summary"]["metrics"][key], key
    assert on_cluster["statistics"] == local["statistics"]
