#!/usr/bin/env python3
"""Run the integration tests K times with N CPU hogs beside them; per test, how often it failed.

    python3 scripts/stress_tests.py [--hogs 2] [--repeat 3] [pytest args ...]

With no path among the pytest arguments it runs every package's ``test/`` and ``tests/``,
``-m integration``; give a path or ``-k`` to narrow it (e.g. ``tests/test_composition.py -k
bag_equals --repeat 20``). The logic is ``ulpes_bringup.stress``.
"""
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

if __name__ == "__main__":
    _bootstrap.ensure()
    from ulpes_bringup.stress import main

    os.chdir(_bootstrap.REPO)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(main(sys.argv[1:], default_paths=_bootstrap.test_paths()))
