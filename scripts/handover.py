#!/usr/bin/env python3
"""The cycle-change transient with and without the smooth hand-over (paper Sect. 4.3, future work).

    python3 scripts/handover.py [--scenarios case1,case3] [--duration 40] [--out results/handover]
                                [--reuse] [--before 0.1] [--after 1.0] [--seed N]

For each scenario, UPTAC runs twice on the ROS graph (scripts/run_sim.py): as in the paper (each
cycle restarts the path at phase 0 with the new k_d, outer ``handover.enabled: false``) and with
the smooth hand-over (``handover.enabled: true``, default ``handover.time``: the phase runs on and
its rate 1/k_d is blended to the new one). From each bag, the cycle changes are where
AssistReference.cycle increments (cross-checked with the CycleReport stamps on
/ulpes/outer/cycle). In the window [t_c − before, t_c + after] around each change t_c it
measures, per joint: peak |e| (InnerLoopState.tracking_error), peak |τ_m|
(Interaction.motor_torque), peak |Δτ_m| per 1 ms step (jerkiness), funnel violations and exits,
peak |τ_da − τ_a| (AssistReference.assist_torque against Interaction.assist_torque). The same
window placed in the middle of each cycle gives the steady-state reference ("mid-cycle").

Writes ``results.md`` (a table per scenario: with / without, per cycle change, the mean over the
changes and the mid-cycle reference), ``results.json`` and per scenario
``<scenario>_change.png`` (error, motor torque and assistive-torque error around the cycle change
with the largest jump of the phase rate, with and without) and ``<scenario>_per_change.png``
(the peaks per change). Run folders in ``--out/runs/<scenario>-<with|without>/``; ``--reuse``
keeps finished ones.

Wall time: a 40 s run takes about 85 s on an idle machine, 115–135 s on the 2 shared cores, so
the default (2 scenarios × 2 runs) takes 6–9 minutes (measured: 9.0 min).
"""
import sys, pathlib; sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent)); import _bootstrap; _bootstrap.ensure()  # noqa: E401,E702,E501

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

import _experiments as X  # noqa: E402

REPO = _bootstrap.REPO
MODES = ("without", "with")
MODE_LABELS = {"without": "without hand-over (paper)", "with": "with smooth hand-over"}
METRICS = (  # key, label, unit
    ("peak_abs_e", "peak |e|", "rad"),
    ("peak_abs_tau_m", "peak |τ_m|", "N·m"),
    ("peak_abs_dtau_m", "peak |Δτ_m| per step", "N·m"),
    ("violations", "funnel violations", "steps"),
    ("exits", "funnel exits", "steps"),
    ("peak_abs_assist_error", "peak |τ_da − τ_a|", "N·m"),
)
INNER, INTER, REF, CYCLE = ("/ulpes/inner/state", "/ulpes/plant/interaction",
                            "/ulpes/outer/assist_reference", "/ulpes/outer/cycle")


# ----- pure analysis ------------------------------------------------------------------------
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
    ratio = X.funnel_ratio(e, signals["lower"], signals["upper"])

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
    for key, _, _ in METRICS:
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
    for a, b in zip(bounds[:-1], bounds[1:]):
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
    from ulpes_record.bag_reader import Bag
    from ulpes_record.metrics import settling_time

    bag = Bag(bag_path)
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


# ----- tables -------------------------------------------------------------------------------
def pair(v) -> str:
    return X.fmt(v, 3) if v is not None else "—"


TABLE_HEAD = ["cycle change", "mode", "t_c [s]", "k_d before → after [s]",
              "peak |e| [rad]", "peak |τ_m| [N·m]", "peak |Δτ_m| per step [N·m]",
              "funnel violations", "funnel exits", "peak |τ_da − τ_a| [N·m]"]


def _row(label, mode, t, kd, w) -> list:
    return [label, mode, t, kd] + [pair(w.get(k)) for k, _, _ in METRICS]


