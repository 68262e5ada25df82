"""Run one scenario with several control laws and compare them like the paper's Table 3.

    python3 scripts/compare.py --scenario case1 --laws uptac,tde_smc,blf_smc [--out DIR] [--reuse]
                               [--duration S] [--seed N] [--ray-address ADDR] [--serial]

Each law runs on the full ROS 2 graph (scripts/run_sim.py, each recorded), each a Ray task.
The results folder gets ``results.md`` (our mean absolute errors beside the paper's Table 3 and
the UPTAC/other ratios), ``results.json``, overlay figures in ``figures/`` and one run folder
per law in ``runs/<law>/``. ``--reuse`` keeps runs that already finished there with the same
parameters (scenario content, law, duration, seed, composition). A failed run is a row with its
status and reason.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ulpes_experiments import engine
from ulpes_experiments.runner import TAG, RunSpec
from ulpes_experiments.tables import LAW_LABELS, split_names
from ulpes_experiments.variants import load_scenario

#: Table 3 of the paper (Case 1): mean absolute error of each quantity.
PAPER_TABLE3 = {
    "tde_smc": {"theta_r1": 2.60e-4, "theta_r2": 4.38e-4, "assist_shoulder": 1.25e-1,
                "assist_elbow": 1.78e-1, "endpoint_x": 8.77e-4, "endpoint_y": 1.28e-3},
    "blf_smc": {"theta_r1": 5.98e-4, "theta_r2": 4.99e-4, "assist_shoulder": 8.52e-2,
                "assist_elbow": 1.02e-1, "endpoint_x": 1.32e-3, "endpoint_y": 3.19e-3},
    "uptac": {"theta_r1": 1.82e-4, "theta_r2": 5.11e-5, "assist_shoulder": 2.05e-2,
              "assist_elbow": 1.03e-2, "endpoint_x": 1.56e-4, "endpoint_y": 8.05e-4},
}
ROWS = (  # key, label, unit, (metric name, joint index)
    ("theta_r1", "Reference trajectory θ_r,1 tracking error", "rad",
     ("mean_abs_tracking_error", 0)),
    ("theta_r2", "Reference trajectory θ_r,2 tracking error", "rad",
     ("mean_abs_tracking_error", 1)),
    ("assist_shoulder", "Assistive torque error, shoulder", "N·m",
     ("mean_abs_assist_torque_error", 0)),
    ("assist_elbow", "Assistive torque error, elbow", "N·m",
     ("mean_abs_assist_torque_error", 1)),
    ("endpoint_x", "Position error, x axis", "m", ("mean_abs_endpoint_error", 0)),
    ("endpoint_y", "Position error, y axis", "m", ("mean_abs_endpoint_error", 1)),
)


def _value(summary: dict, metric: tuple[str, int]):
    name, joint = metric
    v = summary.get("metrics", {}).get(name)
    return None if v is None else float(v[joint])


def _e(v) -> str:
    return "—" if v is None else f"{v:.3g}"


def table(scenario: str, summaries: dict[str, dict]) -> str:
    laws = list(summaries)
    paper = PAPER_TABLE3 if scenario == "case1" else {}
    head = ["quantity", "unit"] + [f"{LAW_LABELS.get(law, law)} (ours)" for law in laws]
    if paper:
        head += [f"{LAW_LABELS.get(law, law)} (paper)" for law in laws if law in paper]
    ratio_laws = [law for law in laws if law != "uptac"] if "uptac" in laws else []
    for other in ratio_laws:
        head += [f"UPTAC/{LAW_LABELS.get(other, other)} ours"]
        if other in paper:
            head += [f"UPTAC/{LAW_LABELS.get(other, other)} paper"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for key, label, unit, metric in ROWS:
        ours = {law: _value(summaries[law], metric) for law in laws}
        row = [label, unit] + [_e(ours[law]) for law in laws]
        if paper:
            row += [_e(paper[law][key]) for law in laws if law in paper]
        for other in ratio_laws:
            u, o = ours.get("uptac"), ours.get(other)
            row.append("—" if not u or not o else f"{100 * u / o:.1f} %")
            if other in paper:
                row.append(f"{100 * paper['uptac'][key] / paper[other][key]:.1f} %")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def extra_table(summaries: dict[str, dict]) -> str:
    head = ["law", "status", "mean \\|e\\| after T_d [rad]", "funnel violations after T_d",
            "max \\|τ_m\\| [N·m]", "cycle durations [s]", "deadline misses", "RTF"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for law, s in summaries.items():
        m = s.get("metrics", {})
        after = m.get("mean_abs_tracking_error_after_settling") or [None, None]
        cycles = m.get("cycle_durations") or []
        exp = s.get(TAG) or {}
        status = exp.get("status", s.get("status", "?"))
        if exp.get("reason"):
            status += f": {exp['reason']}"
        cells = [LAW_LABELS.get(law, law), status.replace("|", "\\|"),
                 f"{_e(after[0])}, {_e(after[1])}",
                 str(m.get("funnel_violations_after_settling")),
                 ", ".join(f"{v:.2f}" for v in (m.get("max_abs_motor_torque") or [])),
                 ", ".join(f"{c:.2f}" for c in cycles[:8]) + (" …" if len(cycles) > 8 else ""),
                 str(m.get("deadline_misses")), _e(s.get("real_time_factor"))]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv=None, repo: Path | None = None) -> int:
    repo = Path(repo or Path.cwd())
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--scenario", default="case1")
    ap.add_argument("--laws", default="uptac,tde_smc,blf_smc")
    ap.add_argument("--out", type=Path, default=None, help="results folder "
                    "(default: results/<scenario>/)")
    ap.add_argument("--duration", type=float, default=None,
                    help="sim seconds (default: the scenario's)")
    ap.add_argument("--seed", type=int, default=None)
    engine.add_arguments(ap)
    args = ap.parse_args(argv)
    laws = split_names(args.laws)
    scenario_name = Path(args.scenario).stem
    out = (args.out or repo / "results" / scenario_name).resolve()
    out.mkdir(parents=True, exist_ok=True)
    base = load_scenario(args.scenario, repo / "scenarios")
    duration = (args.duration if args.duration is not None else
                float((base.get("plant") or {}).get("ros__parameters", {}).get("duration", 40.0)))
    jobs = [engine.Job(law, RunSpec(base, law, duration, args.seed, {}, args.composition,
                                    scenario_name), out / "runs" / law) for law in laws]
    print(f"compare: {scenario_name}, {len(laws)} laws, {duration:g} s each, into {out}",
          flush=True)
    t0 = time.monotonic()
    results = engine.run_study("compare", args, jobs, repo, bags=True)
    wall = time.monotonic() - t0
    summaries = dict(zip(laws, results, strict=True))
    ok = {law: s for law, s in summaries.items() if s[TAG]["status"] == "ok" and s.get("bag")}
    from ulpes_record.plots import overlay_plots
    figures = (overlay_plots({LAW_LABELS.get(law, law): Path(s["bag"]) for law, s in ok.items()},
                             out / "figures") if ok else [])
    cmd = "python3 scripts/compare.py " + " ".join(argv if argv is not None else sys.argv[1:])
    md = [f"# {scenario_name}: {', '.join(LAW_LABELS.get(law, law) for law in laws)}", "",
          f"Produced by `{cmd.strip()}` in {wall:.0f} s wall.", "",
          "Mean absolute error over the whole run (the paper's Table 3 measure)"
          + (", with the paper's values." if scenario_name == "case1" else "."), "",
          table(scenario_name, summaries), "", "Per run:", "", extra_table(summaries), "",
          "Figures:", ""] + [f"- [{Path(f).name}](figures/{Path(f).name})" for f in figures]
    (out / "results.md").write_text("\n".join(md) + "\n")
    (out / "results.json").write_text(json.dumps(
        {"scenario": scenario_name, "laws": laws, "duration": duration, "seed": args.seed,
         "wall_time": round(wall, 1),
         "runs": {law: {"status": s[TAG]["status"], "reason": s[TAG].get("reason") or "",
                      "run_folder": s.get("run_folder"), "metrics": s.get("metrics"),
                      "real_time_factor": s.get("real_time_factor")}
                  for law, s in summaries.items()}}, indent=2))
    print("\n".join(md[4:7]))
    print(f"compare: wrote {out / 'results.md'} and {len(figures)} figures in {wall:.0f} s")
    return 0 if len(ok) == len(laws) else 1
