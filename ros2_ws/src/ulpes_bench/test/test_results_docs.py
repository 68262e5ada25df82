"""The README's tables of figures: the committed blocks equal what ``results_docs`` makes from the
newest JSON of each benchmark, every JSON of docs/results/bench_* names its date, commit and load
average, and ``--check`` catches a README that drifted from its JSON."""
from __future__ import annotations

import datetime
import json
import re
import shutil
from pathlib import Path

import pytest

from ulpes_bench import results_docs

REPO = Path(__file__).resolve().parents[4]
RESULTS = REPO / "docs" / "results"


def test_the_readme_tables_equal_the_ones_made_from_the_newest_json():
    diffs = results_docs.differences(REPO)
    assert not diffs, ("the README's tables of figures are out of date; run python3 "
                       "scripts/gen_param_docs.py\n" + "\n".join(diffs))


def test_every_block_is_in_the_readme_once():
    text = (REPO / "README.md").read_text()
    for name in results_docs.BLOCKS:
        assert text.count(results_docs.BEGIN.format(name=name)) == 1, name
        assert text.count(results_docs.END.format(name=name)) == 1, name


@pytest.mark.parametrize("path", sorted(RESULTS.glob("bench_*/*.json")),
                         ids=lambda p: str(p.relative_to(RESULTS)))
def test_every_bench_json_names_its_date_commit_command_and_load(path):
    doc = json.loads(path.read_text())
    when = datetime.datetime.fromisoformat(doc["date"])
    assert when.utcoffset() == datetime.timedelta(0), "dates are UTC"
    assert re.fullmatch(r"[0-9a-f]{7,40}", doc["commit"]), doc["commit"]
    assert doc["command"].startswith("python3 scripts/bench")
    assert doc["load_average"]["start"] and all(v >= 0 for v in doc["load_average"]["start"])
    # named by its date: no file of the lab notebook is named after anything else
    assert path.stem == f"{when:%Y-%m-%d_%H%M}", path.name


def _copy(tmp_path: Path) -> Path:
    repo = tmp_path / "repo"
    (repo / "docs" / "results").mkdir(parents=True)
    shutil.copy(REPO / "README.md", repo / "README.md")
    for block in results_docs.BLOCKS.values():
        shutil.copytree(RESULTS / block.folder, repo / "docs" / "results" / block.folder)
    return repo


def test_check_reports_a_changed_figure_and_a_newer_invocation(tmp_path, capsys):
    repo = _copy(tmp_path)
    assert results_docs.main(["--check", "--repo", str(repo)]) == 0
    readme = repo / "README.md"
    text = readme.read_text()
    path, doc = results_docs.newest(repo / "docs" / "results" / "bench_graph")
    rtf = f"{doc['rows'][2]['rtf']:7.2f}"
    line = next(ln for ln in text.splitlines() if ln.startswith("one-process  yes"))
    readme.write_text(text.replace(line, line.replace(rtf, f"{99.99:7.2f}")))
    capsys.readouterr()
    assert results_docs.main(["--check", "--repo", str(repo)]) == 1
    assert f"-{line.replace(rtf, f'{99.99:7.2f}')}" in capsys.readouterr().out
    readme.write_text(text)

    # a newer invocation: the README's table follows it once regenerated
    later = dict(doc, date="2030-01-02T03:04+00:00", commit="abcdef0")
    later["rows"] = [dict(r) for r in doc["rows"]]
    later["rows"][0]["wall_s"] = 1.2345
    (path.parent / "2030-01-02_0304.json").write_text(json.dumps(later))
    assert results_docs.main(["--check", "--repo", str(repo)]) == 1
    assert results_docs.main(["--repo", str(repo)]) == 0
    new = readme.read_text()
    assert "2030-01-02 03:04 UTC, at `abcdef0`" in new and "     1.23 " in new
    assert "2030-01-02_0304.json" in new
    assert results_docs.main(["--check", "--repo", str(repo)]) == 0


def test_the_newest_is_the_latest_date_and_a_json_without_one_is_refused(tmp_path):
    folder = tmp_path / "bench_x"
    folder.mkdir()
    head = {"commit": "1234567", "load_average": {"start": [1.0]}}
    (folder / "b.json").write_text(json.dumps({**head, "date": "2026-12-18T10:00+00:00"}))
    (folder / "a.json").write_text(json.dumps({**head, "date": "2026-12-19T09:00+00:00"}))
    assert results_docs.newest(folder)[0].name == "a.json"
    (folder / "c.json").write_text(json.dumps({"rows": []}))
    with pytest.raises(results_docs.ResultsError, match="c.json: no date, commit, load_average"):
        results_docs.newest(folder)


def test_the_studies_table_is_the_one_its_bench_wrote():
    """The README's studies table is made by the code that writes the bench's own ``bench.md``:
    the copy of that file kept in the history is what it makes of the JSON beside it."""
    from ulpes_bench import studies

    _, doc = results_docs.newest(RESULTS / "bench_studies")
    history = (RESULTS / "bench_studies" / "history.md").read_text()
    table = studies.table(doc["rows"], doc["equal"], doc.get("direct_loop_s"))
    assert "\n".join(table) in history
