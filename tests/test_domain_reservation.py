"""Host-wide ROS domain reservation with more concurrent runs than a deliberately small range
allows (one ID, 14, outside every other range of the repository): without waiting the extra run
fails clearly before it starts a node; with waiting the runs queue, and each records exactly what
it records alone (no cross-talk)."""
import json
import os
import sys
import time

import pytest

from conftest import REPO

pytestmark = pytest.mark.integration
RUN_SIM = str(REPO / "scripts" / "run_sim.py")
METRICS = ("mean_abs_tracking_error", "mean_abs_assist_torque_error", "max_abs_motor_torque",
           "inner_loop_steps", "message_counts")


def _start(processes, out, wait, seed=1):
    env = dict(os.environ, ULPES_DOMAIN_RANGE="14")
    env.pop("ROS_DOMAIN_ID", None)
    return processes.start([sys.executable, RUN_SIM, "--scenario", "case1", "--duration", "1",
                            "--seed", str(seed), "--out", str(out), "--quiet", "--no-plots",
                            "--domain-wait", str(wait)], env)


def _wait_for_domain(proc) -> str:
    """run_sim's first line about the run names its domain once it holds the reservation."""
    seen = []
    for line in proc.stdout:
        seen.append(line)
        if "ROS_DOMAIN_ID" in line:
            return line.rsplit("ROS_DOMAIN_ID", 1)[1].strip()
        assert len(seen) < 20, "".join(seen)
    raise AssertionError("run_sim ended before naming its domain:\n" + "".join(seen))


def test_runs_beyond_the_range_fail_clearly_or_queue_without_cross_talk(tmp_path, processes):
    first = _start(processes, tmp_path / "a", wait=0)
    assert _wait_for_domain(first) == "14"
    # the only ID is held: a run that may not wait stops at once, naming the range
    t0 = time.monotonic()
    refused = _start(processes, tmp_path / "b", wait=0)
    out, _ = refused.communicate(timeout=60)
    assert refused.returncode != 0 and time.monotonic() - t0 < 30
    assert "no free ROS_DOMAIN_ID in 14-14" in out, out
    assert not (tmp_path / "b" / "logs" / "plant.log").exists()  # no node was started
    # a run that may wait queues behind the first and gets the ID when it is released
    queued = _start(processes, tmp_path / "c", wait=120)
    out_first, _ = first.communicate(timeout=120)
    out_queued, _ = queued.communicate(timeout=180)
    assert first.returncode == 0, out_first
    assert queued.returncode == 0, out_queued
    assert "waiting up to 120 s" in out_queued and "ROS_DOMAIN_ID 14" in out_queued
    a, c = (json.loads((tmp_path / d / "summary.json").read_text())["metrics"] for d in "ac")
    for key in METRICS:  # same scenario and seed: the same recording, so nobody cross-talked
        assert a[key] == c[key], key
