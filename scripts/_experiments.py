"""Shared pieces of the experiment scripts (sweep.py, handover.py): build a scenario variant, run
it once on the ROS graph (scripts/run_sim.py), classify and collect its summary, format tables.

Pure helpers (no ROS, no process): :func:`load_scenario`, :func:`scenario_variant`,
:func:`point_name`, :func:`classify`, :func:`markdown_table`, :func:`fmt`. :func:`run_point`
starts one ``run_sim.py`` (quiet, no plots) in a run folder and returns its summary with an
``experiment`` entry: the overrides it ran with, the status (``ok`` / ``diverged`` /
``failed`` / ``timeout``) and the wall time. ``reuse=True`` keeps a run folder whose
``summary.json`` is finished (any status but interrupted) and was made with the same overrides.

compare.py's ``run_law`` is not reused: it stops the whole script on a failed run, while a sweep
must record a divergence as a result and go on.
"""
from __future__ import annotations

import copy
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

REPO = Path(__file__).resolve().parent.parent
SCENARIOS = REPO / "scenarios"
NODES = ("plant", "outer_loop", "inner_loop", "recorder", "/**")
FINISHED = ("ok", "failed")  # run_sim's statuses of a run that ended by itself


def load_scenario(name_or_path: str | Path) -> dict:
    """A scenario (``case1`` or a path to a ROS 2 parameter YAML) as a dict."""
    import yaml

    p = Path(name_or_path)
    if p.suffix not in (".yaml", ".yml"):
        p = SCENARIOS / f"{name_or_path}.yaml"
    doc = yaml.safe_load(p.read_text()) or {}
    if not isinstance(doc, dict):
        raise ValueError(f"{p} is not a ROS 2 parameter file")
    return doc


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
            rp[name] = _plain(value)
    return doc


def _plain(value):
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "item"):  # numpy scalar
        return value.item()
    return value


def write_scenario(doc: Mapping, path: Path) -> Path:
    import yaml

    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump(dict(doc), sort_keys=False))
    return path


def g(v: float) -> str:
    """Compact number for names and labels: 0.5, 1, 2e-3, 0.111."""
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e6:
        return str(int(v))
    return f"{v:.3g}"


def point_name(**parts) -> str:
    """A file-system-safe run name from key/value parts: ``uptac_Jr0.5_alpha1``."""
    out = []
    for k, v in parts.items():
        if isinstance(v, (list, tuple)):
            v = "-".join(g(x) for x in v)
        elif isinstance(v, float):
            v = g(v)
        out.append(f"{k}{v}" if k != "law" else str(v))
    return "_".join(out).replace("/", "-").replace(" ", "")


def classify(returncode: int | None, summary: Mapping | None, plant_log: str = "") -> str:
    """ok / diverged (the plant's divergence guard stopped the run) / failed / timeout /
    interrupted, from run_sim's exit status, its summary and the plant's log text."""
    if returncode == "timeout":
        return "timeout"
    status = (summary or {}).get("status")
    if status == "interrupted" or returncode == 130:
        return "interrupted"
    if returncode == 0 and status == "ok":
        return "ok"
    if "plant diverged" in plant_log:
        return "diverged"
    return "failed"


PER_STEP_TOPICS = ("/ulpes/inner/state", "/ulpes/plant/interaction",
                   "/ulpes/outer/assist_reference")


def recording_complete(summary: Mapping, duration: float, dt: float = 1e-3) -> bool:
    """Whether the bag holds every step of the per-step topics (no gaps; for a run that ended
    normally, at least duration/dt messages each). The recorder can miss a topic's start when
    it discovers it late; such a run is retried by :func:`run_point`."""
    m = (summary or {}).get("metrics") or {}
    counts, missing = m.get("message_counts") or {}, m.get("missing_steps") or {}
    n = [counts.get(t) or 0 for t in PER_STEP_TOPICS]
    if min(n) == 0 or any(missing.get(t) != 0 for t in PER_STEP_TOPICS):
        return False
    if summary.get("status") == "ok":
        return min(n) >= round(duration / dt)
    return max(n) - min(n) <= 2


def _read(path: Path) -> str:
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


