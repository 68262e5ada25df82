"""The metrics the studies compute from a run's bag, beyond run_sim's summary (pure numpy on
arrays; the ``*_bag`` functions read a bag with ulpes_record's ROS-free reader).

- funnel use: :func:`funnel_ratio`, :func:`funnel_usage`; :func:`bag_extras` (sweep, Monte-Carlo:
  funnel use and the steps at the torque limit);
- transient windows around cycle changes (hand-over): :func:`cycle_changes`,
  :func:`window_metrics`, :func:`transients`, :func:`aligned`, :func:`analyse_bag`;
- the TDE stability margin max eig(M_e⁻¹)/2α (docs/errata.md#n1): :func:`tde_margin`.
"""
from __future__ import annotations

import numpy as np

INNER, INTER, REF, CYCLE = ("/ulpes/inner/state", "/ulpes/plant/interaction",
                            "/ulpes/outer/assist_reference", "/ulpes/outer/cycle")
#: per-window metrics of :func:`window_metrics`: key, label, unit
WINDOW_METRICS = (
    ("peak_abs_e", "peak |e|", "rad"),
    ("peak_abs_tau_m", "peak |τ_m|", "N·m"),
    ("peak_abs_dtau_m", "peak |Δτ_m| per step", "N·m"),
    ("violations", "funnel violations", "steps"),
    ("exits", "funnel exits", "steps"),
    ("peak_abs_assist_error", "peak |τ_da − τ_a|", "N·m"),
)


# ----- funnel use -------------------------------------------------------------------------------
def funnel_ratio(e, lower, upper):
    """|e| over the funnel bound of its side: |e|/μ_eu for e > 0, |e|/μ_el for e ≤ 0 (arrays of
    the same shape; < 1 inside the funnel (−μ_el, μ_eu), (3.11)–(3.12))."""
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


def torque_limited_steps(t, tau_c, tau_m, t_d: float) -> dict:
    """Steps at the torque limit: the inner loop's unsaturated τ_c beyond the sent τ_m (2.4), per
    joint, over the run and after T_d. (The plant's own saturation counter stays 0 because the
    inner loop already sends the clipped torque.)"""
    t = np.asarray(t, dtype=float)
    limited = np.abs(np.asarray(tau_c, float)) > np.abs(np.asarray(tau_m, float)) + 1e-9
    after = t >= t[0] + t_d - 1e-12 if len(t) else np.zeros(0, bool)
    return {"limited_steps": [int(v) for v in limited.sum(axis=0)],
            "limited_steps_after_Td": [int(v) for v in limited[after].sum(axis=0)]}


def bag_extras(bag, t_d: float) -> dict:
    """From the bag's InnerLoopState: :func:`funnel_usage` and :func:`torque_limited_steps`
    (``bag``: a path or an open ``Bag``, whose columns already read are not read again)."""
    from ulpes_record.bag_reader import open_bag

    cols = open_bag(bag).columns([INNER])[INNER]
    if not cols or "tracking_error[0]" not in cols:
        return {}
    t = cols["header.stamp"]

    def joints(field):
        return np.column_stack([cols[f"{field}[{j}]"] for j in (0, 1)])

    out = funnel_usage(t, joints("tracking_error"), joints("funnel_lower"),
                       joints("funnel_upper"), t_d)
    out.update(torque_limited_steps(t, joints("torque_unsaturated"), joints("torque_saturated"),
                                    t_d))
    return out


def summary_extras(summary: dict) -> dict:
    """:func:`bag_extras` of a run summary's bag with its own T_d (a Job's ``analyse``)."""
    t_d = float((summary.get("metrics") or {}).get("settling_time") or 0.5)
    return bag_extras(summary["bag"], t_d)


# ----- transient windows ------------------------------------------------------------------------
def cycle_changes(t, cycle) -> list[int]:
    """Indices i where cycle[i] != cycle[i − 1] (the first sample of each new cycle)."""
    c = np.asarray(cycle)
    return [int(i) for i in np.nonzero(c[1:] != c[:-1])[0] + 1]


