"""Every law tuned fairly: the same engine, budget, seeds and objective (issue 19).

    python3 scripts/tune.py --scenario case1|case3|FILE --laws uptac,tde_smc,blf_smc,ipd
                            --trials N [--seeds K] [--duration S] [--objective NAME] [--out DIR]
                            [--holdout-seeds M] [--holdout-first-seed F] [--holdout-duration S]
                            [--sampler-seed N] [--set NODE.PARAM=VALUE] [--storage URL]
                            [--resume] [--prune]
                            [--ray-address ADDR] [--serial] [--slots N] [--reuse]
                            [--engine direct|graph]

For each law in turn, N trials of Optuna's TPE sampler through the ask-and-tell API: each batch
of trials is asked, every trial is K real runs of the graph (seeds 0…K−1, run_sim's default
one-process composition, recorded: the objective reads the bag's analysis) submitted to the
studies' Ray engine (:mod:`ulpes_experiments.engine`: graph slots, host-wide ROS domains, run
folders, ``--reuse``), and the trials' scores are told back in trial order. The search space is
what each law declares in its ``TUNABLE`` table (``ulpes_control.laws.Tunable``: parameter,
range, log or linear scale; one dimension per joint of a per-joint gain); the funnels, the plant
and the scenario are never tuned. Trial 0 of every law is the scenario's (the paper's) gains.
The objective (:mod:`ulpes_experiments.objective`) is the same function for every law; a run
that diverged or failed scores the worst score and the study goes on.

Batch size = the graph slots free when the study starts, divided by K (rounded up; 1 with
``--serial``); it is recorded with the study.

The studies live in Optuna's storage (``--storage``): a journal file, ``<out>/optuna.log`` by
default (no server, safe with one writer: the tuner), or an RDB URL (``sqlite:///PATH``, any URL
Optuna's RDBStorage takes). One study per law, named ``tune-<law>``; its user attrs hold the
configuration, the search space, the batch size and the start-up count. A trial is in the
storage from its ask (RUNNING: ``optuna-dashboard`` shows the running study) and told as soon as
its batch has run: its params (the search space as Optuna distributions), its score as its value
(COMPLETE, a failed or diverged run's worst score too: TPE learns from it as before) and as user
attrs what ``results.json`` says of it (law, paper, gains, seeds, status, reason; per seed the
score, status and run folder relative to ``--out``). ``results.json`` (rewritten after every
batch) and ``results.md`` are the report, written from the storage's trials.

``--resume`` loads each law's study from the storage (its configuration and search space must
equal the command's, as ``results.json``'s must) and goes on to ``--trials`` told trials: the
told ones are kept; the ones a Ctrl-C or a kill left RUNNING (asked, never told) run again with
their stored points and numbers (their runs that had finished are reused by key), so their batch
is completed as it would have been; one killed before its point was stored whole is marked FAIL.
Every ask seeds its TPE sampler from (``--sampler-seed``, the trial's number), so a proposal is
a function of the seed, the number and the stored trials only: the same command gives the same
trials, and a resumed study asks the trials of one never interrupted (tested). A sampler seeded
once would not: reloaded, its random state starts again and its proposals differ from the
uninterrupted study's from the first new trial on. This holds with the same Optuna version and
ends at a trial marked FAIL (the history after it differs). Trials in ``results.json`` but not in
the storage (a study recorded before the storage, or another ``--storage``) are added to it as
recorded. Ctrl-C cancels the runs in flight (the engine stops their graphs) and leaves no
process behind.

``--prune``: a batch's seeds run in rounds (``round_seeds``, recorded), the seed that scored
worst in the finished trials first (:func:`seed_order`), and a trial whose score
so far bounds its score from below at or above the best told trial's stops
(:func:`stop_early`): it could not have become the best. It is told PRUNED, its bound reported
as its intermediate value after each round; ``results.json`` keeps it with the runs it made.

The trials run on the direct engine by default (``ulpes_bringup.direct``: the same models, bag
and metrics without the middleware; ``--engine graph``: the graph); the held-out runs are always
the graph's.

Then the held-out check: each law's best gains and its paper gains, each on M seeds the tuner
never saw (``--holdout-first-seed`` 1000 on) when the scenario draws at random (Case 3: masses,
noise), else on one; over the scenario's full duration (40 s) unless ``--holdout-duration``.

Writes into ``--out``: ``optuna.log`` (the default storage), ``results.md``, ``results.json``
(every trial: law, gains, seeds, score, status; the held-out runs), ``<law>.yaml`` per law (a
partial ROS 2 parameter file that ``run_sim.py --params`` takes as is), ``convergence.png``
(best score against trials) and ``heldout.png`` (held-out metrics, paper against tuned gains);
run folders in ``runs/<law>/trial<n>/seed<k>/`` and ``heldout/<law>/<paper|tuned>/seed<k>/``.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ulpes_experiments import engine, grid, names
from ulpes_experiments import objective as O
from ulpes_experiments import tables as T
from ulpes_experiments.montecarlo import seeds_of
from ulpes_experiments.runner import TAG, RunSpec
from ulpes_experiments.tune_record import (  # noqa: F401  (re-exported: the tuner's API)
    HELDOUT_METRICS,
    VARIANTS,
    best_trial,
    finished_trials,
    overlay,
    shown_path,
    write_overlay,
)
from ulpes_experiments.variants import content_hash, load_scenario, plain

DEFAULT_LAWS = "uptac,tde_smc,blf_smc,ipd"
HOLDOUT_FIRST_SEED = 1000
RESULTS = "results.json"
#: plant parameters (names.py roles) that make the seed draw something when above 0
RANDOM_AMOUNTS = ("mass_spread", "angle_noise", "velocity_noise")


# ----- the search space (pure) ----------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Dimension:
    """One search dimension: ``key`` (``uptac.lambda0[1]``, ``ipd.kp``) of law parameter
    ``param`` (element ``index`` of a per-joint one), over [low, high], log or linear."""

    key: str
    param: str
    index: int | None
    low: float
    high: float
    log: bool


def search_space(law: str) -> list[Dimension]:
    """The dimensions of ``law``'s ``TUNABLE`` declaration, in its order (a per-joint gain: one
    per element). ParameterError (``law``) for an unknown law."""
    from ulpes_control.laws import law_class

    cls = law_class(law)
    specs = {s.name: s for s in cls.PARAMS}
    out = []
    for t in cls.TUNABLE:
        spec = specs[t.name]
        n = (spec.length or len(spec.default)) if spec.is_array else None
        for i in (range(n) if n else (None,)):
            out.append(Dimension(t.name if i is None else f"{t.name}[{i}]", t.name, i,
                                 float(t.low), float(t.high), t.scale == "log"))
    return out


def distributions(space: Sequence[Dimension]) -> dict:
    """{key: optuna FloatDistribution} of the space."""
    from optuna.distributions import FloatDistribution

    return {d.key: FloatDistribution(d.low, d.high, log=d.log) for d in space}


def gains_of(point: Mapping[str, float], space: Sequence[Dimension],
             base: Mapping[str, Any]) -> dict[str, Any]:
    """The law parameters {param: value} of a point of the space; a per-joint parameter starts
    from its ``base`` value (the scenario's) and gets the point's elements."""
    out: dict[str, Any] = {}
    for d in space:
        v = float(point[d.key])
        if d.index is None:
            out[d.param] = v
        else:
            arr = out.setdefault(d.param, [float(x) for x in base[d.param]])
            arr[d.index] = v
    return out


def point_of(gains: Mapping[str, Any], space: Sequence[Dimension]) -> dict[str, float]:
    """The point {key: value} of law parameters (the inverse of :func:`gains_of`)."""
    return {d.key: float(gains[d.param] if d.index is None else gains[d.param][d.index])
            for d in space}


def inside(point: Mapping[str, float], space: Sequence[Dimension]) -> bool:
    return all(d.low <= point[d.key] <= d.high for d in space)


def space_record(space: Sequence[Dimension]) -> list[dict]:
    return [dataclasses.asdict(d) for d in space]


# ----- the record and resuming (pure) ---------------------------------------------------------
#: config fields that must be equal for --resume (laws, --trials and the held-out may change)
RESUME_KEYS = ("scenario", "scenario_sha256", "sets", "duration", "seeds", "objective",
               "sampler_seed", "composition", "prune")


def new_record(config: Mapping) -> dict:
    return {"version": 1, "config": dict(config), "batch_size": None, "spaces": {},
            "paper_gains": {}, "trials": [], "heldout": None, "status": "tuning"}


def resume_problems(old: Mapping, new: Mapping, spaces_old: Mapping,
                    spaces_new: Mapping) -> list[str]:
    """Why a recorded study cannot be continued with this command (empty: it can)."""
    out = [f"{k}: recorded {old.get(k)!r}, now {new.get(k)!r}" for k in RESUME_KEYS
           if plain(old.get(k)) != plain(new.get(k))]
    for law, space in spaces_new.items():
        if law in spaces_old and plain(spaces_old[law]) != plain(space):
            out.append(f"the search space of {law} changed (its TUNABLE declaration)")
    return out


def save(record: Mapping, path: Path) -> None:
    """Write ``results.json`` atomically (an interrupt never leaves half a file)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(record, indent=2, default=str))
    os.replace(tmp, path)


