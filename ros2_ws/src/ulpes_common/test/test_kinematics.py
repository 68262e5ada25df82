"""Tests for ulpes_common.kinematics (planar 2-link arm)."""
import math

import numpy as np
import pytest

from ulpes_common import kinematics as kin

L1, L2 = 0.30, 0.28


def _workspace_angles(elbow_sign, n=25):
    # θ2 away from the singularities 0, ±π where the branch is undefined.
    t1 = np.linspace(-math.pi + 0.05, math.pi - 0.05, n)
    t2 = elbow_sign * np.linspace(0.05, math.pi - 0.05, n)
    return [(a, b) for a in t1 for b in t2]


def test_forward_kinematics_known_poses():
    np.testing.assert_allclose(kin.forward_kinematics([0.0, 0.0], L1, L2), [L1 + L2, 0.0])
    np.testing.assert_allclose(kin.forward_kinematics([math.pi / 2, 0.0], L1, L2),
                               [0.0, L1 + L2], atol=1e-15)
    # Elbow at 90°: forearm points along +y from the elbow at (l1, 0).
    np.testing.assert_allclose(kin.forward_kinematics([0.0, math.pi / 2], L1, L2), [L1, L2],
                               atol=1e-15)


@pytest.mark.parametrize("elbow_sign", [1, -1])
def test_ik_of_fk_is_identity_over_workspace(elbow_sign):
    for t1, t2 in _workspace_angles(elbow_sign):
        p = kin.forward_kinematics([t1, t2], L1, L2)
        th = kin.inverse_kinematics(p, L1, L2, elbow_sign=elbow_sign)
        assert np.sign(th[1]) == elbow_sign
        np.testing.assert_allclose(th, [t1, t2], atol=1e-9)


@pytest.mark.parametrize("elbow_sign", [1, -1])
def test_fk_of_ik_is_identity_over_annulus(elbow_sign):
    rng = np.random.default_rng(0)
    for _ in range(500):
        r = rng.uniform(abs(L1 - L2) + 1e-4, L1 + L2 - 1e-4)
        a = rng.uniform(-math.pi, math.pi)
        p = np.array([r * math.cos(a), r * math.sin(a)])
        th = kin.inverse_kinematics(p, L1, L2, elbow_sign)
        np.testing.assert_allclose(kin.forward_kinematics(th, L1, L2), p, atol=1e-12)


def test_default_branch_is_elbow_positive_and_boundary_reachable():
    assert kin.inverse_kinematics([0.35, 0.0], L1, L2)[1] > 0
    # Exactly stretched: θ2 = 0, finite.
    np.testing.assert_allclose(kin.inverse_kinematics([L1 + L2, 0.0], L1, L2), [0.0, 0.0],
                               atol=1e-7)


@pytest.mark.parametrize("point", [(0.7, 0.0), (0.0, 0.01), (0.0, 0.0)])
def test_ik_unreachable_raises_naming_point(point):
    with pytest.raises(ValueError, match="unreachable") as err:
        kin.inverse_kinematics(point, L1, L2)
    assert f"{point[0]:g}" in str(err.value)


def test_ik_rejects_bad_inputs():
    with pytest.raises(ValueError):
        kin.inverse_kinematics([0.3, 0.1], L1, L2, elbow_sign=0)
    with pytest.raises(ValueError):
        kin.inverse_kinematics([float("nan"), 0.1], L1, L2)
    with pytest.raises(ValueError):
        kin.inverse_kinematics([0.3, 0.1], -0.3, L2)


def test_jacobian_matches_finite_differences():
    h = 1e-6
    for t1, t2 in _workspace_angles(1, n=7) + _workspace_angles(-1, n=7):
        J = kin.jacobian([t1, t2], L1, L2)
        for j in range(2):
            d = np.zeros(2)
            d[j] = h
            col = (kin.forward_kinematics(np.array([t1, t2]) + d, L1, L2)
                   - kin.forward_kinematics(np.array([t1, t2]) - d, L1, L2)) / (2 * h)
            np.testing.assert_allclose(J[:, j], col, atol=1e-8)
        assert math.isclose(np.linalg.det(J), L1 * L2 * math.sin(t2), abs_tol=1e-14)


def _path(t):
    """An arbitrary smooth reachable endpoint path with its analytic derivatives."""
    w = 1.3
    p = np.array([0.35 + 0.1 * math.cos(w * t), 0.05 + 0.12 * math.sin(2 * w * t)])
    v = np.array([-0.1 * w * math.sin(w * t), 0.24 * w * math.cos(2 * w * t)])
    a = np.array([-0.1 * w * w * math.cos(w * t), -0.48 * w * w * math.sin(2 * w * t)])
    return p, v, a


@pytest.mark.parametrize("elbow_sign", [1, -1])
def test_joint_velocity_and_acceleration_match_fd_of_ik(elbow_sign):
    h = 1e-4
    ik = lambda t: kin.inverse_kinematics(_path(t)[0], L1, L2, elbow_sign)  # noqa: E731
    for t in np.linspace(0.0, 5.0, 21):
        p, v, a = _path(t)
        th = ik(t)
        w = kin.joint_velocity(th, v, L1, L2)
        acc = kin.joint_acceleration(th, w, a, L1, L2)
        w_fd = (ik(t + h) - ik(t - h)) / (2 * h)
        a_fd = (ik(t + h) - 2 * th + ik(t - h)) / (h * h)
        np.testing.assert_allclose(w, w_fd, rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(acc, a_fd, rtol=1e-4, atol=1e-4)


def test_joint_velocity_singular_raises():
    with pytest.raises(ValueError, match="singular"):
        kin.joint_velocity([0.3, 0.0], [0.1, 0.0], L1, L2)
    with pytest.raises(ValueError, match="singular"):
        kin.joint_acceleration([0.3, 0.0], [0.0, 0.0], [0.1, 0.0], L1, L2)