def window_metrics(t, signals: dict, t0: float, before: float, after: float) -> dict:
    """Peaks over the samples with t0 − before ≤ t ≤ t0 + after.

    ``signals`` (arrays of N × joints, aligned with t): ``e``, ``lower``, ``upper`` (funnels),
    ``violation`` (bool), ``tau_m``, ``assist_error`` (τ_da − τ_a). Δτ_m of sample i is
    τ_m[i] − τ_m[i − 1] (so a jump onto the window's first sample counts). Returns per-joint
    lists: peak_abs_e, peak_abs_tau_m, peak_abs_dtau_m, violations, exits (|e| ≥ funnel of its
    side), peak_abs_assist_error; and ``samples``."""
    t = np.asarray(t, dtype=float)
    mask = (t >= t0 - before - 1e-9) & (t <= t0 + after + 1e-9)
    out: dict = {"samples": int(mask.sum())}
    if not mask.any():
        return out
    e = np.asarray(signals["e"], dtype=float)
    tau = np.asarray(signals["tau_m"], dtype=float)
    dtau = np.vstack([np.zeros((1, tau.shape[1])), np.diff(tau, axis=0)])
    ratio = funnel_ratio(e, signals["lower"], signals["upper"])

    def peak(a):
        return [float(v) for v in np.max(np.abs(a[mask]), axis=0)]

    out.update(peak_abs_e=peak(e), peak_abs_tau_m=peak(tau), peak_abs_dtau_m=peak(dtau),
               violations=[int(v) for v in np.asarray(signals["violation"], bool)[mask]
                           .sum(axis=0)],
               exits=[int(v) for v in (~(ratio[mask] < 1.0)).sum(axis=0)],
               peak_abs_assist_error=peak(np.asarray(signals["assist_error"], float)))
    return out


def mean_over(windows: list[dict]) -> dict:
    """Per metric and joint, the mean over windows (None if there are none)."""
    out = {}
    for key, _, _ in WINDOW_METRICS:
        vals = [w[key] for w in windows if key in w]
        out[key] = [float(v) for v in np.mean(vals, axis=0)] if vals else None
    return out


def transients(data: dict, before: float, after: float, t_d: float = 0.5) -> dict:
    """Per cycle change (from data['cycle']): the window metrics plus t_change, cycle index and
    k_d before/after; mid-cycle windows of the same shape between consecutive changes (or
    between the only change and the end); and their means."""
    t = data["t"]
    idx = cycle_changes(t, data["cycle"])
    changes = []
    for n, i in enumerate(idx):
        w = window_metrics(t, data, t[i], before, after)
        w.update(index=n, t_change=float(t[i]), cycle=int(data["cycle"][i]),
                 k_d_before=float(data["cycle_duration"][i - 1]),
                 k_d_after=float(data["cycle_duration"][i]))
        w["rate_jump"] = abs(1.0 / w["k_d_after"] - 1.0 / w["k_d_before"])
        changes.append(w)
    bounds = [float(t[i]) for i in idx]
    if len(bounds) == 1:
        bounds.append(float(t[-1]))
    mids = []
    for a, b in zip(bounds[:-1], bounds[1:], strict=True):
        m = 0.5 * (a + b)
        if (m - before >= a + after and m + after <= min(b - before, float(t[-1]))
                and m - before >= t_d):
            w = window_metrics(t, data, m, before, after)
            w["t_centre"] = m
            mids.append(w)
    return {"changes": changes, "mid_cycle": mids, "mean_changes": mean_over(changes),
            "mean_mid_cycle": mean_over(mids)}


