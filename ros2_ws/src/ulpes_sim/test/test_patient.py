"""Patient muscle model (3.3), k_m(t) schedule and tremor."""
import math

import pytest

from ulpes_common.paramspec import ParameterError
from ulpes_sim.patient import (
    CASE1_CAPABILITY_KNOTS,
    CASE1_CAPABILITY_TIMES,
    CASE1_CAPABILITY_VALUES,
    CapabilitySchedule,
    Tremor,
    muscle_torque,
)


def paper_case1_km(t):
    """Sect. 4.1 as printed."""
    if t <= 6:
        return 0.1
    if t <= 24:
        return 0.1 + 0.05 * (t - 6)
    return 1.0


@pytest.mark.parametrize("t", [0.0, 3.0, 6.0, 6.001, 10.0, 15.5, 23.999, 24.0, 30.0, 1e4])
def test_case1_schedule_matches_the_paper(t):
    km = CapabilitySchedule(CASE1_CAPABILITY_TIMES, CASE1_CAPABILITY_VALUES)
    assert km(t) == pytest.approx(paper_case1_km(t), abs=1e-12)


def test_schedule_is_constant_outside_knots_and_linear_between():
    km = CapabilitySchedule((1.0, 3.0), (0.2, 0.6))
    assert km(-5.0) == 0.2 and km(0.0) == 0.2 and km(100.0) == 0.6
    assert km(2.0) == pytest.approx(0.4)
    assert km(1.5) == pytest.approx(0.3)
    assert CapabilitySchedule((0.0,), (0.7,))(12.0) == 0.7
    assert km.knots == ((1.0, 0.2), (3.0, 0.6))
    assert CASE1_CAPABILITY_KNOTS == ((0.0, 0.1), (6.0, 0.1), (24.0, 1.0))


@pytest.mark.parametrize("times, values, bad", [
    ((0.0, 6.0, 6.0), (0.1, 0.2, 0.3), "patient.capability_times"),   # not increasing
    ((0.0, 6.0, 3.0), (0.1, 0.2, 0.3), "patient.capability_times"),
    ((), (), "patient.capability_times"),                              # no knot
    ((0.0, 6.0), (0.1,), "patient.capability_values"),                 # length mismatch
    ((0.0, 6.0), (0.0, 0.5), "patient.capability_values"),             # k_m must be > 0
    ((0.0, 6.0), (0.5, 1.2), "patient.capability_values"),             # and ≤ 1
])
def test_schedule_validation_names_the_parameter(times, values, bad):
    with pytest.raises(ParameterError) as err:
        CapabilitySchedule(times, values)
    assert err.value.name == bad
    assert bad in str(err.value)


def test_muscle_torque_is_eq_3_3():
    kp, bp = (85.0, 60.0), (15.5, 10.0)
    qd, dqd, q, dq = (0.5, 1.0), (0.2, -0.3), (0.4, 1.3), (0.0, 0.1)
    tau = muscle_torque(0.3, kp, bp, qd, dqd, q, dq)
    assert tau[0] == pytest.approx(0.3 * (85.0 * 0.1 + 15.5 * 0.2))
    assert tau[1] == pytest.approx(0.3 * (60.0 * -0.3 + 10.0 * -0.4))
    # Linear in k_m, zero on the desired trajectory, restoring (pulls towards θ_d).
    tau1 = muscle_torque(1.0, kp, bp, qd, dqd, q, dq)
    assert tau1 == pytest.approx((tau[0] / 0.3, tau[1] / 0.3))
    assert muscle_torque(1.0, kp, bp, q, dq, q, dq) == (0.0, 0.0)
    assert muscle_torque(1.0, kp, (0.0, 0.0), (1.0, 1.0), (0, 0), (0.0, 2.0), (0, 0)) == \
        (85.0, -60.0)


def test_case3_tremor_is_0_075_sin_8_pi_t():
    tremor = Tremor((0.075, 0.075), 4.0)
    for t in (0.0, 0.01, 1 / 16, 0.1, 0.37, 2.0):
        expected = 0.075 * math.sin(8 * math.pi * t)
        assert tremor(t) == pytest.approx((expected, expected), abs=1e-15)
    assert tremor(1 / 16)[0] == pytest.approx(0.075)  # a peak


def test_tremor_off_and_per_joint():
    assert Tremor()(0.3) == (0.0, 0.0)
    t = Tremor((0.1, 0.0), 2.0, math.pi / 2)
    assert t(0.0) == pytest.approx((0.1, 0.0))
    assert t(0.25) == pytest.approx((-0.1, 0.0))


def test_piece_gives_the_same_floats_as_the_schedule_inside_it():
    """The plant evaluates k_m on its substeps from ``piece``: bit for bit __call__'s values."""
    s = CapabilitySchedule(CASE1_CAPABILITY_TIMES, CASE1_CAPABILITY_VALUES)
    assert s.piece(-1.0)[:2] == (-math.inf, 0.0) and s.piece(30.0)[:2] == (24.0, math.inf)
    assert s.piece(6.0)[:2] == (6.0, 24.0) and s.piece(5.99999)[:2] == (0.0, 6.0)
    for k in range(-10, 120000, 7):
        t = k * 0.00025
        start, end, value, slope, knot = s.piece(t)
        assert start <= t < end
        assert value + slope * (t - knot) == s(t)
        assert value + slope * (end - 1e-9 - knot) == s(end - 1e-9) or end == math.inf
