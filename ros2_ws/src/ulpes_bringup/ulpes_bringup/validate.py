"""Check a run's parameters against every node's declared schema before any process starts.

Each node declares its parameters once (ParamSpec tables); this module collects those tables
(the same ones the nodes declare, so nothing is written twice) and reports, all at once:

* unknown node sections (with the closest node name),
* unknown parameter names, with the new name of a renamed one ("renamed to tde.alpha") or the
  closest declared names ("did you mean strap.stiffness?"),
* wrong types, out-of-range values, wrong lengths (ParamSpec.check: name, value, allowed range),
* the nodes' cross-parameter checks that need no ROS (funnels, UPTAC exponents, the plant's
  reachable start pose, ...), by building their pure configuration objects,

each prefixed by where the value came from (``file:line``, ``--set``, ``--law``). The nodes keep
their own checks for users who start them alone.
"""
from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

from ulpes_common.paramspec import ParameterError, ParamSpec, unknown_name_error

ALL_NODES = "/**"
#: Declared by rclpy itself in every node.
RCLPY_PARAMS = (ParamSpec("use_sim_time", False, "take time from /clock (rclpy)"),
                ParamSpec("start_type_description_service", True,
                          "offer the type description service (rclpy)"))
_RCLPY_NAMES = {s.name for s in RCLPY_PARAMS}


def graph_nodes() -> tuple[str, ...]:
    from ulpes_bringup.nodes import NODE_ORDER
    return NODE_ORDER


#: node -> ``module:ATTRIBUTE`` of its {old name: new name} table (refused with that hint).
RENAMED_TABLES = {"plant": "ulpes_sim.plant_node:RENAMED_PARAMS",
                  "outer_loop": "ulpes_control.outer_loop:RENAMED_PARAMS",
                  "inner_loop": "ulpes_control.inner_loop:RENAMED_PARAMS",
                  "recorder": "ulpes_record.recorder_node:RENAMED_PARAMS"}


def node_schema(node: str, values: Mapping[str, Any] | None = None
                ) -> tuple[tuple[ParamSpec, ...], dict[str, str]]:
    """(declared ParamSpecs, {old name: new name}) of ``node``, from the tables the node declares
    (``ulpes_bringup.param_docs.NODE_PARAMETERS``, the one registry of them). For the inner loop
    the table depends on ``values['laws.modules']`` (user laws add their parameters): those
    modules are imported first (ParameterError if one cannot be)."""
    import importlib

    from ulpes_bringup.param_docs import NODE_PARAMETERS

    values = values or {}
    if node not in NODE_PARAMETERS:
        raise KeyError(node)
    if node == "inner_loop":
        from ulpes_control.laws import load_laws
        modules = values.get("laws.modules") or ()
        load_laws([modules] if isinstance(modules, str) else modules)
    module, _, attribute = RENAMED_TABLES[node].partition(":")
    return NODE_PARAMETERS[node].specs(), dict(getattr(importlib.import_module(module), attribute))


def _coerce(spec: ParamSpec, value: Any) -> Any:
    """What the node's declaration accepts (YAML ``1`` for a float, ``[20, 10]`` for floats)."""
    from ulpes_common.ros_params import _coerce as ros_coerce  # the nodes' own rule
    if value is None and spec.is_array:
        return []  # rcl reads `[]` as "not set": the node takes an empty list
    return ros_coerce(spec, value)


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


@dataclass
class Checked:
    """Checked values {node: {name: value}} (normalised: floats, lists), the errors, and each
    node's schema (to complete the set with defaults)."""

    values: dict[str, dict[str, Any]]
    errors: list[str] = field(default_factory=list)
    schemas: dict[str, tuple[ParamSpec, ...]] = field(default_factory=dict)

    def complete(self) -> dict[str, dict[str, Any]]:
        """Every declared parameter of every node: set values, else ``/**``, else the default."""
        everyone = self.values.get(ALL_NODES, {})
        out: dict[str, dict[str, Any]] = {}
        if everyone:
            out[ALL_NODES] = dict(everyone)
        for node, specs in self.schemas.items():
            given = self.values.get(node, {})
            section = {}
            for name in ("use_sim_time",):
                if name in given or name in everyone:
                    section[name] = given.get(name, everyone.get(name))
            for spec in specs:
                if spec.name in _RCLPY_NAMES:
                    continue
                section[spec.name] = given.get(spec.name, everyone.get(
                    spec.name, _plain(spec.check(spec.default))))
            for name, value in given.items():  # rclpy's own (start_type_description_service)
                section.setdefault(name, value)
            out[node] = section
        return out


