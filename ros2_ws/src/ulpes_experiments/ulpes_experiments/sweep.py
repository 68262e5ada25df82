"""Sensitivity sweep on the ROS graph: when does UPTAC's constraint handling pay off?

    python3 scripts/sweep.py [--laws uptac,tde_smc] [--duration 2.0] [--out results/sweep]
                             [--reuse] [--parts a,b,c] [--jr 0.1,0.25,0.5,1,2,4]
                             [--alpha 0.5,1,2] [--eps 1/9,1/7,1/5,1/4]
                             [--offsets 0,5e-4,5e-3,2e-2] [--seed N]

One short Case-1 run per point, each a Ray task (engine options: --ray-address, --serial,
--slots, --composition; ``--engine``: ``direct`` by default, the graph's models without the
middleware, ``ulpes_bringup.direct``; ``graph``: the full graph through scripts/run_sim.py):

(a) exoskeleton reflected inertia J_r (plant ``exo.armature``, both joints) × TDE input gain α
    (inner-loop TDE α, names.PARAMETERS['tde_alpha']), for every law of ``--laws``. TDE is
    stable only if the eigenvalues of M_e⁻¹ lie in (0, 2α) (docs/errata.md#n1); the predicted
    margin max eig(M_e⁻¹)/2α over the Case-1 circle is listed beside each point;
(b) UPTAC's ε (``uptac.epsilon``) at J_r = 1, α = 1;
(c) an initial tracking error inside or outside the funnel: plant ``initial.exo_offset`` (both
    joints, θ_e(0) = θ_p(0) + offset) at J_r = 1, α = 1, for every law of ``--laws``. The Case-1
    funnel at t = 0 is μ0 + μ∞: upper (3.5e-3, 2.5e-3) rad, lower (2.75e-3, 3.5e-3) rad.

Identical points (the J_r = 1, α = 1 baseline appears in all three parts) run once. Per point:
status (ok / diverged / failed), funnel violations and exits after T_d, mean and max |e| after
T_d, max |e|/μ after T_d, peak |e| over the run, the last time e was outside the funnel, max
|τ_m|, saturated steps. Writes ``results.md`` (tables), ``results.json``, ``sweep.png`` (J_r × α
grids per law, ε and initial-error panels) and ``initial_error.png`` (|e|(t) of part (c) with
the funnel) in ``--out``; one run folder per point in ``--out/runs/``. ``--reuse`` keeps run
folders whose summary is finished and was made with the same parameters.

The default grid is 45 runs of 2 s: about 8 s each on an idle machine (6 minutes); measured
11.9 minutes on the 2 shared cores (10–15 s per run, and 11 runs repeated because the recorder
had missed the start of a topic, see runner.recording_complete), one run at a time.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from fractions import Fraction
from pathlib import Path

from ulpes_experiments import engine, names
from ulpes_experiments import metrics as M
from ulpes_experiments import tables as T
from ulpes_experiments.runner import TAG, RunSpec
from ulpes_experiments.variants import load_scenario

LAW_LABELS = T.LAW_LABELS

DEFAULT_JR = (0.1, 0.25, 0.5, 1.0, 2.0, 4.0)
DEFAULT_ALPHA = (0.5, 1.0, 2.0)
DEFAULT_EPS = ("1/9", "1/7", "1/5", "1/4")
DEFAULT_OFFSETS = (0.0, 5e-4, 5e-3, 2e-2)
BASE_JR, BASE_ALPHA, BASE_EPS = 1.0, 1.0, 1.0 / 9.0
CATEGORIES = ("inside", "leaves", "diverged", "failed")  # figure colours, in this order
CATEGORY_LABELS = {"inside": "ok, e inside the funnel after T_d",
                   "leaves": "ok, e leaves the funnel after T_d",
                   "diverged": "diverged (plant guard)", "failed": "failed / timeout"}
CATEGORY_COLOURS = {"inside": "#4caf50", "leaves": "#ff9800", "diverged": "#d32f2f",
                    "failed": "#9e9e9e"}


def parse_list(text: str) -> list[float]:
    """'0.1, 1/9,2e-3' -> [0.1, 0.111.., 0.002] (fractions allowed)."""
    out = []
    for part in text.split(","):
        part = part.strip()
        if part:
            out.append(float(Fraction(part)) if "/" in part else float(part))
    return out


# ----- the points ---------------------------------------------------------------------------
def make_point(law: str, jr: float, alpha: float, eps: float, offset: float) -> dict:
    """One sweep point: its name, the scenario overrides and its coordinates."""
    name = T.point_name(law=law, Jr=jr, alpha=alpha, eps=eps, off=offset)
    roles = dict(exo_armature=[jr, jr], tde_alpha=alpha, uptac_epsilon=eps)
    if offset:
        roles["exo_offset"] = [offset, offset]
    overrides = names.override(**roles)
    return {"name": name, "law": law, "J_r": jr, "alpha": alpha, "epsilon": eps,
            "offset": offset, "overrides": overrides, "parts": []}


def build_points(laws, jr_values, alpha_values, eps_values, offsets, parts="abc") -> list[dict]:
    """Every point of parts (a), (b), (c), duplicates merged (a point keeps the list of parts it
    belongs to), in run order: (a), then (b), then (c)."""
    points: dict[str, dict] = {}

    def add(part, *coords):
        pt = make_point(*coords)
        pt = points.setdefault(pt["name"], pt)
        if part not in pt["parts"]:
            pt["parts"].append(part)

    if "a" in parts:
        for law in laws:
            for jr in jr_values:
                for alpha in alpha_values:
                    add("a", law, jr, alpha, BASE_EPS, 0.0)
    if "b" in parts and "uptac" in laws:
        for eps in eps_values:
            add("b", "uptac", BASE_JR, BASE_ALPHA, eps, 0.0)
    if "c" in parts:
        for law in laws:
            for off in offsets:
                add("c", law, BASE_JR, BASE_ALPHA, BASE_EPS, off)
    return list(points.values())


tde_margin = M.tde_margin  # the study's name for it


# ----- per point results --------------------------------------------------------------------
def point_result(pt: dict, summary: dict) -> dict:
    """A point's row: its coordinates, the run's status and metrics, the bag's extras (computed
    in the run's task: ``summary["analysis"]``)."""
    exp = summary.get(TAG, {})
    m = summary.get("metrics") or {}
    res = {k: pt[k] for k in ("name", "law", "J_r", "alpha", "epsilon", "offset", "parts")}
    res.update(status=exp.get("status", "failed"), reason=exp.get("reason") or "",
               wall_time=exp.get("wall_time_total", exp.get("wall_time")),
               attempts=exp.get("attempts"), recording_complete=exp.get("recording_complete"),
               reused=exp.get("reused", False), run_folder=summary.get("run_folder"),
               sim_time_reached=m.get("duration"),
               violations_after_Td=m.get("funnel_violations_after_settling"),
               exits_after_Td=m.get("funnel_exits_after_settling"),
               mean_abs_e_after_Td=m.get("mean_abs_tracking_error_after_settling"),
               max_abs_e_after_Td=m.get("max_abs_tracking_error_after_settling"),
               max_abs_tau_m=m.get("max_abs_motor_torque"),
               ray_node=exp.get("ray_node"),
               tde_margin=round(tde_margin(pt["J_r"], pt["alpha"]), 4))
    res.update(summary.get("analysis") or {})
    if summary.get("analysis_error"):
        res["bag_error"] = summary["analysis_error"]
    res["category"] = category(res)
    return res


