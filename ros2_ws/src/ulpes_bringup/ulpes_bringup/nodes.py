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
    extra = qualify_overrides(name, extra)
    if params_file or extra:
        args.append("--ros-args")
        if params_file:
            args += ["--params-file", str(params_file)]
        args += extra
    return args
