"""The J_r and loop-delay studies' pure parts: value lists, rows, per-point statistics, the
measured edge and thresholds, the Case-3 verdict, the TDE margin over a path (no ROS, no runs)."""
from pathlib import Path

import pytest

from ulpes_experiments import delay_study, grid, jr_study, names
from ulpes_experiments import metrics as M
from ulpes_experiments.runner import TAG


def test_parse_values():
    assert grid.parse_values("0.3, 0.4,1") == [0.3, 0.4, 1.0]
    assert grid.parse_values("0,1,2", int) == [0, 1, 2]
    for bad in ("", "1,1"):
        with pytest.raises(ValueError):
            grid.parse_values(bad)
    assert grid.parse_laws("uptac, tde_smc,") == ["uptac", "tde_smc"]


def test_jobs_set_the_parameter_of_their_point():
    base = {"plant": {"ros__parameters": {}}}
    jobs = jr_study.build_jobs(base, [0.5, 1.0], ["uptac", "blf_smc"], [0, 1], 2.0,
                               Path("/tmp/x"))
    assert len(jobs) == 8 and len({j.spec.key() for j in jobs}) == 8
    node, par = names.PARAMETERS["exo_armature"]
    assert jobs[0].spec.overrides[node][par] == [0.5, 0.5]
    assert jobs[-1].spec.overrides[node][par] == [1.0, 1.0] and jobs[-1].spec.law == "blf_smc"
    assert str(jobs[5].run_dir).endswith("Jr1/uptac/seed1")
    djobs = delay_study.build_jobs(base, [0, 5], ["ipd"], [0], 2.0,
                                   Path("/tmp/y"))
    assert names.PARAMETERS["command_delay"] == ("plant", "command.delay_steps")
    assert [j.spec.overrides["plant"]["command.delay_steps"] for j in djobs] == [0, 5]


def _summary(status="ok", e=(1e-5, 2e-5), viol=(0, 0), tau=(5.0, 9.0), sat=(0, 0),
             share=(0.0, 0.0), vbc=(0, 0), kd=(6.0, 4.0), t=40.0):
    return {TAG: {"status": status, "reason": "", "wall_time": 1.0},
            "run_folder": "/r", "metrics": {
                "duration": t, "mean_abs_tracking_error_after_settling": list(e),
                "funnel_violations_after_settling": list(viol),
                "max_abs_motor_torque": list(tau), "torque_limit": [20.0, 10.0],
                "cycle_durations": list(kd)},
            "analysis": {"limited_steps": list(sat), "limited_steps_after_Td": list(sat),
                         "limited_share_after_Td": list(share),
                         "violations_by_cycle": list(vbc), "cycle_duration_by_cycle": list(kd)}}


def test_run_row_and_point_stats():
    rows = [grid.run_row(_summary(e=(1e-5, 1e-4), viol=(1, 2), sat=(3, 4)), J_r=1.0,
                         law="uptac", seed=0),
            grid.run_row(_summary(e=(3e-5, 3e-4), viol=(0, 0), sat=(5, 6), kd=(6.0,)),
                         J_r=1.0, law="uptac", seed=1),
            grid.run_row(_summary(status="failed"), J_r=1.0, law="uptac", seed=2)]
    assert rows[0]["violations_total"] == 3 and rows[0]["saturated_total"] == 7
    [p] = grid.point_stats(rows, "J_r")
    assert p["runs"] == 3 and p["status_counts"] == {"ok": 2, "failed": 1}
    m = p["metrics"]
    assert m["violations_total"] == {"n": 2, "median": 1.5, "min": 0.0, "max": 3.0}
    assert m["mean_abs_e_after_Td[1]"]["median"] == pytest.approx(2e-4)
    assert m["saturated_steps[0]"]["max"] == 5
    assert grid.cycle_text(p["cycle_durations"]) == "6.00, 4.00 s"
    assert grid.cycle_text([]) == "—"


def test_violations_by_cycle_counts_after_Td_only():
    t = [0.0, 0.1, 0.6, 0.7, 0.8, 0.9]
    viol = [[1, 1], [1, 0], [1, 0], [0, 0], [1, 1], [0, 1]]
    cyc = [0, 0, 0, 1, 1, 1]
    kd = [6.0, 6.0, 6.0, 5.5, 5.5, 5.5]
    res = grid.violations_by_cycle(t, viol, cyc, kd, 0.5)
    assert res == {"violations_by_cycle": [1, 3], "cycle_duration_by_cycle": [6.0, 5.5]}


def _jr_rows(spec):
    """spec: {(J_r, law): [(violations, slow violations, e, share), ...] per seed}."""
    rows = []
    for (jr, law), seeds in spec.items():
        for k, (v, slow, e, share) in enumerate(seeds):
            s = _summary(e=(e, e), viol=(v, 0), share=(0.0, share), vbc=(slow, v - slow),
                         kd=(6.0, 3.0))
            rows.append(grid.run_row(s, J_r=jr, law=law, seed=k))
    return rows


def test_edge_is_the_smallest_jr_from_which_on_a_law_stays_inside():
    rows = _jr_rows({(0.3, "tde_smc"): [(50, 50, 1e-3, 0.0)],
                     (0.5, "tde_smc"): [(20, 0, 1e-4, 0.0), (0, 0, 1e-5, 0.0)],
                     (1.0, "tde_smc"): [(10, 0, 1e-5, 0.0)],
                     (1.5, "tde_smc"): [(0, 0, 1e-5, 0.0)]})
    jrs = [0.3, 0.5, 1.0, 1.5]
    assert jr_study.edge(rows, "tde_smc", jrs, slow_kd=5.0) == 0.5
    assert jr_study.edge(rows, "tde_smc", jrs) == 1.5
    assert jr_study.edge(rows, "uptac", jrs) is None
    assert jr_study.slow_violations(rows[0]) == 50 and jr_study.slow_violations(rows[1]) == 0


