"""The studies' pure parts: the sweep grid and its tables, the hand-over table, the Monte-Carlo
rows and statistics, the progress line, number formatting (no ROS, no runs)."""
import io

import pytest

from test_experiments_metrics import _synthetic_run
from ulpes_experiments import engine, handover, montecarlo, names, stats, sweep
from ulpes_experiments import tables as T
from ulpes_experiments.runner import TAG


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
    node, offset = names.PARAMETERS["exo_offset"]
    off = next(p for p in pts if p["offset"] == 2e-2 and p["law"] == "tde_smc")
    assert off["overrides"][node][offset] == [2e-2, 2e-2]
    assert offset not in base[0]["overrides"][node]


def _res(law, jr, alpha, status="ok", viol=(0, 0), exits=(0, 0), reason=""):
    r = {"name": "x", "law": law, "J_r": jr, "alpha": alpha, "epsilon": 1 / 9, "offset": 0.0,
         "parts": ["a"], "status": status, "reason": reason, "violations_after_Td": list(viol),
         "exits_after_Td": list(exits), "max_abs_e_after_Td": [1e-5, 2e-5],
         "mean_abs_e_after_Td": [1e-6, 2e-6], "sim_time_reached": 0.84 if status == "diverged"
         else 2.0, "tde_margin": sweep.tde_margin(jr, alpha), "max_abs_tau_m": [20.0, 10.0],
         "saturated_steps": [5, 6]}
    r["category"] = sweep.category(r)
    return r


def test_sweep_categories_and_grid_table():
    rs = [_res("uptac", 0.1, 1.0, "diverged"), _res("uptac", 1.0, 1.0),
          _res("uptac", 0.1, 2.0, viol=(3, 0)),
          _res("uptac", 1.0, 2.0, "failed", reason="node 'plant' exited with status -9")]
    assert [r["category"] for r in rs] == ["diverged", "inside", "leaves", "failed"]
    table = sweep.grid_table(rs, "uptac", [0.1, 1.0], [1.0, 2.0]).splitlines()
    assert table[0].startswith("| J_r [kg·m²] ↓, α → | α = 1 | α = 2 |")
    assert "**diverged** at 0.84 s" in table[2] and "leaves: 3 viol." in table[2]
    assert "inside, max\\|e\\| 2.00e-05" in table[3]
    assert "failed (node 'plant' exited with status -9)" in table[3]
    detail = sweep.detail_table(rs, "a").splitlines()
    assert len(detail) == 2 + 4 and detail[2].count("|") == len(sweep.DETAIL_HEAD) + 1


def test_sweep_point_result_takes_the_task_analysis():
    pt = sweep.make_point("uptac", 1.0, 1.0, 1 / 9, 0.0)
    summary = {"metrics": {"funnel_violations_after_settling": [0, 0],
                           "funnel_exits_after_settling": [0, 2]},
               "analysis": {"limited_steps": [3, 4], "peak_abs_e": [1e-3, 2e-3]},
               TAG: {"status": "ok", "reason": "", "wall_time": 9.0, "ray_node": "n1"}}
    r = sweep.point_result(pt, summary)
    assert r["limited_steps"] == [3, 4] and r["ray_node"] == "n1" and r["category"] == "leaves"
    failed = sweep.point_result(pt, {TAG: {"status": "timeout", "reason": "no result"}})
    assert failed["category"] == "failed" and failed["reason"] == "no result"


def test_handover_scenario_table_has_rows_per_change_and_means():
    r = handover.transients(_synthetic_run(), 0.1, 1.0)
    res = {"without": r, "with": r}
    lines = handover.scenario_table(res).splitlines()
    assert len(lines) == 2 + 2 * 2 + 2 + 2
    assert lines[2].startswith("| 1 (cycle 0 → 1) | without | 2.000 | 6.00 → 5.00 |")
    assert "(100 %)" in handover.ratio_line(res)


def test_describe_median_iqr_worst():
    d = stats.describe([4.0, 1.0, 3.0, 2.0, None, float("nan")])
    assert d["n"] == 4 and d["missing"] == 2
    assert d["median"] == 2.5 and d["q1"] == 1.75 and d["q3"] == 3.25
    assert d["iqr"] == pytest.approx(1.5) and d["worst"] == 4.0
    assert stats.describe([1.0, 5.0], worst="min")["worst"] == 1.0
    empty = stats.describe([None])
    assert empty["n"] == 0 and empty["median"] is None and empty["missing"] == 1
    g = stats.by_group([{"law": "a", "x": 1.0}, {"law": "b", "x": 5.0}, {"law": "a", "x": 3.0}],
                       "law", ["x"])
    assert list(g) == ["a", "b"] and g["a"]["x"]["median"] == 2.0


def _mc_summary(status, e, viol, tau, limited, reason=""):
    return {"run_folder": "/r", TAG: {"status": status, "reason": reason, "wall_time": 5.0},
            "metrics": {"mean_abs_tracking_error_after_settling": e,
                        "funnel_violations_after_settling": viol,
                        "max_abs_motor_torque": tau},
            "analysis": {"limited_steps": limited}}