def category(res: dict) -> str:
    if res["status"] == "diverged":
        return "diverged"
    if res["status"] != "ok":
        return "failed"
    bad = sum(res.get("violations_after_Td") or [0]) + sum(res.get("exits_after_Td") or [0])
    return "leaves" if bad else "inside"


def eps_label(eps: float) -> str:
    f = Fraction(eps).limit_denominator(20)
    return f"{f.numerator}/{f.denominator}" if abs(float(f) - eps) < 1e-9 else T.g(eps)


# ----- tables -------------------------------------------------------------------------------
def cell(res: dict | None) -> str:
    """Compact grid cell: 'inside, max|e| 1.2e-05' / 'leaves: 12 viol., 30 exits' /
    'diverged at 0.84 s'."""
    if res is None:
        return "—"
    c = res["category"]
    if c == "diverged":
        return f"**diverged** at {T.fmt(res.get('sim_time_reached'))} s"
    if c == "failed":
        return res["status"] + (f" ({res['reason']})" if res.get("reason") else "")
    mx = res.get("max_abs_e_after_Td")
    mx = max(mx) if mx else None
    if c == "inside":
        return f"inside, max|e| {T.fmt(mx)}"
    return (f"leaves: {sum(res.get('violations_after_Td') or [0])} viol., "
            f"{sum(res.get('exits_after_Td') or [0])} exits, max|e| {T.fmt(mx)}")