def trial_record(law: str, number: int, point: Mapping[str, float], gains: Mapping[str, Any],
                 seeds: Sequence[int], summaries: Sequence[dict], obj: O.Objective,
                 paper: bool = False, root: Path | None = None,
                 stopped: Mapping | None = None) -> dict:
    """One trial's entry: its point and gains, per seed the run's score, status, reason and run
    folder (relative to ``root``, the study's folder, when inside it); the trial's score over the
    seeds and its status (ok only if every seed was).

    ``stopped`` (``--prune``: :func:`stop_early`): the trial ran only ``seeds`` of its
    ``stopped["of"]``; its score is then the least it could have ended with
    (:meth:`Objective.lower_bound`), its status ``pruned`` (or its failed run's), and the entry
    keeps ``stopped`` (of, bound, best, best_trial)."""
    per_seed = []
    for k, s in zip(seeds, summaries, strict=True):
        r = obj.run(s)
        exp = s.get(TAG) or {}
        folder = s.get("run_folder")
        per_seed.append({"seed": int(k), "score": r["score"], "status": r["status"],
                         "reason": r["reason"], "terms": r["terms"],
                         "run_folder": shown_path(folder, root) if folder and root else folder,
                         "wall_time": exp.get("wall_time_total", exp.get("wall_time")),
                         "reused": bool(exp.get("reused"))})
    bad = [p for p in per_seed if p["status"] != "ok"]
    scores = [p["score"] for p in per_seed]
    reasons = [f"seed {p['seed']}: {p['reason'] or p['status']}" for p in bad]
    rec = {"law": law, "number": int(number), "paper": bool(paper),
           "params": {k: float(v) for k, v in point.items()}, "gains": plain(dict(gains)),
           "seeds": [int(k) for k in seeds], "score": obj.over(scores),
           "status": bad[0]["status"] if bad else "ok", "reason": "; ".join(reasons),
           "per_seed": per_seed}
    if stopped:
        rec["score"] = obj.lower_bound(scores, int(stopped["of"]))
        rec["status"] = bad[0]["status"] if bad else "pruned"
        rec["reason"] = "; ".join(reasons + [
            f"stopped after {len(seeds)} of {stopped['of']} seeds: its score is at least "
            f"{T.fmt(rec['score'])}, not below the best told trial's {T.fmt(stopped['best'])} "
            f"(trial {stopped['best_trial']})"])
        rec["stopped"] = plain(dict(stopped))
    return rec