def scenario_table(res: dict) -> str:
    """res = {mode: analyse_bag result}: one row per change and mode, then means."""
    rows = []
    n = max(len(res[m]["changes"]) for m in res)
    for i in range(n):
        for mode in MODES:
            if mode not in res or i >= len(res[mode]["changes"]):
                continue
            w = res[mode]["changes"][i]
            rows.append(_row(f"{i + 1} (cycle {w['cycle'] - 1} → {w['cycle']})", mode,
                             f"{w['t_change']:.3f}",
                             f"{w['k_d_before']:.2f} → {w['k_d_after']:.2f}", w))
    for mode in MODES:
        if mode in res:
            rows.append(_row("**mean over changes**", mode, "—",
                             f"{len(res[mode]['changes'])} changes",
                             res[mode]["mean_changes"]))
    for mode in MODES:
        if mode in res:
            rows.append(_row("mid-cycle reference (mean)", mode, "—",
                             f"{len(res[mode]['mid_cycle'])} windows",
                             res[mode]["mean_mid_cycle"]))
    return X.markdown_table(TABLE_HEAD, rows)


def ratio_line(res: dict) -> str:
    """'with / without' of the mean-over-changes peaks, max over joints."""
    if not all(m in res for m in MODES):
        return ""
    parts = []
    for key, label, _ in METRICS:
        a, b = res["with"]["mean_changes"].get(key), res["without"]["mean_changes"].get(key)
        if a is None or b is None:
            continue
        a, b = max(a), max(b)
        parts.append(f"{label}: {X.fmt(a)} vs {X.fmt(b)}"
                     + (f" ({100 * a / b:.0f} %)" if b else ""))
    return "With / without hand-over, mean over changes (max over joints): " + "; ".join(parts)


# ----- figures ------------------------------------------------------------------------------
def plot_change(scenario: str, bags: dict, res: dict, out: Path, before: float,
                after: float) -> Path | None:
    """Error, τ_m and τ_da − τ_a around the change with the largest phase-rate jump."""
    from matplotlib.figure import Figure
    from ulpes_record.bag_reader import Bag

    ref_changes = res.get("without", res.get("with"))["changes"]
    if not ref_changes:
        return None
    k = int(np.argmax([c["rate_jump"] for c in ref_changes]))
    pad_b, pad_a = max(0.5, 2 * before), max(1.5, after + 0.5)
    fig = Figure(figsize=(12, 9.5), layout="constrained")
    ax = fig.subplots(3, 2, squeeze=False)
    funnel, peak_e, funnel_curves = [None, None], [0.0, 0.0], [None, None]
    styles = {"without": dict(color="tab:red", lw=1.0), "with": dict(color="tab:blue", lw=1.0)}
    for mode in MODES:
        if mode not in bags or k >= len(res[mode]["changes"]):
            continue
        c = res[mode]["changes"][k]
        b = Bag(bags[mode])
        cols = b.columns([INNER, INTER, REF])
        d = aligned(cols)
        m = (d["t"] >= c["t_change"] - pad_b) & (d["t"] <= c["t_change"] + pad_a)
        x = d["t"][m] - c["t_change"]
        lab = f"{MODE_LABELS[mode]} (t_c = {c['t_change']:.2f} s)"
        for j, name in enumerate(("shoulder", "elbow")):
            ax[0, j].plot(x, d["e"][m, j], label=lab, **styles[mode])
            funnel[j] = (float(np.min(d["lower"][m, j])), float(np.min(d["upper"][m, j])))
            peak_e[j] = max(peak_e[j], float(np.max(np.abs(d["e"][m, j]))))
            if mode == "without":
                funnel_curves[j] = (x, d["lower"][m, j], d["upper"][m, j])
            ax[1, j].plot(x, d["tau_m"][m, j], label=lab, **styles[mode])
            ax[2, j].plot(x, d["assist_error"][m, j], label=lab, **styles[mode])
    for j in (0, 1):  # the funnel only where the error comes near it (else off scale)
        if funnel[j] is None:
            continue
        if funnel_curves[j] is not None and peak_e[j] > 0.2 * min(funnel[j]):
            xf, lo, up = funnel_curves[j]
            ax[0, j].plot(xf, up, "k--", lw=0.7, label="funnel μ_eu, −μ_el")
            ax[0, j].plot(xf, -lo, "k--", lw=0.7)
        else:
            ax[0, j].text(0.01, 0.02, f"funnel (−{funnel[j][0]:.2g}, {funnel[j][1]:.2g}) rad: "
                          "off scale", transform=ax[0, j].transAxes, fontsize=7)
    for j, name in enumerate(("shoulder", "elbow")):
        for r, (what, unit) in enumerate((("tracking error e", "rad"),
                                          ("motor torque τ_m", "N·m"),
                                          ("assistive torque error τ_da − τ_a", "N·m"))):
            a = ax[r, j]
            a.axvline(0.0, color="0.5", lw=0.7, ls=":")
            a.axvspan(-before, after, color="0.92", zorder=0)
            a.set(xlabel="time from the cycle change t − t_c [s]", ylabel=f"{what} [{unit}]",
                  title=f"{name}: {what}")
            a.legend(fontsize=7, loc="best")
    c = ref_changes[k]
    fig.suptitle(f"{scenario}, UPTAC: cycle change {k + 1} (cycle {c['cycle'] - 1} → "
                 f"{c['cycle']}, k_d {c['k_d_before']:.2f} → {c['k_d_after']:.2f} s) with and "
                 f"without the smooth hand-over (shaded: the measured window)")
    path = out / f"{scenario}_change.png"
    fig.savefig(path, dpi=120)
    return path


