"""Assertions on a :class:`~ulpes_testing.runs.Run` whose failure messages say what went wrong
in the run's own terms: the status and the failing node's last lines, the funnel violations
after T_d with the first one, the steps at the torque limit, the metrics that differ."""
from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from .runs import Run, _tail

JOINTS = ("shoulder", "elbow")
#: Metrics that are not a function of the graph's messages (left out of comparisons).
VOLATILE_METRICS = ("real_time_factor",)
INNER_STATE = "/ulpes/inner/state"
INTERACTION = "/ulpes/plant/interaction"


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in v) + "]"
    return repr(v)


def assert_ok(run: Run) -> None:
    """The run ended ``ok`` (its duration reached, nothing failed, not diverged, every step of
    the plant's per-step topics in the bag)."""
    if run.ok:
        return
    lines = [f"the run ended with status {run.status!r} (exit status {run.exit_code}); "
             f"run folder {run.folder}"]
    if run.summary.get("diverged"):
        lines.append(f"divergence: {run.summary['diverged']}")
    gaps = run.summary.get("recording_gaps")
    if gaps:
        lost = run.summary.get("recorder_lost")
        lines.append("the recording is incomplete: " + "; ".join(gaps)
                     + (f" (the recorder {lost})" if lost else ""))
        log = run.log("recorder")
        if log:
            lines.append("last lines of the log of recorder:\n    " + _tail(log))
    if run.status.startswith("failed: "):
        node = run.status.split(":")[1].strip()
        log = run.log(node)
        if log:
            lines.append(f"last lines of the log of {node}:\n    " + _tail(log))
    if run.output:
        lines.append("run_sim's last lines:\n    " + _tail(run.output))
    raise AssertionError("\n".join(lines))


def _after(run: Run, after) -> tuple[float, str]:
    """(seconds after the first step, its label) for ``after="T_d"`` or a number of seconds."""
    if after == "T_d":
        from ulpes_record.metrics import settling_time

        t_d = settling_time(run.reader)
        return t_d, f"after T_d = {t_d:g} s"
    return float(after), f"after t = {float(after):g} s"


def _per_joint(value, name: str) -> list:
    if isinstance(value, Sequence) and not isinstance(value, str):
        if len(value) != len(JOINTS):
            raise ValueError(f"{name}: one value or one per joint {JOINTS}")
        return list(value)
    return [value] * len(JOINTS)


def _joints(cols: dict, field: str):
    import numpy as np

    return np.column_stack([cols[f"{field}[{j}]"].astype(float) for j in range(len(JOINTS))])


def assert_in_funnels(run: Run, after="T_d", max_violations=0) -> None:
    """At most ``max_violations`` steps (per joint; one number or one per joint) with
    ``InnerLoopState.funnel_violation`` from ``after`` on: ``"T_d"`` (the funnels' settling
    time ``funnel.predefined_time``, as ``ulpes_record.metrics`` counts
    ``funnel_violations_after_settling``) or seconds after the first step."""
    import numpy as np

    inner = run.columns(INNER_STATE)
    if not inner or "funnel_violation[0]" not in inner:
        raise AssertionError(f"the bag of {run.folder} has no {INNER_STATE}: the funnels are the "
                             f"inner loop's (status {run.status!r})")
    t_after, label = _after(run, after)
    allowed = _per_joint(max_violations, "max_violations")
    t = inner["header.stamp"]
    sel = t >= t[0] + t_after - 1e-12  # the definition of ulpes_record.metrics
    flags = _joints(inner, "funnel_violation")[sel] > 0.5
    counts = flags.sum(axis=0)
    if all(int(c) <= a for c, a in zip(counts, allowed, strict=True)):
        return
    per_joint = ", ".join(f"{j} {int(c)}" for j, c in zip(JOINTS, counts, strict=True))
    lines = [f"funnel violations {label}: {per_joint} (allowed at most {_fmt(allowed)} per "
             f"joint; {int(sel.sum())} steps checked, run {run.folder})"]
    step, joint = np.argwhere(flags)[0]
    e = _joints(inner, "tracking_error")[sel][step, joint]
    lo = _joints(inner, "funnel_lower")[sel][step, joint]
    hi = _joints(inner, "funnel_upper")[sel][step, joint]
    lines.append(f"first: {JOINTS[joint]} at t = {t[sel][step]:.4f} s: e = {e:.3e} rad, "
                 f"funnel (-{lo:.3e}, {hi:.3e}) rad")
    raise AssertionError("\n".join(lines))


