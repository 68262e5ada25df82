#!/usr/bin/env python3
"""Benchmark the graph against the middleware-free floor (Case 1, UPTAC).

    python3 scripts/bench_graph.py [--duration 10] [--json FILE]
                                   [--modes direct,one-process,per-node]

Runs the same window in a direct loop (plant model, outer loop, inner loop called in order, no
middleware), the one-process graph and the per-node graph, each graph with and without recording,
and prints wall time, real-time factor, µs per step, ratio to the direct loop, CPU time per step
(every process of the mode, all threads: run_sim's ``cpu_per_step_us``) and peak memory.
``--json FILE`` writes ``{"rows": [{"mode", "record", "wall_s", "rtf", "us_per_step",
"ratio_to_direct", "cpu_us_per_step", "peak_rss_mib"}, ...]}``. The code is ``ulpes_bringup.bench``.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402


def main(argv=None) -> int:
    from ulpes_bringup.bench import main as bench_main

    return bench_main(argv, repo=_bootstrap.REPO)


if __name__ == "__main__":
    _bootstrap.ensure()
    sys.exit(main())
