"""The one-process graph (run_sim --composition one-process) against the per-node graph: the same
bag value for value, and the same guarantees (Ctrl-C, a node that raises, nothing left behind)."""
import json
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import REPO
from test_run_sim import PER_STEP, _graph_processes, _read_with_rosbags
from ulpes_bench import graph as bench
from ulpes_testing import assert_same_steps
from ulpes_testing.checks import step_columns

pytestmark = pytest.mark.integration


def test_one_process_bag_equals_per_node_bag(ulpes_run):
    """Same scenario and seed: every per-step message of both bags is equal, value for value."""
    runs = {}
    for composition in ("one-process", "per-node"):
        run = runs[composition] = ulpes_run(scenario="case1", law="uptac", duration=2.0,
                                            composition=composition, timeout=240)
        assert run.exit_code == 0, run.output
        assert not _graph_processes(run.folder)
    assert_same_steps(runs["one-process"], runs["per-node"], PER_STEP, min_messages=2000)
    summary = runs["one-process"].summary
    assert summary["composition"] == "one-process" and summary["status"] == "ok"
    assert summary["metrics"]["deadline_misses"] == 0
    assert runs["per-node"].metrics == runs["one-process"].metrics


def test_ctrl_c_stops_the_one_process_graph_with_a_complete_bag(ulpes_run):
    with ulpes_run.start(scenario="case1", law="uptac", duration=60.0,
                         composition="one-process") as running:
        running.wait_for_sim_time(1.0)
        t0 = time.monotonic()
        running.interrupt()
        run = running.result(timeout=60)
        assert time.monotonic() - t0 < 20, "shutdown took too long"
    assert run.exit_code == 130, run.output
    assert not _graph_processes(run.folder)
    assert "interrupted at step" in (run.folder / "logs" / "graph.log").read_text()
    msgs = _read_with_rosbags(run.folder / "bag")
    n = len(msgs["/ulpes/exo/joint_states"])
    assert n >= 1000
    # the controllers answered every state the plant published before it stopped
    for topic in ("/ulpes/inner/state", "/ulpes/exo/torque_command",
                  "/ulpes/outer/assist_reference"):
        assert abs(len(msgs[topic]) - n) <= 1, f"{topic}: {len(msgs[topic])} of {n}"
    assert run.status == "interrupted"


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


@pytest.mark.parametrize("composition", ["one-process", "per-node"])
def test_a_node_that_raises_ends_the_run_naming_it(ulpes_run, tmp_path, composition):
    """The inner loop's update raises after 1500 steps (patched in by a sitecustomize module)."""
    hook = tmp_path / "hook"
    hook.mkdir()
    (hook / "sitecustomize.py").write_text(_FAULT)
    env = dict(os.environ, ULPES_TEST_FAIL_AFTER="1500",
               PYTHONPATH=os.pathsep.join([str(hook), os.environ.get("PYTHONPATH", "")]))
    run = ulpes_run(scenario="case1", law="uptac", duration=30.0, composition=composition,
                    env=env, timeout=180)
    log = run.output
    assert run.exit_code == 1, log
    assert "node 'inner_loop'" in log, log
    if composition == "one-process":
        assert "ZeroDivisionError: injected by the test" in log
    assert run.status.startswith("failed: inner_loop: "), run.status
    assert not _graph_processes(run.folder)
    msgs = _read_with_rosbags(run.folder / "bag")
    assert 1400 <= len(msgs["/ulpes/inner/state"]) <= 1500


def test_bench_graph_prints_and_writes_the_table(tmp_path, ulpes_domain):
    out = tmp_path / "bench.json"
    res = subprocess.run([sys.executable, str(REPO / "scripts" / "bench_graph.py"), "--duration",
                          "0.3", "--json", str(out), "--domain", str(ulpes_domain.id)],
                         env=ulpes_domain.env, capture_output=True, text=True, timeout=400)
    assert res.returncode == 0, res.stdout + res.stderr
    rows = json.loads(out.read_text())["rows"]
    assert [(r["mode"], r["record"]) for r in rows] == [
        ("direct", False), ("one-process", False), ("one-process", True), ("per-node", False),
        ("per-node", True)]
    keys = {"mode", "record", "wall_s", "rtf", "us_per_step", "ratio_to_direct", "cpu_us_per_step",
            "peak_rss_mib"}
    for r in rows:
        assert set(r) == keys
        assert r["cpu_us_per_step"] > 0, r  # measured for every mode (run_sim's summary)
        assert r["wall_s"] > 0 and r["rtf"] > 0 and r["us_per_step"] > 0 and r["peak_rss_mib"] > 0
        # wall_s has 4 decimals: the direct row of a 0.3 s window is only ~30 ms
        assert r["rtf"] == pytest.approx(0.3 / r["wall_s"], rel=1e-2)
    assert rows[0]["ratio_to_direct"] == 1.0
    for line in ("direct", "one-process", "per-node", "RTF", "µs/step"):
        assert line in res.stdout
    # the model's physics calls, timed inside the running loop and alone (both measured)
    budget = json.loads(out.read_text())["budget_us"]
    physics = [us for name, us in budget.items() if name.startswith(bench.SUB_ROW)]
    assert len(physics) == 2 and all(us > 0 for us in physics), budget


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
                                                                            ulpes_run,
                                                                            ulpes_domain):
    """The hosted recorder takes the graph's own per-step messages at their publishers; what a
    process outside the graph publishes, on a topic of the graph or a new one, is recorded too,
    and nothing twice."""
    with ulpes_run.start(scenario="case1", law="uptac", duration=60.0,
                         composition="one-process",
                         args=["--domain", str(ulpes_domain.id)]) as running:
        running.wait_for_sim_time(1.0)
        client = processes.start([sys.executable, "-c", _OUTSIDE], ulpes_domain.env)
        log, _ = client.communicate(timeout=90)
        assert "sent and acknowledged" in log, log
        running.interrupt()
        run = running.result(timeout=60)
    assert run.exit_code == 130, run.output
    graph_log = (run.folder / "logs" / "graph.log").read_text()
    assert "/ulpes/inner/state: a publisher outside this process" in graph_log
    cols = step_columns(run, ["/ulpes/inner/state", "/ulpes/exo/joint_states", "/outside/notes"])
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


def test_an_outside_reader_that_joins_a_one_process_run_midway_gets_every_step_on(ulpes_graph):
    """Every reader of the run is hosted, so the per-step writers go to DDS only while a reader
    outside the process is matched (topics.contained_topics): a reader that joins mid-run gets
    the steps from its match on (no replay of those written while nobody outside listened),
    and the hosted recorder gets every step."""
    nodes = ["recorder", "outer_loop", "inner_loop", "plant"]
    with ulpes_graph(nodes=nodes, duration=8.0, composition="one-process") as g:
        assert g.wait_for_step(1000) >= 1000
        first = g.wait_for_topic("/ulpes/inner/state", count=1, timeout=60)
        last = g.wait_for_topic("/ulpes/inner/state", count=200, timeout=60)
        g.wait_for_end()
    stamp = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in (first, last)]
    assert 1.0 <= stamp[0] < stamp[1], stamp   # live steps, after the reader joined
    assert g.run.ok, g.run.status
    assert g.run.metrics["missing_steps"]["/ulpes/inner/state"] == 0
