"""CPU time per step of a run's processes (run_sim's ``cpu_per_step_us``)."""
import os
import subprocess
import sys

import pytest

from ulpes_bringup.processes import group_cpu_s
from ulpes_bringup.run import cpu_per_step_us

# A process group of two: the leader burns CPU, its child too; each says when it is done.
_BURN = """
import os, subprocess, sys, time
def burn(s):
    end = time.process_time() + s
    while time.process_time() < end:
        pass
child = subprocess.Popen([sys.executable, "-c",
    "import time\\nend = time.process_time() + 0.4\\nwhile time.process_time() < end: pass\\n"
    "print('child done', flush=True)\\ntime.sleep(60)"], stdout=sys.stdout)
burn(0.4)
print('leader done', flush=True)
time.sleep(60)
"""


def test_group_cpu_counts_every_live_process_of_the_group():
    proc = subprocess.Popen([sys.executable, "-c", _BURN], stdout=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        seen = {proc.stdout.readline().strip(), proc.stdout.readline().strip()}
        assert seen == {"leader done", "child done"}
        cpu = group_cpu_s([proc.pid, os.getpgid(0)])
        # both processes' 0.4 s, not the leader's alone (and not this test's own group's)
        assert cpu[proc.pid] >= 0.75
        assert os.getpgid(0) in cpu  # this process is live in its own group
    finally:
        os.killpg(proc.pid, 9)
        proc.wait()


def test_group_cpu_leaves_out_a_group_without_a_process():
    proc = subprocess.Popen([sys.executable, "-c", "pass"], start_new_session=True)
    proc.wait()  # reaped: nothing of its group is left in /proc
    assert group_cpu_s([proc.pid]) == {}


def test_cpu_per_step_is_the_difference_over_the_steps_and_adds_up():
    start = {"plant": 1.0, "recorder": 2.0, "gone": 0.5}
    end = {"plant": 3.0, "recorder": 2.5, "late": 1.0}
    per = cpu_per_step_us(start, end, 10_000)
    assert per == {"plant": 200.0, "recorder": 50.0, "total": 250.0}


@pytest.mark.parametrize("steps", [1, 40_000])
def test_cpu_per_step_of_no_change_is_zero(steps):
    assert cpu_per_step_us({"a": 1.0}, {"a": 1.0}, steps) == {"a": 0.0, "total": 0.0}
