"""run_sim.py end to end: a short Case-1 graph, recorded, checked with an independent reader.

The runs come from the ulpes_testing plugin's ``ulpes_run`` (run_sim in its own process group,
a reserved domain, the Run with status, output, summary and bag); the bag is read here with
rosbags, not our code."""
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
from ulpes_record.metrics import PER_STEP_TOPICS
from ulpes_testing import processes_of

pytestmark = pytest.mark.integration
INSPECT = str(REPO / "scripts" / "inspect_bag.py")
PER_STEP = PER_STEP_TOPICS  # test_composition imports this name


def _graph_processes(out: Path) -> list[int]:
    """PIDs of the processes started for this run (their command line names the run folder),
    run_sim's own left out."""
    return [pid for pid, cmd in processes_of(out).items() if "run_sim.py" not in cmd]


def _register_schema_types(store, type_name: str, schema: str) -> None:
    """Register ``type_name`` and its nested types from a ros2msg schema text (rosbag2 layout)."""
    from rosbags.typesys import get_types_from_msg

    parts = schema.split("=" * 80 + "\n")
    types = dict(get_types_from_msg(parts[0], type_name))
    for part in parts[1:]:
        header, _, body = part.partition("\n")
        name = header.replace("MSG: ", "").strip()
        if "/msg/" not in name:
            name = name.replace("/", "/msg/")
        types.update(get_types_from_msg(body, name))
    store.register(types)


def _read_with_rosbags(bag: Path):
    """Decode every message with rosbags (not our code); returns {topic: [(log_ns, msg)]}."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    out = {}
    with Reader(bag) as reader:
        for conn in reader.connections:
            # the bag's own schema text carries every definition rosbags needs
            text = conn.msgdef.data if hasattr(conn.msgdef, "data") else conn.msgdef
            _register_schema_types(store, conn.msgtype, text)
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, store.deserialize_cdr(raw, conn.msgtype)))
    return out


@pytest.fixture(scope="module")
def short_run(ulpes_run):
    return ulpes_run(scenario="case1", law="uptac", duration=3.0, plots=True, timeout=240)


def test_short_case1_run_records_every_step(short_run):
    run = short_run
    assert run.exit_code == 0, run.output
    bag = run.folder / "bag"
    assert (bag / "metadata.yaml").is_file() and list(bag.glob("*.mcap")), run.output
    msgs = _read_with_rosbags(bag)
    steps = 3000
    for topic in PER_STEP:
        assert topic in msgs, f"{topic} missing from the bag"
        assert abs(len(msgs[topic]) - steps) <= 1, f"{topic}: {len(msgs[topic])} messages"
        times = [t for t, _ in msgs[topic]]
        assert times == sorted(times), f"{topic}: log times not monotonic"
    assert "/rosout" in msgs and "/diagnostics" in msgs
    summary = json.loads((run.folder / "summary.json").read_text())
    assert summary["recording_gaps"] == []
    assert "recording is incomplete" not in run.output
    # after T_d the tracking error stays inside the funnel (UPTAC's guarantee)
    inner = [m for _, m in msgs["/ulpes/inner/state"]]
    t = np.array([m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in inner])
    e = np.array([m.tracking_error for m in inner])
    lo = np.array([m.funnel_lower for m in inner])
    hi = np.array([m.funnel_upper for m in inner])
    after = t > 0.5
    assert np.all((e[after] > -lo[after]) & (e[after] < hi[after])), \
        f"max |e| after T_d = {np.abs(e[after]).max(axis=0)}"
    torques = np.array([m.motor_torque for _, m in msgs["/ulpes/plant/interaction"]])
    assert np.all(np.abs(torques) <= np.array([20.0, 10.0]) + 1e-12)
    assert np.all(np.isfinite(torques))
    assert not _graph_processes(run.folder)


def test_summary_json_matches_inspect_bag_metrics(short_run):
    run = short_run
    assert run.exit_code == 0, run.output
    summary = json.loads((run.folder / "summary.json").read_text())
    res = subprocess.run([sys.executable, INSPECT, "metrics", str(run.folder / "bag"), "--json"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout) == summary["metrics"]
    for f in ("plots",):
        assert summary.get(f), f"summary has no {f}"
        for p in summary[f]:
            assert Path(p).is_file()


def test_same_seed_gives_identical_metrics(short_run, ulpes_run):
    run = short_run
    assert run.exit_code == 0, run.output
    again = ulpes_run(scenario="case1", law="uptac", duration=3.0, timeout=240)
    assert again.exit_code == 0, again.output
    first = json.loads((run.folder / "summary.json").read_text())["metrics"]
    second = json.loads((again.folder / "summary.json").read_text())["metrics"]
    assert first == second


def test_ctrl_c_stops_everything_and_leaves_a_readable_bag(ulpes_run):
    with ulpes_run.start(scenario="case1", law="uptac", duration=60.0,
                         composition="per-node") as running:
        running.wait_for_sim_time(1.0, timeout=120)
        t0 = time.monotonic()
        running.interrupt()  # Ctrl-C: SIGINT to its process group
        run = running.result(timeout=30)
        assert time.monotonic() - t0 < 20, "shutdown took too long"
    assert run.exit_code == 130, run.output
    assert json.loads((run.folder / "summary.json").read_text())["status"] == "interrupted"
    assert not _graph_processes(run.folder)
    msgs = _read_with_rosbags(run.folder / "bag")
    n = len(msgs["/ulpes/exo/joint_states"])
    assert n >= 1000 and abs(len(msgs["/ulpes/inner/state"]) - n) <= 2


def test_a_node_that_dies_is_named_and_nothing_is_left_behind(ulpes_run):
    with ulpes_run.start(scenario="case1", law="uptac", duration=60.0,
                         composition="per-node") as running:
        running.wait_for_sim_time(1.0, timeout=120)
        victims = [pid for pid in _graph_processes(running.folder)
                   if "inner_loop" in Path(f"/proc/{pid}/cmdline").read_text()]
        assert victims
        os.kill(victims[0], signal.SIGKILL)
        run = running.result(timeout=60)
    assert run.exit_code == 1, run.output
    assert "inner_loop" in run.output and "exited" in run.output
    status = json.loads((run.folder / "summary.json").read_text())["status"]
    assert status == "failed: inner_loop: exited: killed by signal SIGKILL", status
    assert run.status == status
    assert not _graph_processes(run.folder)
    msgs = _read_with_rosbags(run.folder / "bag")
    assert len(msgs["/ulpes/exo/joint_states"]) >= 1000