# ----- progress -------------------------------------------------------------------------------
class TrialProgress(engine.Progress):
    """One line per law's study: ``tune uptac: 12/40 trials (10 resumed), 5 pruned, 1 failed,
    best 0.0123 (trial 7), 5m10s, ETA 15m`` (ETA from the trials run in this invocation; pruned:
    stopped early by ``--prune``, shown when there are any)."""

    def __init__(self, law: str, total: int, stream=None, now=time.monotonic):
        super().__init__(f"tune {law}", total, stream, now)
        self.best: tuple[float, int] | None = None
        self.pruned = 0

    def trial(self, rec: Mapping, resumed: bool = False, show: bool = True) -> None:
        if rec["status"] == "ok" and (self.best is None or rec["score"] < self.best[0]):
            self.best = (rec["score"], rec["number"])
        pruned = rec["status"] == "pruned"
        self.pruned += pruned
        if show and pruned:
            self.done += 1
            self.show(f"   last: trial {rec['number']} pruned after "
                      f"{len(rec['seeds'])}/{rec['stopped']['of']} seeds")
        elif show:
            self.finished({TAG: {"status": rec["status"], "reason": rec["reason"],
                                 "reused": resumed}}, f"trial {rec['number']}")
        else:
            self.done += 1
            self.reused += resumed
            self.failed += rec["status"] not in ("ok", "pruned")

    def line(self) -> str:
        parts = [f"{self.study}: {self.done}/{self.total} trials"
                 + (f" ({self.reused} resumed)" if self.reused else "")]
        if self.pruned:
            parts.append(f"{self.pruned} pruned")
        parts += [f"{self.failed} failed",
                 "best —" if self.best is None else
                 f"best {T.fmt(self.best[0])} (trial {self.best[1]})",
                 T.duration_text(self.now() - self.t0)]
        if self.done < self.total:
            parts.append(f"ETA {T.duration_text(self.eta())}")
        return ", ".join(parts)


# ----- the study ------------------------------------------------------------------------------
@dataclasses.dataclass
class Context:
    """What every law's study shares."""

    repo: Path
    out: Path
    base: dict
    scenario_name: str
    scenario_arg: str                 # as the command line gave it (case3, or a file)
    laws: list[str]
    trials: int
    seeds: list[int]
    duration: float
    objective: O.Objective
    sampler_seed: int
    set_overrides: dict
    composition: str | None
    serial: bool
    reuse: bool
    paper: dict[str, dict]            # law -> {param: the scenario's value}
    spaces: dict[str, list[Dimension]]
    holdout_seeds: list[int]
    holdout_duration: float
    random_draws: bool
    batch: int = 1                    # trials per batch (recorded with the study)
    startup: int = 2                  # TPE's random start-up trials (recorded)
    stream: Any = None
    engine: str = "graph"             # the trials' (--engine); the held-out runs are the graph's
    storage_url: str = ""             # the studies' Optuna storage (storage_url(--storage))
    storage: Any = None               # ... opened (open_storage)
    prune: bool = False               # --prune: a trial stops once it cannot be the best
    round_seeds: int = 0              # ... after each round of this many seeds (recorded)

    def spec(self, law: str, gains: Mapping, seed: int, duration: float,
             engine: str | None = None) -> RunSpec:
        over = names.merge(self.set_overrides, {"inner_loop": dict(gains)})
        return RunSpec(self.base, law, duration, seed, over, self.composition,
                       self.scenario_name, engine or self.engine)


