"""What a tuning study writes (:mod:`ulpes_experiments.tune`): the overlays, ``results.md``, the
figures (pure: from the study's record)."""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

from ulpes_experiments import objective as O
from ulpes_experiments import tables as T
from ulpes_experiments.tune_record import (
    HELDOUT_METRICS,
    VARIANTS,
    best_trial,
    finished_trials,
    shown_path,
    write_overlay,
)

#: held-out panels and table columns: metric key, label
HELDOUT_COLUMNS = (
    ("score", "score"),
    ("E", "E (mean |e| / width)"),
    ("mean_abs_e_after_Td[0]", "mean |e| after T_d, shoulder [rad]"),
    ("mean_abs_e_after_Td[1]", "mean |e| after T_d, elbow [rad]"),
    ("violations_total", "violations after T_d"),
    ("limited_after_Td_total", "steps at the limit after T_d"),
    ("mean_abs_dtau_m_after_Td[0]", "mean |Δτ_m| a step after T_d, shoulder [N·m]"),
    ("mean_abs_dtau_m_after_Td[1]", "mean |Δτ_m| a step after T_d, elbow [N·m]"),
)
assert {k for k, _ in HELDOUT_METRICS} <= {k for k, _ in HELDOUT_COLUMNS}


def _num(v) -> str:
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_num(x) for x in v) + "]"
    return f"{float(v):.4g}"


def gains_text(gains: Mapping) -> str:
    """``lambda0 = [12.3, 4.56]; eta = 0.1`` (the law's prefix dropped)."""
    return "; ".join(f"{k.split('.', 1)[-1]} = {_num(v)}" for k, v in gains.items())


def write_overlays(ctx, record: Mapping) -> list[Path]:
    """``<out>/<law>.yaml`` with the best gains of every law that has a trial that finished ok."""
    out = []
    for law in ctx.laws:
        trials = finished_trials(record, law)
        best = best_trial(trials)
        path = ctx.out / f"{law}.yaml"
        if best is None:
            if path.exists():
                path.unlink()  # a stale overlay of an earlier study must not look current
            continue
        paper = next((t for t in trials if t.get("paper")), None)
        comment = [f"{T.law_label(law)} gains tuned by scripts/tune.py: trial {best['number']} of "
                   f"{len(trials)}, score {T.fmt(best['score'])} (objective "
                   f"{ctx.objective.name}"
                   + (f"; the paper's gains: {T.fmt(paper['score'])}" if paper else "") + ")",
                   f"on scenario {ctx.scenario_name}, seed{'s' * (len(ctx.seeds) != 1)} "
                   f"{', '.join(map(str, ctx.seeds))}; {ctx.duration:g} s per run; see "
                   "results.md beside this file",
                   f"run: python3 scripts/run_sim.py --scenario {ctx.scenario_arg} --params "
                   f"{shown_path(path, ctx.repo)}"]
        out.append(write_overlay(path, law, best["gains"], comment))
    return out


# ----- results.md -----------------------------------------------------------------------------
def tuning_table(ctx, record: Mapping, overlays: list[Path]) -> str:
    names = {p.stem: p.name for p in overlays}
    rows = []
    for law in ctx.laws:
        trials = finished_trials(record, law)
        best = best_trial(trials)
        paper = next((t for t in trials if t.get("paper")), None)
        ok = sum(t["status"] == "ok" for t in trials)
        pruned = sum(t["status"] == "pruned" for t in trials)
        rows.append([T.law_label(law), ", ".join(d.key.split(".", 1)[-1]
                                                 for d in ctx.spaces[law]),
                     len(trials), f"{ok} ok, " + (f"{pruned} pruned, " if pruned else "")
                     + f"{len(trials) - ok - pruned} not",
                     "—" if paper is None else T.fmt(paper["score"]),
                     "—" if best is None else f"{T.fmt(best['score'])} (trial {best['number']})",
                     "none: no trial finished ok" if best is None else gains_text(best["gains"]),
                     f"[{names[law]}]({names[law]})" if law in names else "—"])
    return T.markdown_table(["law", "searched", "trials", "outcomes", "score, paper gains "
                             "(trial 0)", "best score", "tuned gains", "overlay"], rows)


