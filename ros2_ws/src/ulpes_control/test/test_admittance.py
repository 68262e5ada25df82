"""Admittance (3.5)-(3.6): theta_r = theta_p + Delta_theta, (B_s s + K_s)·Delta_theta = tau_da."""
import math

import pytest

from ulpes_common.paramspec import ParameterError, validate
from ulpes_control.admittance import ADMITTANCE_PARAMS, AdmittanceFilter

H = 1e-3


def run(filt, torque, steps, patient=lambda t: ((0.0, 0.0), (0.0, 0.0))):
    out = []
    for k in range(steps + 1):
        t = k * H
        pos, vel = patient(t)
        out.append((t, filt.update(pos, vel, torque(t), H), filt.offset))
    return out


def test_starts_at_rest():
    f = AdmittanceFilter((200.0, 200.0), (20.0, 20.0))
    pos, vel, acc = f.update((0.3, -0.2), (0.1, 0.0), (2.0, -1.0), H)
    assert f.offset == (0.0, 0.0)
    assert pos == (0.3, -0.2)                     # theta_r = theta_p
    assert vel == pytest.approx((0.1 + 2.0 / 20.0, 0.0 - 1.0 / 20.0))  # Delta_theta' = tau/B
    assert acc == pytest.approx((-200.0 * 2.0 / 400.0, 200.0 * 1.0 / 400.0))


def test_step_response_steady_state_and_time_constant():
    k, b = (200.0, 100.0), (20.0, 50.0)           # time constants 0.1 s and 0.5 s
    tau = (2.0, -1.5)
    f = AdmittanceFilter(k, b)
    hist = run(f, lambda t: tau, 8000)            # 16 time constants of the slower joint
    for j in range(2):
        tc = b[j] / k[j]
        final = tau[j] / k[j]
        step_tc = round(tc / H)
        # one time constant: 1 - 1/e of the final value (exact discretisation of a step)
        assert hist[step_tc][2][j] == pytest.approx(final * (1 - math.exp(-1)), rel=1e-9)
        assert hist[-1][2][j] == pytest.approx(final, rel=1e-6)
        # velocity is the filter ODE: (tau/B)·e^{-t/T}
        t, (pos, vel, acc), _ = hist[step_tc]
        assert vel[j] == pytest.approx(tau[j] / b[j] * math.exp(-1), rel=1e-9)
        assert acc[j] == pytest.approx(-tau[j] / b[j] / tc * math.exp(-1), rel=1e-9)


def test_ramp_input_is_integrated_exactly():
    k, b, rate = 200.0, 20.0, 3.0                  # tau_da = rate·t
    tc = b / k
    f = AdmittanceFilter((k, k), (b, b))
    hist = run(f, lambda t: (rate * t, -rate * t), 300)
    for t, (_pos, vel, acc), offset in hist[1:]:
        exact = rate / k * (t - tc * (1 - math.exp(-t / tc)))
        exact_rate = rate / k * (1 - math.exp(-t / tc))
        exact_acc = rate / k * math.exp(-t / tc) / tc
        assert offset[0] == pytest.approx(exact, rel=1e-9, abs=1e-15)
        assert offset[1] == pytest.approx(-exact, rel=1e-9, abs=1e-15)
        assert vel[0] == pytest.approx(exact_rate, rel=1e-9)
        assert acc[0] == pytest.approx(exact_acc, rel=1e-9)


def test_sinusoid_matches_frequency_response():
    k, b, w = 200.0, 20.0, 2 * math.pi * 2.0
    f = AdmittanceFilter((k, k), (b, b))
    hist = run(f, lambda t: (math.sin(w * t), 0.0), 3000)
    gain, phase = 1 / math.hypot(k, b * w), -math.atan2(b * w, k)
    for t, _, offset in hist[-500:]:               # transients (tau = 0.1 s) long gone
        # first-order hold: error O((w·h)^2)
        assert offset[0] == pytest.approx(gain * math.sin(w * t + phase), abs=1e-4 * gain)
        assert offset[1] == 0.0


def test_reference_adds_patient_motion():
    # theta_p with constant acceleration 0.8, 0: theta_r'' = theta_p'' from the velocity difference
    f = AdmittanceFilter((200.0, 200.0), (20.0, 20.0))

    def patient(t):
        return (0.4 * t * t, 0.1), (0.8 * t, 0.0)

    hist = run(f, lambda t: (0.0, 0.0), 50, patient)
    for t, (pos, vel, acc), offset in hist[1:]:
        assert offset == (0.0, 0.0)
        assert pos == pytest.approx((0.4 * t * t, 0.1))
        assert vel == pytest.approx((0.8 * t, 0.0))
        assert acc == pytest.approx((0.8, 0.0), rel=1e-9)


def test_reset_returns_to_rest():
    f = AdmittanceFilter((200.0, 200.0), (20.0, 20.0))
    run(f, lambda t: (1.0, 1.0), 100)
    assert f.offset[0] > 0
    f.reset()
    f.update((0.0, 0.0), (0.0, 0.0), (1.0, 1.0), H)
    assert f.offset == (0.0, 0.0)


@pytest.mark.parametrize("name,value", [("model.strap_stiffness", [0.0, 200.0]),
                                        ("model.strap_damping", [20.0, -1.0]),
                                        ("model.strap_damping", [20.0])])
def test_bad_strap_parameters_raise_naming_them(name, value):
    with pytest.raises(ParameterError) as err:
        validate(ADMITTANCE_PARAMS, {name: value})
    assert err.value.name == name


def test_defaults_from_parameters_md():
    values = validate(ADMITTANCE_PARAMS)
    assert values["model.strap_stiffness"] == (200.0, 200.0)
    assert values["model.strap_damping"] == (20.0, 20.0)
