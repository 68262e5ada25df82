#!/usr/bin/env python3
"""The control laws under a deterministic loop delay (plant command.delay_steps; issue 14).

    python3 scripts/delay_study.py [--delays 0,1,2,5,10] [--laws uptac,tde_smc,ipd]
                                   [--scenario case1] [--seeds 1] [--out results/loop_delay]
                                   [--ray-address ADDR] [--serial] [--reuse]

A thin front end: the study is ``ulpes_experiments.delay_study``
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
    from ulpes_experiments.delay_study import main
    sys.exit(main(repo=_bootstrap.REPO))