def pruning_text(ctx, record: Mapping) -> str:
    """Per law: the runs its trials made of trials × seeds (``--prune`` stops some early)."""
    parts = []
    for law in ctx.laws:
        trials = finished_trials(record, law)
        made = sum(len(t["seeds"]) for t in trials)
        full = len(trials) * len(ctx.seeds)
        if full:
            parts.append(f"{T.law_label(law)} {made} of {full} ({100 * made / full:.0f} %)")
    return ", ".join(parts)


def _mr(d: Mapping | None) -> str:
    if not d or d.get("median") is None:
        return "—"
    if d["min"] == d["max"]:
        return T.fmt(d["median"])
    return f"{T.fmt(d['median'])} [{T.fmt(d['min'])}, {T.fmt(d['max'])}]"


def heldout_table(ctx, held: Mapping) -> str:
    rows = []
    for law in ctx.laws:
        entry = held["laws"].get(law)
        if not entry:
            rows.append([T.law_label(law), "—", "not run: no trial finished ok", "—"]
                        + ["—"] * (len(HELDOUT_COLUMNS) - 1))
            continue
        same = entry["paper"]["gains"] == entry["tuned"]["gains"]
        for variant in VARIANTS:
            v = entry[variant]
            label = ("tuned (= paper: no trial beat them)" if same and variant == "tuned"
                     else variant)
            rows.append([T.law_label(law), f"{label}: {gains_text(v['gains'])}",
                         ", ".join(f"{k} {n}" for k, n in v["status_counts"].items()),
                         T.fmt(v["score"])]
                        + [_mr(v["metrics"].get(k)) for k, _ in HELDOUT_COLUMNS[1:]])
    return T.markdown_table(["law", "gains", "runs", "score (over the seeds)"]
                            + [label for _, label in HELDOUT_COLUMNS[1:]], rows)


def trials_table(ctx, record: Mapping) -> str:
    rows = []
    for law in ctx.laws:
        for t in finished_trials(record, law):
            rows.append([T.law_label(law), t["number"] if not t.get("paper")
                         else f"{t['number']} (paper)", t["status"], T.fmt(t["score"]),
                         gains_text(t["gains"]), (t["reason"] or "")[:160]])
    return T.markdown_table(["law", "trial", "status", "score", "gains", "reason"], rows)


