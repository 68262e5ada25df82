#!/usr/bin/env python3
"""Start a Ray node for ULPES-Sim studies: `ray start` in this repository's environment, with the
node's graph slots declared.

    python3 scripts/ray_node.py --head [--port 6379] [--slots N] [ray start options ...]
    python3 scripts/ray_node.py --address HEAD:6379 [--slots N] [ray start options ...]

The node's Ray workers inherit the environment set up here (the venv and the built ros2_ws), so
they can run the graph; the repository must be at the same path on every node (and the study's
--out on a filesystem they share, see README "Studies"). ``--slots N`` sets the node's
``ulpes_graph_slots`` resource, the number of graphs it runs at once (default: min(cores, free ROS
domain IDs on this host); on one host shared by several Ray nodes, split the host's slots between
them). Other options go to ``ray start`` unchanged (e.g. ``--num-cpus``, ``--block``); stop the
node with ``ray stop`` (all Ray processes of this user) or, with ``--block``, by ending this
command.
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402


def main(argv: list[str]) -> int:
    import json
    import os

    from ulpes_experiments.engine import GRAPH_SLOTS, graph_slots, use_token_auth

    slots = None
    rest: list[str] = []
    it = iter(argv)
    for a in it:
        if a == "--slots":
            slots = int(next(it))
        elif a.startswith("--slots="):
            slots = int(a.split("=", 1)[1])
        else:
            rest.append(a)
    if not any(a == "--head" or a.startswith("--address") for a in rest):
        print("ray_node: give --head or --address HEAD:PORT", file=sys.stderr)
        return 2
    if any(a.startswith("--resources") for a in rest):
        print("ray_node: --resources is set here (use --slots N)", file=sys.stderr)
        return 2
    slots = slots or graph_slots()
    if any(a.startswith("--address") for a in rest):
        use_token_auth()  # the head enables token authentication; a joining node must use it
    ray = Path(sys.executable).parent / "ray"
    cmd = [str(ray), "start", *rest, "--resources", json.dumps({GRAPH_SLOTS: slots})]
    print(f"ray_node: {' '.join(cmd)}", file=sys.stderr, flush=True)
    os.execv(str(ray), cmd)
    return 0


if __name__ == "__main__":
    _bootstrap.ensure()
    sys.exit(main(sys.argv[1:]))