def startup_trials(trials: int) -> int:
    """TPE's random start-up trials: a quarter of the budget, 2 to 10 (trial 0, the paper's
    gains, is one of them). Recorded with the study: a resumed study keeps it even when
    --trials grows, so its sampler is the one that was interrupted."""
    return max(2, min(10, trials // 4))


def ask_seed(seed: int, number: int) -> int:
    """The seed of the TPE sampler that proposes trial ``number`` of a study seeded ``seed``."""
    import numpy as np

    return int(np.random.SeedSequence([int(seed), int(number)]).generate_state(1)[0])


def make_sampler(seed: int, startup: int, number: int):
    """The seeded TPE sampler of trial ``number`` (``startup`` random trials first)."""
    import optuna

    return optuna.samplers.TPESampler(seed=ask_seed(seed, number), n_startup_trials=startup,
                                      multivariate=True, constant_liar=True)


def sampler_text(seed: int, startup: int) -> str:
    return (f"Optuna TPESampler(seed=SeedSequence([{seed}, trial number]), n_startup_trials="
            f"{startup}, multivariate=True, constant_liar=True), ask-and-tell, minimise")


# ----- Optuna's storage -----------------------------------------------------------------------
JOURNAL = "optuna.log"
#: a told trial's user attrs: what results.json says of it besides its number, params and value
TRIAL_ATTRS = ("law", "paper", "gains", "seeds", "status", "reason", "per_seed")


def study_name(law: str) -> str:
    return f"tune-{law}"


def storage_url(arg: str | None, out: Path) -> str:
    """--storage as the tuner opens it: a URL (``sqlite:///PATH``: anything with ``://``) as
    given, else a journal file's absolute path (default ``<out>/optuna.log``)."""
    if arg and "://" in arg:
        return arg
    return str(Path(arg).resolve() if arg else Path(out) / JOURNAL)


def open_storage(url: str):
    """The Optuna storage of ``url`` (:func:`storage_url`): a journal file, or an RDB URL through
    Optuna's RDBStorage. ValueError when Optuna cannot open it."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    try:
        if "://" in url:
            return optuna.storages.get_storage(url)
        return JournalStorage(JournalFileBackend(url))
    except Exception as exc:  # a malformed URL, a missing database driver, an unreadable file
        raise ValueError(f"--storage {url}: {type(exc).__name__}: {exc}") from None


def stored_studies(storage) -> dict[str, dict]:
    """{study name: its user attrs} of every study in ``storage``."""
    return {s.study_name: dict(s.user_attrs) for s in storage.get_all_studies()}


def storage_problems(stored: Mapping[str, Mapping], laws: Sequence[str], config: Mapping,
                     spaces: Mapping, resume: bool) -> list[str]:
    """Why the studies already in the storage (:func:`stored_studies`) cannot be this command's
    (empty: they can). Without --resume none of the laws' may be there; with it, each one there
    was made with an equal configuration and search space (:func:`resume_problems`)."""
    out = []
    for law in laws:
        attrs = stored.get(study_name(law))
        if attrs is None:
            continue
        if not resume:
            out.append(f"it already holds the study {study_name(law)}: --resume continues it; "
                       "or choose another --storage")
        elif "config" in attrs:  # none: created, then stopped before its attrs were stored
            old_space = {law: attrs["space"]} if "space" in attrs else {}
            out += [f"{study_name(law)}: {p}" for p in
                    resume_problems(attrs["config"], config, old_space, {law: spaces[law]})]
    return out


def open_study(storage, law: str, attrs: Mapping):
    """``law``'s study in ``storage``: loaded, or created (minimise) with ``attrs`` as its user
    attrs (those it lacks are set: a study created by a tuner stopped right after)."""
    import optuna

    study = optuna.create_study(study_name=study_name(law), storage=storage,
                                direction="minimize", load_if_exists=True)
    for k, v in attrs.items():
        if k not in study.user_attrs:
            study.set_user_attr(k, plain(v))
    return study


def ask(study, dists: Mapping, seed: int, startup: int):
    """The study's next trial over ``dists`` (an enqueued one first), proposed by the sampler
    seeded for its number (:func:`ask_seed`), so the proposal depends on the seed, the number and
    the stored trials, not on the state of a sampler that asked the earlier ones."""
    from optuna.trial import TrialState

    number = sum(t.state != TrialState.WAITING for t in study.get_trials(deepcopy=False))
    study.sampler = make_sampler(seed, startup, number)
    return study.ask(dict(dists))


def trial_attrs(rec: Mapping) -> dict:
    """The user attrs of a trial's entry (:func:`trial_record`)."""
    attrs = {k: plain(rec[k]) for k in TRIAL_ATTRS}
    if rec.get("stopped"):
        attrs["stopped"] = plain(rec["stopped"])
    return attrs


def tell(study, trial, rec: Mapping) -> None:
    """Tell ``rec`` (:func:`trial_record`): its attrs first (a finished trial takes none), then
    its score, whatever its status (a failed run's worst score is a told value, as before); a
    trial stopped early (``rec["stopped"]``) is told PRUNED: its value is then its last
    reported one, the lower bound its entry scores (:func:`report_step`)."""
    from optuna.trial import TrialState

    for k, v in trial_attrs(rec).items():
        trial.set_user_attr(k, v)
    if rec.get("stopped"):
        study.tell(trial, state=TrialState.PRUNED)
    else:
        study.tell(trial, rec["score"])


def report_step(study, trial, seeds_run: int, value: float) -> None:
    """The trial's score so far (its lower bound) as Optuna's intermediate value at step
    ``seeds_run`` (the dashboard plots it; TPE ranks a pruned trial by its last). A step a
    stopped tuner reported already is left as it is."""
    if seeds_run not in study._storage.get_trial(trial._trial_id).intermediate_values:
        trial.report(float(value), int(seeds_run))


def stored_trial(trial, law: str) -> dict:
    """The entry (:func:`trial_record`) of a told trial (an Optuna FrozenTrial)."""
    a = trial.user_attrs
    rec = {"law": law, "number": trial.number, "paper": bool(a.get("paper")),
           "params": dict(trial.params), "gains": a.get("gains", {}),
           "seeds": a.get("seeds", []), "score": trial.value, "status": a.get("status", "ok"),
           "reason": a.get("reason", ""), "per_seed": a.get("per_seed", [])}
    if a.get("stopped"):
        rec["stopped"] = a["stopped"]
    return rec


def told_states():
    from optuna.trial import TrialState

    return (TrialState.COMPLETE, TrialState.PRUNED)


def stored_trials(study, law: str) -> list[dict]:
    """The entries of the study's told trials (COMPLETE, or PRUNED by ``--prune``), in trial
    order."""
    return [stored_trial(t, law) for t in sorted(
        study.get_trials(deepcopy=False, states=told_states()), key=lambda t: t.number)]


def complete_trials(study) -> list:
    """The study's told trials that ran every seed (COMPLETE)."""
    from optuna.trial import TrialState

    return study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))


def best_told(complete) -> Any:
    """The trial of the lowest score among ``complete`` (:func:`complete_trials`; the first on a
    tie), or None: the score a trial must be able to beat to go on (:func:`stop_early`)."""
    return min(complete, key=lambda t: (t.value, t.number)) if complete else None


def seed_rounds(seeds: Sequence[int], size: int) -> list[list[int]]:
    """``seeds`` in rounds of ``size`` (the last may be shorter); one round when ``size`` < 1."""
    seeds = list(seeds)
    size = size if size >= 1 else len(seeds)
    return [seeds[i:i + size] for i in range(0, len(seeds), size)]


def seed_order(seeds: Sequence[int], told: Sequence[Mapping]) -> list[int]:
    """``seeds`` in the order ``--prune`` runs them: the seed that scored worst in the told
    trials that ran every seed (``told``: their entries) first. Each such trial ranks its seeds by
    score (0: its best, ties by seed); the seeds go by falling mean rank, ties in seed order. With
    none told, as given. The order changes no finished trial's score (the objectives are a worst
    or a mean), only how soon :func:`stop_early` can stop a bad one; it depends on the told
    trials alone, so a resumed batch runs its seeds in the order it did."""
    seeds = [int(k) for k in seeds]
    rank = dict.fromkeys(seeds, 0.0)
    n = 0
    for t in told:
        score = {int(p["seed"]): p["score"] for p in t.get("per_seed", [])}
        if set(score) != set(seeds):
            continue
        for r, k in enumerate(sorted(seeds, key=lambda k: (score[k], k))):
            rank[k] += r
        n += 1
    return sorted(seeds, key=lambda k: (-rank[k], k)) if n else seeds


