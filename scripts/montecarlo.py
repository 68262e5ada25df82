#!/usr/bin/env python3
"""Monte-Carlo runs of a scenario over seeds, per control law (default: Case 3, Table 4).

    python3 scripts/montecarlo.py [--scenario case3] [--laws uptac,tde_smc,blf_smc] [--seeds 32]
                                  [--first-seed 0] [--duration S] [--out results/montecarlo]
                                  [--ray-address ADDR] [--serial] [--reuse]

A thin front end: the study is ``ulpes_experiments.montecarlo`` (ros2_ws/src/ulpes_experiments), its
runs are Ray tasks (a local instance, or the cluster of --ray-address / $RAY_ADDRESS).
``--help`` lists every option.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

if __name__ == "__main__":
    _bootstrap.ensure()
    from ulpes_experiments.montecarlo import main
    sys.exit(main(repo=_bootstrap.REPO))
