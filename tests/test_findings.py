"""The paper's qualitative findings that our graph reproduces, on short Case-1 runs per law.

Each law runs 6.2 s of Case 1 on the full graph (the first cycle ends at k_max = 6 s). The full
comparison (Table 3, 40 s, every case) is scripts/compare.py, not a test.
"""
import math

import numpy as np
import pytest

from ulpes_testing import assert_in_funnels, assert_ok

pytestmark = [pytest.mark.integration, pytest.mark.slow]
LAWS = ("uptac", "tde_smc", "blf_smc", "ipd")


@pytest.fixture(scope="module")
def runs(ulpes_run):
    """Each law's run (ulpes_testing: run_sim on a reserved domain, its Run)."""
    return {law: ulpes_run(scenario="case1", law=law, duration=6.2, timeout=400) for law in LAWS}


@pytest.mark.parametrize("law", LAWS)
def test_run_is_finite_and_within_input_limits(runs, law):
    run = runs[law]
    assert_ok(run)
    m = run.metrics
    assert m["deadline_misses"] == 0 and m["rejected_commands"] == 0
    assert m["max_abs_motor_torque"][0] <= 20.0 and m["max_abs_motor_torque"][1] <= 10.0
    inner = run.columns("/ulpes/inner/state")
    for field in ("tracking_error[0]", "torque_unsaturated[0]", "torque_saturated[1]",
                  "lumped_estimate[0]", "reference_position[1]"):
        assert np.all(np.isfinite(inner[field])), field
    # every law converges: after T_d the error is small (BLF-SMC is the loosest, ~1e-4 rad)
    assert max(m["mean_abs_tracking_error_after_settling"]) < 1e-3


def test_uptac_stays_inside_the_funnel_after_predefined_time(runs):
    run = runs["uptac"]
    assert_ok(run)
    inner = run.columns("/ulpes/inner/state")
    t = inner["header.stamp"]
    for j in (0, 1):
        e = inner[f"tracking_error[{j}]"][t > 0.5]
        assert np.all(e > -inner[f"funnel_lower[{j}]"][t > 0.5])
        assert np.all(e < inner[f"funnel_upper[{j}]"][t > 0.5])
    assert run.metrics["funnel_violations_after_settling"] == [0, 0]
    assert_in_funnels(run, after="T_d", max_violations=0)


@pytest.mark.parametrize("law", LAWS)
def test_first_cycle_lasts_k_max_and_the_next_stays_near_six_seconds(runs, law):
    """Fig. 4b: 6.0 s at first; with k_m = 0.1 the patient needs ~93 % assistance -> k_d ~ 6 s."""
    run = runs[law]
    assert_ok(run)
    cycles = run.columns("/ulpes/outer/cycle")
    assert len(cycles["duration"]) == 1
    assert math.isclose(cycles["duration"][0], 6.0, abs_tol=1e-9)
    assert 85.0 < cycles["mean_assist"][0] < 97.0
    assert 5.8 < cycles["next_duration"][0] <= 6.0