def stop_early(obj: O.Objective, scores: Sequence[float], total: int, best) -> dict | None:
    """``--prune``'s rule: a trial whose first ``scores`` (of ``total`` runs) already bound its
    score from below (:meth:`Objective.lower_bound`) at or above ``best``'s value (the best
    told trial, :func:`best_told`) cannot become the best one, whatever its other runs give:
    stop it (its ``stopped`` record: of, bound, best, best_trial). Else None: go on."""
    if best is None or len(scores) >= total:
        return None
    bound = obj.lower_bound(scores, total)
    if bound < best.value:
        return None
    return {"of": int(total), "bound": float(bound), "best": float(best.value),
            "best_trial": int(best.number)}


def merge_trials(trials: Sequence[Mapping], law: str, new: Sequence[Mapping]) -> list[dict]:
    """``trials`` with those of ``law`` replaced by ``new``, where the first of them was (at the
    end when there was none)."""
    out: list[dict] = []
    placed = False
    for t in trials:
        if t["law"] != law:
            out.append(dict(t))
        elif not placed:
            out += [dict(n) for n in new]
            placed = True
    return out if placed else out + [dict(n) for n in new]


def interrupted_trials(study, dists: Mapping) -> tuple[list, list]:
    """The trials a stopped tuner asked and never told (RUNNING), in trial order: those whose
    point is stored whole (to run again) and those stopped before it was."""
    from optuna.trial import TrialState

    running = sorted(study.get_trials(deepcopy=False, states=(TrialState.RUNNING,)),
                     key=lambda t: t.number)
    whole = [t for t in running if set(t.params) == set(dists)]
    return whole, [t for t in running if set(t.params) != set(dists)]


def add_recorded(study, recs: Sequence[Mapping], dists: Mapping) -> None:
    """Add trials recorded in results.json (not in this storage) to ``study``, as told then."""
    import optuna

    for rec in recs:
        if rec.get("stopped"):
            study.add_trial(optuna.trial.create_trial(
                state=optuna.trial.TrialState.PRUNED, params=rec["params"],
                distributions=dict(dists), user_attrs=trial_attrs(rec), value=rec["score"],
                intermediate_values={len(rec["seeds"]): rec["score"]}))
        else:
            study.add_trial(optuna.trial.create_trial(
                params=rec["params"], distributions=dict(dists), value=rec["score"],
                user_attrs=trial_attrs(rec)))


def tune_law(ctx: Context, law: str, record: dict, path: Path) -> None:
    """Run ``law``'s study in the storage to ctx.trials told trials (continuing the stored ones)."""
    import optuna
    from optuna.trial import TrialState

    space = ctx.spaces[law]
    dists = distributions(space)
    paper_point = point_of(ctx.paper[law], space)
    enqueued = inside(paper_point, space)
    study = open_study(ctx.storage, law, {
        "config": record["config"], "space": space_record(space), "batch_size": ctx.batch,
        "n_startup_trials": ctx.startup, "sampler": sampler_text(ctx.sampler_seed, ctx.startup),
        **({"round_seeds": ctx.round_seeds} if ctx.prune else {})})
    notes = []
    if not study.get_trials(deepcopy=False):
        recorded = finished_trials(record, law)
        if recorded:
            add_recorded(study, recorded, dists)
            notes.append(f"{len(recorded)} trials of {RESULTS} added to the storage")
        elif enqueued:
            study.enqueue_trial(paper_point)
    pending, lost = interrupted_trials(study, dists)
    for t in lost:
        study.tell(t.number, state=TrialState.FAIL)
        notes.append(f"trial {t.number} stopped before its point was stored: marked failed")
    told = stored_trials(study, law)
    record["trials"] = merge_trials(record["trials"], law, told)
    save(record, path)
    progress = TrialProgress(law, max(ctx.trials, len(told) + len(pending)), ctx.stream)
    if told or pending:
        for rec in told:
            progress.trial(rec, resumed=True, show=False)
        if pending:
            notes.append(f"interrupted trial{'s' * (len(pending) != 1)} "
                         f"{', '.join(str(t.number) for t in pending)} run again")
        progress.show(f"   resumed from {shown_path(ctx.storage_url, ctx.repo)}"
                      + "".join(f"; {n}" for n in notes))
    # a RUNNING trial of a stopped tuner, taken up by its id (FrozenTrial keeps it private)
    pending = [optuna.trial.Trial(study, t._trial_id) for t in pending]
    while len(told) < ctx.trials or pending:
        n = min(ctx.batch - len(pending), ctx.trials - len(told) - len(pending))
        asked = pending + [ask(study, dists, ctx.sampler_seed, ctx.startup)
                           for _ in range(max(0, n))]
        pending = []
        recs = run_batch(ctx, law, study, asked, enqueued)
        for t, rec in zip(asked, recs, strict=True):
            tell(study, t, rec)
        told = stored_trials(study, law)
        record["trials"] = merge_trials(record["trials"], law, told)
        save(record, path)
        for rec in recs:
            progress.trial(rec)
    progress.close()