def test_montecarlo_rows_and_statistics_over_ok_runs():
    assert montecarlo.seeds_of(3, 5) == [5, 6, 7]
    with pytest.raises(ValueError):
        montecarlo.seeds_of(0)
    runs = [("uptac", 0, _mc_summary("ok", [1e-4, 2e-4], [0, 1], [20.0, 9.0], [3, 4])),
            ("uptac", 1, _mc_summary("ok", [3e-4, 1e-4], [2, 0], [18.0, 10.0], [0, 0])),
            ("uptac", 2, _mc_summary("ok", [2e-4, 3e-4], [0, 0], [19.0, 8.0], [1, 1])),
            ("tde_smc", 0, _mc_summary("diverged", None, None, None, None, "plant diverged")),
            ("tde_smc", 1, _mc_summary("ok", [5e-3, 1e-3], [40, 2], [20.0, 10.0], [90, 10]))]
    rows = [montecarlo.run_row(law, k, s) for law, k, s in runs]
    assert rows[0]["funnel_violations_after_Td"] == 1 and rows[0]["saturated_steps"] == 7
    assert rows[3]["mean_abs_e_after_Td_shoulder"] is None and rows[3]["reason"]
    st = montecarlo.statistics(rows)
    u = st["uptac"]["metrics"]
    assert u["mean_abs_e_after_Td_shoulder"]["median"] == pytest.approx(2e-4)
    assert u["mean_abs_e_after_Td_shoulder"]["worst"] == pytest.approx(3e-4)
    assert u["funnel_violations_after_Td"]["median"] == 1 and u["saturated_steps"]["worst"] == 7
    assert st["tde_smc"]["status_counts"] == {"ok": 1, "diverged": 1}
    assert st["tde_smc"]["metrics"]["max_abs_tau_m_elbow"]["n"] == 1  # the diverged run is out
    table = montecarlo.statistics_table(st).splitlines()
    assert len(table) == 2 + len(montecarlo.METRICS)
    assert table[0].count("median") == 2 and "UPTAC worst" in table[0]
    assert "ok: 1, diverged: 1" in montecarlo.outcome_table(st)


def test_montecarlo_box_plot_is_written(tmp_path):
    rows = [montecarlo.run_row("uptac", k, _mc_summary("ok", [1e-4 * (k + 1), 2e-4], [k, 0],
                                                       [20.0, 9.0], [k, 0])) for k in range(4)]
    p = montecarlo.plot_boxes(rows, ["uptac", "blf_smc"], tmp_path / "b.png", "t")
    assert p.stat().st_size > 10_000


def test_progress_line_counts_failures_and_eta():
    now = [100.0]
    out = io.StringIO()
    p = engine.Progress("sweep", 4, out, now=lambda: now[0])
    assert p.line() == "sweep: 0/4 done, 0 failed, 0 s, ETA ?"
    p.finished({TAG: {"status": "ok", "reused": True}}, "a")  # reused runs do not set the pace
    now[0] = 130.0
    p.finished({TAG: {"status": "ok"}}, "b")
    p.running = 2
    p.finished({TAG: {"status": "failed", "reason": "node 'plant' exited"}}, "c")
    assert p.line() == "sweep: 3/4 done (1 reused), 1 failed, 2 pending, 30 s, ETA 15 s"
    assert out.getvalue().splitlines()[-1].endswith("last: c failed (node 'plant' exited)")


def test_fmt_and_markdown_table():
    assert T.fmt(None) == "—" and T.fmt(0.0) == "0" and T.fmt(3) == "3"
    assert T.fmt(1.2345e-4) == "1.23e-04" and T.fmt(0.5) == "0.5"
    assert T.fmt([1e-5, 2.5]) == "1.00e-05, 2.5" and T.fmt(float("nan")) == "—"
    t = T.markdown_table(["a", "|e|"], [[1.5e-3, "x"], [None, [1, 2]]])
    assert T.markdown_table(["\\|e\\|"], []).splitlines()[0] == "| \\|e\\| |"  # not twice
    lines = t.splitlines()
    assert lines[0] == "| a | \\|e\\| |" and lines[1] == "|---|---|"
    assert lines[2] == "| 1.50e-03 | x |" and lines[3] == "| — | 1, 2 |"
    with pytest.raises(ValueError):
        T.markdown_table(["a"], [[1, 2]])
    assert T.point_name(law="uptac", Jr=0.25, alpha=1.0, off=5e-3) == "uptac_Jr0.25_alpha1_off0.005"
    assert T.duration_text(5) == "5 s" and T.duration_text(125) == "2m05s"
    assert T.duration_text(3720) == "1h02m" and T.duration_text(None) == "?"


def test_graph_slots_are_capped_by_cores_and_free_domain_ids():
    from ulpes_bringup.domains import try_reserve

    assert engine.graph_slots(cores=8, domains=range(10, 12)) == 2
    assert engine.graph_slots(cores=1, domains=range(10, 12)) == 1
    held = try_reserve(10)
    try:
        assert engine.graph_slots(cores=8, domains=range(10, 12)) == 1
    finally:
        held.release()
