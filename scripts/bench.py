#!/usr/bin/env python3
"""Every benchmark of ULPES-Sim, one subcommand each; figures, never tests.

    python3 scripts/bench.py --help                    # the subcommands
    python3 scripts/bench.py graph --duration 40 --json docs/results/bench_graph/DATE_TIME.json
    python3 scripts/bench.py SUBCOMMAND --help         # its options

Subcommands: graph, plant, controllers, cdr, compiled, visualization, live, recorder, bag,
overhead, studies (docs/performance.md says what each measures). The code is the
``ulpes_bench`` package (``ulpes_bench.cli``); the old ``scripts/bench_*.py`` call this script
with their subcommand.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

if __name__ == "__main__":
    _bootstrap.ensure()
    from ulpes_bench.cli import main

    sys.exit(main(sys.argv[1:]))
