#!/usr/bin/env python3
"""Run the whole ULPES-Sim test suite (unit, integration, fault tests), headless.

    python3 scripts/run_tests.py [pytest arguments ...]

Sets up the environment first (scripts/_bootstrap.py: venv, ROS 2 wheels, colcon build; a no-op
when nothing changed). With no arguments it runs every package's ``test/`` folder and the
repository's ``tests/``; any arguments are passed to pytest unchanged (e.g. ``-k funnel``,
``-m "not integration"``, a path). Paths inside the repository are relative to it; a test folder
outside it (your own tests, using the ``ulpes_testing`` plugin) runs from where you called this,
so its paths and ``--junitxml`` are yours. Exit code 5 (no tests collected) is reported as a
failure.
"""
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

_bootstrap.ensure()

import pytest  # noqa: E402  (available only inside the venv)

REPO = _bootstrap.REPO
# Integration tests pick their own ROS_DOMAIN_ID; discovery never leaves this machine.
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("MPLBACKEND", "Agg")


def _paths(args: list[str], base: Path) -> list[Path]:
    """The arguments that name an existing file or folder relative to ``base``."""
    return [(base / a.split("::")[0]).resolve() for a in args
            if not a.startswith("-") and (base / a.split("::")[0]).exists()]


args = sys.argv[1:]
# A test folder outside the repository (a user's own tests, with the ulpes_testing plugin):
# pytest runs where it was called from, so its paths, --junitxml and rootdir are the caller's.
outside = [p for p in _paths(args, Path.cwd()) if REPO != p and REPO not in p.parents]
if not outside:
    os.chdir(REPO)
    if not _paths(args, REPO):
        args = _bootstrap.test_paths() + args
code = pytest.main(args)
if code == pytest.ExitCode.NO_TESTS_COLLECTED:
    print("run_tests: no tests were collected; treating that as a failure", file=sys.stderr)
    code = 1
sys.exit(int(code))