def run_batch(ctx: Context, law: str, study, asked: Sequence, enqueued: bool) -> list[dict]:
    """The entries of a batch's trials, each run on every tuning seed; with ``--prune`` the
    seeds go worst first (:func:`seed_order`) in rounds (:func:`seed_rounds`), each trial's
    score so far is reported after each round (:func:`report_step`), and a trial
    :func:`stop_early` stops runs no more seeds."""
    space = ctx.spaces[law]
    total = len(ctx.seeds)
    gains = [gains_of(t.params, space, ctx.paper[law]) for t in asked]
    summaries: list[list[dict]] = [[] for _ in asked]
    stopped: list[dict | None] = [None] * len(asked)
    best, order = None, list(ctx.seeds)
    if ctx.prune:
        complete = complete_trials(study)
        best = best_told(complete)
        order = seed_order(ctx.seeds, [stored_trial(t, law) for t in complete])
    ran: list[int] = []
    for seeds in seed_rounds(order, ctx.round_seeds if ctx.prune else total):
        ran += seeds
        live = [i for i in range(len(asked)) if stopped[i] is None]
        jobs = [engine.Job(f"{law}/trial{asked[i].number}/seed{k}",
                           ctx.spec(law, gains[i], k, ctx.duration),
                           ctx.out / "runs" / law / f"trial{asked[i].number:03d}" / f"seed{k}",
                           analyse=grid.run_analysis)
                for i in live for k in seeds]
        if not jobs:
            break
        done = engine.run_jobs(f"tune {law}", jobs, ctx.repo, reuse=ctx.reuse,
                               serial=ctx.serial, stream=ctx.stream, quiet=True)
        for j, i in enumerate(live):
            summaries[i] += done[j * len(seeds):(j + 1) * len(seeds)]
            if ctx.prune:
                scores = [ctx.objective.run(s)["score"] for s in summaries[i]]
                report_step(study, asked[i], len(scores),
                            ctx.objective.lower_bound(scores, total))
                stopped[i] = stop_early(ctx.objective, scores, total, best)
    recs = []
    for i, t in enumerate(asked):  # an entry lists its runs by seed, whatever the order run
        runs = sorted(zip(ran[:len(summaries[i])], summaries[i], strict=True),
                      key=lambda r: r[0])
        recs.append(trial_record(law, t.number, t.params, gains[i], [k for k, _ in runs],
                                 [s for _, s in runs], ctx.objective,
                                 paper=enqueued and t.number == 0, root=ctx.out,
                                 stopped=stopped[i]))
    return recs


def heldout(ctx: Context, record: dict) -> dict:
    """Each law's paper and best gains on the held-out seeds, over the held-out duration: one
    run_jobs call for all laws (a run whose parameters equal another's runs once)."""
    plan = []   # (law, variant, gains)
    for law in ctx.laws:
        best = best_trial(finished_trials(record, law))
        if best is None:
            continue
        plan += [(law, "paper", ctx.paper[law]), (law, "tuned", best["gains"])]
    jobs, where = [], {}
    for law, variant, gains in plan:
        for k in ctx.holdout_seeds:
            spec = ctx.spec(law, gains, k, ctx.holdout_duration, engine="graph")
            if spec.key() not in where:
                where[spec.key()] = len(jobs)
                jobs.append(engine.Job(f"{law}/{variant}/seed{k}", spec,
                                       ctx.out / "heldout" / law / variant / f"seed{k}",
                                       analyse=grid.run_analysis))
    if not jobs:
        return {"seeds": ctx.holdout_seeds, "duration": ctx.holdout_duration, "runs": [],
                "laws": {}}
    summaries = engine.run_jobs("tune held-out", jobs, ctx.repo, reuse=ctx.reuse,
                                serial=ctx.serial, stream=ctx.stream)
    # Each held-out run (the graph's) made again on the direct engine: the check that the
    # engine the trials ran on gives the graph's metrics, printed with them.
    picked, checks = engine.cross_check_jobs(jobs, summaries, len(jobs))
    check = None
    if picked:
        checked = engine.run_jobs("tune held-out check", checks, ctx.repo, reuse=ctx.reuse,
                                  serial=ctx.serial, stream=ctx.stream)
        check = engine.cross_check_result(jobs, summaries, picked, checked)
    rows = []
    for law, variant, gains in plan:
        for k in ctx.holdout_seeds:
            s = summaries[where[ctx.spec(law, gains, k, ctx.holdout_duration).key()]]
            rows.append(heldout_row(s, ctx.objective, law=law, variant=variant, seed=k))
    out = heldout_summary(rows, ctx.objective, ctx.holdout_seeds, ctx.holdout_duration,
                          {law: {"paper": ctx.paper[law],
                                 "tuned": best_trial(finished_trials(record, law))["gains"]}
                           for law, _, _ in plan})
    out["cross_check"] = check
    return out


def heldout_row(summary: dict, obj: O.Objective, **coords) -> dict:
    """A held-out run's row: :func:`grid.run_row` plus its score and the objective's terms."""
    row = grid.run_row(summary, **coords)
    r = obj.run(summary)
    t = r["terms"] or {}
    a = summary.get("analysis") or {}
    lim = a.get("limited_steps_after_Td")
    row.update(score=r["score"], score_status=r["status"], E=t.get("E"), V=t.get("V"),
               S=t.get("S"), limited_after_Td_total=None if not lim else int(sum(lim)))
    return row


def heldout_summary(rows: list[dict], obj: O.Objective, seeds, duration, gains) -> dict:
    """Per law and variant: the objective over the seeds, status counts, median [min, max] of
    the metrics over the runs that finished ok, and the gains."""
    groups: dict = {}
    for r in rows:
        groups.setdefault(r["law"], {}).setdefault(r["variant"], []).append(r)
    laws: dict = {}
    for law, variants in groups.items():
        for variant, rs in variants.items():
            ok = [r for r in rs if r["status"] == "ok"]
            metrics = {k: grid.median_range([r.get(k) for r in ok]) for k, _ in HELDOUT_METRICS}
            for j in (0, 1):
                for key in ("mean_abs_e_after_Td", "mean_abs_dtau_m_after_Td"):
                    metrics[f"{key}[{j}]"] = grid.median_range(
                        [grid.value_of(r, key, j) for r in ok])
            laws.setdefault(law, {})[variant] = {
                "gains": plain(gains[law][variant]), "runs": len(rs),
                "status_counts": {s: sum(r["status"] == s for r in rs)
                                  for s in dict.fromkeys(r["status"] for r in rs)},
                "score": obj.over([r["score"] for r in rs]), "metrics": metrics}
    return {"seeds": list(seeds), "duration": duration, "laws": laws, "runs": rows}


# ----- set-up from the command line -----------------------------------------------------------
def _plant_draws(plant: Mapping) -> bool:
    """Whether the plant's seed draws anything (Table-4 masses, noise, a random start pose)."""
    def value(role):
        return plant.get(names.PARAMETERS[role][1])

    return (any(float(value(r) or 0.0) > 0.0 for r in RANDOM_AMOUNTS)
            or value("initial_mode") == "random")


