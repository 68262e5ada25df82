"""The pure parts of scripts/sweep.py, scripts/handover.py and scripts/_experiments.py: scenario
variants, the grid, the funnel and transient-window metrics on synthetic data, the tables (no
ROS, no runs; well under a second)."""
import math

import numpy as np
import pytest

import _experiments as X
import handover
import sweep


# ----- scenario variants --------------------------------------------------------------------
def test_scenario_variant_overrides_sections_and_leaves_the_base_alone():
    base = X.load_scenario("case1")
    doc = X.scenario_variant(base, {"plant": {"exo.armature": (0.5, 0.5),
                                              "initial.exo_offset": [5e-3, 5e-3]},
                                    "inner_loop": {"tde.alpha": 2.0},
                                    "outer_loop": {"handover.enabled": True}})
    plant = doc["plant"]["ros__parameters"]
    assert plant["exo.armature"] == [0.5, 0.5]  # tuples become YAML lists
    assert plant["initial.exo_offset"] == [5e-3, 5e-3]
    assert plant["strap.stiffness"] == [200.0, 200.0]  # the rest is kept
    assert doc["inner_loop"]["ros__parameters"]["tde.alpha"] == 2.0
    assert doc["outer_loop"]["ros__parameters"]["handover.enabled"] is True
    assert base["plant"]["ros__parameters"]["exo.armature"] == [1.0, 1.0]
    assert "initial.exo_offset" not in base["plant"]["ros__parameters"]
    with pytest.raises(ValueError, match="unknown node section"):
        X.scenario_variant(base, {"planet": {"x": 1}})


def test_written_variant_is_a_valid_plant_parameter_set(tmp_path):
    import yaml
    from ulpes_sim.plant_model import PlantConfig

    doc = X.scenario_variant(X.load_scenario("case1"),
                             sweep.make_point("uptac", 0.25, 0.5, 0.2, 5e-3)["overrides"])
    path = X.write_scenario(doc, tmp_path / "v.yaml")
    plant = yaml.safe_load(path.read_text())["plant"]["ros__parameters"]
    keys = {k: v for k, v in plant.items() if k not in ("use_sim_time", "mode", "duration",
                                                          "seed")}
    cfg = PlantConfig.from_params(keys)  # every plant key is a declared, valid parameter
    assert cfg.exo.armature == (0.25, 0.25) and cfg.initial_exo_offset == (5e-3, 5e-3)


def test_default_grid_is_45_unique_runs_with_shared_baseline():
    eps = sweep.parse_list(",".join(sweep.DEFAULT_EPS))
    assert eps[0] == pytest.approx(1 / 9) and eps[-1] == 0.25
    pts = sweep.build_points(["uptac", "tde_smc"], sweep.DEFAULT_JR, sweep.DEFAULT_ALPHA, eps,
                             sweep.DEFAULT_OFFSETS)
    assert len(pts) == 36 + 3 + 6 == 45
    assert len({p["name"] for p in pts}) == 45
    base = [p for p in pts if p["law"] == "uptac" and p["J_r"] == 1 and p["alpha"] == 1
            and p["offset"] == 0 and p["epsilon"] == pytest.approx(1 / 9)]
    assert len(base) == 1 and base[0]["parts"] == ["a", "b", "c"]
    assert all(p["law"] == "uptac" for p in pts if "b" in p["parts"])
    off = next(p for p in pts if p["offset"] == 2e-2 and p["law"] == "tde_smc")
    assert off["overrides"]["plant"]["initial.exo_offset"] == [2e-2, 2e-2]
    assert "initial.exo_offset" not in base[0]["overrides"]["plant"]


def test_tde_margin_follows_the_inverse_inertia():
    # J_r dominates M_e: max eig(M_e⁻¹) → 1/J_r from below; halving α doubles the margin.
    assert sweep.tde_margin(4.0, 1.0) == pytest.approx(1 / 8, rel=0.05)
    assert sweep.tde_margin(1.0, 0.5) == pytest.approx(2 * sweep.tde_margin(1.0, 1.0))
    assert sweep.tde_margin(0.1, 1.0) > 1.0 > sweep.tde_margin(1.0, 1.0)


# ----- funnel and transient metrics on synthetic data ---------------------------------------
def test_funnel_usage_on_a_decaying_error():
    t = np.arange(0, 1.0, 1e-3)
    up = np.column_stack([np.full_like(t, 1e-3)] * 2)
    lo = np.column_stack([np.full_like(t, 2e-3)] * 2)
    e = np.column_stack([5e-3 * np.exp(-t / 0.05), -1.5e-3 * np.ones_like(t)])
    u = X.funnel_usage(t, e, lo, up, t_d=0.5)
    assert u["peak_abs_e"] == pytest.approx([5e-3, 1.5e-3])
    # joint 0 leaves the upper funnel until 5e-3·e^(−t/0.05) < 1e-3: t = 0.05·ln 5
    assert u["last_outside_time"] == pytest.approx(0.05 * math.log(5), abs=1.1e-3)
    assert u["outside_steps"][1] == 0  # |−1.5e-3| < the lower funnel 2e-3
    assert u["max_ratio_after_Td"] == pytest.approx([5e-3 * math.exp(-10) / 1e-3, 0.75])
    inside = X.funnel_usage(t, 0.1 * e, lo, up, 0.5)
    assert inside["last_outside_time"] is None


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


