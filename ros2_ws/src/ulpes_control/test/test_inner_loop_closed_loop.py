"""Inner loop without ROS: TDE, saturation, auxiliary system, controller API, closed loop.

Closed loop: each law on a double integrator plus a smooth bounded disturbance,
theta'' = F(t) + tau/J with J = 1.2 (ULM gain alpha = 1, so 1/(alpha·J) is in (0, 2): TDE-stable),
integrated like the plant (semi-implicit Euler at 1 kHz), tracking a smooth reference produced by
the admittance filter from a moving "patient" and a smooth desired assist torque.
"""
import dataclasses
import math
from pathlib import Path

import pytest

from ulpes_common.paramspec import ParameterError
from ulpes_control.inner_loop import (
    INNER_LOOP_PARAMS,
    InnerLoopController,
    InnerLoopOutput,
    inner_loop_params,
)
from ulpes_control.tde import AuxiliarySystem, TimeDelayEstimator, saturate

H = 0.001
LIMITS = (20.0, 10.0)

# ---------------------------------------------------------------- components


def test_saturation():
    assert saturate(25.0, 20.0) == 20.0 and saturate(-25.0, 20.0) == -20.0
    assert saturate(3.5, 20.0) == 3.5 and saturate(-20.0, 20.0) == -20.0


def plant_accel(t, x, v, tau, j):
    """Lumped dynamics F(t, x, v) + tau/J of the TDE test plant."""
    return (2.0 * math.sin(3 * t) - 5.0 * x - 0.7 * v) + tau / (1.2 if j == 0 else 0.8)


def test_tde_equals_the_lumped_term_of_the_last_interval():
    alpha = 1.0
    tde = TimeDelayEstimator(alpha, H)
    x, v = [0.1, -0.2], [0.0, 0.3]
    applied = (0.0, 0.0)
    prev_x, prev_v = list(x), list(v)                       # the state one step back
    for k in range(200):
        t = k * H
        est = tde.update(t, v, applied)
        if k == 0:
            assert est == (0.0, 0.0)                        # no history yet
        else:
            # F_ulm = theta'' - alpha·tau over [t - H, t], from the previous state
            for j in range(2):
                f_true = (plant_accel(t - H, prev_x[j], prev_v[j], applied[j], j)
                          - alpha * applied[j])
                assert est[j] == pytest.approx(f_true, rel=1e-9, abs=1e-9)
        tau = (3.0 * math.sin(40 * t), -2.0 + k * 0.01)     # anything, even jumpy
        prev_x, prev_v = list(x), list(v)
        for j in range(2):                                  # semi-implicit Euler, like the plant
            v[j] += H * plant_accel(t, x[j], v[j], tau[j], j)
            x[j] += H * v[j]
        applied = tau


def test_tde_with_a_two_step_delay_uses_the_older_interval():
    tde = TimeDelayEstimator(1.0, 2 * H)
    velocities = [0.0, 0.01, 0.03, 0.06, 0.10]               # accelerations 10, 20, 30, 40
    torques = [0.0, 1.0, 2.0, 3.0, 4.0]                      # torque applied over each interval
    est = [tde.update(k * H, (v, -v), (tau, tau)) for k, (v, tau) in
           enumerate(zip(velocities, torques, strict=True))]
    assert est[0] == est[1] == (0.0, 0.0)
    assert est[2][0] == pytest.approx(10.0 - 1.0)           # interval [t - 2H, t - H]
    assert est[4][0] == pytest.approx(30.0 - 3.0)
    assert est[4][1] == pytest.approx(-30.0 - 3.0)
    assert tde.update(4 * H, (9.0, 9.0), (9.0, 9.0)) == est[4]  # repeated time: unchanged


def test_auxiliary_exact_exponential_for_constant_excess():
    aux = AuxiliarySystem((100.0, 50.0), LIMITS)
    for _ in range(30):                                      # Delta_tau = tau_m - tau_v = -5, +2
        aux.advance(H, (25.0, -12.0), (20.0, -10.0))
    t = 30 * H
    assert aux.state[0] == pytest.approx(-5.0 / 100 * (1 - math.exp(-100 * t)), rel=1e-12)
    assert aux.state[1] == pytest.approx(2.0 / 50 * (1 - math.exp(-50 * t)), rel=1e-12)