def report(ctx, record: Mapping, overlays: list[Path], figures: list[Path], wall: float) -> str:
    obj = ctx.objective
    held = record.get("heldout")
    seeds = ", ".join(map(str, ctx.seeds))
    md = [f"# Tuning: {', '.join(T.law_label(law) for law in ctx.laws)} on {ctx.scenario_name}",
          "",
          f"Produced by `{record.get('command', '')}` in {T.duration_text(wall)} wall (this "
          f"invocation). Every law gets the same budget: {ctx.trials} trials of "
          f"{record.get('sampler', '')} in batches of {record.get('batch_size')} (the free "
          f"graph slots / seeds); a trial is {len(ctx.seeds)} run"
          f"{'s' * (len(ctx.seeds) != 1)} (seed{'s' * (len(ctx.seeds) != 1)} {seeds}) of "
          f"{ctx.duration:g} s of the graph (scenario {ctx.scenario_name}"
          + (f", `--set {' --set '.join(record['config']['sets'])}`"
             if record["config"].get("sets") else "")
          + (f", composition {ctx.composition or 'run_sim default'}" if ctx.engine == "graph"
             else ", the direct engine (ulpes_bringup.direct; held-out runs on the graph)")
          + "). Trial 0 of each law is the "
          "scenario's (the paper's) gains. Only the gains each law declares tunable are "
          "searched; the funnels, the plant and the scenario are the same for every law.", "",
          *_storage_text(ctx, record),
          f"Objective `{obj.name}` (lower is better): {obj.formula}; over the seeds: the "
          f"{obj.over_seeds}.", "",
          *([f"`--prune`: a trial's seeds run in rounds of {record.get('round_seeds')}; after "
             "each round a trial whose score so far bounds its score from below at or above "
             "the best told trial's (the worst seed so far for a worst-seed objective, the sum "
             "so far over the seeds for a mean: every run scores 0 or more) stops, as one that "
             "could not have become the best whatever its other seeds give. It is told PRUNED "
             "(its score here is that bound); every other trial ran all its seeds. Runs made: "
             + pruning_text(ctx, record) + ".", ""]
            if ctx.prune else []),
          "## Tuned gains", "",
          tuning_table(ctx, record, overlays), ""]
    if overlays:
        md += [f"Each overlay is a partial parameter file (the law and its gains): `python3 "
               f"scripts/run_sim.py --scenario {ctx.scenario_arg} --params "
               f"{shown_path(overlays[0], ctx.repo)}` runs the tuned law.", ""]
    md += ["## Held out", ""]
    if held:
        md += [f"The paper's and the tuned gains of each law on the same {len(held['seeds'])} "
               f"run{'s' * (len(held['seeds']) != 1)} the tuner never saw (seed"
               f"{'s' * (len(held['seeds']) != 1)} {', '.join(map(str, held['seeds']))}"
               + ("" if ctx.random_draws else "; the scenario draws nothing at random")
               + f"), {held['duration']:g} s each. Score as in tuning (over these seeds); the "
               "other columns are median [min, max] over the runs that finished ok.", "",
               heldout_table(ctx, held), ""]
        if held.get("cross_check"):
            from ulpes_experiments.engine import cross_check_line

            md += [cross_check_line(held["cross_check"]), ""]
    else:
        md += ["Not run (`--holdout-seeds 0`).", ""]
    md += ["## Every trial", "", trials_table(ctx, record), ""]
    md += ["Run folders: `runs/<law>/trial<n>/seed<k>/`, `heldout/<law>/<variant>/seed<k>/`.",
           ""]
    if figures:
        md += ["Figures: " + ", ".join(f"[{f.name}]({f.name})" for f in figures), ""]
    return "\n".join(md)


def _storage_text(ctx, record: Mapping) -> list[str]:
    """Where Optuna's studies are and how to look at them."""
    storage = record.get("storage")
    if not storage:
        return []
    url = storage["url"]
    shown = url if "://" in url else shown_path(url, ctx.repo)
    return [f"The studies are in Optuna's storage `{shown}` (one per law: "
            + ", ".join(f"`{n}`" for n in storage["studies"].values())
            + f"); `optuna-dashboard {shown}` shows them (`pip install optuna-dashboard`).", ""]


def summary_text(ctx, record: Mapping) -> str:
    lines = []
    held = (record.get("heldout") or {}).get("laws", {})
    for law in ctx.laws:
        trials = finished_trials(record, law)
        best = best_trial(trials)
        paper = next((t for t in trials if t.get("paper")), None)
        if best is None:
            lines.append(f"{T.law_label(law)}: no trial finished ok ({len(trials)} trials)")
            continue
        text = (f"{T.law_label(law)}: best {T.fmt(best['score'])} (trial {best['number']}"
                + (f", paper gains {T.fmt(paper['score'])}" if paper else "") + ")")
        if law in held:
            text += (f"; held out: paper {T.fmt(held[law]['paper']['score'])}, tuned "
                     f"{T.fmt(held[law]['tuned']['score'])}")
        lines.append(text)
    return "\n".join(lines)


# ----- figures --------------------------------------------------------------------------------
def figures(ctx, record: Mapping) -> list[Path]:
    out = [plot_convergence(ctx, record, ctx.out / "convergence.png")]
    held = record.get("heldout")
    if held and held.get("laws"):
        out.append(plot_heldout(ctx, held, ctx.out / "heldout.png"))
    return out


