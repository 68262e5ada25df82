"""Shared fixtures for integration tests: a private ROS domain and process cleanup."""
from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO / "scripts"))

# Domains 20-59 belong to tests/ (the record package's tests use 60-69); each test gets its own.
# 10-14 are the domain-reservation tests' (run_sim reserves from 70-101 by default).
_domains = itertools.count(20 + (os.getpid() % 4) * 10)


@pytest.fixture
def ros_env():
    """Environment for child processes: own ROS_DOMAIN_ID, discovery on localhost only."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(next(_domains))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["RCUTILS_LOGGING_BUFFERED_STREAM"] = "0"
    return env


def _die_with_parent() -> None:
    """In the child: SIGTERM when the test process dies, even by SIGKILL (no orphans)."""
    import ctypes
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG


class Processes:
    """Starts child processes in their own process groups and always kills them at the end."""

    def __init__(self):
        self.procs: list[subprocess.Popen] = []

    def start(self, args, env, **kw) -> subprocess.Popen:
        kw = {"stdout": subprocess.PIPE, "stderr": subprocess.STDOUT, "text": True, **kw}
        p = subprocess.Popen(args, env=env, start_new_session=True, preexec_fn=_die_with_parent,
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
