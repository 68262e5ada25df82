"""Funnels (3.11)-(3.12) (corrected, docs/errata.md#e1), Assumption 3.3 bounds, shifting (3.14)."""
import math

import numpy as np
import pytest

from ulpes_common.paramspec import ParameterError, validate
from ulpes_control.funnels import (
    FUNNEL_PARAMS,
    SHIFTING_PARAMS,
    PerformanceFunnel,
    ShiftingFunction,
    barrier_argument,
    check_funnel_params,
    funnel_rate,
    funnel_value,
    sec_squared,
    shifting_rate,
    shifting_value,
)

TD = 0.5
# Case 1, lower funnel: excess (2e-3, 3e-3), final (7.5e-4, 5e-4)
LOWER = PerformanceFunnel((2e-3, 3e-3), (7.5e-4, 5e-4), TD)


def test_funnel_at_start_is_excess_plus_final_width():
    np.testing.assert_allclose(LOWER.value(0.0), [2e-3 + 7.5e-4, 3e-3 + 5e-4], rtol=1e-15)


def test_funnel_at_half_predefined_time():
    # w = 1 - t/T_d = 1/2, e^{1 - 1/w} = e^{-1}
    expected = [2e-3 * 0.5 / math.e + 7.5e-4, 3e-3 * 0.5 / math.e + 5e-4]
    np.testing.assert_allclose(LOWER.value(TD / 2), expected, rtol=1e-14)


@pytest.mark.parametrize("t", [TD, TD + 1e-9, 0.7, 100.0])
def test_funnel_at_and_after_predefined_time_is_final_width(t):
    np.testing.assert_array_equal(LOWER.value(t), [7.5e-4, 5e-4])
    np.testing.assert_array_equal(LOWER.rate(t), [0.0, 0.0])


@pytest.mark.parametrize("dt_before", [1e-3, 1e-6, 1e-12, 1e-300, 5e-324])
def test_funnel_just_before_predefined_time_is_finite_and_continuous(dt_before):
    t = TD - dt_before
    v, r = LOWER.value(t), LOWER.rate(t)
    assert np.all(np.isfinite(v)) and np.all(np.isfinite(r))
    np.testing.assert_allclose(v, [7.5e-4, 5e-4], rtol=1e-6)
    assert np.all(np.abs(r) < 1e-3)
    assert math.isfinite(funnel_rate(t, 2e-3, TD))
    assert funnel_value(t, 2e-3, 7.5e-4, TD) >= 7.5e-4


def test_funnel_decreases_monotonically_to_its_lower_bound():
    ts = np.linspace(0.0, 0.6, 6001)
    values = np.array([LOWER.value(t) for t in ts])
    assert np.all(np.diff(values, axis=0) <= 0.0)
    assert np.all(values >= LOWER.lower_bound)          # mu_m = mu_inf
    np.testing.assert_array_equal(LOWER.lower_bound, [7.5e-4, 5e-4])


@pytest.mark.parametrize("t", [0.001, 0.05, 0.2, 0.37, 0.45, 0.49])
def test_funnel_rate_matches_central_difference(t):
    h = 1e-6
    fd = (LOWER.value(t + h) - LOWER.value(t - h)) / (2 * h)
    np.testing.assert_allclose(LOWER.rate(t), fd, rtol=1e-6, atol=1e-12)


def test_rate_bound_is_the_maximum_of_the_rate():
    ts = np.linspace(0.0, TD, 200001)
    max_rate = np.max(np.abs([[funnel_rate(t, m0, TD) for m0 in (2e-3, 3e-3)] for t in ts]),
                      axis=0)
    np.testing.assert_allclose(LOWER.rate_bound, max_rate, rtol=1e-12)   # attained at t = 0
    np.testing.assert_allclose(LOWER.rate_bound, [2 * 2e-3 / TD, 2 * 3e-3 / TD], rtol=1e-15)