def plot_convergence(ctx, record: Mapping, path: Path) -> Path:
    """Best score so far against the trial number, per law; every trial as a dot (x: not ok)."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 4.6), layout="constrained")
    ax = fig.subplots()
    for i, law in enumerate(ctx.laws):
        trials = finished_trials(record, law)
        xs, best, cur = [], [], None
        for t in trials:
            if t["status"] == "ok":
                cur = t["score"] if cur is None else min(cur, t["score"])
            xs.append(t["number"])
            best.append(cur if cur is not None else O.FAILED_SCORE)
        if not trials:
            continue
        ax.step(xs, best, where="post", color=f"C{i}", label=f"{T.law_label(law)} best so far")
        ok = [t for t in trials if t["status"] == "ok"]
        pruned = [t for t in trials if t["status"] == "pruned"]
        bad = [t for t in trials if t["status"] not in ("ok", "pruned")]
        ax.plot([t["number"] for t in ok], [t["score"] for t in ok], "o", ms=3, alpha=0.5,
                color=f"C{i}")
        if pruned:
            ax.plot([t["number"] for t in pruned], [t["score"] for t in pruned], "^", ms=3,
                    alpha=0.35, color=f"C{i}",
                    label=f"{T.law_label(law)}: pruned ({len(pruned)}), at the bound")
        if bad:
            ax.plot([t["number"] for t in bad], [t["score"] for t in bad], "x", ms=5,
                    color=f"C{i}", label=f"{T.law_label(law)}: not ok ({len(bad)})")
    ax.set_yscale("log")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set(xlabel="trial", ylabel=f"score ({ctx.objective.name}; lower is better)",
           title=f"{ctx.scenario_name}: best score against trials "
                 f"(failed runs score {O.FAILED_SCORE:g})")
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110)
    return path


def plot_heldout(ctx, held: Mapping, path: Path) -> Path:
    """A panel per held-out metric: per law a bar for the paper's and one for the tuned gains
    (median over the seeds, range as whiskers; the score is the objective over the seeds)."""
    import numpy as np
    from matplotlib.figure import Figure

    laws = [law for law in ctx.laws if law in held["laws"]]
    ncol = 3
    nrow = (len(HELDOUT_COLUMNS) + ncol - 1) // ncol
    fig = Figure(figsize=(5.0 * ncol, 3.6 * nrow), layout="constrained")
    axes = fig.subplots(nrow, ncol, squeeze=False).ravel()
    x = np.arange(len(laws))
    for ax, (key, label) in zip(axes, HELDOUT_COLUMNS, strict=False):
        values = []
        for j, variant in enumerate(VARIANTS):
            med, lo, hi = [], [], []
            for law in laws:
                v = held["laws"][law][variant]
                if key == "score":
                    d = {"median": v["score"], "min": v["score"], "max": v["score"]}
                else:
                    d = v["metrics"].get(key) or {}
                m = d.get("median")
                med.append(np.nan if m is None else m)
                lo.append(0.0 if m is None else m - d["min"])
                hi.append(0.0 if m is None else d["max"] - m)
            values += [m for m in med if np.isfinite(m)]
            ax.bar(x + (j - 0.5) * 0.38, med, 0.38, yerr=[lo, hi], capsize=3,
                   color=f"C{j}", alpha=0.8, label=f"{variant} gains")
        ax.set_xticks(x, [T.law_label(law) for law in laws])
        ax.set_title(label, fontsize=9)
        if values and min(values) > 0 and max(values) / min(values) > 30:
            ax.set_yscale("log")
    axes[0].legend(fontsize=7)
    for ax in axes[len(HELDOUT_COLUMNS):]:
        ax.axis("off")
    fig.suptitle(f"{ctx.scenario_name}: held out ({len(held['seeds'])} seed"
                 f"{'s' * (len(held['seeds']) != 1)}, {held['duration']:g} s), paper against "
                 "tuned gains")
    fig.savefig(path, dpi=110)
    return path
