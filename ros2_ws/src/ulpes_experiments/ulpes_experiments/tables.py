"""Numbers, names and markdown tables for study results (pure)."""
from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from typing import Any

LAW_LABELS = {"uptac": "UPTAC", "tde_smc": "TDE-SMC", "blf_smc": "BLF-SMC", "ipd": "iPD"}


def law_label(law: str) -> str:
    return LAW_LABELS.get(law, law)


def g(v: float) -> str:
    """Compact number for names and labels: 0.5, 1, 2e-3, 0.111."""
    if isinstance(v, float) and v.is_integer() and abs(v) < 1e6:
        return str(int(v))
    return f"{v:.3g}"


def point_name(**parts) -> str:
    """A file-system-safe run name from key/value parts: ``uptac_Jr0.5_alpha1``."""
    out = []
    for k, v in parts.items():
        if isinstance(v, (list, tuple)):
            v = "-".join(g(x) for x in v)
        elif isinstance(v, float):
            v = g(v)
        out.append(f"{k}{v}" if k != "law" else str(v))
    return "_".join(out).replace("/", "-").replace(" ", "")


def fmt(v, digits: int = 3) -> str:
    """A number, a pair or None for a table cell: 1.23e-04, '1.2e-4, 3.4e-4', —."""
    if v is None:
        return "—"
    if isinstance(v, (list, tuple)):
        return ", ".join(fmt(x, digits) for x in v)
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return "—"
        if v == 0:
            return "0"
        if 1e-2 <= abs(v) < 1e4:
            return f"{v:.{digits}g}"
        return f"{v:.{max(digits - 1, 0)}e}"
    return str(v)


def markdown_table(head: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """A GitHub markdown table; cells go through :func:`fmt` unless already strings; a '|' in a
    cell is escaped (unless it already is)."""
    def cell(c):
        s = c if isinstance(c, str) else fmt(c)
        return re.sub(r"(?<!\\)\|", r"\\|", s)
    lines = ["| " + " | ".join(cell(h) for h in head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        r = list(r)
        if len(r) != len(head):
            raise ValueError(f"row has {len(r)} cells, header {len(head)}")
        lines.append("| " + " | ".join(cell(c) for c in r) + " |")
    return "\n".join(lines)


def duration_text(seconds: float | None) -> str:
    """12 s, 3m05s, 1h02m."""
    if seconds is None or not math.isfinite(seconds):
        return "?"
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s // 3600}h{(s % 3600) // 60:02d}m"


def split_names(text: str) -> list[str]:
    """A comma-separated command-line list: 'uptac, tde_smc,' -> ['uptac', 'tde_smc']."""
    return [name.strip() for name in str(text).split(",") if name.strip()]
