"""The cycle-change transient with and without the smooth hand-over (paper Sect. 4.3, future work).

    python3 scripts/handover.py [--scenarios case1,case3] [--duration 40] [--out results/handover]
                                [--reuse] [--before 0.1] [--after 1.0] [--seed N]

For each scenario, UPTAC runs twice on the ROS graph (scripts/run_sim.py, each run a Ray task):
as in the paper (each cycle restarts the path at phase 0 with the new k_d, outer
``handover.enabled: false``; names.PARAMETERS['handover']) and with the smooth hand-over
(``handover.enabled: true``, default ``handover.time``: the phase runs on and its rate 1/k_d
is blended to the new one). From each bag, the cycle changes are where AssistReference.cycle
increments (cross-checked with the CycleReport stamps on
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
keeps finished ones with the same parameters. The bag analysis runs in each run's task.

Wall time: a 40 s run takes about 85 s on an idle machine, 115–135 s on the 2 shared cores, so
the default (2 scenarios × 2 runs) takes 6–9 minutes (measured: 9.0 min).
"""
from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

import numpy as np

from ulpes_experiments import engine, names
from ulpes_experiments import tables as X
from ulpes_experiments.metrics import (
    INNER,
    INTER,
    REF,
    WINDOW_METRICS,
    aligned,
    analyse_bag,
    cycle_changes,
    mean_over,
    transients,
    window_metrics,
)
from ulpes_experiments.runner import TAG, RunSpec
from ulpes_experiments.variants import load_scenario

__all__ = ["cycle_changes", "window_metrics", "mean_over", "transients", "aligned",
           "analyse_bag", "scenario_table", "ratio_line", "main"]

MODES = ("without", "with")
MODE_LABELS = {"without": "without hand-over (paper)", "with": "with smooth hand-over"}
METRICS = WINDOW_METRICS


def analyse(summary: dict, before: float, after: float) -> dict:
    """A Job's analysis: the transients of the run's bag."""
    return analyse_bag(summary["bag"], before, after)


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
        for j in (0, 1):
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
def parser(repo: Path) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--scenarios", default="case1,case3")
    ap.add_argument("--duration", type=float, default=40.0, help="sim seconds per run")
    ap.add_argument("--out", type=Path, default=repo / "results" / "handover")
    ap.add_argument("--before", type=float, default=0.1,
                    help="window start before each cycle change [s]")
    ap.add_argument("--after", type=float, default=1.0,
                    help="window end after each cycle change [s] (default: handover.time)")
    ap.add_argument("--seed", type=int, default=None)
    engine.add_arguments(ap)
    return ap


def main(argv=None, repo: Path | None = None) -> int:
    repo = Path(repo or Path.cwd())
    args = parser(repo).parse_args(argv)
    scenarios = X.split_names(args.scenarios)
    out = args.out.resolve()
    (out / "runs").mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    total = len(scenarios) * len(MODES)
    jobs, keys = [], []
    an = functools.partial(analyse, before=args.before, after=args.after)
    for scen in scenarios:
        name = Path(scen).stem
        base = load_scenario(scen, repo / "scenarios")
        for mode in MODES:
            spec = RunSpec(base, "uptac", args.duration, args.seed,
                           names.override(handover=mode == "with"), args.composition, name)
            jobs.append(engine.Job(f"{name}-{mode}", spec, out / "runs" / f"{name}-{mode}", an))
            keys.append((name, mode))
    print(f"handover: {total} runs of {X.g(args.duration)} s (UPTAC; {', '.join(scenarios)}) "
          f"into {out}", flush=True)
    summaries = engine.run_study("handover", args, jobs, repo, bags=True)
    all_res, runs, figures = {}, {}, []
    for (name, mode), s in zip(keys, summaries, strict=True):
        all_res.setdefault(name, {})
        runs.setdefault(name, {})
        exp = s[TAG]
        runs[name][mode] = {"run_folder": s.get("run_folder"), "status": exp["status"],
                            "reason": exp.get("reason") or "",
                            "wall_time": exp.get("wall_time_total", exp.get("wall_time")),
                            "reused": exp.get("reused", False),
                            "recording_complete": exp.get("recording_complete"),
                            "cycle_durations": (s.get("metrics") or {}).get("cycle_durations")}
        if exp["status"] != "ok" or not s.get("analysis"):
            print(f"    {name} {mode}: {exp['status']} {exp.get('reason') or ''}"
                  f"{s.get('analysis_error') or ''}: see {s.get('run_folder')}/logs", flush=True)
            continue
        all_res[name][mode] = s["analysis"]
    for name in all_res:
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
            md.append(f"- {MODE_LABELS[mode]}: {rr.get('status')}"
                      f"{' (' + rr['reason'] + ')' if rr.get('reason') else ''}, "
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