def parse_sets(texts: Sequence[str]) -> dict:
    """--set NODE.PARAM=VALUE as {node: {param: value}}; the law, seed and duration are refused
    (the study sets them)."""
    from ulpes_bringup.scenario import ScenarioError, parse_set

    own = {names.PARAMETERS[r] for r in ("law", "seed", "duration")}
    out: dict = {}
    for text in texts:
        try:
            node, name, value = parse_set(text)
        except ScenarioError as exc:
            raise ValueError("; ".join(exc.errors)) from None
        if (node, name) in own:
            raise ValueError(f"--set {text}: the study sets {node}.{name} (use --laws, --seeds, "
                             "--duration)")
        out.setdefault(node, {})[name] = value
    return out


def setup(args, repo: Path) -> Context:
    """The study's context from the command line: the scenario's effective parameters (checked
    as run_sim checks them), the laws' search spaces and paper gains, the seeds. ValueError
    (with the message for the user) when the command cannot make a study."""
    from ulpes_bringup.scenario import ScenarioError, effective_scenario
    from ulpes_common.paramspec import ParameterError

    laws = list(dict.fromkeys(T.split_names(args.laws)))
    if not laws:
        raise ValueError("--laws names no law")
    if args.trials < 1:
        raise ValueError("--trials must be at least 1")
    if args.sampler_seed < 0:
        raise ValueError("--sampler-seed must be 0 or more")
    obj = O.objective(args.objective)
    base = load_scenario(args.scenario, repo / "scenarios")
    name = Path(args.scenario).stem
    overrides = parse_sets(args.set)
    try:  # checked as run_sim checks them; imports the laws of laws.modules
        eff = effective_scenario(base, overlays=[overrides], scenarios_dir=repo / "scenarios")
        spaces = {law: search_space(law) for law in laws}
    except ScenarioError as exc:
        raise ValueError("the parameters are refused:\n  " + "\n  ".join(exc.errors)) from None
    except ParameterError as exc:
        raise ValueError(str(exc)) from None
    for law, sp in spaces.items():
        if not sp:
            raise ValueError(f"law {law!r} declares no tunable gains (TUNABLE)")
        for d in sp:
            if d.param in overrides.get("inner_loop", {}):
                raise ValueError(f"--set inner_loop.{d.param}: a gain the study tunes")
    inner, plant = eff.values["inner_loop"], eff.values["plant"]
    t_d = float(inner["funnel.predefined_time"])
    duration = float(args.duration if args.duration is not None else plant["duration"])
    hold_duration = float(args.holdout_duration if args.holdout_duration is not None
                          else plant["duration"])
    for what, d in (("--duration", duration), ("--holdout-duration", hold_duration)):
        if not d > t_d:
            raise ValueError(f"{what} {d:g} s must exceed the funnel's T_d = {t_d:g} s (the "
                             "objective scores the steps after T_d)")
    draws = _plant_draws(plant)
    seeds = seeds_of(args.seeds if draws else 1, 0)
    if args.holdout_seeds < 0:
        raise ValueError("--holdout-seeds must be 0 or more")
    hold = (seeds_of(args.holdout_seeds if draws else 1, args.holdout_first_seed)
            if args.holdout_seeds else [])
    if set(hold) & set(seeds):
        raise ValueError(f"the held-out seeds {hold[0]}…{hold[-1]} overlap the tuning seeds "
                         f"{seeds[0]}…{seeds[-1]}")
    paper = {law: {d.param: plain(inner[d.param]) for d in sp} for law, sp in spaces.items()}
    out = Path(args.out) if args.out is not None else repo / "results" / f"tune_{name}"
    return Context(repo=repo, out=out.resolve(), base=base, scenario_name=name,
                   scenario_arg=str(args.scenario), laws=laws,
                   trials=args.trials, seeds=seeds, duration=duration, objective=obj,
                   sampler_seed=args.sampler_seed, set_overrides=overrides,
                   composition=args.composition, serial=args.serial,
                   reuse=bool(args.reuse or args.resume), paper=paper, spaces=spaces,
                   holdout_seeds=hold, holdout_duration=hold_duration, random_draws=draws,
                   engine=args.engine, storage_url=storage_url(args.storage, out.resolve()),
                   prune=bool(args.prune))


def config_of(ctx: Context, args) -> dict:
    config = {"scenario": ctx.scenario_name, "scenario_sha256": content_hash(ctx.base),
              "sets": list(args.set), "duration": ctx.duration, "seeds": ctx.seeds,
              "objective": ctx.objective.name, "sampler_seed": ctx.sampler_seed,
              "composition": ctx.composition, "engine": ctx.engine}
    if ctx.prune:  # only then: a study made before --prune existed resumes as it was
        config["prune"] = True
    return config


def open_record(ctx: Context, args, path: Path) -> dict:
    """The study's record: a new one, or with --resume the one in ``--out`` (checked; the
    storage is checked by :func:`check_storage`)."""
    config = config_of(ctx, args)
    spaces = {law: space_record(ctx.spaces[law]) for law in ctx.laws}
    if path.is_file():
        if not args.resume:
            raise ValueError(f"{path.parent} already holds a tuning study ({RESULTS}): --resume "
                             "continues it; or choose another --out")
        record = json.loads(path.read_text())
        problems = resume_problems(record.get("config", {}), config,
                                   record.get("spaces", {}), spaces)
        if problems:
            raise ValueError(f"cannot resume the study in {path.parent}: "
                             + "; ".join(problems))
    else:
        record = new_record(config)
    record["spaces"].update(spaces)
    record["paper_gains"].update(ctx.paper)
    return record


