"""The control laws under a loop delay (issue 14): the plant's ``command.delay_steps`` = d.

    python3 scripts/delay_study.py [--delays 0,1,2,5,10] [--laws uptac,tde_smc,ipd]
                                   [--scenario case1] [--seeds 1] [--duration S]
                                   [--out results/loop_delay] [--ray-address ADDR]
                                   [--serial] [--reuse] [--composition MODE]

Over step k the plant applies the command that answered step k − d (ulpes_sim doc/plant.md,
Loop delay): a deterministic d·Δ delay between controller and motor, the joint-state effort
reporting the torque actually applied. One graph run per (d, law, seed), a Ray task of the
studies engine; every law keeps the paper's parameters.

Per delay and law: mean |e| after T_d, funnel violations after T_d, steps at the torque limit,
max |τ_m|, diverged or not. Measured thresholds per law (pure, :func:`thresholds`): the smallest
delay at which it first leaves the funnels (a funnel violation after T_d in some seed), and the
smallest at which it fails: diverges (plant guard), or sits on its limits (some joint at a limit
for at least ``ON_LIMITS`` of the steps after T_d in some seed).

Writes ``results.md``, ``results.json`` and ``loop_delay.png`` in ``--out``; run folders in
``--out/runs/d<d>/<law>/seed<k>/``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ulpes_experiments import engine, grid, names
from ulpes_experiments import tables as T
from ulpes_experiments.montecarlo import seeds_of
from ulpes_experiments.runner import TAG, RunSpec
from ulpes_experiments.variants import load_scenario

DEFAULT_DELAYS = "0,1,2,5,10"
DEFAULT_LAWS = "uptac,tde_smc,ipd"
ON_LIMITS = 0.1  # share of the steps after T_d at a limit from which a law "sits on its limits"
AXIS = "delay_steps"


def build_jobs(base: dict, delays, laws, seeds, duration: float, out: Path, composition=None,
               name="case1") -> list[engine.Job]:
    """One job per (delay, law, seed), in that order."""
    jobs = []
    for d in delays:
        over = names.override(command_delay=int(d))
        for law in laws:
            for k in seeds:
                jobs.append(engine.Job(f"d{d}/{law}/seed{k}",
                                       RunSpec(base, law, duration, k, over, composition, name),
                                       out / "runs" / f"d{d}" / law / f"seed{k}",
                                       analyse=grid.run_analysis))
    return jobs


# ----- per run and thresholds (pure) ----------------------------------------------------------
def leaves(row: dict) -> bool:
    """The error left the funnels after T_d (a violation), or the run did not finish ok."""
    return row["status"] != "ok" or not row.get("violations_total") == 0


def on_limits(row: dict, share: float = ON_LIMITS) -> bool:
    sh = row.get("saturated_share_after_Td")
    return bool(sh) and any(v is not None and v >= share for v in sh)


def fails(row: dict, share: float = ON_LIMITS) -> bool:
    """Diverged (or failed) or sat on a limit for ≥ ``share`` of the steps after T_d."""
    return row["status"] != "ok" or on_limits(row, share)


def first_delay(rows: list[dict], law: str, test) -> int | None:
    """The smallest delay at which ``test(row)`` is true for some seed of ``law``."""
    hits = sorted({r[AXIS] for r in rows if r["law"] == law and test(r)})
    return hits[0] if hits else None


def thresholds(rows: list[dict], laws, share: float = ON_LIMITS) -> dict:
    """{law: {leaves_funnels, fails, diverges}}: the first delay (steps) of each, None if none
    on the grid."""
    return {law: {"leaves_funnels": first_delay(rows, law, leaves),
                  "fails": first_delay(rows, law, lambda r: fails(r, share)),
                  "diverges": first_delay(rows, law, lambda r: r["status"] == "diverged")}
            for law in laws}


def outcome(row: dict, share: float = ON_LIMITS) -> str:
    if row["status"] == "diverged":
        return f"**diverged** at {T.fmt(row.get('sim_time'))} s"
    if row["status"] != "ok":
        return row["status"] + (f" ({row['reason']})" if row.get("reason") else "")
    if on_limits(row, share):
        return "on its limits"
    return "inside" if row.get("violations_total") == 0 else "leaves the funnels"


# ----- tables and figure ----------------------------------------------------------------------
def run_table(rows: list[dict], dt: float) -> str:
    head = ["delay d [steps]", "d·Δ [ms]", "law", "seed", "outcome", "violations after T_d",
            "mean |e| after T_d [rad]", "max |τ_m| [N·m]", "steps at limit (after T_d)",
            "share after T_d at limit"]
    return T.markdown_table(head, [
        [r[AXIS], T.g(r[AXIS] * dt * 1e3), T.law_label(r["law"]), r["seed"], outcome(r),
         T.fmt(r["violations_after_Td"]), T.fmt(r["mean_abs_e_after_Td"]),
         T.fmt(r["max_abs_tau_m"]),
         f"{T.fmt(r['saturated_steps'])} ({T.fmt(r['saturated_steps_after_Td'])})",
         T.fmt(r["saturated_share_after_Td"], 2)] for r in rows])


def violation_series(rows: list[dict], law: str, delays) -> list:
    """Median funnel violations after T_d (both joints) of ``law`` at each delay (None: no
    finished run): how fast leaving the funnels grows with the delay."""
    out = []
    for d in delays:
        m = grid.median_range([r["violations_total"] for r in rows
                               if r["law"] == law and r[AXIS] == d and grid.finished(r)])
        out.append(None if m["median"] is None else m["median"])
    return out


def threshold_table(th: dict, dt: float, rows: list[dict] | None = None, delays=()) -> str:
    def txt(d):
        return "none on the grid" if d is None else f"d = {d} ({T.g(d * dt * 1e3)} ms)"
    head = ["law", "first leaves the funnels", "first diverges or sits on its limits",
            "first diverges"]
    if rows:
        head.append("violations after T_d at d = " + ", ".join(str(d) for d in delays))
    body = []
    for law, v in th.items():
        row = [T.law_label(law), txt(v["leaves_funnels"]), txt(v["fails"]), txt(v["diverges"])]
        if rows:
            row.append(" → ".join("—" if x is None else f"{x:.0f}"
                                  for x in violation_series(rows, law, delays)))
        body.append(row)
    return T.markdown_table(head, body)


def plot(points: list[dict], rows: list[dict], delays, laws, path: Path, title: str) -> Path:
    """Mean |e| after T_d and violations against the delay per law (median, range over seeds);
    diverged runs marked with an x."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 4.2), layout="constrained")
    ax_e, ax_v = fig.subplots(1, 2)
    xpos = {d: i for i, d in enumerate(delays)}
    for i, law in enumerate(laws):
        for j, (joint, mk, ls) in enumerate((("shoulder", "s", ":"), ("elbow", "o", "-"))):
            xs, med = [], []
            for d in delays:
                p = grid.find(points, AXIS, d, law)
                m = p["metrics"][f"mean_abs_e_after_Td[{j}]"] if p else None
                if m and m["median"]:
                    xs.append(xpos[d])
                    med.append(m["median"])
            ax_e.semilogy(xs, med, mk + ls, color=f"C{i}", label=f"{T.law_label(law)}, {joint}")
        xs, med = [], []
        for d in delays:
            p = grid.find(points, AXIS, d, law)
            m = p["metrics"]["violations_total"] if p else None
            if m and m["median"] is not None:
                xs.append(xpos[d])
                med.append(m["median"] + 1)
        ax_v.semilogy(xs, med, "o-", color=f"C{i}", label=T.law_label(law))
        div = [xpos[r[AXIS]] for r in rows if r["law"] == law and r["status"] == "diverged"]
        if div:
            ax_e.plot(div, [ax_e.get_ylim()[1] if ax_e.has_data() else 1.0] * len(div), "x",
                      color=f"C{i}", ms=9, mew=2)
    ax_e.axhline(5e-4, color="k", ls="--", lw=0.8, label="μ∞ upper (5e-4 rad)")
    for ax in (ax_e, ax_v):
        ax.set_xticks(range(len(delays)), [str(d) for d in delays])
        ax.set_xlabel("loop delay d [steps of Δ = 1 ms]")
    ax_e.set(ylabel="mean |e| after T_d [rad]", title="tracking error (x: diverged)")
    ax_v.set(ylabel="funnel violations after T_d + 1 [steps]", title="funnel violations")
    ax_e.legend(fontsize=7, ncol=2)
    ax_v.legend(fontsize=7)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    return path


