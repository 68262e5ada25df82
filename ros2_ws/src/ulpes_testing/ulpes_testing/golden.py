"""Golden-run regression: a run's metrics (and chosen per-step fields) against a JSON file made
from an earlier run; ``pytest --ulpes-update-golden`` rewrites the file after an intended change.

File layout (JSON, numbers written exactly)::

    {"about": {"made_from": ..., "scenario": ..., "law": ..., "format": 1},
     "parameters": {"plant.exo.armature": [1.0, 1.0], ...},   # the effective set (a hint)
     "metrics": {...},                                        # summary.json's, but volatile ones
     "topics": {"/ulpes/inner/state": {"every": 1, "header.stamp": [...],
                                       "fields": {"tracking_error[0]": [...]}}}}
"""
from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping
from pathlib import Path

from .checks import VOLATILE_METRICS, _fmt, compare_values
from .runs import Run

FORMAT = 1
#: Set by the plugin: whether --ulpes-update-golden was given, and the running test's file.
STATE = {"update": False, "test_file": None}
#: Parameters that name the run folder (they differ on every run): not stored.
RUN_SPECIFIC = {("recorder", "bag.output_dir"), ("recorder", "run.scenario_file"),
                ("recorder", "run.info"), ("recorder", "run.scenario_name")}


class GoldenWritten(UserWarning):
    """A golden file was (re)written from this run (--ulpes-update-golden)."""


def golden_path(path: str | Path) -> Path:
    """``path`` as given if absolute, else relative to the folder of the running test file."""
    path = Path(path)
    if path.is_absolute() or STATE["test_file"] is None:
        return path.resolve()
    return (Path(STATE["test_file"]).parent / path).resolve()


def _plain(values) -> list:
    """A numpy column as JSON values (floats exact; NaN -> None)."""
    out = []
    for v in values.tolist():
        if isinstance(v, float) and not math.isfinite(v):
            v = None
        out.append(v if isinstance(v, (int, float, bool, type(None))) else str(v))
    return out


def _topic_spec(topics) -> dict[str, list[str] | None]:
    if isinstance(topics, str):
        return {topics: None}
    if isinstance(topics, Mapping):
        return {t: (None if f is None else [f] if isinstance(f, str) else list(f))
                for t, f in topics.items()}
    return {t: None for t in topics}


def record(run: Run, topics=(), metrics=None, every: int = 1) -> dict:
    """What a golden file holds for ``run`` (see the module docstring)."""
    m = run.metrics
    keys = list(metrics) if metrics is not None else [k for k in m if k not in VOLATILE_METRICS]
    missing = [k for k in keys if k not in m]
    if missing:
        raise KeyError(f"metrics {missing} are not in the run's summary (status {run.status!r})")
    params = {f"{node}.{name}": value for node, section in sorted(run.params.items())
              for name, value in sorted(section.items()) if (node, name) not in RUN_SPECIFIC}
    out = {"about": {"format": FORMAT, "made_from": str(run.folder),
                     "scenario": m.get("scenario"), "law": m.get("law"),
                     "duration": m.get("duration"),
                     "rewrite": "pytest --ulpes-update-golden"},
           "parameters": params, "metrics": {k: m[k] for k in keys}, "topics": {}}
    spec = _topic_spec(topics)
    columns = run.columns(list(spec)) if spec else {}
    for topic, fields in spec.items():
        cols = columns.get(topic) or {}
        if not cols:
            raise KeyError(f"topic {topic} is not in the bag of {run.folder}")
        names = fields if fields is not None else [n for n in cols if n != "log_time"]
        unknown = [n for n in names if n not in cols]
        if unknown:
            raise KeyError(f"{topic} has no field(s) {unknown}; it has {sorted(cols)}")
        entry = {"every": every, "fields": {n: _plain(cols[n][::every]) for n in names}}
        if "header.stamp" in cols:
            entry["header.stamp"] = _plain(cols["header.stamp"][::every])
        out["topics"][topic] = entry
    return out


def _topic_diffs(topic: str, expected: dict, got: dict, rtol: float, atol: float) -> list[str]:
    out = []
    stamps = expected.get("header.stamp") or []
    every = expected.get("every", 1)
    for field, exp in expected["fields"].items():
        have = got["fields"].get(field)
        if have is None:
            out.append(f"{topic} {field}: missing from the run")
            continue
        where = f"{topic} {field}"
        if len(exp) != len(have):
            out.append(f"{where}: {len(exp)} values expected, {len(have)} got")
        bad = [i for i, (e, g) in enumerate(zip(exp, have, strict=False))  # lengths told above
               if compare_values(e, g, rtol, atol, "")]
        if bad:
            i = bad[0]
            when = f" (t = {stamps[i]:.4f} s)" if i < len(stamps) else ""
            out.append(f"{where}: {len(bad)} of {min(len(exp), len(have))} steps differ; first "
                       f"at step {i * every}{when}: expected {_fmt(exp[i])}, got "
                       f"{_fmt(have[i])} (rtol {rtol:g}, atol {atol:g})")
    return out


def assert_matches_golden(run: Run, path: str | Path, topics=(), rtol: float = 1e-9,
                          atol: float = 1e-12, metrics=None, every: int = 1) -> None:
    """The run matches the golden file ``path`` (relative to the test file's folder): its
    metrics (all but the volatile ones, or ``metrics``), and for ``topics`` (a topic, a list,
    or {topic: [fields]}) every ``every``-th step of each field, within ``rtol``/``atol``.
    With ``pytest --ulpes-update-golden`` the file is (re)written from this run instead."""
    path = golden_path(path)
    got = record(run, topics, metrics, every)
    if STATE["update"]:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(got, indent=1) + "\n")
        warnings.warn(GoldenWritten(f"golden file {path} written from {run.folder}"),
                      stacklevel=2)
        return
    if not path.is_file():
        raise AssertionError(f"golden file {path} does not exist: run pytest with "
                             "--ulpes-update-golden to write it from this run")
    expected = json.loads(path.read_text())
    diffs = []
    for key, value in expected.get("metrics", {}).items():
        if key not in got["metrics"]:
            diffs.append(f"metric {key!r}: expected {_fmt(value)}, missing from the run")
        else:
            diffs += compare_values(value, got["metrics"][key], rtol, atol, f"metric {key!r}")
    for topic, entry in expected.get("topics", {}).items():
        if topic not in got["topics"]:
            try:
                got["topics"].update(record(run, {topic: list(entry["fields"])}, [],
                                            entry.get("every", 1))["topics"])
            except KeyError as exc:
                diffs.append(f"{topic}: {exc.args[0]}")
                continue
        diffs += _topic_diffs(topic, entry, got["topics"][topic], rtol, atol)
    if not diffs:
        return
    lines = [f"run {run.folder} differs from the golden run {path} in {len(diffs)} place(s):"]
    lines += [f"  {d}" for d in diffs[:40]]
    if len(diffs) > 40:
        lines.append(f"  ... and {len(diffs) - 40} more")
    changed = [f"{k}: {_fmt(v)} -> {_fmt(got['parameters'].get(k))}"
               for k, v in expected.get("parameters", {}).items()
               if got["parameters"].get(k) != v]
    changed += [f"{k}: (not set) -> {_fmt(v)}" for k, v in got["parameters"].items()
                if k not in expected.get("parameters", {})]
    if changed:
        lines.append(f"the effective parameters differ from the golden run's ({len(changed)}):")
        lines += [f"  {c}" for c in changed[:20]]
    lines.append("if the change is intended, rewrite the file: pytest --ulpes-update-golden")
    raise AssertionError("\n".join(lines))