def run_point(scenario: str | Path | Mapping, overrides: Mapping[str, Mapping[str, Any]],
              law: str, run_dir: Path, duration: float, seed: int | None = None,
              reuse: bool = False, timeout: float | None = None,
              tag: str = "experiment", retries: int = 2) -> dict:
    """One run_sim.py run of ``scenario`` with ``overrides`` and ``law`` into ``run_dir``.

    Returns run_sim's summary plus ``experiment`` = {status, overrides, law, duration, seed,
    wall_time, reused, returncode, attempts, recording_complete}. A run whose recording is
    incomplete (:func:`recording_complete`) is repeated up to ``retries`` times (the runs are
    deterministic, only the recording differs). Never raises for a run that failed or
    diverged."""
    total = 0.0
    for attempt in range(1, retries + 2):
        summary = _run_once(scenario, overrides, law, run_dir, duration, seed,
                            reuse and attempt == 1, timeout, tag)
        exp = summary[tag]
        if exp.get("reused"):
            return summary
        total += exp["wall_time"]
        exp["attempts"], exp["wall_time_total"] = attempt, round(total, 1)
        if exp["recording_complete"] or exp["status"] in ("timeout", "interrupted"):
            break
    Path(summary["run_folder"], "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def _run_once(scenario, overrides, law, run_dir, duration, seed, reuse, timeout, tag) -> dict:
    run_dir = Path(run_dir).resolve()
    spec = {"scenario": str(scenario) if not isinstance(scenario, Mapping) else "<dict>",
            "overrides": json.loads(json.dumps(_plain_tree(overrides))), "law": law,
            "duration": float(duration), "seed": seed}
    summary_file = run_dir / "summary.json"
    if reuse and summary_file.is_file():
        try:
            old = json.loads(summary_file.read_text())
        except ValueError:
            old = {}
        exp = old.get("experiment") or {}
        same = all(exp.get(k) == spec[k] for k in ("overrides", "law", "duration", "seed"))
        if same and exp.get("status") not in (None, "interrupted", "timeout") \
                and exp.get("recording_complete"):
            old["experiment"]["reused"] = True
            return old
    if run_dir.exists():
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    base = scenario if isinstance(scenario, Mapping) else load_scenario(scenario)
    scen_file = write_scenario(scenario_variant(base, overrides), run_dir / f"{run_dir.name}.yaml")
    cmd = [sys.executable, str(REPO / "scripts" / "run_sim.py"), "--scenario", str(scen_file),
           "--law", law, "--duration", str(duration), "--out", str(run_dir), "--quiet",
           "--no-plots"]
    if seed is not None:
        cmd += ["--seed", str(seed)]
    timeout = timeout if timeout is not None else 10.0 * duration + 120.0
    t0 = time.monotonic()
    with open(run_dir / "run_sim.out", "w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
        try:
            code: Any = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            code = "timeout"
            _stop(proc)
        except KeyboardInterrupt:
            _stop(proc)
            raise
    wall = time.monotonic() - t0
    summary = {}
    if summary_file.is_file():
        try:
            summary = json.loads(summary_file.read_text())
        except ValueError:
            summary = {}
    status = classify(code, summary, _read(run_dir / "logs" / "plant.log"))
    summary.setdefault("run_folder", str(run_dir))
    summary[tag] = dict(spec, status=status, wall_time=round(wall, 1), reused=False,
                        returncode=code,
                        recording_complete=recording_complete(summary, duration))
    summary_file.write_text(json.dumps(summary, indent=2))
    return summary


def _stop(proc: subprocess.Popen) -> None:
    """Stop our own run_sim child: SIGINT (it shuts its graph down), then SIGKILL."""
    if proc.poll() is not None:
        return
    try:
        os.kill(proc.pid, signal.SIGINT)
        proc.wait(timeout=40)
    except (subprocess.TimeoutExpired, ProcessLookupError):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait(timeout=10)


def _plain_tree(x):
    if isinstance(x, Mapping):
        return {str(k): _plain_tree(v) for k, v in x.items()}
    return _plain(x)


# ----- funnel use of a tracking-error record (pure) -------------------------------------------
def funnel_ratio(e, lower, upper):
    """|e| over the funnel bound of its side: |e|/μ_eu for e > 0, |e|/μ_el for e ≤ 0 (arrays of
    the same shape; < 1 inside the funnel (−μ_el, μ_eu))."""
    import numpy as np

    e, lower, upper = (np.asarray(a, dtype=float) for a in (e, lower, upper))
    bound = np.where(e > 0, upper, lower)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.abs(e) / bound


def funnel_usage(t, e, lower, upper, t_d: float) -> dict:
    """From per-step stamps t (N), errors e, funnels lower/upper (N × joints):

    ``peak_abs_e`` (per joint, whole record), ``max_ratio_after_Td`` (per joint, max |e|/μ of
    the side over t ≥ t[0] + t_d; None if no step there), ``last_outside_time`` (last stamp at
    which some joint had |e|/μ ≥ 1, relative to t[0]; None if never), ``outside_steps`` (per
    joint, steps with |e|/μ ≥ 1, whole record)."""
    import numpy as np

    t = np.asarray(t, dtype=float)
    e = np.asarray(e, dtype=float).reshape(len(t), -1)
    r = funnel_ratio(e, np.asarray(lower, float).reshape(e.shape),
                     np.asarray(upper, float).reshape(e.shape))
    if not len(t):
        return {}
    after = t >= t[0] + t_d - 1e-12
    outside = ~(r < 1.0)  # NaN counts as outside
    any_out = outside.any(axis=1)
    return {
        "peak_abs_e": [float(v) for v in np.max(np.abs(e), axis=0)],
        "max_ratio_after_Td": ([float(v) for v in np.max(r[after], axis=0)] if after.any()
                               else None),
        "last_outside_time": (float(t[np.nonzero(any_out)[0][-1]] - t[0]) if any_out.any()
                              else None),
        "outside_steps": [int(v) for v in outside.sum(axis=0)],
    }


# ----- formatting ---------------------------------------------------------------------------
def fmt(v, digits: int = 3) -> str:
    """A number, a pair or None for a table cell: 1.23e-04, '1.2e-4, 3.4e-4', —."""
    if v is None:
        return "—"
    if isinstance(v, (list, tuple)):
        return ", ".join(fmt(x, digits) for x in v)
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "—"
        if v == 0:
            return "0"
        if 1e-2 <= abs(v) < 1e4:
            return f"{v:.{digits}g}"
        return f"{v:.{max(digits - 1, 0)}e}"
    return str(v)


def markdown_table(head: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A GitHub markdown table; cells go through :func:`fmt` unless already strings; a '|' in a
    cell is escaped (unless it already is)."""
    import re

    def cell(c):
        s = c if isinstance(c, str) else fmt(c)
        return re.sub(r"(?<!\\)\|", r"\\|", s)
    lines = ["| " + " | ".join(cell(h) for h in head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        r = list(r)
        if len(r) != len(head):
            raise ValueError(f"row has {len(r)} cells, header {len(head)}")
        lines.append("| " + " | ".join(cell(c) for c in r) + " |")
    return "\n".join(lines)
