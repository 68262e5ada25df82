#!/usr/bin/env python3
"""Run the ULPES-Sim graph for one scenario, record it to MCAP, print and save a summary.

    python3 scripts/run_sim.py [--scenario case1|case2i|case2ii|case3|FILE.yaml] [--law NAME]
                               [--params FILE ...] [--set NODE.PARAM=VALUE ...]
                               [--duration 40] [--seed 0] [--out DIR] [--gui] [--no-record]
                               [--nodes N1,N2 | --join] [--domain N] [--discovery SPEC]

The parameters (scenario, overlays, --set, defaults) are checked against every node's declared
schema before anything starts: every error is listed with file, line and key (exit status 2).

Starts the recorder, outer-loop, inner-loop and plant nodes on a private ROS_DOMAIN_ID with
localhost-only discovery — as nodes of one process on one executor (``--composition
one-process``, the default) or as one process per node (``--composition per-node``) — shows
progress (sim time, real-time factor), stops when the scenario's duration is reached and shuts
every node down. Ctrl-C or a node that dies or raises stops the whole graph (the node is named
with its own message and last log lines; exit status 1; 3 when the plant's divergence guard
stopped the run). Writes
into the run folder: ``params.yaml`` (the effective parameters), ``bag/`` (rosbag2-style MCAP),
``logs/<node>.log``, ``summary.json``, ``hosts.json`` and ``plots/*.png``.

Across hosts (README, "Across hosts"): ``--nodes plant,recorder`` starts only those here and waits
for the others, which another computer starts with ``--join`` (the same scenario, overlays and
seed); ``--discovery subnet|peers=ADDR|server=ADDR`` lets the hosts find each other, and
``--domain N`` (the same on both) is required unless discovery is a server.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402


def main(argv=None) -> int:
    from ulpes_bringup.run import main as run_main

    return run_main(argv, repo=_bootstrap.REPO)


if __name__ == "__main__":
    _bootstrap.ensure()
    status = main()
    from ulpes_bringup.processes import exit_process

    exit_process(status)  # the run is over: no teardown of the interpreter's modules