def test_funnel_is_per_joint_and_held_before_zero():
    f = PerformanceFunnel((1e-3, 4e-3), (1e-4, 2e-4), 1.0)
    v = f.value(0.3)
    assert v.shape == (2,) and v[0] != v[1]
    np.testing.assert_array_equal(f.value(-1.0), f.value(0.0))
    np.testing.assert_array_equal(f.rate(-1.0), [0.0, 0.0])


def test_shifting_endpoints_rate_and_continuity():
    ts_, c = 0.5, 0.01
    g = ShiftingFunction(ts_, c)
    assert g.value(0.0) == c
    assert g.rate(0.0) == pytest.approx(1 / ts_)
    assert g.value((1 - c) * ts_) == 1.0
    assert g.value(ts_) == 1.0 and g.value(10.0) == 1.0
    assert g.rate(ts_) == 0.0 and g.rate(10.0) == 0.0
    assert g.value(0.2) == pytest.approx(0.2 / ts_ + c, rel=1e-15)
    # continuous: no step larger than the ramp slope allows (the printed (3.14) jumps by c at T_s)
    ts = np.linspace(-0.1, 1.0, 110001)
    values = np.array([g.value(t) for t in ts])
    assert np.max(np.abs(np.diff(values))) <= (ts[1] - ts[0]) / ts_ + 1e-12
    assert np.all(values >= c) and np.all(values <= 1.0)
    # scalar helpers agree with the class
    for t in (0.0, 0.1, 0.49, 0.5, 0.7):
        assert shifting_value(t, ts_, c) == g.value(t)
        assert shifting_rate(t, ts_, c) == g.rate(t)


def test_shifting_rate_matches_finite_difference_on_the_ramp():
    g = ShiftingFunction(0.5, 0.01)
    h = 1e-7
    for t in (0.01, 0.2, 0.4):
        assert g.rate(t) == pytest.approx((g.value(t + h) - g.value(t - h)) / (2 * h), rel=1e-6)


def test_barrier_argument_inside_and_clipped():
    x, clipped = barrier_argument(-3e-4, 6e-4, 1e-3, 2.0, 0.995)
    assert x == pytest.approx(0.25) and not clipped            # lower side for e <= 0
    x, clipped = barrier_argument(5e-4, 6e-4, 1e-3, 2.0, 0.995)
    assert x == pytest.approx(0.25) and not clipped            # upper side for e > 0
    for e in (1e-3, 2e-3, 1.0, 1e300):
        x, clipped = barrier_argument(e, 6e-4, 1e-3, 2.0, 0.995)
        assert x == 0.995 and clipped
        assert math.isfinite(sec_squared(x)) and sec_squared(x) > 1e4
    assert sec_squared(0.0) == 1.0


def _funnel_values(**overrides):
    return validate(FUNNEL_PARAMS + SHIFTING_PARAMS, overrides)


def test_funnel_defaults_pass_the_cross_checks():
    check_funnel_params(_funnel_values())


@pytest.mark.parametrize("name,value", [
    ("funnel.lower_final", [-1e-4, 5e-4]),
    ("funnel.upper_initial_excess", [0.0, 2e-3]),
    ("funnel.predefined_time", 0.0),
    ("funnel.barrier_clip", 1.0),
    ("shifting.offset", 0.0),
    ("shifting.time", -0.5),
    ("funnel.lower_final", [1e-4]),
])
def test_bad_funnel_values_raise_naming_the_parameter(name, value):
    with pytest.raises(ParameterError) as err:
        _funnel_values(**{name: value})
    assert err.value.name == name and name in str(err.value)


def test_excess_not_above_final_width_raises():
    values = _funnel_values(**{"funnel.lower_initial_excess": [5e-4, 3e-3]})  # 5e-4 < 7.5e-4
    with pytest.raises(ParameterError) as err:
        check_funnel_params(values)
    assert err.value.name == "funnel.lower_initial_excess"


def test_shifting_time_beyond_predefined_time_raises():
    values = _funnel_values(**{"shifting.time": 0.6})
    with pytest.raises(ParameterError) as err:
        check_funnel_params(values)
    assert err.value.name == "shifting.time"
