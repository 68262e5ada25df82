"""Funnel use, torque-limit steps, transient windows and the TDE margin on synthetic data."""
import math

import numpy as np
import pytest

from ulpes_experiments import metrics as M


def test_funnel_usage_on_a_decaying_error():
    t = np.arange(0, 1.0, 1e-3)
    up = np.column_stack([np.full_like(t, 1e-3)] * 2)
    lo = np.column_stack([np.full_like(t, 2e-3)] * 2)
    e = np.column_stack([5e-3 * np.exp(-t / 0.05), -1.5e-3 * np.ones_like(t)])
    u = M.funnel_usage(t, e, lo, up, t_d=0.5)
    assert u["peak_abs_e"] == pytest.approx([5e-3, 1.5e-3])
    # joint 0 leaves the upper funnel until 5e-3·e^(−t/0.05) < 1e-3: t = 0.05·ln 5
    assert u["last_outside_time"] == pytest.approx(0.05 * math.log(5), abs=1.1e-3)
    assert u["outside_steps"][1] == 0  # |−1.5e-3| < the lower funnel 2e-3
    assert u["max_ratio_after_Td"] == pytest.approx([5e-3 * math.exp(-10) / 1e-3, 0.75])
    inside = M.funnel_usage(t, 0.1 * e, lo, up, 0.5)
    assert inside["last_outside_time"] is None


def test_torque_limited_steps_count_clipped_commands():
    t = np.arange(0, 1.0, 1e-3)
    tau_c = np.column_stack([np.where(t < 0.2, 25.0, 5.0), np.where(t > 0.9, -12.0, 1.0)])
    tau_m = np.clip(tau_c, [-20.0, -10.0], [20.0, 10.0])
    s = M.torque_limited_steps(t, tau_c, tau_m, t_d=0.5)
    assert s["limited_steps"] == [200, 99]
    assert s["limited_steps_after_Td"] == [0, 99]


def _synthetic_run(change_at=(2.0, 5.0), dt=1e-3, end=8.0):
    t = np.arange(0, end, dt)
    n = len(t)
    cycle = np.searchsorted(np.array(change_at), t, side="right")
    kd = np.array([6.0, 5.0, 4.0])[cycle]
    e = np.full((n, 2), 1e-5)
    tau = np.ones((n, 2))
    for c in change_at:  # a transient after each change: error bump, torque step + spike
        k = int(round(c / dt))
        e[k:k + 50, 0] = 3e-4
        e[k + 10, 1] = -2e-3      # one step outside the lower funnel (1e-3)
        tau[k:, 0] += 0.5
        tau[k, 1] = 4.0
    return {"t": t, "e": e, "lower": np.full((n, 2), 1e-3), "upper": np.full((n, 2), 1e-3),
            "violation": np.abs(e) >= 1e-3, "tau_m": tau,
            "assist_error": np.where(np.abs(t - 2.0)[:, None] < 0.01, 0.3, 0.01) * np.ones((n, 2)),
            "cycle": cycle, "cycle_duration": kd}


@pytest.fixture
def synthetic_run():
    return _synthetic_run()


def test_cycle_changes_and_window_metrics(synthetic_run):
    d = synthetic_run
    idx = M.cycle_changes(d["t"], d["cycle"])
    assert [round(d["t"][i], 6) for i in idx] == [2.0, 5.0]
    w = M.window_metrics(d["t"], d, 2.0, 0.1, 1.0)
    assert w["samples"] == 1101
    assert w["peak_abs_e"] == pytest.approx([3e-4, 2e-3])
    assert w["peak_abs_tau_m"] == pytest.approx([1.5, 4.0])
    # Δτ_m: the 0.5 step on joint 0, the 1 → 4 → 1 spike on joint 1
    assert w["peak_abs_dtau_m"] == pytest.approx([0.5, 3.0])
    assert w["violations"] == [0, 1] and w["exits"] == [0, 1]
    assert w["peak_abs_assist_error"] == pytest.approx([0.3, 0.3])
    quiet = M.window_metrics(d["t"], d, 3.0, 0.1, 0.5)
    assert quiet["peak_abs_dtau_m"] == [0.0, 0.0] and quiet["violations"] == [0, 0]


def test_transients_per_change_mid_cycle_and_means(synthetic_run):
    r = M.transients(synthetic_run, before=0.1, after=1.0)
    assert [c["t_change"] for c in r["changes"]] == pytest.approx([2.0, 5.0])
    assert [(c["k_d_before"], c["k_d_after"]) for c in r["changes"]] == [(6.0, 5.0), (5.0, 4.0)]
    assert r["changes"][1]["rate_jump"] == pytest.approx(1 / 4 - 1 / 5)
    assert [m["t_centre"] for m in r["mid_cycle"]] == pytest.approx([3.5])
    assert r["mean_changes"]["peak_abs_assist_error"] == pytest.approx([0.155, 0.155])
    assert r["mean_mid_cycle"]["peak_abs_dtau_m"] == [0.0, 0.0]
    assert r["mean_changes"]["violations"] == [0.0, 1.0]


def test_tde_margin_follows_the_inverse_inertia():
    # J_r dominates M_e: max eig(M_e⁻¹) → 1/J_r from below; halving α doubles the margin.
    assert M.tde_margin(4.0, 1.0) == pytest.approx(1 / 8, rel=0.05)
    assert M.tde_margin(1.0, 0.5) == pytest.approx(2 * M.tde_margin(1.0, 1.0))
    assert M.tde_margin(0.1, 1.0) > 1.0 > M.tde_margin(1.0, 1.0)
