"""Monte-Carlo runs of a scenario over seeds, per control law (default: Case 3, Table 4).

    python3 scripts/montecarlo.py [--scenario case3] [--laws uptac,tde_smc,blf_smc] [--seeds 32]
                                  [--first-seed 0] [--duration S] [--out results/montecarlo]
                                  [--ray-address ADDR] [--serial] [--reuse]
                                  [--engine direct|graph]

Seed k is run_sim's ``--seed k``: in Case 3 it draws the Table-4 mass spread of the plant and the
measurement noise (the tremor is deterministic), so rerunning seed k reproduces its summary.
Every (law, seed) is one run, a Ray task: by default the direct engine (the graph's models
without the middleware, ``ulpes_bringup.direct``), ``--engine graph`` the full graph. Per law,
over the runs that finished ``ok``: the median, interquartile range and worst case of mean |e|
after T_d (per joint), funnel violations after T_d, max |τ_m| (per joint) and the steps at the
torque limit; runs that diverged or failed are counted beside them and listed with their
reason.

Writes ``results.md``, ``results.json`` (one entry per run: law, seed, status, reason, its
summary; the per-law statistics) and ``boxplots.png`` (one panel per metric, a box per law with
the runs as dots) in ``--out``; run folders in ``--out/runs/<law>/seed<k>/``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ulpes_experiments import engine, stats
from ulpes_experiments import metrics as M
from ulpes_experiments import tables as T
from ulpes_experiments.runner import TAG, RunSpec
from ulpes_experiments.variants import load_scenario

#: per-run metrics of the statistics: key, label, unit
METRICS = (
    ("mean_abs_e_after_Td_shoulder", "mean |e| after T_d, shoulder", "rad"),
    ("mean_abs_e_after_Td_elbow", "mean |e| after T_d, elbow", "rad"),
    ("funnel_violations_after_Td", "funnel violations after T_d (both joints)", "steps"),
    ("max_abs_tau_m_shoulder", "max |τ_m|, shoulder", "N·m"),
    ("max_abs_tau_m_elbow", "max |τ_m|, elbow", "N·m"),
    ("saturated_steps", "steps at the torque limit (both joints)", "steps"),
)
METRIC_KEYS = tuple(k for k, _, _ in METRICS)


def seeds_of(n: int, first: int = 0) -> list[int]:
    """The study's seeds: first, first + 1, …, first + n − 1 (reproducible)."""
    if n < 1:
        raise ValueError("--seeds must be at least 1")
    return list(range(first, first + n))


def _joint(v, j):
    return None if not v or len(v) <= j or v[j] is None else float(v[j])


def _total(v):
    return None if v is None or any(x is None for x in v) else int(sum(v))


def run_row(law: str, seed: int, summary: dict) -> dict:
    """One run's entry: law, seed, status, reason, run folder and the scalar metrics."""
    exp = summary.get(TAG) or {}
    m = summary.get("metrics") or {}
    extra = summary.get("analysis") or {}
    after = m.get("mean_abs_tracking_error_after_settling")
    tau = m.get("max_abs_motor_torque")
    row = {"law": law, "seed": seed, "status": exp.get("status", "failed"),
           "reason": exp.get("reason") or summary.get("analysis_error") or "",
           "run_folder": summary.get("run_folder"), "ray_node": exp.get("ray_node"),
           "wall_time": exp.get("wall_time_total", exp.get("wall_time")),
           "mean_abs_e_after_Td_shoulder": _joint(after, 0),
           "mean_abs_e_after_Td_elbow": _joint(after, 1),
           "funnel_violations_after_Td": _total(m.get("funnel_violations_after_settling")),
           "max_abs_tau_m_shoulder": _joint(tau, 0), "max_abs_tau_m_elbow": _joint(tau, 1),
           "saturated_steps": _total(extra.get("limited_steps"))}
    return row


def statistics(rows: list[dict]) -> dict:
    """Per law: ``runs``, counts per status, and for every metric :func:`stats.describe` over the
    runs that finished ok."""
    out = {}
    for law in dict.fromkeys(r["law"] for r in rows):
        mine = [r for r in rows if r["law"] == law]
        ok = [r for r in mine if r["status"] == "ok"]
        counts = {s: sum(r["status"] == s for r in mine) for s in
                  dict.fromkeys(["ok"] + [r["status"] for r in mine])}
        out[law] = {"runs": len(mine), "status_counts": counts,
                    "metrics": {k: stats.describe([r[k] for r in ok]) for k in METRIC_KEYS}}
    return out


def statistics_table(st: dict) -> str:
    head = ["metric", "unit"]
    for law in st:
        head += [f"{T.law_label(law)} median", f"{T.law_label(law)} IQR [q1, q3]",
                 f"{T.law_label(law)} worst"]
    rows = []
    for key, label, unit in METRICS:
        row = [label, unit]
        for law in st:
            d = st[law]["metrics"][key]
            row += [T.fmt(d["median"]),
                    "—" if d["q1"] is None else f"{T.fmt(d['iqr'])} [{T.fmt(d['q1'])}, "
                                                 f"{T.fmt(d['q3'])}]",
                    T.fmt(d["worst"])]
        rows.append(row)
    return T.markdown_table(head, rows)


def outcome_table(st: dict) -> str:
    rows = [[T.law_label(law), s["runs"], ", ".join(f"{k}: {v}" for k, v in
                                                    s["status_counts"].items())]
            for law, s in st.items()]
    return T.markdown_table(["law", "runs", "outcomes"], rows)