def test_cycle_changes_and_window_metrics():
    d = _synthetic_run()
    idx = handover.cycle_changes(d["t"], d["cycle"])
    assert [round(d["t"][i], 6) for i in idx] == [2.0, 5.0]
    w = handover.window_metrics(d["t"], d, 2.0, 0.1, 1.0)
    assert w["samples"] == 1101
    assert w["peak_abs_e"] == pytest.approx([3e-4, 2e-3])
    assert w["peak_abs_tau_m"] == pytest.approx([1.5, 4.0])
    # Δτ_m: the 0.5 step on joint 0, the 1 → 4 → 1 spike on joint 1
    assert w["peak_abs_dtau_m"] == pytest.approx([0.5, 3.0])
    assert w["violations"] == [0, 1] and w["exits"] == [0, 1]
    assert w["peak_abs_assist_error"] == pytest.approx([0.3, 0.3])
    quiet = handover.window_metrics(d["t"], d, 3.0, 0.1, 0.5)
    assert quiet["peak_abs_dtau_m"] == [0.0, 0.0] and quiet["violations"] == [0, 0]


def test_transients_per_change_mid_cycle_and_means():
    d = _synthetic_run()
    r = handover.transients(d, before=0.1, after=1.0)
    assert [c["t_change"] for c in r["changes"]] == pytest.approx([2.0, 5.0])
    assert [(c["k_d_before"], c["k_d_after"]) for c in r["changes"]] == [(6.0, 5.0), (5.0, 4.0)]
    assert r["changes"][1]["rate_jump"] == pytest.approx(1 / 4 - 1 / 5)
    assert [m["t_centre"] for m in r["mid_cycle"]] == pytest.approx([3.5])
    assert r["mean_changes"]["peak_abs_assist_error"] == pytest.approx([0.155, 0.155])
    assert r["mean_mid_cycle"]["peak_abs_dtau_m"] == [0.0, 0.0]
    assert r["mean_changes"]["violations"] == [0.0, 1.0]


# ----- tables -------------------------------------------------------------------------------
def test_fmt_and_markdown_table():
    assert X.fmt(None) == "—" and X.fmt(0.0) == "0" and X.fmt(3) == "3"
    assert X.fmt(1.2345e-4) == "1.23e-04" and X.fmt(0.5) == "0.5"
    assert X.fmt([1e-5, 2.5]) == "1.00e-05, 2.5" and X.fmt(float("nan")) == "—"
    t = X.markdown_table(["a", "|e|"], [[1.5e-3, "x"], [None, [1, 2]]])
    assert X.markdown_table(["\\|e\\|"], []).splitlines()[0] == "| \\|e\\| |"  # not twice
    lines = t.splitlines()
    assert lines[0] == "| a | \\|e\\| |" and lines[1] == "|---|---|"
    assert lines[2] == "| 1.50e-03 | x |" and lines[3] == "| — | 1, 2 |"
    with pytest.raises(ValueError):
        X.markdown_table(["a"], [[1, 2]])
    assert X.point_name(law="uptac", Jr=0.25, alpha=1.0, off=5e-3) == "uptac_Jr0.25_alpha1_off0.005"


def _res(law, jr, alpha, status="ok", viol=(0, 0), exits=(0, 0)):
    r = {"name": "x", "law": law, "J_r": jr, "alpha": alpha, "epsilon": 1 / 9, "offset": 0.0,
         "parts": ["a"], "status": status, "violations_after_Td": list(viol),
         "exits_after_Td": list(exits), "max_abs_e_after_Td": [1e-5, 2e-5],
         "mean_abs_e_after_Td": [1e-6, 2e-6], "sim_time_reached": 0.84 if status == "diverged"
         else 2.0, "tde_margin": sweep.tde_margin(jr, alpha), "max_abs_tau_m": [20.0, 10.0],
         "saturated_steps": [5, 6]}
    r["category"] = sweep.category(r)
    return r


def test_sweep_categories_and_grid_table():
    rs = [_res("uptac", 0.1, 1.0, "diverged"), _res("uptac", 1.0, 1.0),
          _res("uptac", 0.1, 2.0, viol=(3, 0)), _res("uptac", 1.0, 2.0, "failed")]
    assert [r["category"] for r in rs] == ["diverged", "inside", "leaves", "failed"]
    table = sweep.grid_table(rs, "uptac", [0.1, 1.0], [1.0, 2.0]).splitlines()
    assert table[0].startswith("| J_r [kg·m²] ↓, α → | α = 1 | α = 2 |")
    assert "**diverged** at 0.84 s" in table[2] and "leaves: 3 viol." in table[2]
    assert "inside, max\\|e\\| 2.00e-05" in table[3] and "failed" in table[3]
    detail = sweep.detail_table(rs, "a").splitlines()
    assert len(detail) == 2 + 4 and detail[2].count("|") == len(sweep.DETAIL_HEAD) + 1


def test_handover_scenario_table_has_rows_per_change_and_means():
    d = _synthetic_run()
    r = handover.transients(d, 0.1, 1.0)
    res = {"without": r, "with": r}
    lines = handover.scenario_table(res).splitlines()
    assert len(lines) == 2 + 2 * 2 + 2 + 2
    assert lines[2].startswith("| 1 (cycle 0 → 1) | without | 2.000 | 6.00 → 5.00 |")
    assert "(100 %)" in handover.ratio_line(res)