def check_storage(ctx: Context, args, record: dict) -> None:
    """Open the studies' storage into ``ctx`` and check it holds no other study of these laws
    (:func:`storage_problems`, ValueError). A record without a batch size or start-up count
    (none in ``--out``) takes the stored studies' (so a resumed sampler is the interrupted one)."""
    ctx.storage = open_storage(ctx.storage_url)
    stored = stored_studies(ctx.storage)
    problems = storage_problems(stored, ctx.laws, config_of(ctx, args),
                                {law: space_record(ctx.spaces[law]) for law in ctx.laws},
                                args.resume)
    if problems:
        raise ValueError(f"cannot use the storage {ctx.storage_url}: " + "; ".join(problems))
    for law in ctx.laws:
        for key in ("batch_size", "n_startup_trials", "round_seeds"):
            if not record.get(key) and key in stored.get(study_name(law), {}):
                record[key] = stored[study_name(law)][key]
    record["storage"] = {"url": ctx.storage_url,
                         "studies": {law: study_name(law) for law in ctx.laws}}


def parser(repo: Path) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--scenario", default="case1", help="case1, case3, … or a .yaml file")
    ap.add_argument("--laws", default=DEFAULT_LAWS)
    ap.add_argument("--trials", type=int, default=40, help="trials per law (the same for all)")
    ap.add_argument("--seeds", type=int, default=2,
                    help="seeds 0…K−1 per trial where the scenario draws at random (else 1)")
    ap.add_argument("--duration", type=float, default=None,
                    help="sim seconds of a tuning run (default: the scenario's)")
    ap.add_argument("--objective", default="funnel", choices=sorted(O.OBJECTIVES))
    ap.add_argument("--out", type=Path, default=None,
                    help="results folder (default: results/tune_<scenario>)")
    ap.add_argument("--holdout-seeds", type=int, default=8,
                    help="held-out seeds per law and gains (1 where nothing is random; 0: none)")
    ap.add_argument("--holdout-first-seed", type=int, default=HOLDOUT_FIRST_SEED)
    ap.add_argument("--holdout-duration", type=float, default=None,
                    help="sim seconds of a held-out run (default: the scenario's, 40 s)")
    ap.add_argument("--sampler-seed", type=int, default=0, help="seed of the TPE sampler")
    ap.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE",
                    help="a parameter of every run (repeatable; not a tuned gain)")
    ap.add_argument("--storage", default=None, metavar="URL",
                    help=f"Optuna storage of the studies (one per law, tune-<law>): a journal "
                         f"file (default: --out/{JOURNAL}) or an RDB URL (sqlite:///PATH, …)")
    ap.add_argument("--resume", action="store_true",
                    help="continue the studies in --storage (and --out's results)")
    ap.add_argument("--prune", action="store_true",
                    help="run a trial's seeds in rounds and stop it once its score so far "
                         "shows it cannot beat the best told trial (its lower bound)")
    engine.add_arguments(ap, engine="direct")  # the search phase (issue 31)
    ap.set_defaults(composition="one-process")
    return ap


def main(argv=None, repo: Path | None = None) -> int:
    from ulpes_experiments import tune_report as R

    repo = Path(repo or Path.cwd())
    args = parser(repo).parse_args(argv)
    try:
        ctx = setup(args, repo)
        ctx.out.mkdir(parents=True, exist_ok=True)
        path = ctx.out / RESULTS
        record = open_record(ctx, args, path)
        check_storage(ctx, args, record)
    except (ValueError, FileNotFoundError) as exc:
        print(f"tune: {exc}", file=sys.stderr)
        return 2
    ctx.stream = sys.stderr
    cmd = ("python3 scripts/tune.py " + " ".join(argv if argv is not None else sys.argv[1:]))
    record["command"] = cmd.strip()
    print(f"tune: {ctx.scenario_name}, {len(ctx.laws)} laws × {ctx.trials} trials × "
          f"{len(ctx.seeds)} seed{'s' * (len(ctx.seeds) != 1)} of {ctx.duration:g} s, objective "
          f"{ctx.objective.name}; held out: {len(ctx.holdout_seeds)} seed"
          f"{'s' * (len(ctx.holdout_seeds) != 1)} × "
          f"{ctx.holdout_duration:g} s; into {ctx.out}", flush=True)
    if not ctx.random_draws and args.seeds != 1:
        print(f"tune: {ctx.scenario_name} draws nothing at random: one seed per trial",
              flush=True)
    t0 = time.monotonic()
    with engine.session("tune", args, interrupted="every told trial is in "
                        f"{shown_path(ctx.storage_url, repo)}; continue with --resume"):
        if not record.get("batch_size"):
            record["batch_size"] = 1 if args.serial else math.ceil(engine.free_slots()
                                                                   / len(ctx.seeds))
        ctx.batch = int(record["batch_size"])
        record.setdefault("n_startup_trials", startup_trials(ctx.trials))
        ctx.startup = int(record["n_startup_trials"])
        if ctx.prune:  # a round fills the slots a batch leaves (recorded, as the batch is)
            record.setdefault("round_seeds", 1 if args.serial else max(
                1, engine.free_slots() // ctx.batch))
            ctx.round_seeds = int(record["round_seeds"])
        record["sampler"] = sampler_text(ctx.sampler_seed, ctx.startup)
        save(record, path)
        for law in ctx.laws:
            tune_law(ctx, law, record, path)
        record["status"] = "held-out"
        save(record, path)
        record["heldout"] = (heldout(ctx, record) if ctx.holdout_seeds else None)
    wall = time.monotonic() - t0
    record["status"] = "finished"
    record["wall_time"] = round(wall, 1)
    overlays = R.write_overlays(ctx, record)
    figures = R.figures(ctx, record)
    (ctx.out / "results.md").write_text(R.report(ctx, record, overlays, figures, wall))
    save(record, path)
    untuned = [law for law in ctx.laws if best_trial(finished_trials(record, law)) is None]
    print(R.summary_text(ctx, record))
    print(f"tune: wrote {ctx.out / 'results.md'}, {RESULTS}, {len(overlays)} overlays and "
          f"{len(figures)} figures in {T.duration_text(wall)}"
          + (f"; no trial finished ok for {', '.join(untuned)}" if untuned else ""))
    return 1 if untuned else 0