def plot_boxes(rows: list[dict], laws: list[str], path: Path, title: str) -> Path:
    """A panel per metric: a box per law over its ok runs, each run a dot."""
    import numpy as np
    from matplotlib.figure import Figure

    n = len(METRICS)
    ncol = 3
    nrow = (n + ncol - 1) // ncol
    fig = Figure(figsize=(5.0 * ncol, 3.8 * nrow), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    rng = np.random.default_rng(0)  # jitter only
    for ax, (key, label, unit) in zip(axes, METRICS, strict=False):  # more axes than metrics
        data = [[r[key] for r in rows if r["law"] == law and r["status"] == "ok"
                 and r[key] is not None] for law in laws]
        pos = [i + 1 for i, d in enumerate(data) if d]
        if pos:
            ax.boxplot([d for d in data if d], positions=pos, widths=0.5, showfliers=False)
        for i, d in enumerate(data):
            if d:
                ax.plot(i + 1 + rng.uniform(-0.12, 0.12, len(d)), d, "o", ms=3, alpha=0.6,
                        color=f"C{i}")
        ax.set_xticks(range(1, len(laws) + 1), [T.law_label(law) for law in laws])
        ax.set(title=label, ylabel=f"[{unit}]")
        vals = [v for d in data for v in d]
        if unit != "steps" and vals and min(vals) > 0 and max(vals) / min(vals) > 30:
            ax.set_yscale("log")
    for ax in axes[n:]:
        ax.axis("off")
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    return path


def parser(repo: Path) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--scenario", default="case3")
    ap.add_argument("--laws", default="uptac,tde_smc,blf_smc")
    ap.add_argument("--seeds", type=int, default=32, help="number of seeds per law")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=None,
                    help="sim seconds per run (default: the scenario's)")
    ap.add_argument("--out", type=Path, default=repo / "results" / "montecarlo")
    engine.add_arguments(ap, engine="direct")  # the search phase (issue 31)
    return ap


def main(argv=None, repo: Path | None = None) -> int:
    repo = Path(repo or Path.cwd())
    args = parser(repo).parse_args(argv)
    laws = T.split_names(args.laws)
    seeds = seeds_of(args.seeds, args.first_seed)
    name = Path(args.scenario).stem
    base = load_scenario(args.scenario, repo / "scenarios")
    duration = (args.duration if args.duration is not None else
                float((base.get("plant") or {}).get("ros__parameters", {}).get("duration", 40.0)))
    out = args.out.resolve()
    (out / "runs").mkdir(parents=True, exist_ok=True)
    jobs = [engine.Job(f"{law}/seed{k}", RunSpec(base, law, duration, k, {}, args.composition,
                                                 name),
                       out / "runs" / law / f"seed{k}", analyse=M.summary_extras)
            for law in laws for k in seeds]
    print(f"montecarlo: {name}, {len(laws)} laws × {len(seeds)} seeds = {len(jobs)} runs of "
          f"{duration:g} s into {out}", flush=True)
    t0 = time.monotonic()
    summaries, check = engine.run_study_checked("montecarlo", args, jobs, repo)
    wall = time.monotonic() - t0
    pairs = [(law, k) for law in laws for k in seeds]
    rows = [run_row(law, k, s) for (law, k), s in zip(pairs, summaries, strict=True)]
    st = statistics(rows)
    figure = plot_boxes(rows, laws, out / "boxplots.png",
                        f"{name}: {len(seeds)} seeds per law, {duration:g} s per run")
    cmd = ("python3 scripts/montecarlo.py "
           + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    nodes = len({r["ray_node"] for r in rows if r.get("ray_node")})
    bad = [r for r in rows if r["status"] != "ok"]
    md = [f"# Monte-Carlo: {name}, {', '.join(T.law_label(law) for law in laws)}", "",
          f"Produced by `{cmd}`: {len(rows)} runs ({len(seeds)} seeds {seeds[0]}–{seeds[-1]} "
          f"per law, {duration:g} s each) in {T.duration_text(wall)} wall "
          f"({'one run at a time' if args.serial else 'Ray tasks'} on {nodes} Ray "
          f"node{'s' * (nodes != 1)}). Statistics over the runs that finished ok; worst = the "
          "largest value. Seed k reproduces its run.", "",
          outcome_table(st), "", statistics_table(st), ""]
    if check:  # after the paragraph that says how the study was made
        md[4:4] = [engine.cross_check_line(check), ""]
    if bad:
        md += ["Runs that did not finish ok:", "",
               T.markdown_table(["law", "seed", "status", "reason", "run folder"],
                                [[T.law_label(r["law"]), r["seed"], r["status"], r["reason"],
                                  str(r["run_folder"])] for r in bad]), ""]
    md += ["Per run:", "",
           T.markdown_table(["law", "seed", "status"] + [lab for _, lab, _ in METRICS],
                            [[T.law_label(r["law"]), r["seed"], r["status"]]
                             + [r[k] for k in METRIC_KEYS] for r in rows]), "",
           f"Figure: [{figure.name}]({figure.name})"]
    (out / "results.md").write_text("\n".join(md) + "\n")
    (out / "results.json").write_text(json.dumps(
        {"command": cmd, "scenario": name, "laws": laws, "seeds": seeds, "duration": duration,
         "wall_time": round(wall, 1), "serial": bool(args.serial),
         "runs": [dict(r, summary=s) for r, s in zip(rows, summaries, strict=True)],
         "statistics": st, "cross_check": check}, indent=2, default=str))
    print("\n".join(md[4:7]))
    if check:
        print(f"montecarlo: {engine.cross_check_line(check)}")
    print(f"montecarlo: wrote {out / 'results.md'}, results.json and {figure.name} in "
          f"{T.duration_text(wall)}")
    return 0
