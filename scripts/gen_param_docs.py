#!/usr/bin/env python3
"""Regenerate every generated block: the parameter tables of ``ros2_ws/src/*/doc/*.md`` and the
README's topic table from the nodes' and the graph's tables, and the README's tables of figures
from the newest JSON of each benchmark in ``docs/results/<bench>/``.

    python3 scripts/gen_param_docs.py            # rewrite the generated blocks
    python3 scripts/gen_param_docs.py --check    # exit 1 with a diff when a block is out of date

The logic is ``ulpes_bringup.param_docs`` (which node declares which tables, the markers, the
table format) and ``ulpes_bench.results_docs`` (which benchmark's JSON makes which table).
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

if __name__ == "__main__":
    _bootstrap.ensure()
    from ulpes_bench import results_docs
    from ulpes_bringup import param_docs

    check = ["--check"] if "--check" in sys.argv[1:] else []
    codes = [param_docs.main(["--src", str(_bootstrap.WS / "src"), *sys.argv[1:]]),
             results_docs.main(["--repo", str(_bootstrap.REPO), *check])]
    sys.exit(max(codes))
