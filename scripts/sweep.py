#!/usr/bin/env python3
"""Sensitivity sweep on the ROS graph: when does UPTAC's constraint handling pay off?

    python3 scripts/sweep.py [--laws uptac,tde_smc] [--duration 2.0] [--out results/sweep]
                             [--reuse] [--parts a,b,c] [--jr 0.1,0.25,0.5,1,2,4]
                             [--alpha 0.5,1,2] [--eps 1/9,1/7,1/5,1/4]
                             [--offsets 0,5e-4,5e-3,2e-2] [--seed N]

A thin front end: the study is ``ulpes_experiments.sweep`` (ros2_ws/src/ulpes_experiments), its
runs are Ray tasks (a local instance, or the cluster of --ray-address / $RAY_ADDRESS).
``--help`` lists every option.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

if __name__ == "__main__":
    _bootstrap.ensure()
    from ulpes_experiments.sweep import main
    sys.exit(main(repo=_bootstrap.REPO))
