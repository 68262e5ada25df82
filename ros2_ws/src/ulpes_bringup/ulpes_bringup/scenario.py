"""Scenarios and their variants: ROS 2 parameter files layered into one complete parameter set.

A run's parameters are built in layers, each later one winning per (node, parameter):

1. the scenario: a shipped name (``case1``) or any ROS 2 parameter file, complete or partial;
2. overlays (``run_sim --params FILE``, repeatable): partial files, or dicts from a study;
3. one-off settings (``run_sim --set NODE.PARAM=VALUE``, repeatable, values read as YAML);
4. the declared default of every parameter no layer set.

:func:`effective_scenario` does exactly that, checks the result against every node's declared
schema (:mod:`ulpes_bringup.validate`: unknown sections and names, types, ranges, lengths; all
errors at once, each naming the file, line and key) and returns the complete set: what run_sim
writes to ``params.yaml`` and what the studies (sweep, Monte-Carlo, compare) run their variants
with::

    from ulpes_bringup.scenario import effective_scenario
    s = effective_scenario("case3", overlays=["my_changes.yaml",
                                              {"plant": {"exo.armature": [0.5, 0.5]}}],
                           sets=["inner_loop.law=tde_smc"])
    s.write("params.yaml")           # complete: every declared parameter of every node

A file's sections are node names (``plant``, ``/plant``) or ``/**`` (every node); nested
mappings under ``ros__parameters`` are dotted names, as rcl reads them (``exo: {length: ...}``
is ``exo.length``).
"""
from __future__ import annotations

import functools
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

ALL_NODES = "/**"


class ScenarioError(Exception):
    """Inputs that cannot make a run; ``errors`` is every problem found, each a full sentence
    naming where it is (``file:line: node: ...``). run_sim exits with status 2 on it."""

    exit_code = 2

    def __init__(self, errors: Iterable[str]):
        self.errors = list(errors)
        super().__init__("\n".join(self.errors))


@dataclass
class Layer:
    """One source of parameters: ``sections`` = {node: {dotted name: value}}; ``lines`` =
    {(node, name): line number} for messages; ``label`` names it (a path, ``--set``, ...)."""

    label: str
    sections: dict[str, dict[str, Any]] = field(default_factory=dict)
    lines: dict[tuple[str, str], int] = field(default_factory=dict)
    labels: dict[tuple[str, str], str] = field(default_factory=dict)

    def where(self, node: str, name: str | None = None) -> str:
        if (node, name) in self.labels:
            return self.labels[(node, name)]
        line = self.lines.get((node, name)) if name is not None else self.lines.get((node, None))
        return f"{self.label}:{line}" if line else self.label


@functools.cache
def _loader(fast: bool = True):
    """PyYAML's safe loader reading numbers as rcl does: ``1e-3`` is a float (YAML 1.2), not
    the string PyYAML's YAML 1.1 rules make of it. ``fast``: on libyaml's parser where PyYAML
    has it (~10x faster: a scenario is read at every run's start), else the pure-Python one."""
    import re

    import yaml

    base = getattr(yaml, "CSafeLoader", None) if fast else None

    class Loader(base or yaml.SafeLoader):
        pass

    Loader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
        list("-+0123456789"))
    return Loader


def load_yaml(text: str):
    """The YAML document ``text``; a YAMLError is the pure-Python parser's (its messages)."""
    import yaml
    try:
        return yaml.load(text, Loader=_loader())  # noqa: S506  (a SafeLoader subclass)
    except yaml.YAMLError:
        return yaml.load(text, Loader=_loader(fast=False))  # noqa: S506


def _normal_node(name: str) -> str:
    return name if name == ALL_NODES else name.lstrip("/")


def _flatten(prefix: str, value: Any, out: dict) -> None:
    """Nested mappings as dotted names, as rcl reads them: ``{exo: {length: v}}`` -> exo.length."""
    if isinstance(value, dict):
        for key, sub in value.items():
            _flatten(f"{prefix}.{key}" if prefix else str(key), sub, out)
    else:
        out[prefix] = value


