"""Tests for ulpes_control.trajectory: paths, phase schedule (hand-over), θ_d and derivatives."""
import math

import numpy as np
import pytest

from ulpes_common import kinematics as kin
from ulpes_control import trajectory as traj

L1, L2 = 0.30, 0.28
CENTRE, RADIUS = (0.35, 0.0), 0.15


def _fd(f, x, h):
    return (np.asarray(f(x + h)) - np.asarray(f(x - h))) / (2 * h)


@pytest.mark.parametrize("name", ["circle", "case3_curve"])
def test_path_phase_derivatives_match_finite_differences(name):
    path = traj.make_path(name, CENTRE, RADIUS)
    h = 1e-6
    pos = lambda s: path.evaluate(s)[0:2]  # noqa: E731
    vel = lambda s: path.evaluate(s)[2:4]  # noqa: E731
    for s in np.linspace(0.0, 1.0, 37):
        p = path.evaluate(s)
        np.testing.assert_allclose(p[2:4], _fd(pos, s, h), atol=1e-7)
        np.testing.assert_allclose(p[4:6], _fd(vel, s, h), atol=1e-5)


@pytest.mark.parametrize("name", ["circle", "case3_curve"])
def test_paths_are_periodic_in_one_revolution(name):
    path = traj.make_path(name, CENTRE, RADIUS)
    for s in (0.0, 0.13, 0.5, 0.77):
        np.testing.assert_allclose(path.evaluate(s), path.evaluate(s + 1.0), atol=1e-12)


def test_circle_matches_eq_3_1():
    path = traj.make_path("circle", CENTRE, RADIUS)
    k_d = 6.0
    for t in (0.0, 0.7, 2.9, 5.5):
        x, y = path.evaluate(t / k_d)[:2]
        assert math.isclose(x, 0.35 + 0.15 * math.cos(2 * math.pi * t / k_d), abs_tol=1e-15)
        assert math.isclose(y, 0.15 * math.sin(2 * math.pi * t / k_d), abs_tol=1e-15)


def test_case3_curve_matches_printed_formula():
    path = traj.make_path("case3_curve", CENTRE, RADIUS)
    k_d = 4.0
    for t in (0.0, 0.3, 1.1, 2.5, 3.9):
        b = 0.15 * math.sin(4 * math.pi * t / k_d)
        x, y = path.evaluate(t / k_d)[:2]
        assert math.isclose(x, 0.35 + b * math.sin(2 * math.pi * t / k_d), abs_tol=1e-15)
        assert math.isclose(y, b * math.cos(2 * math.pi * t / k_d), abs_tol=1e-15)


@pytest.mark.parametrize("name", ["circle", "case3_curve"])
@pytest.mark.parametrize("k_d", [3.0, 6.0])
def test_joint_trajectory_time_derivatives_match_finite_differences(name, k_d):
    gen = traj.TrajectoryGenerator(traj.make_path(name, CENTRE, RADIUS), L1, L2)
    h = 1e-5
    pos = lambda t: gen.sample_cycle_time(t, k_d).position  # noqa: E731
    vel = lambda t: gen.sample_cycle_time(t, k_d).velocity  # noqa: E731
    ep = lambda t: gen.sample_cycle_time(t, k_d).endpoint  # noqa: E731
    epv = lambda t: gen.sample_cycle_time(t, k_d).endpoint_velocity  # noqa: E731
    for t in np.linspace(0.01, k_d - 0.01, 23):
        s = gen.sample_cycle_time(t, k_d)
        np.testing.assert_allclose(s.endpoint_velocity, _fd(ep, t, h), atol=1e-8)
        np.testing.assert_allclose(s.endpoint_acceleration, _fd(epv, t, h), atol=1e-6)
        np.testing.assert_allclose(s.velocity, _fd(pos, t, h), atol=1e-7)
        np.testing.assert_allclose(s.acceleration, _fd(vel, t, h), atol=1e-5)
        # θ_d really is the IK of P_d on the kept branch.
        np.testing.assert_allclose(kin.forward_kinematics(s.position, L1, L2), s.endpoint,
                                   atol=1e-12)
        assert s.position[1] > 0


@pytest.mark.parametrize("blend", traj.BLENDS)
def test_phase_schedule_derivatives_and_end_state(blend):
    t0, phi0, r0, r1, th = 2.0, -0.0003, 1 / 6.0, 1 / 3.0, 1.5
    sch = traj.PhaseSchedule(t0, phi0, r0, r1, th, blend)
    h = 1e-6
    phi = lambda t: sch.evaluate(t)[0]  # noqa: E731
    rate = lambda t: sch.evaluate(t)[1]  # noqa: E731
    for t in np.linspace(t0 + 1e-3, t0 + 2 * th, 41):
        p, r, a = sch.evaluate(t)
        assert math.isclose(r, _fd(phi, t, h), abs_tol=1e-8)
        assert math.isclose(a, _fd(rate, t, h), abs_tol=1e-6)
        assert min(r0, r1) - 1e-15 <= r <= max(r0, r1) + 1e-15
    assert sch.evaluate(t0) == (phi0, r0, 0.0)  # rate continuous, no phase acceleration jump
    # After the blend: constant target rate, φ gained during the blend = T_h (r0 + r1)/2.
    p_end, r_end, a_end = sch.evaluate(t0 + th)
    assert (r_end, a_end) == (r1, 0.0)
    assert math.isclose(p_end, phi0 + th * (r0 + r1) / 2, abs_tol=1e-14)
    assert math.isclose(sch.evaluate(t0 + th + 0.5)[0], p_end + 0.5 * r1, abs_tol=1e-14)
    # Both sides of the blend end agree (continuity of φ, φ̇ and φ̈).
    np.testing.assert_allclose(sch.evaluate(t0 + th - 1e-9), sch.evaluate(t0 + th + 1e-9),
                               atol=1e-8)


