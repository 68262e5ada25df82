#!/usr/bin/env python3
"""Would compiling the per-step model (Cython) make the direct loop faster? A benchmark.

    python3 scripts/bench_compiled_model.py [--duration 10] [--rounds 5]
                                            [--variants compiled,typed] [--json FILE]

Compiles copies of the plant step, the controllers and their laws in a temporary folder (as they
are, and with C-double locals in the hottest functions), runs bench_graph's direct loop on each,
alternated with the pure-Python loop, and prints the median µs per step, the paired ratio and
whether the final state is bit for bit the pure loop's. Nothing in the repository is compiled.
The code is ``ulpes_bringup.bench_compiled``.
"""
from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402


def main(argv=None) -> int:
    from ulpes_bringup.bench_compiled import main as bench_main

    return bench_main(argv, repo=_bootstrap.REPO)


if __name__ == "__main__":
    _bootstrap.ensure()
    sys.exit(main())
