"""Statistics over the runs of a study (pure): median, interquartile range, worst case."""
from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np


def describe(values: Iterable[float | None], worst: str = "max") -> dict:
    """{n, median, q1, q3, iqr, worst, missing} of the finite values (``worst`` = the max, or the
    min for a metric where lower is worse); None entries and NaN count as missing."""
    vals = [None if v is None else float(v) for v in values]
    finite = np.array([v for v in vals if v is not None and math.isfinite(v)], dtype=float)
    missing = len(vals) - len(finite)
    if not len(finite):
        return {"n": 0, "median": None, "q1": None, "q3": None, "iqr": None, "worst": None,
                "missing": missing}
    q1, med, q3 = (float(x) for x in np.percentile(finite, [25, 50, 75]))
    return {"n": int(len(finite)), "median": med, "q1": q1, "q3": q3, "iqr": q3 - q1,
            "worst": float(finite.max() if worst == "max" else finite.min()),
            "missing": missing}


def by_group(rows: Sequence[dict], group: str, metrics: Sequence[str]) -> dict:
    """{group value: {metric: describe(values of the rows in that group)}}, groups in first-seen
    order."""
    out: dict = {}
    for r in rows:
        out.setdefault(r[group], [])
        out[r[group]].append(r)
    return {k: {m: describe([r.get(m) for r in rs]) for m in metrics} for k, rs in out.items()}
