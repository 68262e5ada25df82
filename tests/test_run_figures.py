"""run_sim's figures for every scenario: the five PNGs a reader expects, listed in the summary,
drawn from the bag that the metrics were read from (one read of it)."""
from pathlib import Path

import pytest

from conftest import REPO

pytestmark = pytest.mark.integration
SCENARIOS = sorted(p.stem for p in (REPO / "scenarios").glob("*.yaml"))


def test_every_scenario_is_tested():
    assert {"case1", "case2i", "case2ii", "case3"} <= set(SCENARIOS)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_run_sim_writes_every_figure(ulpes_run, scenario):
    from ulpes_record.plots import KINDS

    run = ulpes_run(scenario=scenario, duration=0.5, plots=True, timeout=240)
    assert run.exit_code == 0, run.output
    plots = [Path(p) for p in run.summary["plots"]]
    assert [p.name for p in plots] == [f"{k}.png" for k in KINDS], run.summary
    for p in plots:
        assert p.parent == run.folder / "plots"
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000, p
    assert "plots_error" not in run.summary and "metrics_error" not in run.summary
    assert run.summary["metrics"]["inner_loop_steps"] >= 500