def grid_table(results: list[dict], law: str, jr_values, alpha_values) -> str:
    idx = {(r["J_r"], r["alpha"]): r for r in results
           if r["law"] == law and "a" in r["parts"]}
    head = ["J_r [kg·m²] ↓, α →"] + [f"α = {T.g(a)}" for a in alpha_values]
    rows = [[T.g(jr)] + [cell(idx.get((jr, a))) + f" (λ/2α {idx[(jr, a)]['tde_margin']:.2g})"
                         if (jr, a) in idx else "—" for a in alpha_values]
            for jr in jr_values]
    return T.markdown_table(head, rows)


DETAIL_HEAD = ["law", "J_r [kg·m²]", "α", "ε", "exo offset [rad]", "max eig(M_e⁻¹)/2α",
               "status", "violations after T_d", "exits after T_d", "mean |e| after T_d [rad]",
               "max |e| after T_d [rad]", "max |e|/μ after T_d", "peak |e| [rad]",
               "last outside funnel [s]", "max |τ_m| [N·m]",
               "steps at the torque limit (after T_d)"]


def detail_row(r: dict) -> list:
    last = r.get("last_outside_time")
    return [LAW_LABELS.get(r["law"], r["law"]), T.g(r["J_r"]), T.g(r["alpha"]),
            eps_label(r["epsilon"]), T.fmt(r["offset"]), f"{r['tde_margin']:.3g}",
            r["status"] + (f" at {T.fmt(r.get('sim_time_reached'))} s"
                           if r["status"] == "diverged" else
                           (f": {r['reason']}" if r.get("reason") else "")),
            T.fmt(r.get("violations_after_Td")), T.fmt(r.get("exits_after_Td")),
            T.fmt(r.get("mean_abs_e_after_Td")), T.fmt(r.get("max_abs_e_after_Td")),
            T.fmt(r.get("max_ratio_after_Td")), T.fmt(r.get("peak_abs_e")),
            ("never" if last is None else T.fmt(last)) if "outside_steps" in r else "—",
            T.fmt(r.get("max_abs_tau_m")),
            f"{T.fmt(r.get('limited_steps'))} ({T.fmt(r.get('limited_steps_after_Td'))})"
            if "limited_steps" in r else "—"]


def detail_table(results: list[dict], part: str) -> str:
    return T.markdown_table(DETAIL_HEAD, [detail_row(r) for r in results if part in r["parts"]])


