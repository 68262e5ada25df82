"""run_sim.py end to end: a short Case-1 graph, recorded, checked with an independent reader."""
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

pytestmark = pytest.mark.integration
RUN_SIM = str(REPO / "scripts" / "run_sim.py")
INSPECT = str(REPO / "scripts" / "inspect_bag.py")
PER_STEP = ("/clock", "/ulpes/exo/joint_states", "/ulpes/patient/joint_states",
            "/ulpes/plant/interaction", "/ulpes/exo/torque_command",
            "/ulpes/outer/assist_reference", "/ulpes/inner/state")


def _run_sim(out: Path, env, *extra, duration=3.0, composition=None):
    """run_sim in the default composition, or ``composition`` (the process tests: per-node)."""
    args = [sys.executable, RUN_SIM, "--scenario", "case1", "--law", "uptac", "--duration",
            str(duration), "--out", str(out), "--quiet", "--domain", env["ROS_DOMAIN_ID"], *extra]
    if composition:
        args += ["--composition", composition]
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, start_new_session=True)


def _graph_processes(out: Path) -> list[int]:
    """PIDs of processes started for this run (their command line names the run folder)."""
    pids = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            except OSError:
                continue
            if str(out) in cmd and "run_sim.py" not in cmd and int(d.name) != os.getpid():
                pids.append(int(d.name))
    return pids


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
def short_run(tmp_path_factory):
    env = dict(os.environ, ROS_DOMAIN_ID="40", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    out = tmp_path_factory.mktemp("run") / "case1-uptac"
    proc = _run_sim(out, env)
    log, _ = proc.communicate(timeout=240)
    return proc.returncode, log, out


def test_short_case1_run_records_every_step(short_run):
    code, log, out = short_run
    assert code == 0, log
    bag = out / "bag"
    assert (bag / "metadata.yaml").is_file() and list(bag.glob("*.mcap")), log
    msgs = _read_with_rosbags(bag)
    steps = 3000
    for topic in PER_STEP:
        assert topic in msgs, f"{topic} missing from the bag"
        assert abs(len(msgs[topic]) - steps) <= 1, f"{topic}: {len(msgs[topic])} messages"
        times = [t for t, _ in msgs[topic]]
        assert times == sorted(times), f"{topic}: log times not monotonic"
    assert "/rosout" in msgs and "/diagnostics" in msgs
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
    assert not _graph_processes(out)


def test_summary_json_matches_inspect_bag_metrics(short_run):
    code, log, out = short_run
    assert code == 0, log
    summary = json.loads((out / "summary.json").read_text())
    res = subprocess.run([sys.executable, INSPECT, "metrics", str(out / "bag"), "--json"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert json.loads(res.stdout) == summary["metrics"]
    for f in ("plots",):
        assert summary.get(f), f"summary has no {f}"
        for p in summary[f]:
            assert Path(p).is_file()


def test_same_seed_gives_identical_metrics(short_run, tmp_path):
    code, log, out = short_run
    assert code == 0, log
    env = dict(os.environ, ROS_DOMAIN_ID="41", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    proc = _run_sim(tmp_path / "again", env, "--no-plots")
    log2, _ = proc.communicate(timeout=240)
    assert proc.returncode == 0, log2
    first = json.loads((out / "summary.json").read_text())["metrics"]
    second = json.loads((tmp_path / "again" / "summary.json").read_text())["metrics"]
    assert first == second


def _wait_for_sim_time(out: Path, seconds: float, timeout: float = 120):
    deadline = time.monotonic() + timeout
    log = out / "logs" / "plant.log"
    while time.monotonic() < deadline:
        if log.is_file() and f"sim_time={seconds:.3f}" in log.read_text():
            return
        time.sleep(0.1)
    raise AssertionError(f"the plant never reached {seconds} s")


def test_ctrl_c_stops_everything_and_leaves_a_readable_bag(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID="42", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    out = tmp_path / "interrupted"
    proc = _run_sim(out, env, duration=60.0, composition="per-node")
    try:
        _wait_for_sim_time(out, 1.0)
        t0 = time.monotonic()
        os.killpg(proc.pid, signal.SIGINT)
        log, _ = proc.communicate(timeout=30)
        assert time.monotonic() - t0 < 20, "shutdown took too long"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130, log
    assert json.loads((out / "summary.json").read_text())["status"] == "interrupted"
    assert not _graph_processes(out)
    msgs = _read_with_rosbags(out / "bag")
    n = len(msgs["/ulpes/exo/joint_states"])
    assert n >= 1000 and abs(len(msgs["/ulpes/inner/state"]) - n) <= 2


def test_a_node_that_dies_is_named_and_nothing_is_left_behind(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID="43", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    out = tmp_path / "crash"
    proc = _run_sim(out, env, duration=60.0, composition="per-node")
    try:
        _wait_for_sim_time(out, 1.0)
        victims = [pid for pid in _graph_processes(out)
                   if "inner_loop" in Path(f"/proc/{pid}/cmdline").read_text()]
        assert victims
        os.kill(victims[0], signal.SIGKILL)
        log, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 1, log
    assert "inner_loop" in log and "exited" in log
    status = json.loads((out / "summary.json").read_text())["status"]
    assert status == "failed: inner_loop: exited: killed by signal SIGKILL", status
    assert not _graph_processes(out)
    msgs = _read_with_rosbags(out / "bag")
    assert len(msgs["/ulpes/exo/joint_states"]) >= 1000
