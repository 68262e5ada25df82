#!/usr/bin/env python3
"""Run the ULPES-Sim graph (plant, outer loop, inner loop, recorder) for one scenario."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

if __name__ == "__main__":
    _bootstrap.ensure()
    print("run_sim: the graph is not wired yet (issues 3-5); the environment is ready.")
    sys.exit(1)
