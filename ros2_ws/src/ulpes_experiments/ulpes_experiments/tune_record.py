"""The names a tuning study's search (:mod:`ulpes_experiments.tune`) and its report
(:mod:`ulpes_experiments.tune_report`) share: the variants, the held-out metrics, the trials of a
record and the overlay files (pure). One module both import, so neither imports the other's
internals."""
from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ulpes_experiments.variants import plain

VARIANTS = ("paper", "tuned")

#: held-out metrics per (law, variant): key, label
HELDOUT_METRICS = (
    ("score", "score"),
    ("E", "E: mean |e| after T_d / funnel width"),
    ("violations_total", "funnel violations after T_d (both joints)"),
    ("limited_after_Td_total", "steps at the torque limit after T_d (both joints)"),
)


def shown_path(path, root: Path) -> str:
    """``path`` relative to ``root`` when inside it (as a results file names it), else as is."""
    try:
        return (os.path.relpath(path, root) if Path(path).resolve().is_relative_to(
            Path(root).resolve()) else str(path))
    except ValueError:
        return str(path)


# ----- the overlay file ---------------------------------------------------------------------
def overlay(law: str, gains: Mapping[str, Any]) -> dict:
    """A partial ROS 2 parameter file: the inner loop's ``law`` and its gains."""
    return {"inner_loop": {"ros__parameters": {"law": law, **plain(dict(gains))}}}


def write_overlay(path: Path, law: str, gains: Mapping[str, Any],
                  comment: Sequence[str] = ()) -> Path:
    import yaml

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    head = "".join(f"# {line}\n" for line in comment)
    class Dumper(yaml.SafeDumper):  # per-joint values on one line: [10.0, 10.0]
        pass

    Dumper.add_representer(list, lambda d, v: d.represent_sequence(
        "tag:yaml.org,2002:seq", v, flow_style=True))
    path.write_text(head + yaml.dump(overlay(law, gains), Dumper=Dumper, sort_keys=False))
    return path


# ----- the record's trials -------------------------------------------------------------------
def finished_trials(record: Mapping, law: str) -> list[dict]:
    """The recorded trials of ``law`` in trial order."""
    return sorted((t for t in record.get("trials", []) if t["law"] == law),
                  key=lambda t: t["number"])


def best_trial(trials: Sequence[Mapping]) -> dict | None:
    """The trial with the lowest score among those that finished ok (first on a tie)."""
    ok = [t for t in trials if t["status"] == "ok"]
    return dict(min(ok, key=lambda t: (t["score"], t["number"]))) if ok else None