# ----- command line ---------------------------------------------------------------------------
def parser(repo: Path) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--delays", default=DEFAULT_DELAYS, help="delays d [plant steps]")
    ap.add_argument("--laws", default=DEFAULT_LAWS)
    ap.add_argument("--scenario", default="case1")
    ap.add_argument("--seeds", type=int, default=1, help="number of seeds per (delay, law)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=None,
                    help="sim seconds per run (default: the scenario's)")
    ap.add_argument("--out", type=Path, default=repo / "results" / "loop_delay")
    engine.add_arguments(ap)
    return ap


def main(argv=None, repo: Path | None = None) -> int:
    repo = Path(repo or Path.cwd())
    args = parser(repo).parse_args(argv)
    delays = grid.parse_values(args.delays, int)
    if min(delays) < 0:
        raise SystemExit("delay_study: --delays must be >= 0")
    laws = grid.parse_laws(args.laws)
    seeds = seeds_of(args.seeds, args.first_seed)
    name = Path(args.scenario).stem
    base = load_scenario(args.scenario, repo / "scenarios")
    plant = (base.get("plant") or {}).get("ros__parameters") or {}
    duration = args.duration if args.duration is not None else float(plant.get("duration", 40.0))
    dt = float(plant.get("physics.dt", 1e-3))
    out = args.out.resolve()
    (out / "runs").mkdir(parents=True, exist_ok=True)
    jobs = build_jobs(base, delays, laws, seeds, duration, out, args.composition, name)
    print(f"delay_study: {name}, {len(delays)} delays × {len(laws)} laws × {len(seeds)} seeds = "
          f"{len(jobs)} runs of {duration:g} s into {out}", flush=True)
    t0 = time.monotonic()
    summaries = engine.run_study("delay_study", args, jobs, repo)
    wall = time.monotonic() - t0
    coords = [(d, law, k) for d in delays for law in laws for k in seeds]
    rows = [grid.run_row(s, **{AXIS: d, "law": law, "seed": k})
            for (d, law, k), s in zip(coords, summaries, strict=True)]
    points = grid.point_stats(rows, AXIS)
    th = thresholds(rows, laws)
    figure = plot(points, rows, delays, laws, out / "loop_delay.png",
                  f"{name}: loop delay, {len(seeds)} seed{'s' * (len(seeds) != 1)}, "
                  f"{duration:g} s per run")
    cmd = ("python3 scripts/delay_study.py "
           + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    nodes = len({r["ray_node"] for r in rows if r.get("ray_node")})
    reused = sum(bool((s.get(TAG) or {}).get("reused")) for s in summaries)
    md = [f"# Loop delay ({name}): {', '.join(T.law_label(law) for law in laws)}", "",
          f"Produced by `{cmd}`: {len(rows)} runs ({len(delays)} delays × {len(laws)} laws × "
          f"{len(seeds)} seed{'s' * (len(seeds) != 1)}, {duration:g} s each) in "
          f"{T.duration_text(wall)} wall ({grid.where_text(args.serial, nodes, reused)}). "
          "Plant `command.delay_steps` = d: over "
          "step k the command that answered step k − d is applied (the first d steps: zero "
          "torque). Every law keeps the paper's parameters.", "",
          "## Thresholds", "",
          f"Leaves the funnels: a funnel violation after T_d in some seed. Sits on its limits: "
          f"some joint at its torque limit for ≥ {ON_LIMITS:.0%} of the steps after T_d in some "
          "seed.", "", threshold_table(th, dt, rows, delays), "",
          "## Per delay, law and seed", "", run_table(rows, dt), "",
          f"Figure: [{figure.name}]({figure.name})", ""]
    (out / "results.md").write_text("\n".join(md))
    (out / "results.json").write_text(json.dumps(
        {"command": cmd, "scenario": name, "delays": delays, "laws": laws, "seeds": seeds,
         "duration": duration, "dt": dt, "wall_time": round(wall, 1), "on_limits": ON_LIMITS,
         "thresholds": th, "points": points,
         "runs": [dict(r, summary=s) for r, s in zip(rows, summaries, strict=True)]},
        indent=2, default=str))
    print(threshold_table(th, dt, rows, delays))
    print(f"delay_study: wrote {out / 'results.md'}, results.json and {figure.name} in "
          f"{T.duration_text(wall)}")
    return 0
