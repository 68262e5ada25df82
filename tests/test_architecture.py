"""The import rules of docs/architecture.md: math apart from plumbing.

Every module of ulpes_common, ulpes_sim, ulpes_control, ulpes_record, ulpes_experiments and
ulpes_bench is pure (no rclpy, no rcl_interfaces, no message package, not even inside a function)
unless it is one of the ROS adapters listed here and in the package map; a new module is pure
until it is added to the list. The packages import each other only downwards: common <- sim,
control, record <- bringup <- experiments, the test plugin (ulpes_testing) on top of bringup,
record and common, never the studies, and the benchmarks (ulpes_bench) on the experiments' floor,
on top of everything but the studies and the test plugin; nothing imports ulpes_bench.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parent.parent / "ros2_ws" / "src"

#: The ROS adapters: node modules and the plumbing that wires ParamSpecs and executors to rclpy.
ADAPTERS = {
    "ulpes_common/ros_params.py", "ulpes_common/node_runtime.py", "ulpes_common/topics.py",
    "ulpes_sim/plant_node.py", "ulpes_sim/visualization.py",
    "ulpes_control/outer_loop_node.py", "ulpes_control/inner_loop_node.py",
    "ulpes_record/recorder_node.py", "ulpes_record/live_node.py",
    "ulpes_testing/graph.py",
    "ulpes_bench/cdr.py", "ulpes_bench/recorder.py", "ulpes_bench/visualization.py",
}
#: package -> the packages of ours it may import (ulpes_msgs only from its adapters).
ALLOWED = {
    "ulpes_common": set(),
    "ulpes_sim": {"ulpes_common"},
    "ulpes_control": {"ulpes_common"},
    "ulpes_record": {"ulpes_common"},
    "ulpes_testing": {"ulpes_bringup", "ulpes_record", "ulpes_common"},
    # studies never talk ROS (each run is a run_sim process): pure, above bringup
    "ulpes_experiments": {"ulpes_common", "ulpes_sim", "ulpes_control", "ulpes_record",
                          "ulpes_bringup"},
    # the benchmarks, beside the studies: a study they time is a process, never an import
    "ulpes_bench": {"ulpes_common", "ulpes_sim", "ulpes_control", "ulpes_record",
                    "ulpes_bringup"},
}
ROS = ("rclpy", "rcl_interfaces", "ulpes_msgs")


def _imports(path: Path) -> set[str]:
    """Top-level names of the absolute imports in ``path`` (also those inside functions)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names


def _modules(package: str) -> list[Path]:
    return sorted((SRC / package / package).rglob("*.py"))


MODULES = [(pkg, path) for pkg in ALLOWED for path in _modules(pkg)]


def _rel(path: Path) -> str:
    return str(path.relative_to(SRC)).split("/", 1)[1]


def _id(value) -> str:
    return value if isinstance(value, str) else _rel(value)


PURE = [(pkg, path) for pkg, path in MODULES if _rel(path) not in ADAPTERS]


def test_the_adapters_exist():
    present = {_rel(p) for _, p in MODULES}
    assert ADAPTERS <= present, f"stale adapter entries: {sorted(ADAPTERS - present)}"


@pytest.mark.parametrize("package,path", PURE, ids=_id)
def test_pure_modules_import_no_ros(package, path):
    ros = sorted(m for m in _imports(path) if m in ROS or m.endswith("_msgs"))
    assert not ros, (f"{_rel(path)} is a pure module but imports {ros}; move the ROS part into a "
                     "node module (or list it as an adapter in docs/architecture.md and here)")


@pytest.mark.parametrize("package,path", MODULES, ids=_id)
def test_packages_import_only_downwards(package, path):
    ours = {m for m in _imports(path) if m.startswith("ulpes_")} - {package, "ulpes_msgs"}
    assert ours <= ALLOWED[package], (f"{_rel(path)} imports {sorted(ours - ALLOWED[package])}; "
                                      f"{package} may import only {sorted(ALLOWED[package])}")


def _module_imports(path: Path, package: str) -> set[str]:
    """Dotted names of the modules of ``package`` that ``path`` imports (also inside functions):
    ``from ulpes_x import a`` counts ``ulpes_x.a`` when that is a module, else ``ulpes_x``."""
    root = SRC / package
    out = set()

    def add(name: str) -> None:
        if name.split(".")[0] == package:
            out.add(name)

    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                add(a.name)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            for a in node.names:
                sub = f"{node.module}.{a.name}"
                is_module = (root / (sub.replace(".", "/") + ".py")).is_file() or \
                    (root / sub.replace(".", "/") / "__init__.py").is_file()
                add(sub if is_module else node.module)
    return out


def _module_name(path: Path, package: str) -> str:
    rel = path.relative_to(SRC / package).with_suffix("")
    parts = list(rel.parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_no_import_circle_inside_a_package(package):
    """No module of a package imports, directly or through others, a module that imports it
    back (a package's ``__init__`` re-exporting its modules is not a circle)."""
    graph = {_module_name(p, package): _module_imports(p, package) for p in _modules(package)}
    graph = {m: {d for d in deps if d in graph and d != m and not m.startswith(d + ".")
                 and d != package} for m, deps in graph.items()}
    circles = []
    for start in graph:
        stack, seen = [(start, [start])], set()
        while stack:
            node, path = stack.pop()
            for dep in graph[node]:
                if dep == start:
                    circles.append(" -> ".join(path + [start]))
                elif dep not in seen:
                    seen.add(dep)
                    stack.append((dep, path + [dep]))
    assert not circles, "import circles: " + "; ".join(sorted(set(circles)))
