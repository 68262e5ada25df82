"""Case 3 against the exoskeleton's reflected actuator inertia J_r (issue 14, finding (f)).

    python3 scripts/jr_study.py [--jr 0.3,0.4,0.5,0.6,0.75,1.0,1.25,1.5]
                                [--laws uptac,tde_smc,blf_smc] [--seeds 4] [--first-seed 0]
                                [--duration 40] [--out results/jr_case3] [--ray-address ADDR]
                                [--serial] [--reuse] [--composition MODE]

Case 3 (Table 4 mass spread drawn by the seed, tremor, measurement noise) for every J_r (plant
``exo.armature`` = [J_r, J_r]), law and seed: one graph run each, a Ray task of the studies
engine. Every law keeps the paper's parameters (scenarios/case3.yaml); only J_r changes.

Per J_r and law, over the seeds: median and range of the funnel violations after T_d, mean |e|
after T_d per joint, steps at the torque limit per joint, max |τ_m|, the cycle durations; the
predicted TDE margin max eig(M_e⁻¹)/2α over the figure-eight (nominal masses, and its range over
Table 4's mass spread). Then, measured from the runs:

- the **stability edge** per law (:func:`edge`): the smallest J_r of the grid from which on the
  law keeps the error inside the funnels in the slow cycles (k_d ≥ ``SLOW_KD``: before the
  figure-eight is fast enough to saturate the elbow) for every seed; and the same over the whole
  run;
- the **verdict** (:func:`verdict`): the J_r at which the paper's Case-3 claims hold: UPTAC
  inside the funnels after T_d (every seed), its inputs within limits (|τ_m| ≤ μ_τ and at most
  ``LIMIT_SHARE`` of the steps after T_d at a limit, every seed), and better than both
  comparators (median mean |e| after T_d below each comparator's on both joints, median
  violations not above theirs).

Writes ``results.md``, ``results.json`` and ``jr_case3.png`` in ``--out``; run folders in
``--out/runs/Jr<J>/<law>/seed<k>/``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from ulpes_experiments import engine, grid, names
from ulpes_experiments import metrics as M
from ulpes_experiments import tables as T
from ulpes_experiments.montecarlo import seeds_of
from ulpes_experiments.runner import TAG, RunSpec
from ulpes_experiments.variants import load_scenario

DEFAULT_JR = "0.3,0.4,0.5,0.6,0.75,1.0,1.25,1.5"
DEFAULT_LAWS = "uptac,tde_smc,blf_smc"
COMPARATORS = ("tde_smc", "blf_smc")
SLOW_KD = 5.0        # s: cycles at least this long count as "slow" for the stability edge
LIMIT_SHARE = 0.01   # the inputs are "within limits" if at most this share of steps sits at one
AXIS = "J_r"


def build_jobs(base: dict, jr_values, laws, seeds, duration: float, out: Path,
               composition=None, name="case3") -> list[engine.Job]:
    """One job per (J_r, law, seed), in that order; J_r set on both exo joints."""
    jobs = []
    for jr in jr_values:
        over = names.override(exo_armature=[jr, jr])
        for law in laws:
            for k in seeds:
                jobs.append(engine.Job(
                    f"Jr{T.g(jr)}/{law}/seed{k}",
                    RunSpec(base, law, duration, k, over, composition, name),
                    out / "runs" / f"Jr{T.g(jr)}" / law / f"seed{k}",
                    analyse=grid.run_analysis))
    return jobs


def margins(jr_values, alpha: float, spread: float, path="case3_curve", centre=(0.35, 0.0),
            radius=0.15) -> dict:
    """{J_r: {nominal, min, max}} of max eig(M_e⁻¹)/2α over the path (nominal exo masses; min
    and max over Table 4's mass spread)."""
    out = {}
    for jr in jr_values:
        kw = dict(path=path, centre=centre, radius=radius)
        lo, hi = M.tde_margin_range(jr, alpha, spread, **kw)
        out[jr] = {"nominal": M.tde_margin(jr, alpha, **kw), "min": lo, "max": hi}
    return out


# ----- measured edge and verdict (pure) -------------------------------------------------------
def slow_violations(row: dict, slow_kd: float = SLOW_KD) -> int | None:
    """Funnel violations after T_d in the cycles with k_d ≥ slow_kd (None if not analysed)."""
    v, kd = row.get("violations_by_cycle"), row.get("cycle_duration_by_cycle")
    if v is None or kd is None:
        return None
    return int(sum(n for n, d in zip(v, kd, strict=False) if d is not None and d >= slow_kd))


def inside(rows: list[dict], law: str, jr, slow_kd: float | None = None) -> bool | None:
    """Whether every seed of (law, J_r) finished ok with no funnel violation after T_d (over
    the whole run, or only in the slow cycles when ``slow_kd`` is given); None without runs."""
    rs = [r for r in rows if r["law"] == law and r[AXIS] == jr]
    if not rs:
        return None
    for r in rs:
        if r["status"] != "ok":
            return False
        v = r["violations_total"] if slow_kd is None else slow_violations(r, slow_kd)
        if v is None or v > 0:
            return False
    return True


def edge(rows: list[dict], law: str, jr_values, slow_kd: float | None = None):
    """The smallest J_r of the grid from which on (it and every larger J_r) ``law`` stays
    inside (:func:`inside`); None if the largest J_r is not inside."""
    found = None
    for jr in sorted(jr_values, reverse=True):
        if inside(rows, law, jr, slow_kd):
            found = jr
        else:
            break
    return found


def within_limits(row: dict, share: float = LIMIT_SHARE) -> bool:
    """|τ_m| ≤ μ_τ on both joints and at most ``share`` of the steps after T_d at a limit."""
    tau, lim = row.get("max_abs_tau_m") or [], row.get("torque_limit") or []
    if len(tau) < 2 or len(lim) < 2 or None in tau or None in lim:
        return False
    if any(t > m + 1e-9 for t, m in zip(tau, lim, strict=False)):
        return False
    sh = row.get("saturated_share_after_Td")
    return sh is not None and None not in sh and max(sh) <= share


def claims_at(rows: list[dict], points: list[dict], jr, share: float = LIMIT_SHARE,
              comparators=COMPARATORS) -> dict:
    """The three Case-3 claims at one J_r: {inside, within_limits, better, holds, why}."""
    ups = [r for r in rows if r["law"] == "uptac" and r[AXIS] == jr]
    res = {"J_r": jr, "inside": bool(inside(rows, "uptac", jr)),
           "within_limits": bool(ups) and all(within_limits(r, share) for r in ups),
           "better": None, "why": []}
    u = grid.find(points, AXIS, jr, "uptac")
    better = u is not None
    for law in comparators:
        c = grid.find(points, AXIS, jr, law)
        if u is None or c is None:
            better = False
            res["why"].append(f"no {T.law_label(law)} runs")
            continue
        for j, joint in enumerate(("shoulder", "elbow")):
            ue = u["metrics"][f"mean_abs_e_after_Td[{j}]"]["median"]
            ce = c["metrics"][f"mean_abs_e_after_Td[{j}]"]["median"]
            if ue is None or ce is None or not ue < ce:
                better = False
                res["why"].append(f"{joint} mean |e| not below {T.law_label(law)}'s "
                                  f"({T.fmt(ue)} vs {T.fmt(ce)} rad)")
        uv = u["metrics"]["violations_total"]["median"]
        cv = c["metrics"]["violations_total"]["median"]
        if uv is None or cv is None or uv > cv:
            better = False
            res["why"].append(f"more violations than {T.law_label(law)} "
                              f"({T.fmt(uv)} vs {T.fmt(cv)})")
    res["better"] = better
    if not res["inside"]:
        res["why"].insert(0, "UPTAC leaves the funnels after T_d")
    if not res["within_limits"]:
        res["why"].insert(0, "UPTAC's inputs sit at a limit (or exceed it)")
    res["holds"] = res["inside"] and res["within_limits"] and res["better"]
    return res


def verdict(rows: list[dict], points: list[dict], jr_values, share: float = LIMIT_SHARE,
            comparators=COMPARATORS) -> dict:
    """{claims: [claims_at per J_r], holds_at: [J_r where all three hold]}."""
    claims = [claims_at(rows, points, jr, share, comparators) for jr in jr_values]
    return {"claims": claims, "holds_at": [c["J_r"] for c in claims if c["holds"]]}


# ----- tables and figure ----------------------------------------------------------------------
def mr(d: dict) -> str:
    """'median [min, max]' of a median_range."""
    if not d or d.get("median") is None:
        return "—"
    if d["min"] == d["max"]:
        return T.fmt(d["median"])
    return f"{T.fmt(d['median'])} [{T.fmt(d['min'])}, {T.fmt(d['max'])}]"


def point_table(points: list[dict], rows: list[dict], margin: dict, jr_values, laws) -> str:
    head = ["J_r [kg·m²]", "λ/2α nominal [Table 4 range]", "law", "runs",
            "violations after T_d", "in slow cycles", "mean |e| after T_d shoulder [rad]",
            "mean |e| after T_d elbow [rad]", "steps at limit shoulder", "steps at limit elbow",
            "max |τ_m| [N·m]", "cycle durations k_d (median over seeds)"]
    out = []
    for jr in jr_values:
        mg = margin.get(jr)
        for law in laws:
            p = grid.find(points, AXIS, jr, law)
            if p is None:
                continue
            m = p["metrics"]
            slow = grid.median_range([slow_violations(r) for r in rows
                                      if r["law"] == law and r[AXIS] == jr
                                      and grid.finished(r)])
            out.append([T.g(jr), f"{mg['nominal']:.3f} [{mg['min']:.3f}, {mg['max']:.3f}]"
                        if mg else "—", T.law_label(law),
                        ", ".join(f"{k} {v}" for k, v in p["status_counts"].items() if v),
                        mr(m["violations_total"]), mr(slow), mr(m["mean_abs_e_after_Td[0]"]),
                        mr(m["mean_abs_e_after_Td[1]"]), mr(m["saturated_steps[0]"]),
                        mr(m["saturated_steps[1]"]),
                        f"{mr(m['max_abs_tau_m[0]'])}; {mr(m['max_abs_tau_m[1]'])}",
                        grid.cycle_text(p["cycle_durations"])])
    return T.markdown_table(head, out)


def verdict_table(v: dict) -> str:
    yn = {True: "yes", False: "no", None: "—"}
    return T.markdown_table(
        ["J_r [kg·m²]", "UPTAC inside after T_d", "inputs within limits",
         "better than TDE-SMC and BLF-SMC", "claims hold", "why not"],
        [[T.g(c["J_r"]), yn[c["inside"]], yn[c["within_limits"]], yn[c["better"]],
          "**yes**" if c["holds"] else "no", "; ".join(c["why"]) or "—"] for c in v["claims"]])


def plot(points: list[dict], margin: dict, jr_values, laws, path: Path, title: str) -> Path:
    """Violations and mean |e| after T_d (median, range over seeds as bars) against J_r per
    law; the predicted TDE margin on a second axis of the violations panel."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(14.0, 4.4), layout="constrained")
    ax_v, ax_s, ax_e = fig.subplots(1, 3)

    def series(law, key):
        xs, med, lo, hi = [], [], [], []
        for jr in jr_values:
            p = grid.find(points, AXIS, jr, law)
            d = p["metrics"][key] if p else None
            if d and d["median"] is not None:
                xs.append(jr)
                med.append(d["median"])
                lo.append(d["median"] - d["min"])
                hi.append(d["max"] - d["median"])
        return xs, med, [lo, hi]

    for i, law in enumerate(laws):
        xs, med, err = series(law, "violations_total")
        ax_v.errorbar(xs, [v + 1 for v in med], yerr=err, fmt="o-", color=f"C{i}", capsize=3,
                      label=T.law_label(law))
        for j, (joint, mk, ls) in enumerate((("shoulder", "s", ":"), ("elbow", "o", "-"))):
            xs, med, err = series(law, f"mean_abs_e_after_Td[{j}]")
            ax_e.errorbar(xs, med, yerr=err, fmt=mk + ls, color=f"C{i}", capsize=3,
                          label=f"{T.law_label(law)}, {joint}")
            xs, med, err = series(law, f"saturated_steps[{j}]")
            ax_s.errorbar(xs, med, yerr=err, fmt=mk + ls, color=f"C{i}", capsize=3,
                          label=f"{T.law_label(law)}, {joint}")
    ax_v.set_yscale("log")
    ax_v.set(xlabel="reflected inertia J_r [kg·m²]",
             ylabel="funnel violations after T_d + 1 [steps]",
             title="violations (median, range over seeds)")
    tw = ax_v.twinx()
    tw.plot(list(margin), [m["nominal"] for m in margin.values()], "k--", lw=1,
            label="λ/2α (TDE unstable above 1)")
    tw.axhline(1.0, color="k", lw=0.5)
    tw.set_ylabel("predicted TDE margin max eig(M_e⁻¹)/2α")
    h1, l1 = ax_v.get_legend_handles_labels()
    h2, l2 = tw.get_legend_handles_labels()
    ax_v.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper right")
    ax_e.axhline(5e-4, color="k", ls="--", lw=0.8, label="μ∞ upper (5e-4 rad)")
    ax_e.set_yscale("log")
    ax_e.set(xlabel="reflected inertia J_r [kg·m²]", ylabel="mean |e| after T_d [rad]",
             title="tracking error (median, range)")
    ax_e.legend(fontsize=6, ncol=2)
    ax_s.set(xlabel="reflected inertia J_r [kg·m²]", ylabel="steps at the torque limit",
             title="saturated steps (median, range)")
    ax_s.legend(fontsize=6, ncol=2)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    return path


# ----- command line ---------------------------------------------------------------------------
def parser(repo: Path) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--jr", default=DEFAULT_JR, help="J_r values [kg·m²], comma-separated")
    ap.add_argument("--laws", default=DEFAULT_LAWS)
    ap.add_argument("--seeds", type=int, default=4, help="number of seeds per (J_r, law)")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=40.0, help="sim seconds per run")
    ap.add_argument("--scenario", default="case3")
    ap.add_argument("--out", type=Path, default=repo / "results" / "jr_case3")
    engine.add_arguments(ap)
    return ap


def main(argv=None, repo: Path | None = None) -> int:
    repo = Path(repo or Path.cwd())
    args = parser(repo).parse_args(argv)
    jr_values = grid.parse_values(args.jr)
    laws = grid.parse_laws(args.laws)
    seeds = seeds_of(args.seeds, args.first_seed)
    name = Path(args.scenario).stem
    base = load_scenario(args.scenario, repo / "scenarios")
    alpha = float(names.value(base, "tde_alpha", 1.0))
    plant = (base.get("plant") or {}).get("ros__parameters") or {}
    outer = (base.get("outer_loop") or {}).get("ros__parameters") or {}
    spread = float(plant.get("uncertainty.mass_spread", 0.0))
    out = args.out.resolve()
    (out / "runs").mkdir(parents=True, exist_ok=True)
    jobs = build_jobs(base, jr_values, laws, seeds, args.duration, out, args.composition, name)
    print(f"jr_study: {name}, {len(jr_values)} J_r × {len(laws)} laws × {len(seeds)} seeds = "
          f"{len(jobs)} runs of {args.duration:g} s into {out}", flush=True)
    margin = margins(jr_values, alpha, spread, outer.get("trajectory.name", "case3_curve"),
                     tuple(outer.get("trajectory.centre", (0.35, 0.0))),
                     float(outer.get("trajectory.radius", 0.15)))
    t0 = time.monotonic()
    summaries, check = engine.run_study_checked("jr_study", args, jobs, repo)
    wall = time.monotonic() - t0
    coords = [(jr, law, k) for jr in jr_values for law in laws for k in seeds]
    rows = [grid.run_row(s, **{AXIS: jr, "law": law, "seed": k})
            for (jr, law, k), s in zip(coords, summaries, strict=True)]
    points = grid.point_stats(rows, AXIS)
    v = verdict(rows, points, jr_values) if "uptac" in laws else {"claims": [], "holds_at": []}
    edges = {law: {"slow_cycles": edge(rows, law, jr_values, SLOW_KD),
                   "whole_run": edge(rows, law, jr_values)} for law in laws}
    figure = plot(points, margin, jr_values, laws, out / "jr_case3.png",
                  f"{name}: J_r study, {len(seeds)} seed{'s' * (len(seeds) != 1)} per point, "
                  f"{args.duration:g} s per run")
    cmd = ("python3 scripts/jr_study.py "
           + " ".join(argv if argv is not None else sys.argv[1:])).strip()
    reused = sum(bool((s.get(TAG) or {}).get("reused")) for s in summaries)
    md = report(cmd, name, rows, points, margin, jr_values, laws, seeds, args.duration, wall,
                v, edges, alpha, spread, figure.name, args.serial, reused)
    if check:  # after the first paragraph
        head, _, rest = md.partition("\n\n## Measured")
        md = f"{head}\n\n{engine.cross_check_line(check)}\n\n## Measured{rest}"
    (out / "results.md").write_text(md)
    (out / "results.json").write_text(json.dumps(
        {"command": cmd, "scenario": name, "J_r": jr_values, "laws": laws, "seeds": seeds,
         "duration": args.duration, "wall_time": round(wall, 1), "alpha": alpha,
         "mass_spread": spread, "slow_kd": SLOW_KD, "limit_share": LIMIT_SHARE,
         "tde_margin": {T.g(k): m for k, m in margin.items()}, "edges": edges, "verdict": v,
         "points": points, "cross_check": check,
         "runs": [dict(r, summary=s) for r, s in zip(rows, summaries, strict=True)]},
        indent=2, default=str))
    print(summary_lines(v, edges, laws))
    if check:
        print(f"jr_study: {engine.cross_check_line(check)}")
    print(f"jr_study: wrote {out / 'results.md'}, results.json and {figure.name} in "
          f"{T.duration_text(wall)}")
    return 0


def edge_text(e) -> str:
    return "none on the grid" if e is None else f"J_r ≥ {T.g(e)} kg·m²"


def summary_lines(v: dict, edges: dict, laws) -> str:
    lines = [f"{T.law_label(law)} inside the funnels after T_d: slow cycles (k_d ≥ "
             f"{SLOW_KD:g} s) {edge_text(e['slow_cycles'])}; whole run "
             f"{edge_text(e['whole_run'])}" for law, e in edges.items()]
    if "uptac" in laws:
        lines.append("Case-3 claims hold at: " + (", ".join(f"J_r = {T.g(j)}"
                                                            for j in v["holds_at"]) or "no J_r"))
    return "\n".join(lines)


def report(cmd, name, rows, points, margin, jr_values, laws, seeds, duration, wall, v, edges,
           alpha, spread, figure, serial, reused=0) -> str:
    bad = [r for r in rows if r["status"] != "ok"]
    nodes = len({r["ray_node"] for r in rows if r.get("ray_node")})
    md = [f"# Case 3 against the reflected actuator inertia J_r ({name})", "",
          f"Produced by `{cmd}`: {len(rows)} runs ({len(jr_values)} J_r × {len(laws)} laws × "
          f"{len(seeds)} seeds {seeds[0]}–{seeds[-1]}, {duration:g} s each) in "
          f"{T.duration_text(wall)} wall ({grid.where_text(serial, nodes, reused)}). "
          "Every law keeps the paper's parameters "
          f"(scenarios/{name}.yaml, α = {T.g(alpha)}); only `exo.armature` = [J_r, J_r] changes. "
          "Seed k draws the Table-4 masses and the noise and reproduces its run.", "",
          "## Measured", "", summary_lines(v, edges, laws).replace("\n", "  \n"), "",
          f"Stability edge = the smallest J_r of the grid from which on every seed of the law "
          f"finished ok with no funnel violation after T_d, in the slow cycles (k_d ≥ "
          f"{SLOW_KD:g} s, before the figure-eight is fast) and over the whole run. Claims: "
          f"UPTAC inside the funnels after T_d (every seed); inputs within limits (|τ_m| ≤ μ_τ "
          f"and at most {LIMIT_SHARE:.0%} of the steps after T_d at a limit, every seed); "
          "better than both comparators (median mean |e| after T_d below each one's on both "
          "joints, median violations not above theirs).", "",
          verdict_table(v) if v["claims"] else "(no UPTAC runs: no verdict)", "",
          "## Per J_r and law", "",
          f"Median [min, max] over the seeds that finished (ok or diverged). λ/2α = max "
          f"eig(M_e⁻¹)/2α over the figure-eight (docs/errata.md#n1): nominal exo masses, and "
          f"its range over Table 4's mass spread ({spread:g}: both exo links ×(1 ± "
          f"{spread / 2:g})); TDE is stable only below 1. Steps at the torque limit: the inner "
          "loop's τ_c beyond the sent τ_m, whole run.", "",
          point_table(points, rows, margin, jr_values, laws), ""]
    if bad:
        md += ["Runs that did not finish ok:", "",
               T.markdown_table(["J_r", "law", "seed", "status", "reason"],
                                [[T.g(r[AXIS]), T.law_label(r["law"]), r["seed"], r["status"],
                                  r["reason"]] for r in bad]), ""]
    md += [f"Figure: [{figure}]({figure})", ""]
    return "\n".join(md)