def assert_below_limits(run: Run, max_fraction: float = 0.01, after=0.0) -> None:
    """At most ``max_fraction`` of the steps (per joint) at the torque limit: the plant applied
    |τ_m| = μ_τ (``Interaction.motor_torque`` against the plant's ``exo.torque_limit``), from
    ``after`` on (seconds after the first step, or ``"T_d"``). Whoever clipped it — the inner
    loop's saturation or the plant's, for a controller that asked for more — it counts."""
    from ulpes_record.metrics import torque_limits

    inter = run.columns(INTERACTION)
    if not inter or "motor_torque[0]" not in inter:
        raise AssertionError(f"the bag of {run.folder} has no {INTERACTION} "
                             f"(status {run.status!r})")
    t_after, label = _after(run, after)
    limits = torque_limits(run.reader)
    t = inter["header.stamp"]
    sel = t >= t[0] + t_after - 1e-12
    tau = _joints(inter, "motor_torque")[sel]
    at = abs(tau) >= [lim * (1.0 - 1e-9) for lim in limits]
    n = max(1, len(tau))
    fractions = at.sum(axis=0) / n
    if all(f <= max_fraction for f in fractions):
        return
    import numpy as np

    per_joint = ", ".join(f"{j} {100 * f:.2f} % ({int(c)} of {len(tau)})" for j, f, c in
                          zip(JOINTS, fractions, at.sum(axis=0), strict=True))
    step, joint = np.argwhere(at)[0]
    raise AssertionError(
        f"steps at the torque limit μ_τ = {_fmt(list(limits))} N·m {label}: {per_joint}; "
        f"allowed at most {100 * max_fraction:g} % per joint (run {run.folder})\n"
        f"first: {JOINTS[joint]} at t = {t[sel][step]:.4f} s, τ_m = {tau[step, joint]:.6g} N·m")


# ----- comparison of values -------------------------------------------------------------------
def compare_values(expected, got, rtol: float, atol: float, where: str) -> list[str]:
    """Readable differences between two JSON-like values: numbers with
    ``math.isclose(got, expected, rel_tol=rtol, abs_tol=atol)``, lists element by element,
    mappings key by key, anything else exactly."""
    if isinstance(expected, Mapping) and isinstance(got, Mapping):
        out = []
        for key in expected:
            if key not in got:
                out.append(f"{where}[{key!r}]: expected {_fmt(expected[key])}, missing")
            else:
                out += compare_values(expected[key], got[key], rtol, atol, f"{where}[{key!r}]")
        out += [f"{where}[{key!r}]: not expected, got {_fmt(got[key])}" for key in got
                if key not in expected]
        return out
    if isinstance(expected, (list, tuple)) and isinstance(got, (list, tuple)):
        if len(expected) != len(got):
            return [f"{where}: expected {len(expected)} values {_fmt(expected)}, got "
                    f"{len(got)} {_fmt(got)}"]
        out = []
        for i, (e, g) in enumerate(zip(expected, got, strict=True)):
            out += compare_values(e, g, rtol, atol, f"{where}[{i}]")
        return out
    numbers = (int, float)
    if isinstance(expected, numbers) and isinstance(got, numbers) \
            and not isinstance(expected, bool) and not isinstance(got, bool):
        if math.isclose(got, expected, rel_tol=rtol, abs_tol=atol) or (
                math.isnan(expected) and math.isnan(got)):
            return []
        diff = abs(got - expected)
        rel = diff / abs(expected) if expected else math.inf
        return [f"{where}: expected {_fmt(expected)}, got {_fmt(got)} (|diff| {diff:.3g}, "
                f"relative {rel:.3g}; rtol {rtol:g}, atol {atol:g})"]
    if expected != got:
        return [f"{where}: expected {_fmt(expected)}, got {_fmt(got)}"]
    return []