def test_auxiliary_unsaturated_law_decays_exactly():
    aux = AuxiliarySystem((100.0, 100.0), LIMITS)
    aux.state = (0.3, -0.2)
    aux.advance(H, (1.0, 1.0), (1.0, 1.0), lambda j, q, dv: 1.0 + 10.0 * q)
    assert aux.state == pytest.approx((0.3 * math.exp(-0.1), -0.2 * math.exp(-0.1)), rel=1e-12)


def test_auxiliary_stiff_saturated_loop_stays_stable():
    # tau_v(q) = K q - 50 with K = 1e5: explicit Euler would have K·dt = 100 (violently unstable).
    # While saturated at -20: q' = -20 - (K q - 50) - phi q -> q* = 30/(K + phi).
    stiff = 1e5
    aux = AuxiliarySystem((100.0, 100.0), LIMITS, substeps=10)
    tau_v = lambda j, q, dv: stiff * q - 50.0  # noqa: E731
    history = []
    for _ in range(20):
        aux.advance(H, (tau_v(0, aux.state[0], 0), tau_v(1, aux.state[1], 0)),
                    (-20.0, -10.0), tau_v)
        history.append(aux.state[0])
    assert all(math.isfinite(q) and q > 0 for q in history)
    assert history[-1] == pytest.approx(30.0 / (stiff + 100.0), rel=1e-6)


# ---------------------------------------------------------------- controller API


def test_output_fields_match_the_inner_loop_state_message():
    msg = Path(__file__).resolve().parents[2] / "ulpes_msgs" / "msg" / "InnerLoopState.msg"
    fields = set()
    for line in msg.read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            fields.add(line.split()[1])
    ours = {f.name for f in dataclasses.fields(InnerLoopOutput)}
    assert fields - {"header"} == ours - {"violation_count"}


def test_every_parameter_is_in_the_package_doc():
    doc = (Path(__file__).resolve().parents[1] / "doc" / "inner_loop.md").read_text()
    missing = [s.name for s in INNER_LOOP_PARAMS if f"| `{s.name}` |" not in doc]
    assert not missing, f"doc/inner_loop.md lacks {missing} (regenerate its parameter table)"


def test_parameter_table_contains_every_law_and_the_shared_settings():
    names = {s.name for s in INNER_LOOP_PARAMS}
    for n in ("law", "tde.alpha", "tde.delay", "model.torque_limit", "model.strap_stiffness",
              "model.strap_damping", "funnel.predefined_time", "shifting.time", "shifting.offset",
              "auxiliary.phi", "uptac.lambda0", "tde_smc.mu1", "blf_smc.beta2", "ipd.kp"):
        assert n in names
    assert len(names) == len(INNER_LOOP_PARAMS)             # no duplicates
    assert all(s.description and s.allowed() for s in inner_loop_params())
    law = next(s for s in INNER_LOOP_PARAMS if s.name == "law")
    assert {"uptac", "tde_smc", "blf_smc", "ipd"} <= set(law.choices)


@pytest.mark.parametrize("values,name", [
    ({"law": "pid"}, "law"),
    ({"tde.alpha": -1.0}, "tde.alpha"),
    ({"tde.delay": 0.0}, "tde.delay"),
    ({"model.torque_limit": [20.0]}, "model.torque_limit"),
    ({"model.strap_damping": [0.0, 20.0]}, "model.strap_damping"),
    ({"auxiliary.substeps": 0}, "auxiliary.substeps"),
    ({"uptac.p": 0.5}, "uptac.p"),
    ({"not_a_parameter": 1.0}, "not_a_parameter"),
])
def test_controller_rejects_bad_parameters_naming_them(values, name):
    with pytest.raises(ParameterError) as err:
        InnerLoopController(values)
    assert err.value.name == name


