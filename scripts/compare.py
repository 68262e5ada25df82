#!/usr/bin/env python3
"""Run one scenario with several control laws and compare them like the paper's Table 3.

    python3 scripts/compare.py --scenario case1 --laws uptac,tde_smc,blf_smc [--out DIR] [--reuse]
                               [--duration S] [--seed N] [--ray-address ADDR] [--serial]

A thin front end: the study is ``ulpes_experiments.compare`` (ros2_ws/src/ulpes_experiments), its
runs are Ray tasks (a local instance, or the cluster of --ray-address / $RAY_ADDRESS).
``--help`` lists every option.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

if __name__ == "__main__":
    _bootstrap.ensure()
    from ulpes_experiments.compare import main
    sys.exit(main(repo=_bootstrap.REPO))