def check(values: Mapping[str, Mapping[str, Any]], origin: Mapping[tuple[str, str], str] = {},
          nodes: Iterable[str] | None = None) -> Checked:
    """Check {node: {name: value}} (``/**`` applies to every node); every problem is reported."""
    nodes = tuple(nodes) if nodes is not None else graph_nodes()
    errors: list[str] = []
    normal: dict[str, dict[str, Any]] = {}
    schemas: dict[str, tuple[ParamSpec, ...]] = {}

    def where(node: str, name: str | None = None) -> str:
        return origin.get((node, name), "") or origin.get((node, None), "") or "<parameters>"

    for node in values:
        if node != ALL_NODES and node not in nodes:
            close = difflib.get_close_matches(node, nodes, n=1, cutoff=0.5)
            first = next((origin[k] for k in origin if k[0] == node), "<parameters>")
            hint = f"did you mean {close[0]}?" if close else "or /** for all"
            errors.append(f"{first}: unknown node section '{node}' (the graph's nodes: "
                          f"{', '.join(nodes)}; {hint})")
    everyone = dict(values.get(ALL_NODES, {}))
    for node in nodes:
        given = dict(values.get(node, {}))
        merged = {**everyone, **given}
        try:
            specs, renamed = node_schema(node, merged)
        except ParameterError as exc:  # a law module that cannot be imported
            errors.append(f"{where(node, exc.name)}: {node}: {exc}")
            specs, renamed = node_schema(node, {})
            merged.pop("law", None)  # its choices are unknown without the module
            given.pop("law", None)
        specs = specs + RCLPY_PARAMS
        schemas[node] = specs
        by_name = {s.name: s for s in specs}
        out: dict[str, Any] = {}
        node_errors = []
        for name, value in merged.items():
            src = node if name in given else ALL_NODES
            spec = by_name.get(name)
            if spec is None:
                if src == ALL_NODES:
                    node_errors.append(f"{where(ALL_NODES, name)}: /**: '{name}' applies to "
                                       f"every node, but {node} does not declare it")
                else:
                    node_errors.append(f"{where(node, name)}: {node}: "
                                       f"{unknown_name_error(name, value, by_name, renamed)}")
                continue
            try:
                checked = spec.check(_coerce(spec, value))
            except ParameterError as exc:
                node_errors.append(f"{where(src, name)}: {node}: {exc}")
                continue
            if src == node:
                out[name] = _plain(checked)
        errors += node_errors
        if not node_errors:
            cross = _cross_check(node, {n: v for n, v in {**everyone, **out}.items()
                                        if n not in _RCLPY_NAMES})
            if cross is not None:
                errors.append(f"{where(node, cross.name)}: {node}: {cross}")
        if given or node in values:
            normal[node] = out
    if everyone:
        normal[ALL_NODES] = everyone
    return Checked(normal, errors, schemas)


def _cross_check(node: str, values: Mapping[str, Any]) -> ParameterError | None:
    """The node's own checks across parameters (pure code, no ROS, no physics engine)."""
    try:
        if node == "plant":
            from ulpes_sim.plant_model import PLANT_PARAMS, PlantConfig
            names = {s.name for s in PLANT_PARAMS}
            PlantConfig.from_params({k: v for k, v in values.items() if k in names})
        elif node == "inner_loop":
            from ulpes_control.inner_loop import InnerLoopController, inner_loop_params
            names = {s.name for s in inner_loop_params()}
            InnerLoopController({k: v for k, v in values.items() if k in names})
        elif node == "outer_loop":
            from ulpes_control.outer_loop import OUTER_LOOP_PARAMS, OuterLoopController
            names = {s.name for s in OUTER_LOOP_PARAMS}
            OuterLoopController({k: v for k, v in values.items() if k in names})
    except ParameterError as exc:
        return exc
    return None


#: The controllers' model copies of plant quantities: (node, parameter, plant parameter). They
#: are separate parameters on purpose (a controller may be given a wrong model); run_sim says so
#: when they differ.
MODEL_COPIES = (
    ("inner_loop", "model.torque_limit", "exo.torque_limit"),
    ("inner_loop", "model.strap_stiffness", "strap.stiffness"),
    ("inner_loop", "model.strap_damping", "strap.damping"),
    ("inner_loop", "tde.delay", "physics.dt"),
    ("outer_loop", "model.time_step", "physics.dt"),
)


def model_differences(values: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """``inner_loop.model.torque_limit [15, 10] != plant.exo.torque_limit [20, 10]``, ... for
    every model copy that differs from the plant's value (complete values expected)."""
    plant = values.get("plant", {})
    out = []
    for node, name, plant_name in MODEL_COPIES:
        if node not in values or name not in values[node] or plant_name not in plant:
            continue
        mine, theirs = values[node][name], plant[plant_name]
        if _differs(mine, theirs):
            out.append(f"{node}.{name} {_fmt(mine)} != plant.{plant_name} {_fmt(theirs)}")
    return out


def _differs(a, b) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) != len(b) or any(_differs(x, y) for x, y in zip(a, b, strict=True))
    try:
        return abs(float(a) - float(b)) > 1e-12 * max(1.0, abs(float(b)))
    except (TypeError, ValueError):
        return a != b


def _fmt(v) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return f"{v:g}" if isinstance(v, float) else str(v)