def _reference_metrics(reference) -> dict:
    if isinstance(reference, Run):
        return reference.metrics
    if isinstance(reference, (str, Path)):
        import json

        reference = json.loads(Path(reference).read_text())
    if isinstance(reference, Mapping) and isinstance(reference.get("metrics"), Mapping):
        return dict(reference["metrics"])  # a summary.json or a golden file
    return dict(reference)


def assert_metrics_close(run: Run, reference, rtol: float = 1e-6, atol: float = 0.0,
                         keys=None) -> None:
    """The run's metrics (summary.json) equal ``reference``'s within ``rtol``/``atol``:
    ``reference`` is another Run, a mapping {metric: value} (only those are compared), or a
    summary.json / golden file (its ``metrics``). ``keys``: compare only these."""
    expected = _reference_metrics(reference)
    keys = list(keys) if keys is not None else [k for k in expected if k not in VOLATILE_METRICS]
    got = run.metrics
    if not got:
        raise AssertionError(f"run {run.folder} has no metrics (status {run.status!r}, "
                             f"{run.summary.get('metrics_error', 'no bag')})")
    diffs = []
    for key in keys:
        if key not in expected:
            raise KeyError(f"metric {key!r} is not in the reference")
        if key not in got:
            diffs.append(f"metric {key!r}: expected {_fmt(expected[key])}, missing from the run")
            continue
        diffs += compare_values(expected[key], got[key], rtol, atol, f"metric {key!r}")
    if diffs:
        raise AssertionError(f"{len(diffs)} metric value(s) differ from the reference "
                             f"(run {run.folder}):\n  " + "\n  ".join(diffs[:40])
                             + (f"\n  ... and {len(diffs) - 40} more" if len(diffs) > 40
                                else ""))


def step_columns(run: Run, topics) -> dict:
    """Per-step columns of ``run``'s bag without log times (two graphs of the same run differ
    only in when a message arrived, never in its stamp or values)."""
    cols = run.columns(list(topics))
    for c in cols.values():
        c.pop("log_time", None)
    return cols


def assert_same_steps(a: Run, b: Run, topics, min_messages: int = 1) -> None:
    """Every message of ``topics`` in both bags is equal, field for field (floats bit for
    bit, NaN equal to NaN), and each topic has at least ``min_messages``."""
    import numpy as np

    one, two = step_columns(a, topics), step_columns(b, topics)
    for topic in topics:
        x, y = one.get(topic), two.get(topic)
        assert x and y, f"{topic} missing from {'the first' if not x else 'the second'} bag"
        assert sorted(x) == sorted(y), f"{topic}: fields differ"
        n = len(next(iter(x.values())))
        assert n >= min_messages, f"{topic}: {n} messages, expected at least {min_messages}"
        for field in x:
            u, v = x[field], y[field]
            assert len(u) == len(v), f"{topic}: {len(u)} vs {len(v)} messages"
            if u.dtype.kind == "f":
                same = np.array_equal(u, v, equal_nan=True)
            else:
                same = list(u) == list(v)
            if not same:
                i = next(i for i in range(len(u)) if not (u[i] == v[i] or (
                    u.dtype.kind == "f" and np.isnan(u[i]) and np.isnan(v[i]))))
                raise AssertionError(f"{topic}.{field} differs first at message {i}: "
                                     f"{u[i]!r} vs {v[i]!r}")