def aligned(cols: dict) -> dict:
    """The per-step columns of InnerLoopState, Interaction and AssistReference matched by header
    stamp, sorted by it: t (s), and N × 2 arrays e, lower, upper, violation, tau_m,
    assist_error; cycle and cycle_duration (N)."""
    def by_stamp(c):
        order = np.argsort(c["header.stamp"], kind="stable")
        return {k: v[order] for k, v in c.items()}

    inner, inter, ref = (by_stamp(cols[t]) for t in (INNER, INTER, REF))
    s = np.intersect1d(np.intersect1d(inner["header.stamp"], inter["header.stamp"]),
                       ref["header.stamp"])

    def pick(c, field, dtype=float):
        i = np.searchsorted(c["header.stamp"], s)
        return np.column_stack([c[f"{field}[{j}]"][i].astype(dtype) for j in (0, 1)])

    i_ref = np.searchsorted(ref["header.stamp"], s)
    return {"t": s, "e": pick(inner, "tracking_error"), "lower": pick(inner, "funnel_lower"),
            "upper": pick(inner, "funnel_upper"),
            "violation": pick(inner, "funnel_violation", bool),
            "tau_m": pick(inter, "motor_torque"),
            "assist_error": pick(ref, "assist_torque") - pick(inter, "assist_torque"),
            "cycle": ref["cycle"][i_ref], "cycle_duration": ref["cycle_duration"][i_ref]}


def analyse_bag(bag_path, before: float, after: float) -> dict:
    """:func:`transients` of a bag, plus the CycleReport stamps and durations."""
    from ulpes_record.bag_reader import open_bag
    from ulpes_record.metrics import settling_time

    bag = open_bag(bag_path)
    cols = bag.columns([INNER, INTER, REF, CYCLE])
    data = aligned(cols)
    res = transients(data, before, after, settling_time(bag))
    reports = cols[CYCLE]
    res["cycle_report_stamps"] = ([float(v) for v in reports["header.stamp"]] if reports
                                  else [])
    res["cycle_report_durations"] = ([float(v) for v in reports["duration"]] if reports
                                     else [])
    res["steps"] = int(len(data["t"]))
    return res


# ----- TDE margin ---------------------------------------------------------------------------------
def tde_margin(jr: float, alpha: float, samples: int = 180, path="circle",
               centre=(0.35, 0.0), radius: float = 0.15,
               mass_factors=(1.0, 1.0)) -> float:
    """max eig(M_e⁻¹) / 2α over ``samples`` poses of a path of the outer loop
    (``ulpes_control.trajectory``: a registered name, e.g. ``"circle"`` = Case 1 or
    ``"case3_curve"`` = the Case-3 figure-eight, with its centre and size; or an object with
    ``evaluate(phase)``): TDE (3.7)–(3.8) is stable only if this is < 1 (docs/errata.md#n1).
    Default exo link parameters with the masses (and COM inertias, as Table 4 scales them)
    times ``mass_factors`` (upper arm, forearm), J_r on both joints."""
    from ulpes_common.kinematics import ik_angles
    from ulpes_control.trajectory import make_path
    from ulpes_sim import arm_model

    if isinstance(path, str):
        path = make_path(path, centre, radius)
    f1, f2 = (float(f) for f in mass_factors)
    m1, m2 = arm_model.table_masses("exo")
    i1, i2 = arm_model.table_inertias("exo")
    exo = arm_model.make_arm((m1 * f1, m2 * f2), arm_model.DEFAULT_LENGTHS_M, (0.5, 0.5),
                             (i1 * f1, i2 * f2), (jr, jr))
    worst = 0.0
    for k in range(samples):
        x, y = path.evaluate(k / samples)[:2]
        t1, t2 = ik_angles(x, y, *exo.lengths, 1)
        m = np.array(arm_model.mass_matrix(exo, (t1, t2)), dtype=float)
        worst = max(worst, float(np.max(np.linalg.eigvalsh(np.linalg.inv(m)))))
    return worst / (2.0 * alpha)


def tde_margin_range(jr: float, alpha: float, spread: float, **kw) -> tuple[float, float]:
    """(min, max) of :func:`tde_margin` over Table 4's mass draws m·(1 + spread·(U − 0.5)) of
    the two exo links: the margin grows as the links get lighter, so the extremes are at the
    corners (1 ± spread/2) of the draw."""
    lo, hi = 1.0 - spread / 2.0, 1.0 + spread / 2.0
    vals = [tde_margin(jr, alpha, mass_factors=(a, b), **kw) for a in (lo, hi) for b in (lo, hi)]
    return min(vals), max(vals)