def test_verdict_needs_inside_limits_and_better_than_both():
    jrs = [0.5, 1.0, 1.5]
    rows = _jr_rows({
        (0.5, "uptac"): [(0, 0, 1e-6, 0.0)], (0.5, "tde_smc"): [(0, 0, 1e-5, 0.0)],
        (0.5, "blf_smc"): [(9, 9, 1e-4, 0.0)],               # holds
        (1.0, "uptac"): [(0, 0, 1e-6, 0.2)], (1.0, "tde_smc"): [(0, 0, 1e-5, 0.0)],
        (1.0, "blf_smc"): [(9, 9, 1e-4, 0.0)],               # sits at the elbow limit
        (1.5, "uptac"): [(0, 0, 2e-5, 0.0)], (1.5, "tde_smc"): [(0, 0, 1e-5, 0.0)],
        (1.5, "blf_smc"): [(9, 9, 1e-4, 0.0)]})              # worse than TDE-SMC
    points = grid.point_stats(rows, "J_r")
    v = jr_study.verdict(rows, points, jrs)
    assert v["holds_at"] == [0.5]
    c = {x["J_r"]: x for x in v["claims"]}
    assert c[1.0]["inside"] and not c[1.0]["within_limits"] and c[1.0]["better"]
    assert c[1.5]["inside"] and c[1.5]["within_limits"] and not c[1.5]["better"]
    assert any("TDE-SMC" in w for w in c[1.5]["why"])
    table = jr_study.verdict_table(v)
    assert table.count("**yes**") == 1
    # a violation in any seed fails "inside"
    rows2 = _jr_rows({(0.5, "uptac"): [(0, 0, 1e-6, 0.0), (1, 0, 1e-6, 0.0)],
                      (0.5, "tde_smc"): [(0, 0, 1e-5, 0.0)],
                      (0.5, "blf_smc"): [(9, 9, 1e-4, 0.0)]})
    assert jr_study.verdict(rows2, grid.point_stats(rows2, "J_r"), [0.5])["holds_at"] == []


def test_within_limits():
    row = grid.run_row(_summary(tau=(20.0, 10.0), share=(0.0, 0.005)), J_r=1, law="uptac",
                       seed=0)
    assert jr_study.within_limits(row)
    assert not jr_study.within_limits(dict(row, saturated_share_after_Td=[0.0, 0.02]))
    assert not jr_study.within_limits(dict(row, max_abs_tau_m=[20.5, 1.0]))
    assert not jr_study.within_limits(dict(row, saturated_share_after_Td=None))


def _delay_rows(spec):
    rows = []
    for (d, law), (status, v, share) in spec.items():
        rows.append(grid.run_row(_summary(status=status, viol=(v, 0), share=(share, 0.0)),
                                 delay_steps=d, law=law, seed=0))
    return rows


def test_delay_thresholds():
    rows = _delay_rows({(0, "uptac"): ("ok", 0, 0.0), (1, "uptac"): ("ok", 4, 0.0),
                        (2, "uptac"): ("ok", 90, 0.5), (5, "uptac"): ("diverged", 900, 0.9),
                        (0, "ipd"): ("ok", 0, 0.0), (1, "ipd"): ("ok", 0, 0.0),
                        (2, "ipd"): ("ok", 0, 0.0), (5, "ipd"): ("ok", 3, 0.0)})
    th = delay_study.thresholds(rows, ["uptac", "ipd"])
    assert th["uptac"] == {"leaves_funnels": 1, "fails": 2, "diverges": 5}
    assert th["ipd"] == {"leaves_funnels": 5, "fails": None, "diverges": None}
    assert [delay_study.outcome(r) for r in rows[:4]] == [
        "inside", "leaves the funnels", "on its limits", "**diverged** at 40 s"]
    assert "none on the grid" in delay_study.threshold_table(th, 1e-3)
    assert "d = 2 (2 ms)" in delay_study.threshold_table(th, 1e-3)
    assert delay_study.violation_series(rows, "uptac", [0, 1, 2, 5, 10]) == [0, 4, 90, 900, None]
    table = delay_study.threshold_table(th, 1e-3, rows, [0, 1, 2, 5, 10])
    assert "0 → 4 → 90 → 900 → —" in table


def test_tde_margin_over_a_path_and_the_mass_spread():
    circle = M.tde_margin(1.0, 1.0)
    assert circle == pytest.approx(M.tde_margin(1.0, 1.0, path="circle"))
    eight = M.tde_margin(1.0, 1.0, path="case3_curve")
    assert eight != circle and 0.3 < eight < 1.0
    lo, hi = M.tde_margin_range(0.5, 1.0, 0.2, path="case3_curve")
    nominal = M.tde_margin(0.5, 1.0, path="case3_curve")
    assert lo < nominal < hi  # lighter links: larger eig(M_e⁻¹)
    assert M.tde_margin(0.5, 1.0, path="case3_curve", mass_factors=(0.9, 0.9)) == pytest.approx(hi)
    m = jr_study.margins([0.5, 1.0], 1.0, 0.2)
    assert m[0.5]["nominal"] == pytest.approx(nominal) and m[0.5]["max"] == pytest.approx(hi)


def test_where_text():
    assert grid.where_text(False, 2, 0) == "Ray tasks on 2 Ray nodes"
    assert grid.where_text(True, 1, 3) == ("one run at a time on 1 Ray node; 3 runs reused from "
                                           "an identical earlier run")
    assert grid.where_text(False, 0, 15) == ("no new run: 15 runs reused from an identical "
                                             "earlier run")