def _key_lines(text: str) -> dict[tuple[str, str | None], int]:
    """1-based line of every section and (dotted) parameter key of a ROS 2 parameter file."""
    import yaml

    lines: dict = {}
    try:
        root = yaml.compose(text, Loader=_loader())
    except yaml.YAMLError:
        return lines
    if not isinstance(root, yaml.MappingNode):
        return lines
    for key, sec in root.value:
        node = _normal_node(str(key.value))
        lines[(node, None)] = key.start_mark.line + 1
        if not isinstance(sec, yaml.MappingNode):
            continue
        for k2, params in sec.value:
            if k2.value != "ros__parameters" or not isinstance(params, yaml.MappingNode):
                continue
            stack = [("", params)]
            while stack:
                prefix, m = stack.pop()
                for k, v in m.value:
                    name = f"{prefix}.{k.value}" if prefix else str(k.value)
                    if isinstance(v, yaml.MappingNode):
                        stack.append((name, v))
                    else:
                        lines[(node, name)] = k.start_mark.line + 1
    return lines


def parse_parameter_text(text: str, label: str) -> Layer:
    """A ROS 2 parameter file's text as a Layer; broken YAML or a wrong shape raises
    ScenarioError with the file, line and what is wrong (never a traceback)."""
    import yaml

    try:
        doc = load_yaml(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
        where = f"{label}:{mark.line + 1}:{mark.column + 1}" if mark else label
        problem = getattr(exc, "problem", None) or str(exc)
        context = getattr(exc, "context", None)
        raise ScenarioError([f"{where}: invalid YAML: {problem}"
                             + (f" ({context})" if context else "")]) from None
    layer = Layer(label, lines=_key_lines(text))
    if doc is None:
        return layer
    shape = ("a ROS 2 parameter file: a mapping of node name -> {ros__parameters: {name: "
             "value}}")
    if not isinstance(doc, dict):
        raise ScenarioError([f"{label}: not {shape}"])
    errors = []
    for raw_node, section in doc.items():
        node = _normal_node(str(raw_node))
        where = layer.where(node)
        if section is None:
            layer.sections.setdefault(node, {})
            continue
        if not isinstance(section, dict) or set(section) - {"ros__parameters"}:
            errors.append(f"{where}: section '{raw_node}' must hold only 'ros__parameters' "
                          f"(a ROS 2 parameter file: node -> ros__parameters -> name: value)")
            continue
        params = section.get("ros__parameters") or {}
        if not isinstance(params, dict):
            errors.append(f"{where}: {raw_node}.ros__parameters must be a mapping of "
                          f"parameter name -> value")
            continue
        flat: dict[str, Any] = {}
        _flatten("", params, flat)
        layer.sections.setdefault(node, {}).update(flat)
    if errors:
        raise ScenarioError(errors)
    return layer


def load_parameter_file(path: str | Path) -> Layer:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ScenarioError([f"{path}: cannot read: {exc.strerror}"]) from None
    return parse_parameter_text(text, str(path))


def layer_from_mapping(values: Mapping, label: str) -> Layer:
    """A study's overlay {node: {name: value}} (``ros__parameters`` level optional)."""
    layer = Layer(label)
    for node, params in values.items():
        params = dict(params or {})
        if set(params) == {"ros__parameters"}:
            params = dict(params["ros__parameters"] or {})
        flat: dict[str, Any] = {}
        _flatten("", params, flat)
        layer.sections.setdefault(_normal_node(str(node)), {}).update(flat)
    return layer


def parse_set(text: str) -> tuple[str, str, Any]:
    """``plant.exo.armature=[0.5,0.5]`` -> ("plant", "exo.armature", [0.5, 0.5]) (YAML value)."""
    import yaml

    key, sep, raw = text.partition("=")
    node, dot, name = key.strip().partition(".")
    if not sep or not dot or not node or not name:
        raise ScenarioError([f"--set {text}: expected NODE.PARAM=VALUE, e.g. "
                             f"plant.exo.armature=[0.5,0.5]"])
    try:
        value = load_yaml(raw) if raw.strip() else ""
    except yaml.YAMLError as exc:
        raise ScenarioError([f"--set {text}: the value is not YAML "
                             f"({getattr(exc, 'problem', exc)})"]) from None
    return _normal_node(node), name, value


def layer_from_sets(sets: Iterable) -> Layer:
    layer = Layer("--set")
    for item in sets:
        node, name, value = parse_set(item) if isinstance(item, str) else item
        layer.sections.setdefault(node, {})[name] = value
        layer.labels[(node, name)] = f"--set {item}" if isinstance(item, str) else "--set"
    return layer


def scenario_path(name: str | Path, scenarios_dir: Path) -> Path:
    """A shipped scenario's file (``case1``) or a user's ``.yaml`` path."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml") or p.is_file():
        if not p.is_file():
            raise ScenarioError([f"scenario file {name} does not exist"])
        return p.resolve()
    p = Path(scenarios_dir) / f"{name}.yaml"
    if not p.is_file():
        known = ", ".join(sorted(f.stem for f in Path(scenarios_dir).glob("*.yaml")))
        raise ScenarioError([f"unknown scenario '{name}' (known: {known}, or a .yaml path)"])
    return p


@dataclass
class Scenario:
    """A complete, checked parameter set: ``values`` = {node: {name: value}} for every node of
    the graph and every declared parameter (plus ``/**``); ``origin`` = {(node, name): where it
    was set} (absent: the declared default)."""

    name: str
    values: dict[str, dict[str, Any]]
    origin: dict[tuple[str, str], str]
    source: Path | None = None

    def get(self, node: str, name: str, default=None):
        return self.values.get(node, {}).get(name, default)

    def to_ros(self) -> dict:
        """As a ROS 2 parameter file document (``node: {ros__parameters: {...}}``)."""
        return {node: {"ros__parameters": dict(params)} for node, params in self.values.items()}

    def dump(self) -> str:
        import yaml

        return yaml.safe_dump(self.to_ros(), sort_keys=False)

    def write(self, path: str | Path) -> Path:
        path = Path(path)
        path.write_text(self.dump())
        return path


def merge_layers(layers: Iterable[Layer]) -> tuple[dict, dict]:
    """{node: {name: value}} with later layers winning, and {(node, name): layer.where(...)}."""
    values: dict[str, dict[str, Any]] = {}
    origin: dict[tuple[str, str], str] = {}
    for layer in layers:
        for node, params in layer.sections.items():
            values.setdefault(node, {})
            for name, value in params.items():
                values[node][name] = value
                origin[(node, name)] = layer.where(node, name)
    return values, origin


def effective_scenario(base: str | Path | Mapping | None = "case1",
                       overlays: Iterable[str | Path | Mapping] = (),
                       sets: Iterable = (), *, scenarios_dir: Path | None = None,
                       extra: Iterable[Layer] = (), nodes: Iterable[str] | None = None,
                       complete: bool = True) -> Scenario:
    """The complete, checked parameters of ``base`` with ``overlays`` and ``sets`` applied.

    ``base``: a shipped scenario name, a path, a mapping, or None (defaults only). ``overlays``:
    parameter files (partial ones are fine) or mappings {node: {name: value}}, later wins.
    ``sets``: ``"node.param=value"`` strings (YAML values) or (node, param, value) tuples,
    applied last. ``extra``: further layers applied after ``sets`` (run_sim's own settings).
    Raises ScenarioError with every problem found."""
    from ulpes_bringup import validate

    if scenarios_dir is None:
        scenarios_dir = default_scenarios_dir()
    layers: list[Layer] = []
    errors: list[str] = []
    source = None
    name = "defaults"
    if isinstance(base, Mapping):
        layers.append(layer_from_mapping(base, "<scenario>"))
        name = "custom"
    elif base is not None:
        try:
            source = scenario_path(base, scenarios_dir)
            name = source.stem
            layers.append(load_parameter_file(source))
        except ScenarioError as exc:
            errors += exc.errors
    for i, overlay in enumerate(overlays):
        try:
            layers.append(layer_from_mapping(overlay, f"<overlay {i + 1}>")
                          if isinstance(overlay, Mapping) else load_parameter_file(overlay))
        except ScenarioError as exc:
            errors += exc.errors
    try:
        layers.append(layer_from_sets(sets))
    except ScenarioError as exc:
        errors += exc.errors
    if errors:
        raise ScenarioError(errors)
    layers += list(extra)
    values, origin = merge_layers(layers)
    checked = validate.check(values, origin, nodes=nodes)
    if checked.errors:
        raise ScenarioError(checked.errors)
    values = checked.complete() if complete else checked.values
    return Scenario(name, values, origin, source)


def default_scenarios_dir() -> Path:
    """``scenarios/`` of the repository this package was built from (run_sim passes its own)."""
    here = Path(__file__).resolve()
    for parent in here.parents:
        if (parent / "scenarios").is_dir() and (parent / "ros2_ws").is_dir():
            return parent / "scenarios"
    return Path.cwd() / "scenarios"
