"""The README's tables of figures, generated from the newest JSON of each benchmark in
``docs/results/<bench>/``, as the parameter reference is generated from the nodes' tables
(``ulpes_bringup.param_docs``). Each block sits between markers in ``README.md``::

    <!-- BEGIN GENERATED BENCH GRAPH -->
    ... (written by this module) ...
    <!-- END GENERATED BENCH GRAPH -->

The newest JSON is the one with the latest ``date``; every JSON there must carry ``date``,
``commit`` and ``load_average`` (``ulpes_bench.common.stamp`` writes them), so a figure in the
README always says when, on what and on how loaded a machine it was measured.
``scripts/gen_param_docs.py`` rewrites the blocks (``--check``: exit 1 with a diff when one is
out of date); ``test/test_results_docs.py`` fails when the README and the JSON differ.
"""
from __future__ import annotations

import argparse
import datetime
import difflib
import json
import re
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .common import REPO

BEGIN = "<!-- BEGIN GENERATED {name} -->"
END = "<!-- END GENERATED {name} -->"
REQUIRED = ("date", "commit", "load_average")


class ResultsError(ValueError):
    """A results folder the README's table cannot be made from; the message says why."""


def newest(folder: Path) -> tuple[Path, dict]:
    """(path, document) of the JSON in ``folder`` with the latest ``date``."""
    docs = []
    for path in sorted(folder.glob("*.json")):
        doc = json.loads(path.read_text())
        missing = [k for k in REQUIRED if k not in doc]
        if missing:
            raise ResultsError(f"{path}: no {', '.join(missing)} (a benchmark's JSON names its "
                               "date, commit and load average: ulpes_bench.common.stamp)")
        docs.append((datetime.datetime.fromisoformat(doc["date"]), path.name, path, doc))
    if not docs:
        raise ResultsError(f"{folder}: no JSON file")
    _, _, path, doc = max(docs)
    return path, doc


def provenance(doc: dict, path: Path, repo: Path) -> str:
    """The line above a table: when, at which commit, how loaded, which command, which file."""
    when = datetime.datetime.fromisoformat(doc["date"]).astimezone(datetime.UTC)
    text = f"{when:%Y-%m-%d %H:%M} UTC"
    if doc.get("date_source"):
        text += f" ({doc['date_source']})"
    text += f", at `{doc['commit']}`"
    if doc.get("code"):
        text += f" ({doc['code']})"
    elif doc.get("dirty"):
        text += " with uncommitted changes"
    load = doc["load_average"]
    text += f", {doc.get('cores', '?')} cores, load average {load['start'][0]:.2f} at the start"
    if load.get("end"):
        text += f" and {load['end'][0]:.2f} at the end"
    if doc.get("note"):
        text += f" ({doc['note']})"
    rel = path.relative_to(repo).as_posix()
    return f"{text}; `{doc['command']}`, [its JSON]({rel}):"


def render_graph(doc: dict) -> str:
    """bench_graph's table and per-step budget as the command printed them."""
    from .graph import format_budget, format_table

    body = format_table(doc["rows"])
    if doc.get("budget_us"):
        body += "\n\n" + format_budget(list(doc["budget_us"].items()))
    return f"```\n{body}\n```"


def render_studies(doc: dict) -> str:
    """bench_studies' table, speed-ups and equality lines (its bench.md)."""
    from .studies import table

    return "\n".join(table(doc["rows"], doc.get("equal", {}), doc.get("direct_loop_s")))


def render_bag(doc: dict) -> str:
    """bench_bag's reader against the anchors, and metrics and figures on the same bag."""
    from .bag import format_result

    # (the load average is in the provenance line above the table)
    body = "\n".join(line for line in format_result(doc).splitlines()
                     if not line.lstrip().startswith("load average"))
    return f"```\n{body}\n```"


def render_overhead(doc: dict) -> str:
    """bench_run_overhead's runs: what run_sim costs around its graph."""
    from .overhead import table

    ip = doc.get("in_process") or {}
    tail = ""
    if ip:
        tail = (f"\n\nin one process, on the first run's bag: compute_metrics "
                f"{ip['compute_metrics']['median_s']:.2f} s, write_plots "
                f"{ip['write_plots']['median_s']:.2f} s")
    return f"```\n{table(doc['runs'])}{tail}\n```"


@dataclass(frozen=True)
class Block:
    folder: str                       #: below docs/results/
    render: Callable[[dict], str]


#: marker name -> where its JSON is and how its table is written.
BLOCKS = {"BENCH GRAPH": Block("bench_graph", render_graph),
          "BENCH STUDIES": Block("bench_studies", render_studies),
          "BENCH BAG": Block("bench_bag", render_bag),
          "BENCH OVERHEAD": Block("bench_run_overhead", render_overhead)}


def block_text(name: str, repo: Path = REPO) -> str:
    """A block's content between its markers."""
    block = BLOCKS[name]
    path, doc = newest(repo / "docs" / "results" / block.folder)
    return provenance(doc, path, repo) + "\n\n" + block.render(doc)


def generated_readme(repo: Path = REPO) -> str:
    """README.md with every block regenerated (a block without its markers is left out)."""
    text = (repo / "README.md").read_text()
    for name in BLOCKS:
        pattern = re.compile(re.escape(BEGIN.format(name=name)) + r"\n(?:.*?\n)?"
                             + re.escape(END.format(name=name)), re.DOTALL)
        found = pattern.search(text)
        if found:
            new = "\n".join((BEGIN.format(name=name), block_text(name, repo),
                             END.format(name=name)))
            text = text[:found.start()] + new + text[found.end():]
    return text


def differences(repo: Path = REPO) -> list[str]:
    """A unified diff (committed → generated) of the README when a block is out of date."""
    old = (repo / "README.md").read_text()
    new = generated_readme(repo)
    if old == new:
        return []
    return ["".join(difflib.unified_diff(old.splitlines(keepends=True),
                                         new.splitlines(keepends=True), "a/README.md",
                                         "b/README.md"))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="Regenerate the README's tables of figures from "
                                 "the newest JSON of each benchmark in docs/results/.")
    ap.add_argument("--check", action="store_true",
                    help="change nothing; exit 1 and print a diff when a table is out of date")
    ap.add_argument("--repo", type=Path, default=REPO, help="the repository (default: this one)")
    args = ap.parse_args(argv)
    try:
        diffs = differences(args.repo)
    except ResultsError as exc:
        print(f"gen_param_docs: {exc}", file=sys.stderr)
        return 1
    if args.check:
        for d in diffs:
            sys.stdout.write(d)
        if diffs:
            print("gen_param_docs: the README's tables of figures are out of date; run "
                  "python3 scripts/gen_param_docs.py", file=sys.stderr)
            return 1
        print("gen_param_docs: every table of figures is up to date")
        return 0
    if diffs:
        (args.repo / "README.md").write_text(generated_readme(args.repo))
        print(f"gen_param_docs: wrote {args.repo / 'README.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
