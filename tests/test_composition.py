"""The one-process graph (run_sim --composition one-process) against the per-node graph: the same
bag value for value, and the same guarantees (Ctrl-C, a node that raises, nothing left behind)."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO
from test_run_sim import PER_STEP, _graph_processes, _read_with_rosbags

pytestmark = pytest.mark.integration
RUN_SIM = str(REPO / "scripts" / "run_sim.py")


def _env(domain: int, **extra) -> dict:
    return dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                **extra)


def _start(out: Path, env, composition, duration, *extra):
    args = [sys.executable, RUN_SIM, "--scenario", "case1", "--law", "uptac", "--duration",
            str(duration), "--out", str(out), "--quiet", "--no-plots", "--composition",
            composition, "--domain", env["ROS_DOMAIN_ID"], *extra]
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)


def _finish(proc, timeout):
    try:
        log, _ = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    return log


def _columns(bag: Path, topics):
    from ulpes_record.bag_reader import Bag

    cols = Bag(bag).columns(list(topics))
    for c in cols.values():
        c.pop("log_time", None)
    return cols


def test_one_process_bag_equals_per_node_bag(tmp_path):
    """Same scenario and seed: every per-step message of both bags is equal, value for value."""
    runs = {}
    for domain, composition in ((48, "one-process"), (49, "per-node")):
        out = tmp_path / composition
        proc = _start(out, _env(domain), composition, 2.0)
        log = _finish(proc, 240)
        assert proc.returncode == 0, log
        assert not _graph_processes(out)
        runs[composition] = out
    one = _columns(runs["one-process"] / "bag", PER_STEP)
    per = _columns(runs["per-node"] / "bag", PER_STEP)
    for topic in PER_STEP:
        a, b = one[topic], per[topic]
        assert a and b, f"{topic} missing"
        assert sorted(a) == sorted(b), topic
        n = len(next(iter(a.values())))
        assert n >= 2000, f"{topic}: {n} messages"
        for field in a:
            x, y = a[field], b[field]
            assert len(x) == len(y), f"{topic}: {len(x)} vs {len(y)} messages"
            if x.dtype.kind == "f":
                assert np.array_equal(x, y, equal_nan=True), f"{topic}.{field} differs"
            else:
                assert list(x) == list(y), f"{topic}.{field} differs"
    summary = json.loads((runs["one-process"] / "summary.json").read_text())
    assert summary["composition"] == "one-process" and summary["status"] == "ok"
    assert summary["metrics"]["deadline_misses"] == 0
    assert json.loads((runs["per-node"] / "summary.json").read_text())["metrics"] == \
        summary["metrics"]


def _wait_for_sim_time(log: Path, seconds: float, timeout: float = 120):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if log.is_file() and f"sim_time={seconds:.3f}" in log.read_text():
            return
        time.sleep(0.1)
    raise AssertionError(f"the plant never reached {seconds} s")


def test_ctrl_c_stops_the_one_process_graph_with_a_complete_bag(tmp_path):
    out = tmp_path / "interrupted"
    proc = _start(out, _env(50), "one-process", 60.0)
    try:
        _wait_for_sim_time(out / "logs" / "graph.log", 1.0)
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        log = _finish(proc, 60)
        assert time.monotonic() - t0 < 20, "shutdown took too long"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, log
    assert not _graph_processes(out)
    assert "interrupted at step" in (out / "logs" / "graph.log").read_text()
    msgs = _read_with_rosbags(out / "bag")
    n = len(msgs["/ulpes/exo/joint_states"])
    assert n >= 1000
    # the controllers answered every state the plant published before it stopped
    for topic in ("/ulpes/inner/state", "/ulpes/exo/torque_command",
                  "/ulpes/outer/assist_reference"):
        assert abs(len(msgs[topic]) - n) <= 1, f"{topic}: {len(msgs[topic])} of {n}"
    assert json.loads((out / "summary.json").read_text())["status"] == "interrupted"


_FAULT = '''
import os
try:  # every python of the run imports this; only those with the workspace get the fault
    from ulpes_control import inner_loop
except ImportError:
    inner_loop = None

if inner_loop is not None:
    _update, _calls = inner_loop.InnerLoopController.update, [0]

    def update(self, *args, **kw):
        _calls[0] += 1
        if _calls[0] > int(os.environ["ULPES_TEST_FAIL_AFTER"]):
            raise ZeroDivisionError("injected by the test")
        return _update(self, *args, **kw)

    inner_loop.InnerLoopController.update = update
'''


@pytest.mark.parametrize("composition,domain", [("one-process", 51), ("per-node", 52)])
def test_a_node_that_raises_ends_the_run_naming_it(tmp_path, composition, domain):
    """The inner loop's update raises after 1500 steps (patched in by a sitecustomize module)."""
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(_FAULT)
    env = _env(domain, ULPES_TEST_FAIL_AFTER="1500",
               PYTHONPATH=os.pathsep.join([str(hook), os.environ.get("PYTHONPATH", "")]))
    out = tmp_path / "crash"
    proc = _start(out, env, composition, 30.0)
    log = _finish(proc, 180)
    assert proc.returncode == 1, log
    assert "node 'inner_loop'" in log, log
    if composition == "one-process":
        assert "ZeroDivisionError: injected by the test" in log
    status = json.loads((out / "summary.json").read_text())["status"]
    assert status.startswith("failed: inner_loop: "), status
    assert not _graph_processes(out)
    msgs = _read_with_rosbags(out / "bag")
    assert 1400 <= len(msgs["/ulpes/inner/state"]) <= 1500


