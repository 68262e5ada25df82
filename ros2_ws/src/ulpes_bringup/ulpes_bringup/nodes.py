"""The graph's nodes: name -> (package, console script), and the argv that starts one."""
from __future__ import annotations

import sys
from pathlib import Path

#: node name -> (package, console script); also the order run_sim starts them in.
NODES = {
    "recorder": ("ulpes_record", "recorder"),
    "outer_loop": ("ulpes_control", "outer_loop"),
    "inner_loop": ("ulpes_control", "inner_loop"),
    "plant": ("ulpes_sim", "plant"),
}
NODE_ORDER = tuple(NODES)
#: Started only on request (run_sim --live): the Foxglove live view.
OPTIONAL_NODES = {"live": ("ulpes_record", "live")}


def executable(name: str) -> Path:
    """The console script of node ``name`` in the sourced workspace (``lib/<pkg>/<script>``)."""
    from ament_index_python.packages import get_package_prefix

    package, script = {**NODES, **OPTIONAL_NODES}[name]
    return Path(get_package_prefix(package)) / "lib" / package / script


def qualify_overrides(name: str, ros_args: list[str]) -> list[str]:
    """``-p law:=ipd`` -> ``-p inner_loop:law:=ipd``: rcl files a bare ``-p`` under ``/**``, and a
    node's own section of a params file beats ``/**`` whatever the order, so the command line's
    override would lose to the file. Qualified with the node's name, the last word on the command
    line wins, as ``ros2 run`` users expect. Already qualified ones are left alone."""
    out, i = [], 0
    args = list(ros_args)
    while i < len(args):
        arg = args[i]
        if arg in ("-p", "--param") and i + 1 < len(args):
            rule = args[i + 1]
            key = rule.split(":=", 1)[0]
            if ":=" in rule and ":" not in key:
                rule = f"{name}:{rule}"
            out += [arg, rule]
            i += 2
            continue
        out.append(arg)
        i += 1
    return out


def node_command(name: str, params_file: str | Path | None = None,
                 ros_args: list[str] = ()) -> list[str]:
    """argv that runs node ``name`` with this interpreter (the venv's, workspace sourced).

    ``ros_args`` after ``params_file``, and every bare ``-p`` qualified with the node's name
    (:func:`qualify_overrides`), so a ``-p`` wins over the file."""
    args = [sys.executable, str(executable(name))]
    extra = list(ros_args)
    if extra and extra[0] == "--ros-args":
        extra = extra[1:]
    return args + _ros_args(params_file, qualify_overrides(name, extra))


def _ros_args(params_file: str | Path | None, extra: list[str]) -> list[str]:
    """``--ros-args [--params-file F] EXTRA...``, or nothing when there is neither."""
    if not (params_file or extra):
        return []
    return ["--ros-args", *(["--params-file", str(params_file)] if params_file else []), *extra]


#: run_sim's --composition choices. one-process: plant, outer and inner loop in one process on
#: one executor (ulpes_bringup.composition); per-node: one process per node (NODES).
COMPOSITIONS = ("one-process", "per-node")
DEFAULT_COMPOSITION = "one-process"
#: Name (and log file) of the one-process graph's process.
GRAPH_PROCESS = "graph"
#: Whether the recorder joins the one-process graph: yes. Measured (README, Performance): in its
#: own process it falls behind a graph that runs several times faster than real time (it takes
#: ~8 messages per step in Python; the lag grew to seconds in 10 s runs and the run's end waited
#: for it to drain), and past its subscriptions' depth it would lose steps. Hosted, its takes run
#: in step with the lock-step loop on the one executor: the bag is complete when the run ends,
#: and the graph needs one process (~70 MiB) less.
RECORDER_IN_GRAPH = True
#: The nodes of the one-process graph (start order of ulpes_bringup.composition).
GRAPH_NODES = ("outer_loop", "inner_loop", "plant")


def graph_command(nodes, params_file: str | Path | None = None,
                  ros_args: list[str] = (), unrecorded: bool = False) -> list[str]:
    """argv that runs ``nodes`` in one process (ulpes_bringup.composition); ``unrecorded``: the
    run has no recorder anywhere (composition's ``--unrecorded``)."""
    args = [sys.executable, "-m", "ulpes_bringup.composition", "--nodes", ",".join(nodes)]
    if unrecorded:
        args.append("--unrecorded")
    return args + _ros_args(params_file, [a for a in ros_args if a != "--ros-args"])


def process_plan(composition: str, params_file, record: bool,
                 recorder_in_graph: bool = RECORDER_IN_GRAPH,
                 nodes=None) -> list[tuple[str, list[str]]]:
    """[(process name, argv)] in start order: the recorder (when recording and not hosted)
    first, the plant last (per-node) or the one-process graph last. ``nodes``: only these of
    the graph's nodes (a run split across hosts, ``run_sim --nodes``); None: all of them."""
    if composition not in COMPOSITIONS:
        raise ValueError(f"composition {composition!r}: one of {COMPOSITIONS}")
    here = set(NODE_ORDER if nodes is None else nodes)
    unknown = here - set(NODE_ORDER)
    if unknown:
        raise ValueError(f"unknown node(s) {sorted(unknown)}: known {', '.join(NODE_ORDER)}")
    if not record:
        here.discard("recorder")
    if composition == "per-node":
        return [(n, node_command(n, params_file)) for n in NODE_ORDER if n in here]
    plan = []
    hosted = [n for n in GRAPH_NODES if n in here]
    if "recorder" in here and recorder_in_graph and hosted:
        hosted.insert(0, "recorder")
    elif "recorder" in here:
        plan.append(("recorder", node_command("recorder", params_file)))
    if hosted:
        plan.append((GRAPH_PROCESS, graph_command(hosted, params_file, unrecorded=not record)))
    return plan
