"""Tests for ulpes_control.outer_loop: (3.2), (3.4), τ̄_a, cycle timing, hand-over, validation."""
import dataclasses
import math
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest

from ulpes_common.paramspec import ParameterError
from ulpes_control import outer_loop as ol
from ulpes_control import trajectory as traj

DT = 0.001
MSG_DIR = Path(__file__).resolve().parents[2] / "ulpes_msgs" / "msg"
K_MIN, K_MAX, Z1, Z2 = 3.0, 6.0, 1 / 13, 55.0


def _share_torques(share_percent):
    """Strap and muscle torque samples whose assistance share is ``share_percent``."""
    return (share_percent, share_percent), (100.0 - share_percent, 100.0 - share_percent)


def _run(ctrl, steps, start_step=0, share=None, patient=((0.0, 1.0), (0.0, 0.0))):
    """Run ``steps`` updates at t = k·Δ; return the list of (step, command)."""
    out = []
    for k in range(start_step, start_step + steps):
        if share is not None:
            ctrl.record_interaction(*_share_torques(share))
        out.append((k, ctrl.update(k * DT, *patient)))
    return out


# --- task performance function (3.2) ---------------------------------------------------------

def test_task_performance_bounded_and_monotone():
    taus = np.linspace(-1e3, 1e3, 4001)
    ks = [ol.task_performance(t, K_MIN, K_MAX, Z1, Z2) for t in taus]
    assert min(ks) >= K_MIN and max(ks) <= K_MAX
    assert all(b >= a for a, b in pairwise(ks))
    assert ks[0] == K_MIN and math.isclose(ks[-1], K_MAX)
    # Unclamped (3.2) would fall below k_min for τ̄_a < ζ2: tanh(0) = 0 gives exactly k_min.
    assert ol.task_performance(Z2, K_MIN, K_MAX, Z1, Z2) == pytest.approx(K_MIN)
    assert ol.task_performance(0.0, K_MIN, K_MAX, Z1, Z2) == K_MIN
    assert all(math.isfinite(ol.task_performance(t, K_MIN, K_MAX, Z1, Z2))
               for t in (1e300, -1e300))


def test_task_performance_reproduces_paper_durations_with_share():
    gamma = 1.25
    share = lambda km: 100 * gamma / (gamma + km)  # noqa: E731
    k_weak = ol.task_performance(share(0.1), K_MIN, K_MAX, Z1, Z2)
    k_strong = ol.task_performance(share(1.0), K_MIN, K_MAX, Z1, Z2)
    assert 5.9 < k_weak <= 6.0
    assert 3.05 < k_strong < 3.25  # paper: 3.14 s


# --- τ̄_a definitions -------------------------------------------------------------------------

def test_assistance_share_and_mean_torque_on_synthetic_torques():
    rng = np.random.default_rng(1)
    e = rng.normal(size=(500, 2))
    gamma, km = 1.25, 0.4
    tau_a, tau_p = gamma * e, km * e  # impedance-like: strap ∝ γ·error, muscle ∝ k_m·error
    acc = ol.InteractionAccumulator()
    for a, p in zip(tau_a, tau_p, strict=True):
        acc.add(a, p)
    assert ol.assistance_share(acc) == pytest.approx(100 * gamma / (gamma + km), rel=1e-12)
    assert ol.mean_torque(acc) == pytest.approx(np.mean(np.abs(tau_a)), rel=1e-12)


def test_definitions_with_no_or_zero_samples_and_nonfinite_rejected():
    acc = ol.InteractionAccumulator()
    assert ol.assistance_share(acc) == 0.0 and ol.mean_torque(acc) == 0.0
    acc.add((0.0, 0.0), (0.0, 0.0))
    assert ol.assistance_share(acc) == 0.0
    assert acc.add((math.nan, 0.0), (1.0, 1.0)) is False
    assert acc.add((1.0, 0.0), (math.inf, 1.0)) is False
    assert acc.rejected == 2 and acc.samples == 1


# --- cycles ----------------------------------------------------------------------------------

def test_first_cycle_is_k_max_and_lasts_exactly_6000_steps():
    ctrl = ol.OuterLoopController({})
    out = _run(ctrl, 6001, share=50.0)
    assert all(c.cycle == 0 and c.cycle_duration == K_MAX for _, c in out[:6000])
    assert all(c.cycle_report is None for _, c in out[:6000])
    k, last = out[6000]
    assert last.cycle == 1 and last.cycle_time == 0.0 and last.cycle_report is not None
    r = last.cycle_report
    assert (r.cycle, r.start_time, r.duration) == (0, 0.0, K_MAX)
    assert r.mean_assist == pytest.approx(50.0)
    assert r.next_duration == ol.task_performance(50.0, K_MIN, K_MAX, Z1, Z2)
    assert last.cycle_duration == r.next_duration


