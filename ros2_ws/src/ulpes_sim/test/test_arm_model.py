"""Closed-form planar 2-link model (arm_model) against independent derivations and pybullet."""
import math

import numpy as np
import pybullet as p
import pytest

from ulpes_sim import arm_model
from ulpes_sim.arm_model import LinkParams, make_arm
from ulpes_sim.urdf import arm_urdf, temporary_urdf

# An arm with unequal, off-centre COMs, so a swapped index or a wrong lc shows up.
ARM = make_arm((2.0, 1.3), (0.31, 0.27), (0.4, 0.6), (0.02, 0.011), (0.7, 0.3))
POSES = [(0.0, 0.0), (0.3, 1.1), (-1.2, 2.6), (2.0, -0.7), (0.5, math.pi)]


def com_positions(arm, q):
    """World COM positions of both links (independent of arm_model's formulas)."""
    l1, lc1, lc2 = arm.upper.length, arm.upper.com, arm.fore.com
    c1 = np.array([lc1 * math.cos(q[0]), lc1 * math.sin(q[0])])
    elbow = np.array([l1 * math.cos(q[0]), l1 * math.sin(q[0])])
    c2 = elbow + lc2 * np.array([math.cos(q[0] + q[1]), math.sin(q[0] + q[1])])
    return c1, c2


def mass_matrix_from_kinetic_energy(arm, q, eps=1e-6):
    """M = Σ m Jvᵀ Jv + I Jωᵀ Jω, with the COM Jacobians by central differences."""
    q = np.asarray(q, float)
    jac = []
    for i in (0, 1):
        cols = []
        for k in (0, 1):
            dq = np.zeros(2)
            dq[k] = eps
            cols.append((com_positions(arm, q + dq)[i] - com_positions(arm, q - dq)[i]) / (2 * eps))
        jac.append(np.column_stack(cols))
    jw = [np.array([[1.0, 0.0]]), np.array([[1.0, 1.0]])]
    links = (arm.upper, arm.fore)
    m = sum(links[i].mass * jac[i].T @ jac[i] + links[i].inertia * jw[i].T @ jw[i] for i in (0, 1))
    return m + np.diag(arm.armature)


def as_np(m):
    return np.array(m, dtype=float)


@pytest.mark.parametrize("q", POSES)
def test_mass_matrix_matches_kinetic_energy_derivation(q):
    m = as_np(arm_model.mass_matrix(ARM, q))
    np.testing.assert_allclose(m, mass_matrix_from_kinetic_energy(ARM, q), rtol=0, atol=1e-8)
    assert m[0, 1] == m[1, 0]
    assert np.all(np.linalg.eigvalsh(m) > 0)


def test_armature_adds_to_diagonal_only():
    q = (0.4, 0.9)
    with_j = as_np(arm_model.mass_matrix(ARM, q))
    without = as_np(arm_model.mass_matrix(ARM, q, include_armature=False))
    np.testing.assert_allclose(with_j - without, np.diag(ARM.armature), rtol=0, atol=1e-15)


@pytest.mark.parametrize("q", POSES)
def test_coriolis_matches_christoffel_symbols(q):
    dq = (1.7, -2.3)
    eps = 1e-6
    dm = []  # ∂M/∂q_k
    for k in (0, 1):
        e = np.zeros(2)
        e[k] = eps
        dm.append((as_np(arm_model.mass_matrix(ARM, np.add(q, e)))
                   - as_np(arm_model.mass_matrix(ARM, np.subtract(q, e)))) / (2 * eps))
    c = [sum((dm[kk][i, j] - 0.5 * dm[i][j, kk]) * dq[j] * dq[kk]
             for j in (0, 1) for kk in (0, 1)) for i in (0, 1)]
    np.testing.assert_allclose(arm_model.coriolis_vector(ARM, q, dq), c, atol=1e-7)


@pytest.mark.parametrize("q", POSES)
def test_gravity_is_gradient_of_potential(q):
    g = 9.81
    eps = 1e-6

    def potential(qq):
        c1, c2 = com_positions(ARM, qq)
        return g * (ARM.upper.mass * c1[1] + ARM.fore.mass * c2[1])  # gravity along −y

    grad = [(potential(np.add(q, e)) - potential(np.subtract(q, e))) / (2 * eps)
            for e in (np.array([eps, 0.0]), np.array([0.0, eps]))]
    np.testing.assert_allclose(arm_model.gravity_vector(ARM, q, g), grad, atol=1e-7)
    assert arm_model.gravity_vector(ARM, q, 0.0) == (0.0, 0.0)


