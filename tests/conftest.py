"""Shared fixtures for integration tests: a private ROS domain and process cleanup."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "scripts"))

# Domains 20-59 belong to tests/ (the record package's tests use 60-69); each test reserves one
# host-wide for its duration (ulpes_testing's reservation, as run_sim's), so concurrent test
# runs (pytest -n 2, two clones) never share one. 10-14 are the domain-reservation tests'
# (run_sim reserves from 70-101 by default).
TEST_DOMAINS = "20-59"


@pytest.fixture
def ros_env():
    """Environment for child processes: own ROS_DOMAIN_ID, discovery on localhost only."""
    from ulpes_testing.domain import reserve

    with reserve(TEST_DOMAINS) as domain:
        yield dict(domain.env)


class Processes:
    """Starts child processes in their own process groups and always kills them at the end."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def start(self, args, env, **kw) -> subprocess.Popen:
        from ulpes_bringup.processes import die_with_parent, prepare_die_with_parent

        prepare_die_with_parent()  # SIGTERM when the test process dies, even by SIGKILL
        kw = {"stdout": subprocess.PIPE, "stderr": subprocess.STDOUT, "text": True, **kw}
        p = subprocess.Popen(args, env=env, start_new_session=True, preexec_fn=die_with_parent,
                             **kw)
        self.procs.append(p)
        return p

    def cleanup(self):
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 5
        for p in self.procs:
            try:
                p.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


@pytest.fixture
def processes():
    procs = Processes()
    yield procs
    procs.cleanup()