# ----- figures ------------------------------------------------------------------------------
def plot_sweep(results: list[dict], laws, jr_values, alpha_values, path: Path,
               duration: float) -> Path:
    import numpy as np
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch, Rectangle

    grid_laws = [law for law in laws if any(r["law"] == law and "a" in r["parts"] for r in results)]
    has_b = any("b" in r["parts"] for r in results)
    has_c = any("c" in r["parts"] for r in results)
    ncol = max(len(grid_laws), int(has_b) + int(has_c), 1)
    nrow = int(bool(grid_laws)) + int(has_b or has_c)
    fig = Figure(figsize=(5.6 * ncol, 4.8 * nrow), layout="constrained")
    axes = np.atleast_2d(fig.subplots(nrow, ncol, squeeze=False))
    cmap = ListedColormap([CATEGORY_COLOURS[c] for c in CATEGORIES])
    row = 0
    if grid_laws:
        for k, law in enumerate(grid_laws):
            ax = axes[row, k]
            idx = {(r["J_r"], r["alpha"]): r for r in results
                   if r["law"] == law and "a" in r["parts"]}
            z = np.full((len(jr_values), len(alpha_values)), np.nan)
            for i, jr in enumerate(jr_values):
                for j, a in enumerate(alpha_values):
                    r = idx.get((jr, a))
                    if r is None:
                        continue
                    z[i, j] = CATEGORIES.index(r["category"])
                    mx = max(r.get("max_ratio_after_Td") or [float("nan")])
                    if r["category"] == "diverged":
                        txt = f"div. {T.fmt(r.get('sim_time_reached'))} s"
                    elif r["category"] == "failed":
                        txt = r["status"]
                    else:
                        txt = f"|e|/μ {T.fmt(mx, 2)}"
                        v = sum(r.get("violations_after_Td") or [0])
                        if v:
                            txt += f"\n{v} viol."
                    ax.text(j, i, txt, ha="center", va="center", fontsize=8)
                    if r["tde_margin"] >= 1.0:
                        ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False,
                                               hatch="///", edgecolor="0.25", lw=0))
            ax.imshow(z, cmap=cmap, vmin=-0.5, vmax=len(CATEGORIES) - 0.5, origin="lower",
                      aspect="auto")
            ax.set_xticks(range(len(alpha_values)), [T.g(a) for a in alpha_values])
            ax.set_yticks(range(len(jr_values)), [T.g(j) for j in jr_values])
            ax.set(xlabel="TDE input gain α [1/(kg·m²)]",
                   ylabel="reflected inertia J_r [kg·m²]",
                   title=f"(a) {LAW_LABELS.get(law, law)}: J_r × α "
                         f"(text: max |e|/μ after T_d)")
        handles = [Patch(color=CATEGORY_COLOURS[c], label=CATEGORY_LABELS[c])
                   for c in CATEGORIES]
        handles.append(Patch(facecolor="white", edgecolor="0.25", hatch="///",
                             label="max eig(M_e⁻¹) ≥ 2α: TDE unstable"))
        axes[row, len(grid_laws) - 1].legend(handles=handles, loc="upper left",
                                             bbox_to_anchor=(1.02, 1.0), fontsize=8)
        for k in range(len(grid_laws), ncol):
            axes[row, k].axis("off")
        row += 1
    if has_b or has_c:
        col = 0
        if has_b:
            ax = axes[row, col]
            col += 1
            rb = sorted((r for r in results if "b" in r["parts"]), key=lambda r: r["epsilon"])
            x = np.arange(len(rb))
            for j, (name, mk, colour) in enumerate((("shoulder", "o", "C0"),
                                                    ("elbow", "s", "C3"))):
                ax.semilogy(x, [(r.get("max_abs_e_after_Td") or [np.nan] * 2)[j] for r in rb],
                            mk + "-", color=colour, label=f"max |e| after T_d, {name}")
                ax.semilogy(x, [(r.get("mean_abs_e_after_Td") or [np.nan] * 2)[j] for r in rb],
                            mk + ":", color=colour, mfc="white",
                            label=f"mean |e| after T_d, {name}")
            ax.axhline(5e-4, color="k", ls="--", lw=0.8, label="μ∞ (upper, both joints)")
            for i, r in enumerate(rb):
                ax.annotate(f"{r['status']}\n{sum(r.get('violations_after_Td') or [0])} viol.\n"
                            f"|τ_m| ≤ {T.fmt(max(r.get('max_abs_tau_m') or [np.nan]), 2)}",
                            (i, 0.02), xycoords=("data", "axes fraction"), ha="center",
                            fontsize=7)
            ax.set_xticks(x, [eps_label(r["epsilon"]) for r in rb])
            ax.set(xlabel="UPTAC ε [-]", ylabel="tracking error |e| [rad]",
                   title="(b) UPTAC: ε (J_r = 1 kg·m², α = 1)")
            ax.legend(fontsize=7, loc="center right")
        if has_c:
            ax = axes[row, col]
            col += 1
            offs = sorted({r["offset"] for r in results if "c" in r["parts"]})
            x = np.arange(len(offs))
            for k, law in enumerate(laws):
                rc = {r["offset"]: r for r in results if "c" in r["parts"] and r["law"] == law}
                if not rc:
                    continue
                peak = [max(rc[o].get("peak_abs_e") or [np.nan]) if o in rc else np.nan
                        for o in offs]
                after = [max(rc[o].get("max_abs_e_after_Td") or [np.nan]) if o in rc
                         else np.nan for o in offs]
                ax.semilogy(x + 0.05 * k, peak, "o--", color=f"C{k}",
                            label=f"{LAW_LABELS.get(law, law)}: peak |e| (whole run)")
                ax.semilogy(x + 0.05 * k, after, "s-", color=f"C{k}",
                            label=f"{LAW_LABELS.get(law, law)}: max |e| after T_d")
                for i, o in enumerate(offs):
                    r = rc.get(o)
                    if r is not None and math.isfinite(peak[i]):
                        last = r.get("last_outside_time")
                        ax.annotate("never outside" if last is None else f"inside from "
                                    f"{T.fmt(last, 2)} s", (i + 0.05 * k, peak[i]), fontsize=7,
                                    color=f"C{k}", xytext=(4, -14 if k else 6),
                                    textcoords="offset points")
                    if r is not None and r["category"] != "inside":
                        ax.annotate(r["category"], (i + 0.05 * k, after[i] if
                                                     math.isfinite(after[i]) else peak[i]),
                                    fontsize=7, color=f"C{k}", xytext=(4, 4),
                                    textcoords="offset points")
            ax.axhline(2.5e-3, color="k", ls="--", lw=0.8,
                       label="funnel at t = 0 (elbow upper, 2.5e-3 rad)")
            ax.axhline(5e-4, color="0.5", ls=":", lw=0.8, label="funnel after T_d (μ∞ = 5e-4)")
            ax.set_xticks(x, [T.g(o) for o in offs])
            ax.set(xlabel="initial exo offset θ_e(0) − θ_p(0), both joints [rad]",
                   ylabel="|e| [rad] (max over joints)",
                   title="(c) initial error inside / outside the funnel")
            ax.legend(fontsize=7, loc="center right")
        for k in range(col, ncol):
            axes[row, k].axis("off")
    fig.suptitle(f"Sensitivity sweep, Case 1, {T.g(duration)} s per run: where the tracking "
                 "error stays inside the funnel")
    fig.savefig(path, dpi=120)
    return path


