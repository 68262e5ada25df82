"""Scenario files and their variants (pure: no ROS, no process).

A scenario is a ROS 2 parameter file (a section per node); a variant is a deep copy with
overrides = {node: {parameter: value}} applied. :func:`content_hash` names a scenario by its
content (a run's reuse key uses it, so an edited scenario file is never mistaken for the old).
"""
from __future__ import annotations

import copy
import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

NODES = ("plant", "outer_loop", "inner_loop", "recorder", "/**")


def scenario_file(name_or_path: str | Path, scenarios_dir: Path) -> Path:
    """``case1`` → scenarios_dir/case1.yaml; a ``.yaml`` path as given."""
    p = Path(name_or_path)
    if p.suffix not in (".yaml", ".yml"):
        p = Path(scenarios_dir) / f"{name_or_path}.yaml"
    if not p.is_file():
        known = ", ".join(sorted(f.stem for f in Path(scenarios_dir).glob("*.yaml")))
        raise FileNotFoundError(f"no scenario {name_or_path!r} (known: {known}, or a .yaml path)")
    return p


def load_scenario(name_or_path: str | Path, scenarios_dir: Path) -> dict:
    """A scenario (``case1`` or a path to a ROS 2 parameter YAML) as a dict."""
    import yaml

    p = scenario_file(name_or_path, scenarios_dir)
    doc = yaml.safe_load(p.read_text()) or {}
    if not isinstance(doc, dict):
        raise ValueError(f"{p} is not a ROS 2 parameter file")
    return doc


def plain(value):
    """Tuples → lists, numpy scalars → Python numbers (YAML- and JSON-safe), recursively."""
    if isinstance(value, Mapping):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if hasattr(value, "item"):  # numpy scalar
        return value.item()
    return value


def scenario_variant(base: Mapping, overrides: Mapping[str, Mapping[str, Any]]) -> dict:
    """A deep copy of ``base`` with ``overrides`` = {node: {dotted parameter: value}} applied in
    each node's ``ros__parameters`` (sections are created if missing; tuples become lists)."""
    doc = copy.deepcopy(dict(base))
    for node, params in overrides.items():
        if node not in NODES:
            raise ValueError(f"unknown node section {node!r} (known: {', '.join(NODES)})")
        section = doc.setdefault(node, {}) or {}
        doc[node] = section
        rp = section.setdefault("ros__parameters", {}) or {}
        section["ros__parameters"] = rp
        for name, value in params.items():
            rp[name] = plain(value)
    return doc


def write_scenario(doc: Mapping, path: Path) -> Path:
    import yaml

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(dict(doc), sort_keys=False))
    return path


def canonical_json(x) -> str:
    """JSON with sorted keys and no whitespace: equal data, equal text (floats by repr)."""
    return json.dumps(plain(x), sort_keys=True, separators=(",", ":"))


def content_hash(doc: Mapping) -> str:
    """SHA-256 of a scenario's content (not of its file's formatting or comments)."""
    return hashlib.sha256(canonical_json(doc).encode()).hexdigest()
