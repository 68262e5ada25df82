#!/usr/bin/env python3
"""Case 3 against the reflected actuator inertia J_r, per control law (issue 14).

    python3 scripts/jr_study.py [--jr 0.3,0.4,0.5,0.6,0.75,1.0,1.25,1.5]
                                [--laws uptac,tde_smc,blf_smc] [--seeds 4] [--duration 40]
                                [--out results/jr_case3] [--ray-address ADDR] [--serial] [--reuse]

A thin front end: the study is ``ulpes_experiments.jr_study``
(ros2_ws/src/ulpes_experiments), its runs are Ray tasks (a local instance, or the cluster of
--ray-address / $RAY_ADDRESS).
``--help`` lists every option.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

if __name__ == "__main__":
    _bootstrap.ensure()
    from ulpes_experiments.jr_study import main
    sys.exit(main(repo=_bootstrap.REPO))