def plot_initial_error(results: list[dict], laws, path: Path) -> Path | None:
    """|e|(t) of part (c), both joints, with the upper funnel μ_eu(t), log scale."""
    import numpy as np
    from matplotlib.figure import Figure

    from ulpes_record.bag_reader import Bag

    rc = [r for r in results if "c" in r["parts"] and r.get("run_folder")]
    if not rc:
        return None
    fig = Figure(figsize=(12, 4.0 * len(laws)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(laws), 2, squeeze=False))
    for i, law in enumerate(laws):
        funnel_drawn = [False, False]
        for k, r in enumerate(sorted((r for r in rc if r["law"] == law),
                                     key=lambda r: r["offset"])):
            bag = Path(r["run_folder"]) / "bag"
            if not bag.exists():
                continue
            c = Bag(bag).columns(["/ulpes/inner/state"])["/ulpes/inner/state"]
            if not c:
                continue
            t = c["header.stamp"]
            for j, name in enumerate(("shoulder", "elbow")):
                ax = axes[i, j]
                ax.semilogy(t, np.abs(c[f"tracking_error[{j}]"]) + 1e-12, color=f"C{k}",
                            lw=1.0, label=f"offset {T.g(r['offset'])} rad ({r['status']})")
                if not funnel_drawn[j]:
                    ax.semilogy(t, c[f"funnel_upper[{j}]"], "k--", lw=0.9,
                                label="upper funnel μ_eu(t) (bound for e > 0)")
                    ax.semilogy(t, c[f"funnel_lower[{j}]"], "k:", lw=0.9,
                                label="lower funnel μ_el(t) (bound for e < 0)")
                    funnel_drawn[j] = True
                ax.set(xlabel="time [s]", ylabel="|e| [rad]",
                       title=f"{LAW_LABELS.get(law, law)}, {name}: |e| from an initial exo "
                             "offset")
                ax.set_ylim(1e-9, 0.1)
        for j in (0, 1):
            axes[i, j].legend(fontsize=7, loc="upper right")
    fig.suptitle("(c) Initial tracking error inside (0, 5e-4 rad) and outside (5e-3, 2e-2 rad) "
                 "the funnel, Case 1, J_r = 1 kg·m², α = 1")
    fig.savefig(path, dpi=120)
    return path