def test_bench_graph_prints_and_writes_the_table(tmp_path):
    out = tmp_path / "bench.json"
    res = subprocess.run([sys.executable, str(REPO / "scripts" / "bench_graph.py"), "--duration",
                          "0.3", "--json", str(out), "--domain", "53"],
                         env=_env(53), capture_output=True, text=True, timeout=400)
    assert res.returncode == 0, res.stdout + res.stderr
    rows = json.loads(out.read_text())["rows"]
    assert [(r["mode"], r["record"]) for r in rows] == [
        ("direct", False), ("one-process", False), ("one-process", True), ("per-node", False),
        ("per-node", True)]
    keys = {"mode", "record", "wall_s", "rtf", "us_per_step", "ratio_to_direct", "peak_rss_mib"}
    for r in rows:
        assert set(r) == keys
        assert r["wall_s"] > 0 and r["rtf"] > 0 and r["us_per_step"] > 0 and r["peak_rss_mib"] > 0
        # wall_s has 4 decimals: the direct row of a 0.3 s window is only ~30 ms
        assert r["rtf"] == pytest.approx(0.3 / r["wall_s"], rel=1e-2)
    assert rows[0]["ratio_to_direct"] == 1.0
    for line in ("direct", "one-process", "per-node", "RTF", "µs/step"):
        assert line in res.stdout


_OUTSIDE = r'''
import sys, time, rclpy
from rclpy.duration import Duration
from std_msgs.msg import String
from ulpes_msgs.msg import InnerLoopState
rclpy.init()
node = rclpy.create_node("outside_client")
# Tutorial-style publishers: one on a topic of the graph (the inner loop publishes it too), one
# on a topic of its own.
state = node.create_publisher(InnerLoopState, "/ulpes/inner/state", 10)
notes = node.create_publisher(String, "/outside/notes", 10)
deadline = time.monotonic() + 60
while (state.get_subscription_count() == 0 or notes.get_subscription_count() == 0) \
        and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
for k in range(30):
    msg = InnerLoopState(law="outside")
    msg.header.stamp.sec = 1000 + k
    state.publish(msg)
    notes.publish(String(data=f"note {k}"))
for pub in (state, notes):
    pub.wait_for_all_acked(Duration(seconds=10))
print("sent and acknowledged", flush=True)
rclpy.shutdown()
'''


def test_an_outside_publisher_on_a_recorded_topic_is_in_the_one_process_bag(processes,
                                                                            tmp_path):
    """The hosted recorder takes the graph's own per-step messages at their publishers; what a
    process outside the graph publishes, on a topic of the graph or a new one, is recorded too,
    and nothing twice."""
    out = tmp_path / "outside"
    env = _env(51)
    run = _start(out, env, "one-process", 60.0)
    try:
        _wait_for_sim_time(out / "logs" / "graph.log", 1.0)
        client = processes.start([sys.executable, "-c", _OUTSIDE], env)
        log, _ = client.communicate(timeout=90)
        assert "sent and acknowledged" in log, log
        os.killpg(run.pid, signal.SIGINT)
        log = _finish(run, 60)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
    assert run.returncode == 130, log
    graph_log = (out / "logs" / "graph.log").read_text()
    assert "/ulpes/inner/state: a publisher outside this process" in graph_log
    cols = _columns(out / "bag", ["/ulpes/inner/state", "/ulpes/exo/joint_states",
                                  "/outside/notes"])
    stamps = cols["/ulpes/inner/state"]["header.stamp"]
    laws = list(cols["/ulpes/inner/state"]["law"])
    outside = [s for s, law in zip(stamps, laws, strict=True) if law == "outside"]
    ours = np.asarray([s for s, law in zip(stamps, laws, strict=True) if law != "outside"])
    assert outside == [1000.0 + k for k in range(30)]
    # ours: every step once, none lost or doubled by the second way in
    n = len(cols["/ulpes/exo/joint_states"]["header.stamp"])
    assert abs(len(ours) - n) <= 1 and len(set(ours.tolist())) == len(ours)
    assert np.array_equal(np.round(ours * 1e9).astype(np.int64),
                          np.arange(len(ours), dtype=np.int64) * 1_000_000)
    assert list(cols["/outside/notes"]["data"]) == [f"note {k}" for k in range(30)]
