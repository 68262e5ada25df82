#!/usr/bin/env python3
"""Run the whole ULPES-Sim test suite (unit, integration, fault tests), headless.

    python3 scripts/run_tests.py [--serial] [--skip-slow] [pytest arguments ...]

Sets up the environment first (scripts/_bootstrap.py: venv, ROS 2 wheels, colcon build; a no-op
when nothing changed), then runs the unit tests, the integration tests (both in parallel,
pytest-xdist) and the tests marked ``serial``, one phase after the other; any pytest arguments
pass through (``-k funnel``, ``-m "not integration"``, a path, your own test folder).
``--serial`` runs one test at a time; ``--skip-slow`` leaves out the tests marked ``slow``;
``$ULPES_TEST_WORKERS`` sets the integration workers. The logic is ``ulpes_bringup.suite``.
"""
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

if __name__ == "__main__":
    _bootstrap.ensure()
    from ulpes_bringup.suite import run

    # Integration tests pick their own ROS_DOMAIN_ID; discovery never leaves this machine.
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(run(sys.argv[1:], _bootstrap.REPO, _bootstrap.test_paths()))