@pytest.mark.parametrize("share", [58.0, 61.3, 70.0, 97.0])
def test_cycle_has_round_kd_over_dt_updates(share):
    ctrl = ol.OuterLoopController({})
    k_d = ol.task_performance(share, K_MIN, K_MAX, Z1, Z2)
    out = _run(ctrl, 6000 + int(2 * K_MAX / DT) + 5, share=share)
    starts = [k for k, c in out if c.cycle_report is not None]
    assert starts[0] == 6000
    assert starts[1] - starts[0] == round(k_d / DT)
    assert starts[2] - starts[1] == round(k_d / DT)
    assert out[starts[1]][1].cycle_report.duration == pytest.approx(k_d, rel=1e-12)


def test_no_drift_over_many_cycles():
    # Steep ζ1: tanh saturates to exactly 1 at share 100 %, so k_d = k_max every cycle.
    ctrl = ol.OuterLoopController({"task.k_min": 0.5, "task.k_max": 1.0, "task.zeta1": 10.0})
    out = _run(ctrl, 20 * 1000 + 1, share=100.0)
    assert out[-1][1].cycle_report.next_duration == 1.0
    starts = [k for k, c in out if c.cycle_report is not None]
    assert starts == [1000 * (i + 1) for i in range(20)]
    # The desired endpoint restarts at the same point each cycle.
    for s in starts:
        np.testing.assert_allclose(out[s][1].endpoint_desired, out[0][1].endpoint_desired,
                                   atol=1e-15)


def test_sample_recorded_before_boundary_update_belongs_to_ending_cycle():
    ctrl = ol.OuterLoopController({"task.mean_assist_definition": "mean_torque"})
    for k in range(6000):
        ctrl.record_interaction((1.0, 1.0), (0.0, 0.0))
        ctrl.update(k * DT, (0.0, 1.0), (0.0, 0.0))
    ctrl.record_interaction((1001.0, 1001.0), (0.0, 0.0))  # the plant's step 5999
    r = ctrl.update(6.0, (0.0, 1.0), (0.0, 0.0)).cycle_report
    assert r.mean_assist == pytest.approx((6000 * 2 + 2002) / (2 * 6001))
    assert r.mean_assist_definition == "mean_torque"
    assert ctrl.interaction.samples == 0


def test_empty_cycle_keeps_duration():
    ctrl = ol.OuterLoopController({})
    out = _run(ctrl, 6001)
    r = out[-1][1].cycle_report
    assert r.mean_assist == 0.0 and r.next_duration == K_MAX


def test_reset_restarts_cycle_zero_at_new_time():
    ctrl = ol.OuterLoopController({})
    _run(ctrl, 6100, share=60.0)
    assert ctrl.cycle == 1
    ctrl.reset()
    c = ctrl.update(100.0, (0.0, 1.0), (0.0, 0.0))
    assert (c.cycle, c.cycle_duration, c.cycle_time) == (0, K_MAX, 0.0)


def test_update_rejects_bad_input():
    ctrl = ol.OuterLoopController({})
    ctrl.update(1.0, (0.0, 1.0), (0.0, 0.0))
    with pytest.raises(ValueError, match="backwards"):
        ctrl.update(0.5, (0.0, 1.0), (0.0, 0.0))
    with pytest.raises(ValueError, match="non-finite"):
        ctrl.update(1.1, (math.nan, 1.0), (0.0, 0.0))


# --- impedance (3.4) -------------------------------------------------------------------------

