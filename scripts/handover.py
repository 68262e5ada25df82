#!/usr/bin/env python3
"""The cycle-change transient with and without the smooth hand-over (paper Sect. 4.3, future work).

    python3 scripts/handover.py [--scenarios case1,case3] [--duration 40] [--out results/handover]
                                [--reuse] [--before 0.1] [--after 1.0] [--seed N]

A thin front end: the study is ``ulpes_experiments.handover`` (ros2_ws/src/ulpes_experiments), its
runs are Ray tasks (a local instance, or the cluster of --ray-address / $RAY_ADDRESS).
``--help`` lists every option.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

if __name__ == "__main__":
    _bootstrap.ensure()
    from ulpes_experiments.handover import main
    sys.exit(main(repo=_bootstrap.REPO))
