"""``python3 scripts/bench.py SUBCOMMAND [options]``: every benchmark, one subcommand each.

Each subcommand is a module of this package with a ``main(argv)``; ``bench.py SUBCOMMAND
--help`` gives its options. The scripts each one replaced (``scripts/bench_graph.py`` ...) stay
as shims that call ``bench.py`` with their subcommand (``OLD_SCRIPTS``), so their commands keep
working. Benchmarks print figures; they are never tests.
"""
from __future__ import annotations

import importlib
import sys

#: subcommand -> (module of ulpes_bench, what it measures)
SUBCOMMANDS = {
    "graph": ("graph", "Case 1 in the direct loop and both compositions, with and without the "
                       "recorder; the per-step budget of a recorded one-process step"),
    "plant": ("plant", "µs per plant step (Case 1, Case 3, substeps, no armature) and its "
                       "pybullet calls alone"),
    "controllers": ("controllers", "µs per inner-loop step per law, closed loop"),
    "cdr": ("cdr", "the per-step messages published as rclpy objects and as CDR bytes"),
    "compiled": ("compiled", "the direct loop on Cython-compiled copies of the per-step modules "
                             "against pure Python"),
    "visualization": ("visualization", "µs per update of the plant's visual topics"),
    "live": ("live", "real-time factor with the visual topics off, on, and on with a live "
                     "Foxglove client"),
    "recorder": ("recorder", "what the recorder sustains (messages recorded, CPU share, "
                             "backlog)"),
    "bag": ("bag", "one bag read by our reader and by rosbags, mcap and small-mcap; metrics "
                   "and figures"),
    "overhead": ("overhead", "what run_sim costs around its graph: start-up, metrics, figures, "
                             "exit"),
    "studies": ("studies", "the studies' wall time, one run at a time against Ray"),
}
#: the scripts the subcommands replaced (each now calls bench.py with its subcommand)
OLD_SCRIPTS = {"bench_graph.py": "graph", "bench_plant.py": "plant",
               "bench_controllers.py": "controllers", "bench_cdr.py": "cdr",
               "bench_compiled_model.py": "compiled", "bench_visualization.py": "visualization",
               "bench_live_view.py": "live", "bench_bag.py": "bag",
               "bench_run_overhead.py": "overhead", "bench_studies.py": "studies"}


def usage() -> str:
    width = max(map(len, SUBCOMMANDS))
    lines = ["usage: python3 scripts/bench.py SUBCOMMAND [options]   (SUBCOMMAND --help: its "
             "options)", "", "subcommands:"]
    lines += [f"  {name:{width}s}  {what}" for name, (_, what) in SUBCOMMANDS.items()]
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        print(f"bench.py: unknown subcommand {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(f"{__package__}.{SUBCOMMANDS[name][0]}")
    return int(module.main(rest) or 0)