def test_free_motion_conserves_kinetic_energy():
    """Horizontal plane, no torque: ½θ̇ᵀMθ̇ is constant (checks M and C together)."""
    def f(x):
        a = arm_model.forward_dynamics(ARM, x[:2], x[2:], (0.0, 0.0))
        return np.array([x[2], x[3], a[0], a[1]])

    def energy(x):
        return 0.5 * x[2:] @ as_np(arm_model.mass_matrix(ARM, x[:2])) @ x[2:]

    x = np.array([0.2, 0.5, 3.0, -4.0])
    e0, dt = energy(x), 1e-3
    for _ in range(2000):  # RK4, 2 s
        k1 = f(x)
        k2 = f(x + dt / 2 * k1)
        k3 = f(x + dt / 2 * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert abs(x[1] - 0.5) > 0.5  # it really moved
    assert energy(x) == pytest.approx(e0, rel=1e-7)


def test_forward_dynamics_solves_the_equation_of_motion():
    q, dq, tau = (0.3, 1.2), (0.5, -1.0), (2.0, -1.5)
    a = arm_model.forward_dynamics(ARM, q, dq, tau, 9.81)
    m = as_np(arm_model.mass_matrix(ARM, q))
    h = np.add(arm_model.coriolis_vector(ARM, q, dq), arm_model.gravity_vector(ARM, q, 9.81))
    np.testing.assert_allclose(m @ a + h, tau, atol=1e-12)


def test_table_inertia_is_largest_moment_in_si_units():
    assert arm_model.joint_axis_inertia_from_table2((1.0, 3.0, 2.0)) == pytest.approx(3e-6)
    exo = arm_model.default_exo_arm()
    assert exo.upper.inertia == pytest.approx(17954.81e-6)   # Iyy of Table 2
    assert exo.fore.inertia == pytest.approx(14474.28e-6)    # Izz
    assert exo.masses == (2.357, 1.177) and exo.armature == (1.0, 1.0)
    pat = arm_model.default_patient_arm()
    assert pat.masses == (1.530, 1.084) and pat.armature == (0.0, 0.0)
    assert pat.upper.com == pytest.approx(0.15) and pat.fore.com == pytest.approx(0.14)


def test_mass_factors_scale_mass_and_inertia_together():
    scaled = ARM.with_mass_factors((1.1, 0.95))
    assert scaled.upper.mass == pytest.approx(2.2) and scaled.upper.inertia == pytest.approx(0.022)
    assert scaled.fore.mass == pytest.approx(1.235)
    assert scaled.fore.inertia == pytest.approx(0.01045)
    assert scaled.upper.length == ARM.upper.length and scaled.armature == ARM.armature


def test_link_inertia_about_joint_is_parallel_axis():
    link = LinkParams(mass=2.0, length=0.3, com=0.1, inertia=0.01)
    assert link.inertia_about_joint() == pytest.approx(0.01 + 2.0 * 0.01)


def test_generated_urdf_matches_closed_form_in_pybullet():
    """The URDF generator and the closed form describe the same arm (pybullet's M and h)."""
    c = p.connect(p.DIRECT)
    try:
        p.setGravity(0, -9.81, 0, physicsClientId=c)
        with temporary_urdf(arm_urdf("t", ARM)) as path:
            body = p.loadURDF(path, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE,
                              physicsClientId=c)
        assert p.getNumJoints(body, physicsClientId=c) == 2
        for q in POSES:
            m_pb = np.array(p.calculateMassMatrix(body, list(q), physicsClientId=c))
            m_cf = as_np(arm_model.mass_matrix(ARM, q, include_armature=False))
            np.testing.assert_allclose(m_pb, m_cf, rtol=0, atol=1e-12)
            dq = [0.8, -1.9]
            h_pb = p.calculateInverseDynamics(body, list(q), dq, [0.0, 0.0], physicsClientId=c)
            h_cf = arm_model.bias_vector(ARM, q, dq, 9.81)
            np.testing.assert_allclose(h_pb, h_cf, rtol=0, atol=1e-12)
    finally:
        p.disconnect(c)