def step(ctrl, t, x, v, applied, tau_da=(0.0, 0.0)):
    return ctrl.update(t, x, v, applied, (0.0, 0.0), (0.0, 0.0), tau_da)


def test_repeated_time_returns_the_same_output_and_earlier_time_resets():
    ctrl = InnerLoopController({"law": "uptac"})
    step(ctrl, 0.0, (0.01, 0.0), (0.0, 0.0), (0.0, 0.0))
    out = step(ctrl, H, (0.01, 0.0), (0.0, 0.0), (20.0, 0.0))
    assert step(ctrl, H, (5.0, 5.0), (1.0, 1.0), (0.0, 0.0)) is out
    assert ctrl.auxiliary.state[0] != 0.0                   # saturated first step -> q moved
    again = step(ctrl, 0.0, (0.01, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert again.auxiliary == (0.0, 0.0) and again.violation_count == (0, 0)


def test_first_step_starts_at_rest_and_accepts_numpy_input():
    np = pytest.importorskip("numpy")
    ctrl = InnerLoopController({"law": "ipd"})
    out = ctrl.update(0.0, np.array([0.2, -0.1]), np.zeros(2), np.zeros(2),
                      np.array([0.2, -0.1]), np.zeros(2), np.array([1.0, 2.0]))
    assert out.reference_position == (0.2, -0.1)            # Delta_theta = 0 at rest
    assert out.lumped_estimate == (0.0, 0.0)                # F_hat = 0 on the first step
    assert out.shifting == 0.01                             # g_s(0) = c
    assert all(type(v) is float for v in out.torque_saturated)


def test_non_finite_measurements_are_replaced_and_never_reach_the_output():
    ctrl = InnerLoopController({"law": "uptac"})
    step(ctrl, 0.0, (0.01, 0.0), (0.0, 0.0), (0.0, 0.0))
    nan, inf = float("nan"), float("inf")
    for k in range(1, 5):
        out = ctrl.update(k * H, (nan, 0.0), (0.0, inf), (0.0, 0.0), (0.0, -inf), (0.0, 0.0),
                          (nan, 0.0))
        assert all_finite(out)
    assert ctrl.repaired_samples == 4 * 4
    out = step(ctrl, 5 * H, (0.01, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert all_finite(out) and ctrl.admittance.offset == (0.0, 0.0)


# ---------------------------------------------------------------- closed loop


def patient(t):
    w = 2 * math.pi / 3
    return ((0.3 * math.sin(w * t), 0.2 * math.cos(w * t)),
            (0.3 * w * math.cos(w * t), -0.2 * w * math.sin(w * t)))


def disturbance(t):
    return (3.0 * math.sin(2 * t) + 2.0 * math.cos(3.3 * t), -2.0 * math.sin(1.7 * t) + 1.5)


def closed_loop(law, duration=3.0, initial_error=(0.0, 0.0), extra=None, inertia=1.2):
    params = {"law": law}
    params.update(extra or {})
    ctrl = InnerLoopController(params)
    pos, vel = patient(0.0)
    x = [pos[0] + initial_error[0], pos[1] + initial_error[1]]
    v = list(vel)
    applied = (0.0, 0.0)
    log = []
    for k in range(int(round(duration / H)) + 1):
        t = k * H
        p, pv = patient(t)
        tau_da = (2.0 * math.sin(1.3 * t), math.cos(0.9 * t))
        out = ctrl.update(t, x, v, applied, p, pv, tau_da)
        log.append((t, out))
        f = disturbance(t)
        for j in range(2):
            v[j] += H * (f[j] + out.torque_saturated[j] / inertia)
            x[j] += H * v[j]
        applied = out.torque_saturated
    return log


def all_finite(out):
    values = (out.reference_position + out.reference_velocity + out.reference_acceleration
              + out.tracking_error + out.funnel_lower + out.funnel_upper + (out.shifting,)
              + out.auxiliary + out.lumped_estimate + out.adaptive_estimate
              + out.torque_unsaturated + out.torque_saturated)
    return all(math.isfinite(v) for v in values)


def mean_abs_error(log, start, end=math.inf):
    errs = [out.tracking_error for t, out in log if start < t <= end]
    return [sum(abs(e[j]) for e in errs) / len(errs) for j in range(2)]


def check_common(log):
    for t, out in log:
        assert all_finite(out), (t, out)
        assert all(abs(tau) <= lim for tau, lim in zip(out.torque_saturated, LIMITS, strict=True))


# Bounds on the mean |e| after T_d: TDE-based laws track to ~1e-5 rad here; BLF-SMC (no model
# compensation, switching term) to ~1e-4 rad. Both far below the final funnel (5e-4 rad).
BOUNDS = {"uptac": 3e-5, "tde_smc": 3e-5, "ipd": 3e-5, "blf_smc": 3e-4}


@pytest.mark.parametrize("law", ["uptac", "tde_smc", "blf_smc", "ipd"])
def test_every_law_converges_and_respects_the_limits(law):
    log = closed_loop(law)
    check_common(log)
    err = mean_abs_error(log, 0.5)
    assert max(err) < BOUNDS[law], err
    assert max(mean_abs_error(log, 2.5)) < BOUNDS[law]


def test_uptac_keeps_the_error_inside_the_funnel_after_the_predefined_time():
    log = closed_loop("uptac")
    saturated = 0
    for t, out in log:
        saturated += any(abs(out.torque_unsaturated[j]) > LIMITS[j] for j in range(2))
        if t >= 0.5:
            for j in range(2):
                assert -out.funnel_lower[j] < out.tracking_error[j] < out.funnel_upper[j], (t, j)
            assert out.funnel_violation == (False, False)
    assert log[-1][1].violation_count == (0, 0)


def test_uptac_with_general_exponents_converges():
    log = closed_loop("uptac", extra={"uptac.p": 2.0, "uptac.sigma": 1.5, "uptac.r1": 1.2})
    check_common(log)
    assert max(mean_abs_error(log, 1.0)) < 1e-4
    for t, out in log:
        if t >= 0.5:
            assert all(-lo < e < up for e, lo, up in
                       zip(out.tracking_error, out.funnel_lower, out.funnel_upper, strict=True))


@pytest.mark.parametrize("law", ["uptac", "tde_smc", "blf_smc", "ipd"])
def test_initial_error_far_outside_the_funnel_recovers(law):
    # 0.05 rad is 14x the initial funnel width: saturation, funnel violations, then convergence
    log = closed_loop(law, duration=3.0, initial_error=(0.05, -0.05))
    check_common(log)
    assert log[-1][1].violation_count != (0, 0)
    # back inside the final funnel with a margin; UPTAC keeps a small offset from the
    # zeta_hat wound up during the transient ((3.47) as printed, see the next test)
    assert max(mean_abs_error(log, 2.0)) < max(BOUNDS[law], 1e-4)


def test_uptac_adaptive_leakage_removes_the_wind_up_offset():
    printed = closed_loop("uptac", initial_error=(0.05, -0.05))
    leaky = closed_loop("uptac", initial_error=(0.05, -0.05),
                        extra={"uptac.adaptive_leakage": 1.0})
    wound = printed[-1][1].adaptive_estimate
    assert min(abs(z) for z in wound) > 1.0                  # (3.47) as printed winds up ...
    assert max(abs(z) for z in leaky[-1][1].adaptive_estimate) < 0.5 * min(abs(z) for z in wound)
    assert max(mean_abs_error(leaky, 2.0)) < 0.5 * max(mean_abs_error(printed, 2.0))


@pytest.mark.parametrize("law", ["uptac", "tde_smc", "blf_smc", "ipd"])
def test_huge_initial_error_never_gives_nan(law):
    log = closed_loop(law, duration=1.0, initial_error=(0.3, -0.3))
    check_common(log)
    assert any(out.funnel_violation != (False, False) for _, out in log)
