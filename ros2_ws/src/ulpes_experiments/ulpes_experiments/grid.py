"""What the one-parameter studies (J_r, loop delay) share (pure): value lists, per-run rows,
per-point statistics over seeds (median and range), and the bag analysis of each run.

A point is one (value, law); its runs are the seeds. A row is one run's scalar metrics
(:func:`run_row`); :func:`point_stats` gives, per point, the status counts and for every metric
the median, minimum and maximum over the runs that finished (ok or diverged: a diverged run's
metrics up to the guard are still a result, and it is counted).
"""
from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ulpes_experiments import metrics as M
from ulpes_experiments.runner import TAG
from ulpes_experiments.tables import split_names


def parse_values(text: str, kind=float) -> list:
    """'0.3, 0.4,1' -> [0.3, 0.4, 1.0] (``kind`` int for integers); duplicates and an empty
    list are refused."""
    vals = [kind(p.strip()) for p in str(text).split(",") if p.strip()]
    if not vals:
        raise ValueError(f"no values in {text!r}")
    if len(set(vals)) != len(vals):
        raise ValueError(f"repeated values in {text!r}")
    return vals


def parse_laws(text: str) -> list[str]:
    """The --laws list (see :func:`tables.split_names`)."""
    return split_names(text)


def _pair(v):
    return [None, None] if not v else [None if x is None else float(x) for x in v[:2]]


def _ints(v):
    return [None, None] if not v else [None if x is None else int(x) for x in v[:2]]


def _total(v):
    return None if not v or any(x is None for x in v) else int(sum(v))


def run_row(summary: dict, **coords) -> dict:
    """One run's row: ``coords`` (e.g. law, J_r, seed), status, reason, run folder, sim time
    reached, and per joint [shoulder, elbow]: mean |e| after T_d, funnel violations after T_d,
    max |τ_m|, mean |Δτ_m| a step after T_d (the input's smoothness), steps at the torque limit
    (whole run and after T_d; from the task's analysis);
    the totals over both joints, the cycle durations, the violations in the slow cycles and the
    share of the steps after T_d that sat at the limit (see :func:`run_analysis`)."""
    exp = summary.get(TAG) or {}
    m = summary.get("metrics") or {}
    a = summary.get("analysis") or {}
    row = dict(coords)
    row.update(
        status=exp.get("status", "failed"),
        reason=exp.get("reason") or summary.get("analysis_error") or "",
        run_folder=summary.get("run_folder"), ray_node=exp.get("ray_node"),
        wall_time=exp.get("wall_time_total", exp.get("wall_time")),
        sim_time=m.get("duration"),
        mean_abs_e_after_Td=_pair(m.get("mean_abs_tracking_error_after_settling")),
        violations_after_Td=_ints(m.get("funnel_violations_after_settling")),
        max_abs_tau_m=_pair(m.get("max_abs_motor_torque")),
        mean_abs_dtau_m_after_Td=_pair(m.get("mean_abs_motor_torque_step_after_settling")),
        torque_limit=_pair(m.get("torque_limit")),
        saturated_steps=_ints(a.get("limited_steps")),
        saturated_steps_after_Td=_ints(a.get("limited_steps_after_Td")),
        saturated_share_after_Td=_pair(a.get("limited_share_after_Td")),
        cycle_durations=[float(v) for v in (m.get("cycle_durations") or [])],
        violations_by_cycle=a.get("violations_by_cycle"),
        cycle_duration_by_cycle=a.get("cycle_duration_by_cycle"),
    )
    row["violations_total"] = _total(row["violations_after_Td"])
    row["saturated_total"] = _total(row["saturated_steps"])
    return row


# ----- the bag analysis (in the run's task) ---------------------------------------------------
def violations_by_cycle(t, violation, cycle, cycle_duration, t_d: float) -> dict:
    """Funnel violations after T_d per cycle index (both joints summed) and each cycle's k_d
    (from the AssistReference the step answered): lists indexed by cycle 0, 1, …"""
    t = np.asarray(t, dtype=float)
    if not len(t):
        return {"violations_by_cycle": [], "cycle_duration_by_cycle": []}
    v = np.asarray(violation, bool).reshape(len(t), -1).sum(axis=1)
    c = np.asarray(cycle, dtype=int)
    kd = np.asarray(cycle_duration, dtype=float)
    after = t >= t[0] + t_d - 1e-12
    n = int(c.max()) + 1 if len(c) else 0
    counts = np.bincount(c[after], weights=v[after], minlength=n) if after.any() else np.zeros(n)
    durations = [float(kd[np.nonzero(c == i)[0][0]]) if (c == i).any() else None
                 for i in range(n)]
    return {"violations_by_cycle": [int(x) for x in counts], "cycle_duration_by_cycle": durations}