def test_phase_schedule_without_blend_is_paper_behaviour():
    sch = traj.PhaseSchedule(4.0, 0.0, 1 / 6.0, 1 / 3.0, 0.0)
    for tau in (0.0, 1.0, 2.5):
        p, r, a = sch.evaluate(4.0 + tau)
        assert (r, a) == (1 / 3.0, 0.0)
        assert math.isclose(p, tau / 3.0, abs_tol=1e-15)


def test_quintic_blend_has_continuous_jerk_and_cubic_does_not():
    def jerk(blend, t):
        sch = traj.PhaseSchedule(0.0, 0.0, 1 / 6.0, 1 / 3.0, 1.0, blend)
        h = 1e-5
        return (sch.evaluate(t + h)[2] - sch.evaluate(t - h)[2]) / (2 * h)
    # Just inside the start of the blend: quintic jerk → 0, cubic jerk → 6Δr/T_h² ≠ 0.
    assert abs(jerk("quintic", 1e-4)) < 1e-2
    assert abs(jerk("cubic", 1e-4)) > 0.5


@pytest.mark.parametrize("name", ["circle", "case3_curve"])
def test_handover_joint_trajectory_derivatives_include_rate_terms(name):
    gen = traj.TrajectoryGenerator(traj.make_path(name, CENTRE, RADIUS), L1, L2)
    sch = traj.PhaseSchedule(0.0, 0.0, 1 / 6.0, 1 / 3.0, 2.0, "quintic")
    f = lambda t: gen.sample(*sch.evaluate(t))  # noqa: E731
    h = 1e-5
    for t in np.linspace(0.05, 2.95, 30):
        s = f(t)
        np.testing.assert_allclose(s.velocity, _fd(lambda u: f(u).position, t, h), atol=1e-7)
        np.testing.assert_allclose(s.acceleration, _fd(lambda u: f(u).velocity, t, h), atol=1e-5)
    # Dropping φ̈ would be wrong during the blend: the rate term is not negligible there.
    p, r, a = sch.evaluate(1.0)
    assert abs(a) > 0.05
    without = gen.sample(p, r, 0.0).acceleration
    assert np.max(np.abs(np.subtract(f(1.0).acceleration, without))) > 1e-2


def test_registry_accepts_user_path_and_rejects_unknown():
    class Line:  # a degenerate "closed" path: back and forth along x
        def __init__(self, centre, radius):
            self.c, self.r = centre, radius

        def evaluate(self, phase):
            w = 2 * math.pi
            return (self.c[0] + self.r * math.sin(w * phase), self.c[1],
                    self.r * w * math.cos(w * phase), 0.0,
                    -self.r * w * w * math.sin(w * phase), 0.0)

    traj.register_path("test_line", Line)
    try:
        gen = traj.TrajectoryGenerator(traj.make_path("test_line", (0.35, 0.1), 0.1), L1, L2)
        gen.check_reachable()
        assert gen.sample_cycle_time(1.5, 6.0).endpoint == pytest.approx((0.45, 0.1))
    finally:
        del traj.PATHS["test_line"]
    with pytest.raises(ValueError, match="unknown trajectory 'nope'"):
        traj.make_path("nope")


def test_check_reachable_rejects_path_outside_workspace():
    with pytest.raises(ValueError, match="unreachable"):
        traj.TrajectoryGenerator(traj.make_path("circle", CENTRE, 0.3), L1, L2).check_reachable()
    # Default paths are fine on both branches.
    for name in ("circle", "case3_curve"):
        for sign in (1, -1):
            traj.TrajectoryGenerator(traj.make_path(name, CENTRE, RADIUS), L1, L2,
                                     sign).check_reachable()


def test_desired_state_convenience_returns_arrays():
    d = traj.desired_state("circle", 0.0, 6.0)
    np.testing.assert_allclose(d["endpoint"], [0.5, 0.0])
    np.testing.assert_allclose(d["position"], kin.inverse_kinematics([0.5, 0.0]))


def test_path_polyline_is_closed_and_on_the_path():
    from ulpes_control.trajectory import CirclePath, path_polyline

    pts = path_polyline(CirclePath((0.35, 0.0), 0.15), samples=60)
    assert len(pts) == 61 and pts[0] == pytest.approx(pts[-1], abs=1e-15)
    for x, y in pts:
        assert math.hypot(x - 0.35, y) == pytest.approx(0.15, abs=1e-15)
    with pytest.raises(ValueError):
        path_polyline(CirclePath(), samples=1)