# ----- main ---------------------------------------------------------------------------------
def jobs_for(points: list[dict], base: dict, out: Path, duration: float, seed, composition):
    return [engine.Job(pt["name"], RunSpec(base, pt["law"], duration, seed, pt["overrides"],
                                           composition, "case1"),
                       out / "runs" / pt["name"], analyse=M.summary_extras)
            for pt in points]


def parser(repo: Path) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--laws", default="uptac,tde_smc")
    ap.add_argument("--duration", type=float, default=2.0, help="sim seconds per run")
    ap.add_argument("--out", type=Path, default=repo / "results" / "sweep")
    ap.add_argument("--parts", default="abc", help="which of the parts a, b, c to run")
    ap.add_argument("--jr", default=",".join(T.g(v) for v in DEFAULT_JR),
                    help="J_r values [kg·m²] of part (a)")
    ap.add_argument("--alpha", default=",".join(T.g(v) for v in DEFAULT_ALPHA),
                    help="α values of part (a)")
    ap.add_argument("--eps", default=",".join(DEFAULT_EPS), help="UPTAC ε values of part (b)")
    ap.add_argument("--offsets", default=",".join(T.g(v) for v in DEFAULT_OFFSETS),
                    help="initial exo offsets [rad] of part (c)")
    ap.add_argument("--seed", type=int, default=None)
    engine.add_arguments(ap, engine="direct")  # the search phase (issue 31)
    return ap


def main(argv=None, repo: Path | None = None) -> int:
    repo = Path(repo or Path.cwd())
    args = parser(repo).parse_args(argv)
    laws = T.split_names(args.laws)
    jr_values, alpha_values = parse_list(args.jr), parse_list(args.alpha)
    eps_values, offsets = parse_list(args.eps), parse_list(args.offsets)
    out = args.out.resolve()
    (out / "runs").mkdir(parents=True, exist_ok=True)
    points = build_points(laws, jr_values, alpha_values, eps_values, offsets, args.parts)
    print(f"sweep: {len(points)} runs of {T.g(args.duration)} s (Case 1) into {out}",
          flush=True)
    t0 = time.monotonic()
    jobs = jobs_for(points, load_scenario("case1", repo / "scenarios"), out, args.duration,
                    args.seed, args.composition)
    summaries = engine.run_study("sweep", args, jobs, repo, bags=True)
    results = [point_result(pt, s) for pt, s in zip(points, summaries, strict=True)]
    wall = time.monotonic() - t0
    write_results(results, args, argv, laws, jr_values, alpha_values, eps_values, offsets, out,
                  wall)
    return 0