def plot_per_change(scenario: str, res: dict, out: Path) -> Path:
    from matplotlib.figure import Figure

    keys = [m for m in METRICS if m[0] not in ("exits",)]
    fig = Figure(figsize=(12, 2.6 * len(keys)), layout="constrained")
    ax = fig.subplots(len(keys), 1, squeeze=False)[:, 0]
    n = max(len(res[m]["changes"]) for m in res)
    x = np.arange(1, n + 1)
    for r, (key, label, unit) in enumerate(keys):
        for k, mode in enumerate(MODES):
            if mode not in res:
                continue
            vals = [max(c[key]) if key in c else np.nan for c in res[mode]["changes"]]
            ax[r].bar(x[:len(vals)] + (k - 0.5) * 0.38, vals, width=0.38,
                      color=("tab:red", "tab:blue")[k], label=MODE_LABELS[mode])
            mid = res[mode]["mean_mid_cycle"].get(key)
            if mid is not None:
                ax[r].axhline(max(mid), color=("tab:red", "tab:blue")[k], ls=":", lw=0.9,
                              label=f"mid-cycle reference, {mode}")
        if unit != "steps":
            ax[r].set_yscale("log")
        ax[r].set(xlabel="cycle change", ylabel=f"{label} [{unit}]",
                  title=f"{label} in the window around each cycle change (max over joints"
                        f"{', log scale' if unit != 'steps' else ''})")
        ax[r].set_xticks(x)
        ax[r].legend(fontsize=7, loc="best")
    fig.suptitle(f"{scenario}, UPTAC: cycle-change transients with and without hand-over")
    path = out / f"{scenario}_per_change.png"
    fig.savefig(path, dpi=120)
    return path


