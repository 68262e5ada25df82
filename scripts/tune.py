#!/usr/bin/env python3
"""Tune every law's control gains on the same engine, budget, seeds and objective.

    python3 scripts/tune.py --scenario case1|case3|FILE --laws uptac,tde_smc,blf_smc,ipd
                            --trials N [--seeds K] [--duration S] [--objective NAME] [--out DIR]
                            [--ray-address ADDR] [--resume] [--serial]

A thin front end: the study is ``ulpes_experiments.tune`` (ros2_ws/src/ulpes_experiments), its
runs are Ray tasks (a local instance, or the cluster of --ray-address / $RAY_ADDRESS).
``--help`` lists every option; docs/tuning.md explains the design.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

if __name__ == "__main__":
    _bootstrap.ensure()
    from ulpes_experiments.tune import main
    sys.exit(main(repo=_bootstrap.REPO))
