"""The generated parameter reference: committed tables equal the generated ones, and the registry
of ``ulpes_bringup.param_docs`` names every node and every table each node declares."""
from __future__ import annotations

import ast
import importlib
import shutil
from pathlib import Path

import pytest

from ulpes_bringup import param_docs
from ulpes_bringup.nodes import NODES
from ulpes_bringup.param_docs import NODE_PARAMETERS

SRC = Path(__file__).resolve().parent.parent / "ros2_ws" / "src"


def test_committed_parameter_tables_equal_the_generated_ones():
    diffs = param_docs.differences(SRC)
    assert not diffs, ("parameter tables out of date; run python3 scripts/gen_param_docs.py\n"
                       + "\n".join(diffs))


def test_every_node_of_the_graph_has_a_parameter_reference():
    assert set(NODE_PARAMETERS) == set(NODES)
    for node, entry in NODE_PARAMETERS.items():
        assert (SRC / entry.doc).is_file(), f"{node}: {entry.doc} does not exist"
        assert entry.specs(), f"{node} documents no parameter"


def _declared_tables(module_name: str) -> set[str]:
    """``module:ATTRIBUTE`` of every name in the node's ``declare_parameters(self, ...)`` call."""
    module = importlib.import_module(module_name)
    tree = ast.parse(Path(module.__file__).read_text())
    calls = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
             and getattr(n.func, "id", getattr(n.func, "attr", None)) == "declare_parameters"]
    assert calls, f"{module_name} has no declare_parameters(...) call"
    refs = set()
    for call in calls:
        for arg in call.args[1:]:
            for name in (n.id for n in ast.walk(arg) if isinstance(n, ast.Name)):
                refs.add(f"{_origin(tree, module_name, name)}:{name}")
    return refs


def _origin(tree: ast.Module, module_name: str, name: str) -> str:
    """The module that defines ``name``: the one it is imported from, else the node module."""
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and node.level == 0 and any(
                a.name == name and a.asname is None for a in node.names):
            return node.module
    return module_name


@pytest.mark.parametrize("node", sorted(NODE_PARAMETERS))
def test_registry_names_exactly_the_tables_the_node_declares(node):
    entry = NODE_PARAMETERS[node]
    node_module = entry.tables[0].partition(":")[0]
    assert node_module.endswith("_node"), f"{node}: the first table must be the node module's"
    assert _declared_tables(node_module) == set(entry.tables)


def test_check_mode_reports_a_stale_table_and_a_missing_block(tmp_path, capsys):
    src = tmp_path / "src"
    for doc in ["ulpes_bringup/package.xml"] + [e.doc for e in NODE_PARAMETERS.values()]:
        target = src / doc
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(SRC / doc, target)
    assert param_docs.main(["--check", "--src", str(src)]) == 0

    plant_doc = src / NODE_PARAMETERS["plant"].doc
    text = plant_doc.read_text()
    plant_doc.write_text(text.replace("| `physics.dt` | `0.001` |", "| `physics.dt` | `0.002` |"))
    capsys.readouterr()
    assert param_docs.main(["--check", "--src", str(src)]) == 1
    assert "-| `physics.dt` | `0.002` |" in capsys.readouterr().out

    # Without markers the generator adds the section itself; rewriting makes --check pass again.
    start = text.index(param_docs.BEGIN.format(node="plant"))
    end = text.index(param_docs.END.format(node="plant")) + len(param_docs.END.format(node="plant"))
    plant_doc.write_text(text[:start] + text[end:])
    assert param_docs.main(["--check", "--src", str(src)]) == 1
    assert param_docs.main(["--src", str(src)]) == 0
    assert "## Parameters of `plant`" in plant_doc.read_text()
    assert param_docs.main(["--check", "--src", str(src)]) == 0


def test_table_cells_escape_pipes_and_write_yaml_values():
    assert param_docs.format_value((1.0, 2.5)) == "[1.0, 2.5]"
    assert param_docs.format_value(False) == "false"
    assert param_docs.format_value("") == "''"
    block = param_docs.render_table("inner_loop", NODE_PARAMETERS["inner_loop"])
    clip = next(line for line in block.splitlines() if line.startswith("| `funnel.barrier_clip`"))
    assert clip.count(" | ") == 4, clip   # five cells: the |z1| in the description is escaped