def write_results(results, args, argv, laws, jr_values, alpha_values, eps_values, offsets, out,
                  wall) -> None:
    run_wall = sum(r["wall_time"] or 0 for r in results)  # as recorded, reused runs too
    repeated = sum((r.get("attempts") or 1) > 1 for r in results)

    figures = [plot_sweep(results, laws, jr_values, alpha_values, out / "sweep.png",
                          args.duration)]
    f2 = plot_initial_error(results, laws, out / "initial_error.png")
    if f2:
        figures.append(f2)
    counts = {c: sum(r["category"] == c for r in results) for c in CATEGORIES}
    cmd = "python3 scripts/sweep.py " + " ".join(argv if argv is not None else sys.argv[1:])
    nodes = len({r.get("ray_node") for r in results if r.get("ray_node")})
    md = [f"# Sensitivity sweep (Case 1, {T.g(args.duration)} s per run)", "",
          f"Produced by `{cmd.strip()}`: {len(results)} runs on the ROS graph "
          f"({sum(r['reused'] for r in results)} reused from an earlier call); the runs took "
          f"{run_wall:.0f} s wall in all ({run_wall / max(1, len(results)):.1f} s per run, "
          f"including {repeated} runs repeated because the recorder had missed messages), "
          f"this call {wall:.0f} s ({'one run at a time' if args.serial else 'Ray tasks'} on "
          f"{nodes} Ray node{'s' * (nodes != 1)}).", "",
          "Outcome counts: " + ", ".join(f"{CATEGORY_LABELS[c]}: {n}" for c, n in counts.items()),
          "",
          "*inside* = no funnel violation (barrier clip) and no exit of e from (−μ_el, μ_eu) "
          "after T_d = 0.5 s; *max |e|/μ* = the largest |e| over the funnel bound of its side "
          "after T_d (< 1 inside); *λ/2α* = max eig(M_e⁻¹)/2α over the Case-1 circle: TDE is "
          "stable only if < 1 (docs/errata.md#n1). Pairs are [shoulder, elbow].", ""]
    for law in laws:
        if any(r["law"] == law and "a" in r["parts"] for r in results):
            md += [f"## (a) {LAW_LABELS.get(law, law)}: J_r × α", "",
                   grid_table(results, law, jr_values, alpha_values), ""]
    if any("a" in r["parts"] for r in results):
        md += ["Every point of (a):", "", detail_table(results, "a"), ""]
    if any("b" in r["parts"] for r in results):
        md += ["## (b) UPTAC: ε (J_r = 1 kg·m², α = 1)", "", detail_table(results, "b"), ""]
    if any("c" in r["parts"] for r in results):
        md += ["## (c) Initial error inside / outside the funnel (J_r = 1 kg·m², α = 1)", "",
               "`initial.exo_offset` on both joints: e(0) = offset. The funnel at t = 0 is "
               "upper (3.5e-3, 2.5e-3) rad, lower (2.75e-3, 3.5e-3) rad, so 0 and 5e-4 start "
               "inside, 5e-3 and 2e-2 outside.", "", detail_table(results, "c"), ""]
    md += ["Figures:", ""] + [f"- [{f.name}]({f.name})" for f in figures]
    (out / "results.md").write_text("\n".join(md) + "\n")
    (out / "results.json").write_text(json.dumps(
        {"command": cmd.strip(), "duration": args.duration, "laws": laws,
         "grid": {"J_r": jr_values, "alpha": alpha_values, "epsilon": eps_values,
                  "offset": offsets},
         "wall_time": round(wall, 1), "counts": counts, "points": results}, indent=2))
    print(f"sweep: {counts}; wrote {out / 'results.md'}, results.json and "
          f"{len(figures)} figures in {wall:.0f} s")