def run_analysis(summary: dict) -> dict:
    """A Job's ``analyse``: :func:`metrics.bag_extras` (funnel use, steps at the limit), the
    share of the steps after T_d at the limit per joint, :func:`violations_by_cycle`, the number
    of the inner loop's steps after T_d (``steps_after_Td``: what the violation and limit counts
    are counted over, so a share is at most 1) and the funnel's width μ_el + μ_eu per joint there
    (``funnel_width_after_Td``, the median: after T_d the funnels are at their steady μ∞)."""
    from ulpes_record.bag_reader import open_bag

    t_d = float((summary.get("metrics") or {}).get("settling_time") or 0.5)
    bag = open_bag(summary["bag"])
    cols = bag.columns([M.INNER, M.INTER, M.REF])  # one pass; bag_extras reuses its columns
    out = M.bag_extras(bag, t_d)
    if all(cols.get(k) for k in (M.INNER, M.INTER, M.REF)):
        d = M.aligned(cols)
        out.update(violations_by_cycle(d["t"], d["violation"], d["cycle"], d["cycle_duration"],
                                       t_d))
        after = (d["t"] >= d["t"][0] + t_d - 1e-12) if len(d["t"]) else np.zeros(0, bool)
        # The steps the violation and limit counts are over: the inner loop's (it also answers
        # the final state, which has no Interaction after it).
        t = cols[M.INNER]["header.stamp"]
        n_after = int((t >= t[0] + t_d - 1e-12).sum())
        out["steps_after_Td"] = n_after
        if n_after:
            out["funnel_width_after_Td"] = [float(v) for v in np.median(
                d["lower"][after] + d["upper"][after], axis=0)]
        if n_after and out.get("limited_steps_after_Td"):
            out["limited_share_after_Td"] = [v / n_after for v in out["limited_steps_after_Td"]]
    return out


# ----- statistics per point -------------------------------------------------------------------
#: per-run metrics of the point statistics: key, joint (None = scalar), label, unit
POINT_METRICS = (
    ("violations_total", None, "funnel violations after T_d (both joints)", "steps"),
    ("mean_abs_e_after_Td", 0, "mean |e| after T_d, shoulder", "rad"),
    ("mean_abs_e_after_Td", 1, "mean |e| after T_d, elbow", "rad"),
    ("saturated_steps", 0, "steps at the torque limit, shoulder", "steps"),
    ("saturated_steps", 1, "steps at the torque limit, elbow", "steps"),
    ("max_abs_tau_m", 0, "max |τ_m|, shoulder", "N·m"),
    ("max_abs_tau_m", 1, "max |τ_m|, elbow", "N·m"),
)


def metric_key(key: str, joint: int | None) -> str:
    return key if joint is None else f"{key}[{joint}]"


def value_of(row: dict, key: str, joint: int | None):
    v = row.get(key)
    if joint is not None:
        v = None if not v or len(v) <= joint else v[joint]
    return None if v is None else float(v)


def median_range(values: Sequence) -> dict:
    """{n, median, min, max} of the values that are not None (None everywhere if none)."""
    vals = [float(v) for v in values if v is not None and np.isfinite(v)]
    if not vals:
        return {"n": 0, "median": None, "min": None, "max": None}
    return {"n": len(vals), "median": float(np.median(vals)), "min": min(vals),
            "max": max(vals)}


def finished(row: dict) -> bool:
    return row["status"] in ("ok", "diverged")


def point_stats(rows: list[dict], axis: str) -> list[dict]:
    """One entry per (value of ``axis``, law), in first-seen order: axis value, law, runs,
    status counts, ``metrics`` = {metric_key: median_range over the finished runs}, and the
    cycle durations of every finished run (``cycle_durations`` per seed)."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r[axis], r["law"]), []).append(r)
    out = []
    for (val, law), rs in groups.items():
        done = [r for r in rs if finished(r)]
        counts = {s: sum(r["status"] == s for r in rs)
                  for s in dict.fromkeys(["ok"] + [r["status"] for r in rs])}
        out.append({axis: val, "law": law, "runs": len(rs), "status_counts": counts,
                    "metrics": {metric_key(k, j): median_range([value_of(r, k, j) for r in done])
                                for k, j, _, _ in POINT_METRICS},
                    "cycle_durations": [r["cycle_durations"] for r in done]})
    return out


def find(points: list[dict], axis: str, value, law: str) -> dict | None:
    return next((p for p in points if p[axis] == value and p["law"] == law), None)


def where_text(serial: bool, nodes: int, reused: int) -> str:
    """How the runs were made: 'Ray tasks on 2 Ray nodes; 3 runs reused …' / 'no new run: …'."""
    again = f"{reused} runs reused from an identical earlier run" if reused else ""
    if not nodes:
        return "no new run" + (f": {again}" if again else "")
    how = "one run at a time" if serial else "Ray tasks"
    return f"{how} on {nodes} Ray node{'s' * (nodes != 1)}" + (f"; {again}" if again else "")


def cycle_text(durations: list[list[float]]) -> str:
    """Cycle durations of the seeds: the per-cycle median over the seeds that reached it,
    '6.00, 5.94, 5.85 s' (— if none)."""
    n = max((len(d) for d in durations), default=0)
    if not n:
        return "—"
    med = [float(np.median([d[i] for d in durations if len(d) > i])) for i in range(n)]
    return ", ".join(f"{v:.2f}" for v in med) + " s"