def test_assist_torque_hand_computed():
    ka, ba = (100.0, 50.0), (10.0, 4.0)
    ctrl = ol.OuterLoopController({"impedance.stiffness": ka, "impedance.damping": ba})
    gen = traj.TrajectoryGenerator(traj.make_path("circle", (0.35, 0.0), 0.15), 0.30, 0.28)
    d = gen.sample_cycle_time(0.0, 6.0)  # computed independently of the controller
    qp = (d.position[0] - 0.01, d.position[1] + 0.02)
    vp = (d.velocity[0] - 0.1, d.velocity[1] + 0.3)
    c = ctrl.update(0.0, qp, vp)
    np.testing.assert_allclose(c.position, d.position, atol=1e-15)
    expected = (100.0 * 0.01 + 10.0 * 0.1, 50.0 * -0.02 + 4.0 * -0.3)
    np.testing.assert_allclose(c.assist_torque, expected, rtol=1e-9)
    # On the path: no assistance.
    c2 = ctrl.update(0.0, d.position, d.velocity)
    np.testing.assert_allclose(c2.assist_torque, (0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(
        ol.impedance_assist_torque(d.position, d.velocity, qp, vp, ka, ba), expected, rtol=1e-9)


def test_default_impedance_is_1_25_times_patient():
    ctrl = ol.OuterLoopController({})
    assert ctrl.params["impedance.stiffness"] == pytest.approx((1.25 * 85, 1.25 * 85))
    assert ctrl.params["impedance.damping"] == pytest.approx((1.25 * 15.5, 1.25 * 15.5))


# --- hand-over -------------------------------------------------------------------------------

def _max_step_jump(out, field, around):
    vals = np.array([getattr(c, field) for _, c in out[around - 3:around + 3]])
    return np.max(np.abs(np.diff(vals, axis=0)))


@pytest.mark.parametrize("name", ["circle", "case3_curve"])
def test_handover_makes_cycle_change_smooth(name):
    base = {"trajectory.name": name}
    paper = _run(ol.OuterLoopController(base), 6010, share=50.0)  # k_d 6 → 3
    smooth = _run(ol.OuterLoopController({**base, "handover.enabled": True, "handover.time": 1.5}),
                  6010, share=50.0)
    assert paper[6000][1].cycle_report.next_duration == K_MIN
    assert smooth[6000][1].cycle_report.next_duration == K_MIN
    # Paper mode: θ̇_d doubles at once and θ̈_d jumps. Hand-over: the step-to-step change across
    # the boundary is no larger than just before it (same place on the path, same speed).
    for field in ("position", "velocity", "acceleration"):
        jump_paper = _max_step_jump(paper, field, 6000)
        jump_smooth = _max_step_jump(smooth, field, 6000)
        jump_before = _max_step_jump(smooth, field, 5990)
        assert jump_smooth <= 1.1 * jump_before + 1e-12, field
        if field != "position":
            assert jump_smooth < 0.01 * jump_paper, field


def test_handover_cycle_ends_when_phase_completes():
    th = 1.5
    ctrl = ol.OuterLoopController({"handover.enabled": True, "handover.time": th,
                                   "handover.blend": "cubic"})
    out = _run(ctrl, 6000 + 6000, share=50.0)
    starts = [k for k, c in out if c.cycle_report is not None]
    r0, r1 = 1 / K_MAX, 1 / K_MIN
    expected = th + (1 - th * (r0 + r1) / 2) / r1  # phase 1 gained: blend, then constant rate
    assert starts[0] == 6000
    assert abs((starts[1] - starts[0]) * DT - expected) <= DT
    # Each cycle starts (within a step) at the path's start point.
    np.testing.assert_allclose(out[starts[1]][1].endpoint_desired, out[0][1].endpoint_desired,
                               atol=0.15 * 2 * math.pi * r1 * DT)
    # Without a change of k_d, hand-over cycles are timed exactly like the paper's.
    ctrl2 = ol.OuterLoopController({"handover.enabled": True, "task.zeta1": 10.0})
    out2 = _run(ctrl2, 12001, share=100.0)
    assert [k for k, c in out2 if c.cycle_report is not None] == [6000, 12000]


# --- messages and validation -----------------------------------------------------------------

def _msg_fields(name):
    fields = []
    for line in (MSG_DIR / name).read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            fields.append(line.split()[1])
    return [f for f in fields if f != "header"]


def test_dataclass_fields_match_messages():
    assert [f.name for f in dataclasses.fields(ol.AssistCommand)] == \
        _msg_fields("AssistReference.msg") + ["cycle_report"]
    assert [f.name for f in dataclasses.fields(ol.CycleSummary)] == _msg_fields("CycleReport.msg")


@pytest.mark.parametrize("params, name", [
    ({"task.k_min": 6.0}, "task.k_min"),
    ({"task.k_min": 7.0, "task.k_max": 6.0}, "task.k_min"),
    ({"task.zeta1": 0.0}, "task.zeta1"),
    ({"task.zeta1": -1.0}, "task.zeta1"),
    ({"task.mean_assist_definition": "median"}, "task.mean_assist_definition"),
    ({"trajectory.name": "square"}, "trajectory.name"),
    ({"trajectory.radius": 0.4}, "trajectory.radius"),
    ({"trajectory.elbow_sign": 0}, "trajectory.elbow_sign"),
    ({"impedance.stiffness": (85.0,)}, "impedance.stiffness"),
    ({"impedance.damping": (-1.0, 1.0)}, "impedance.damping"),
    ({"handover.enabled": True, "handover.time": 3.5}, "handover.time"),
    ({"model.time_step": 0.0}, "model.time_step"),
    ({"no.such": 1.0}, "no.such"),
])
def test_parameter_validation_names_parameter(params, name):
    with pytest.raises(ParameterError) as err:
        ol.OuterLoopController(params)
    assert err.value.name == name
    assert f"'{name}'" in str(err.value)


def test_case3_parameters_accepted():
    ctrl = ol.OuterLoopController({"trajectory.name": "case3_curve", "task.zeta2": 60.0})
    c = ctrl.update(0.0, (0.0, 1.0), (0.0, 0.0))
    np.testing.assert_allclose(c.endpoint_desired, (0.35, 0.0), atol=1e-15)


def test_outputs_always_finite_over_a_run():
    for params in ({}, {"handover.enabled": True, "trajectory.name": "case3_curve"}):
        ctrl = ol.OuterLoopController(params)
        for _k, c in _run(ctrl, 9000, share=30.0, patient=((0.4, 1.2), (0.5, -0.5)))[::7]:
            for f in ("endpoint_desired", "position", "velocity", "acceleration", "assist_torque"):
                assert np.all(np.isfinite(getattr(c, f)))
