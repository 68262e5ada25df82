"""The tuning objective: one score per run from its summary and the engine's analysis (pure).

The same function for every law (lower is better). Per joint j, over the steps after T_d
(run_sim's summary and :func:`ulpes_experiments.grid.run_analysis`, which every tuning run's
task applies to its bag)::

    E = mean_j  mean|e_j| / w_j          w_j = μ_el,j + μ_eu,j, the funnel's steady width
    V = mean_j  violations_j / n         funnel violations (the law's flag: barrier clipped or
                                         |e| outside the funnel), n = steps after T_d
    S = mean_j  limited_j / n            steps at the torque limit (τ_c beyond the sent τ_m)
    score = min(E + 10·V + 1·S, 100)

E is the tracking error in funnel widths (< ~0.5 for a law that stays inside), V and S are shares
of the steps (0…1): being outside the funnel — the performance specification — weighs ten times
a step at the input limit, so a law is first pushed inside its funnels and then towards a small
error. A run that did not finish ``ok`` (diverged, failed, timed out) or cannot be scored scores
:data:`FAILED_SCORE`, worse than any finished run (the cap); it is a result of the trial, never
the end of the study. A trial's score over its K seeds is the worst (``funnel``, the default) or
the mean (``funnel_mean``) of its runs' scores; ``error`` is E alone, worst over the seeds.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from ulpes_experiments.runner import TAG

FAILED_SCORE = 1000.0   # a run that did not finish ok, or cannot be scored
SCORE_CAP = 100.0       # a finished run never scores more (so a failure is always worse)
VIOLATION_WEIGHT = 10.0
LIMIT_WEIGHT = 1.0


def status_of(summary: Mapping) -> tuple[str, str]:
    """(status, reason) of a run: the runner's classification, else run_sim's own status."""
    exp = summary.get(TAG) or {}
    status = exp.get("status") or str(summary.get("status") or "failed").split(":")[0]
    return status, exp.get("reason") or ""


def _pair(v) -> list[float] | None:
    if not isinstance(v, (list, tuple)) or not v:
        return None
    try:
        out = [float(x) for x in v]
    except (TypeError, ValueError):
        return None
    return out if all(math.isfinite(x) for x in out) else None


def terms(summary: Mapping) -> tuple[dict | None, str]:
    """({E, V, S, per joint: e_over_width, violation_share, limit_share}, "") of a run that
    finished ok, or (None, why it cannot be scored)."""
    status, reason = status_of(summary)
    if status != "ok":
        return None, f"{status}: {reason}" if reason else status
    m = summary.get("metrics") or {}
    a = summary.get("analysis") or {}
    e = _pair(m.get("mean_abs_tracking_error_after_settling"))
    v = _pair(m.get("funnel_violations_after_settling"))
    w = _pair(a.get("funnel_width_after_Td"))
    lim = _pair(a.get("limited_steps_after_Td"))
    n = a.get("steps_after_Td")
    missing = [k for k, x in (("mean |e| after T_d", e), ("violations after T_d", v),
                              ("funnel width", w), ("steps at the limit", lim)) if x is None]
    if not n:
        missing.append("steps after T_d")
    if missing:
        why = summary.get("analysis_error") or "missing " + ", ".join(missing)
        return None, f"cannot be scored: {why}"
    if len({len(e), len(v), len(w), len(lim)}) != 1 or min(w) <= 0:
        return None, "cannot be scored: inconsistent per-joint metrics"
    ew = [x / y for x, y in zip(e, w, strict=True)]
    vs = [x / n for x in v]
    ls = [x / n for x in lim]
    mean = sum(ew) / len(ew), sum(vs) / len(vs), sum(ls) / len(ls)
    return {"E": mean[0], "V": mean[1], "S": mean[2], "e_over_width": ew,
            "violation_share": vs, "limit_share": ls}, ""


def _weighted(t: Mapping) -> float:
    return t["E"] + VIOLATION_WEIGHT * t["V"] + LIMIT_WEIGHT * t["S"]


def _error_only(t: Mapping) -> float:
    return t["E"]


def _worst(scores: Sequence[float]) -> float:
    return max(scores)


def _mean(scores: Sequence[float]) -> float:
    return sum(scores) / len(scores)


@dataclass(frozen=True)
class Objective:
    """A named objective: ``combine`` of the runs' terms, aggregated over the seeds."""

    name: str
    formula: str
    combine: Callable[[Mapping], float]
    over_seeds: str
    aggregate: Callable[[Sequence[float]], float]

    def run(self, summary: Mapping) -> dict:
        """{score, status, reason, terms} of one run."""
        status, reason = status_of(summary)
        t, why = terms(summary)
        if t is None:
            if status == "ok":
                status, reason = "failed", why
            return {"score": FAILED_SCORE, "status": status, "reason": reason, "terms": None}
        score = self.combine(t)
        if not math.isfinite(score):
            return {"score": FAILED_SCORE, "status": "failed", "reason": "score not finite",
                    "terms": t}
        return {"score": min(score, SCORE_CAP), "status": "ok", "reason": "", "terms": t}

    def over(self, scores: Sequence[float]) -> float:
        """The trial's score from its runs' scores (FAILED_SCORE if there are none)."""
        return self.aggregate(list(scores)) if scores else FAILED_SCORE

    def lower_bound(self, scores: Sequence[float], total: int) -> float:
        """The least score a trial can end with when ``scores`` are the first of its ``total``
        runs' (every run scores 0 or more): the worst so far for a worst-seed objective, the
        sum so far over ``total`` for a mean. Equal to :meth:`over` once all have run."""
        scores = list(scores)
        if not 0 < len(scores) <= total:
            raise ValueError(f"{len(scores)} scores of {total} runs")
        if len(scores) == total:
            return self.over(scores)
        if self.over_seeds == "worst":
            return max(scores)
        if self.over_seeds == "mean":
            return sum(scores) / total
        raise ValueError(f"objective {self.name}: no lower bound over {self.over_seeds!r}")


_FORMULA = (f"min(E + {VIOLATION_WEIGHT:g}·V + {LIMIT_WEIGHT:g}·S, {SCORE_CAP:g}) per run; "
            "E = mean over joints of mean |e| after T_d / (μ_el∞ + μ_eu∞), V = share of the "
            "steps after T_d with a funnel violation, S = share at the torque limit (means over "
            f"joints); a run not ok scores {FAILED_SCORE:g}")
OBJECTIVES: dict[str, Objective] = {
    "funnel": Objective("funnel", _FORMULA, _weighted, "worst", _worst),
    "funnel_mean": Objective("funnel_mean", _FORMULA, _weighted, "mean", _mean),
    "error": Objective("error", "min(E, 100) per run (E as in funnel); a run not ok scores "
                       f"{FAILED_SCORE:g}", _error_only, "worst", _worst),
}


def objective(name: str) -> Objective:
    try:
        return OBJECTIVES[name]
    except KeyError:
        raise ValueError(f"unknown objective {name!r} (known: {', '.join(OBJECTIVES)})") from None
