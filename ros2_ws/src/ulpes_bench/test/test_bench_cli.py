"""``scripts/bench.py``: one subcommand per benchmark, the old ``scripts/bench_*.py`` as shims of
it, the head every benchmark's JSON carries, and the two pure benchmarks run for a moment (their
figures are not asserted: a benchmark, never a timing test)."""
from __future__ import annotations

import datetime
import importlib
import os
from pathlib import Path

import pytest

from ulpes_bench import cli, common

REPO = Path(__file__).resolve().parents[4]


@pytest.mark.parametrize("name", sorted(cli.SUBCOMMANDS))
def test_every_subcommand_is_a_module_with_main(name):
    module = importlib.import_module(f"ulpes_bench.{cli.SUBCOMMANDS[name][0]}")
    assert callable(module.main)
    assert name in cli.usage()


def test_an_unknown_subcommand_and_no_subcommand_say_what_there_is(capsys):
    assert cli.main(["nope"]) == 2
    assert "unknown subcommand 'nope'" in capsys.readouterr().err
    assert cli.main([]) == 2
    assert "graph" in capsys.readouterr().out
    assert cli.main(["--help"]) == 0


def test_every_old_bench_script_is_a_shim_of_its_subcommand():
    scripts = {p.name for p in (REPO / "scripts").glob("bench_*.py")}
    assert scripts == set(cli.OLD_SCRIPTS), "a bench script that is not a shim of bench.py"
    for script, sub in cli.OLD_SCRIPTS.items():
        assert sub in cli.SUBCOMMANDS
        text = (REPO / "scripts" / script).read_text()
        assert f'"{sub}"' in text and "bench.py" in text, script
        assert len([ln for ln in text.splitlines() if ln and not ln.startswith(("#", '"""'))]) <= 4


def test_the_stamp_names_the_date_commit_command_and_load():
    doc = common.stamp("graph", ["--duration", "40"], REPO)
    assert doc["bench"] == "graph"
    when = datetime.datetime.fromisoformat(doc["date"])
    assert abs(datetime.datetime.now(datetime.UTC) - when) < datetime.timedelta(minutes=2)
    assert doc["command"] == "python3 scripts/bench.py graph --duration 40"
    assert doc["commit"] != "?" and doc["cores"] == os.cpu_count()
    assert len(doc["load_average"]["start"]) == 3
    assert len(common.finish(doc)["load_average"]["end"]) == 3
    assert doc["commit"] in common.provenance_line(doc)


def test_the_controllers_bench_prints_a_row_per_law_and_scenario(capsys):
    from ulpes_bench import controllers

    assert controllers.main(["--duration", "0.6", "--repeat", "1", "--laws", "ipd", "uptac"]) == 0
    rows = [ln.split() for ln in capsys.readouterr().out.splitlines()[1:]]
    assert [(r[0], r[1]) for r in rows] == [("ipd", "nominal"), ("ipd", "saturating"),
                                            ("uptac", "nominal"), ("uptac", "saturating")]
    assert all(float(r[2]) > 0 for r in rows)


def test_the_plant_bench_prints_every_case_and_the_floor(capsys):
    from ulpes_bench import plant

    assert plant.main(["--steps", "20", "--repeat", "1"]) == 0
    out = capsys.readouterr().out
    for name, _ in plant.CASES:
        assert name in out
    floor = next(ln for ln in out.splitlines() if "pybullet calls alone" in ln)
    assert float(floor.split()[-1]) > 0
