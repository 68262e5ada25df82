#!/usr/bin/env python3
"""Start one ULPES-Sim node by itself, for users who wire their own graph.

    python3 scripts/start_node.py plant|outer_loop|inner_loop|recorder
                                  [--params-file F] [--domain N] [--discovery SPEC]
                                  [--ros-args ...]

The node runs in the foreground with the workspace environment (set up on first use). All nodes
take ``use_sim_time`` from the params file (the scenario files set it for every node); a run
folder's ``params.yaml`` gives a node the run's effective parameters, e.g. to join a run split
across hosts (README, Across hosts). ``--domain`` and ``--discovery`` (as run_sim's) set the ROS
domain and discovery; without them the environment's ROS variables are used.
"""
import argparse
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import _bootstrap  # noqa: E402


def node_command(name: str, params_file: str | None = None, ros_args: list[str] = ()) -> list[str]:
    """argv that runs node ``name`` (inside the workspace environment)."""
    from ulpes_bringup.nodes import node_command as command

    return command(name, params_file, ros_args)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    from ulpes_bringup.nodes import NODES

    parser.add_argument("name", choices=sorted(NODES))
    parser.add_argument("--params-file", help="ROS 2 parameter YAML (e.g. scenarios/case1.yaml)")
    parser.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID")
    parser.add_argument("--discovery", default=None, metavar="SPEC",
                        help="localhost, subnet, peers=ADDR[,ADDR] or server=ADDR[:PORT] "
                             "(as run_sim's; default: $ULPES_DISCOVERY, else the environment's "
                             "ROS variables)")
    args, rest = parser.parse_known_args()
    if args.params_file and not Path(args.params_file).is_file():
        parser.error(f"--params-file {args.params_file}: no such file")
    if args.params_file:  # broken YAML: file, line and what is wrong (rcl would only say "failed")
        from ulpes_bringup.scenario import ScenarioError, load_parameter_file
        try:
            load_parameter_file(args.params_file)
        except ScenarioError as exc:
            print(f"start_node: {exc}", file=sys.stderr)
            return 2
    env = dict(os.environ)
    from ulpes_bringup.hosts import DISCOVERY_ENV, DiscoveryError, parse_discovery
    if args.discovery is not None or os.environ.get(DISCOVERY_ENV):
        try:
            env = parse_discovery(args.discovery).environment(env)
        except DiscoveryError as exc:
            parser.error(str(exc))
    if args.domain is not None:
        env["ROS_DOMAIN_ID"] = str(args.domain)
    argv = node_command(args.name, args.params_file, rest)
    os.execve(argv[0], argv, env)


if __name__ == "__main__":
    _bootstrap.ensure()
    sys.exit(main())