# ----- main ---------------------------------------------------------------------------------
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--scenarios", default="case1,case3")
    ap.add_argument("--duration", type=float, default=40.0, help="sim seconds per run")
    ap.add_argument("--out", type=Path, default=REPO / "results" / "handover")
    ap.add_argument("--reuse", action="store_true", help="reuse finished runs in the folder")
    ap.add_argument("--before", type=float, default=0.1,
                    help="window start before each cycle change [s]")
    ap.add_argument("--after", type=float, default=1.0,
                    help="window end after each cycle change [s] (default: handover.time)")
    ap.add_argument("--seed", type=int, default=None)
    args = ap.parse_args(argv)
    scenarios = [s.strip() for s in args.scenarios.split(",") if s.strip()]
    out = args.out.resolve()
    (out / "runs").mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    total = len(scenarios) * len(MODES)
    all_res, runs, figures = {}, {}, []
    i = 0
    for scen in scenarios:
        name = Path(scen).stem
        all_res[name], runs[name] = {}, {}
        for mode in MODES:
            i += 1
            print(f"[{i}/{total}] {name} UPTAC {MODE_LABELS[mode]}, {X.g(args.duration)} s ...",
                  flush=True)
            s = X.run_point(scen, {"outer_loop": {"handover.enabled": mode == "with"}}, "uptac",
                            out / "runs" / f"{name}-{mode}", args.duration, seed=args.seed,
                            reuse=args.reuse)
            exp = s["experiment"]
            runs[name][mode] = {"run_folder": s.get("run_folder"), "status": exp["status"],
                                "wall_time": exp.get("wall_time_total", exp.get("wall_time")),
                                "reused": exp.get("reused", False),
                                "recording_complete": exp.get("recording_complete"),
                                "cycle_durations": (s.get("metrics") or {}).get(
                                    "cycle_durations")}
            if exp["status"] != "ok" or not s.get("bag"):
                print(f"    {exp['status']}: see {s.get('run_folder')}/logs", flush=True)
                continue
            all_res[name][mode] = analyse_bag(s["bag"], args.before, args.after)
            r = all_res[name][mode]
            mc = r["mean_changes"]
            print(f"    ok ({runs[name][mode]['wall_time']} s wall"
                  f"{', reused' if exp.get('reused') else ''}): {len(r['changes'])} cycle "
                  f"changes; mean peak |e| {X.fmt(mc['peak_abs_e'])} rad, peak |Δτ_m| "
                  f"{X.fmt(mc['peak_abs_dtau_m'])} N·m", flush=True)
        if all_res[name]:
            bags = {m: Path(runs[name][m]["run_folder"]) / "bag" for m in all_res[name]}
            f = plot_change(name, bags, all_res[name], out, args.before, args.after)
            figures += [p for p in (f, plot_per_change(name, all_res[name], out)) if p]
    wall = time.monotonic() - t0
    cmd = ("python3 scripts/handover.py "
           + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    md = [f"# Cycle-change transients with and without the smooth hand-over (UPTAC, "
          f"{X.g(args.duration)} s)", "",
          f"Produced by `{cmd}`: {total} runs of {X.g(args.duration)} s that took "
          f"{sum(r.get('wall_time') or 0 for v in runs.values() for r in v.values()):.0f} s "
          f"wall in all (this call {wall:.0f} s). Window around each cycle change t_c: "
          f"[t_c − {X.g(args.before)} s, t_c + {X.g(args.after)} s]; the mid-cycle reference "
          "is the same window centred between two changes. Pairs are [shoulder, elbow]. "
          "Hand-over: outer `handover.enabled: true` with the default `handover.time` (1 s) "
          "and blend; without: the paper's restart at phase 0 with the new k_d.", ""]
    for name in all_res:
        md += [f"## {name}", ""]
        for mode in MODES:
            rr = runs[name].get(mode, {})
            cd = rr.get("cycle_durations") or []
            md.append(f"- {MODE_LABELS[mode]}: {rr.get('status')}, "
                      f"{rr.get('wall_time')} s wall, k_d per cycle "
                      f"{', '.join(f'{v:.2f}' for v in cd)} s")
            if mode in all_res[name]:
                st = all_res[name][mode]["cycle_report_stamps"]
                md[-1] += f"; cycle reports at {', '.join(f'{v:.2f}' for v in st)} s"
        md.append("")
        if all_res[name]:
            md += [scenario_table(all_res[name]), "", ratio_line(all_res[name]), ""]
    md += ["Figures:", ""] + [f"- [{f.name}]({f.name})" for f in figures]
    (out / "results.md").write_text("\n".join(md) + "\n")
    (out / "results.json").write_text(json.dumps(
        {"command": cmd, "duration": args.duration, "window": [args.before, args.after],
         "wall_time": round(wall, 1), "runs": runs, "results": all_res}, indent=2))
    print("\n".join(md[4:]))
    print(f"handover: wrote {out / 'results.md'} and {len(figures)} figures in {wall:.0f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
