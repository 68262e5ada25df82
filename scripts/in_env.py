#!/usr/bin/env python3
"""Run a command inside the project's environment: the venv, the ROS 2 wheels and the workspace
sourced (set up first if needed, as by every script here).

    python3 scripts/in_env.py python ros2_ws/src/ulpes_record/test/test_record_metrics.py
    python3 scripts/in_env.py ros2 topic list
    python3 scripts/in_env.py bash          # a shell with the environment
"""
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    _bootstrap.ensure()  # re-executes this script inside the environment
    try:
        os.execvp(sys.argv[1], sys.argv[1:])
    except FileNotFoundError:
        sys.exit(f"in_env: no command {sys.argv[1]!r} on the environment's PATH")
