#!/usr/bin/env python3
"""Regenerate the parameter tables of ``ros2_ws/src/*/doc/*.md`` from the nodes' ParamSpec tables.

    python3 scripts/gen_param_docs.py            # rewrite the generated blocks
    python3 scripts/gen_param_docs.py --check    # exit 1 with a diff when a block is out of date

The logic (which node declares which tables, the markers, the table format) is
``ulpes_bringup.param_docs``.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402

if __name__ == "__main__":
    _bootstrap.ensure()
    from ulpes_bringup.param_docs import main

    sys.exit(main(["--src", str(_bootstrap.WS / "src"), *sys.argv[1:]]))
