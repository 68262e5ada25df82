"""Planar 2-link arm kinematics (patient and exoskeleton share the geometry; no rclpy).

Convention: shoulder at the origin of the arm plane, θ1 = shoulder angle from +x, θ2 = elbow angle
relative to the upper arm, both counter-clockwise positive about +z. Joint arrays are ordered
[shoulder, elbow]; lengths in m, angles in rad. Defaults (docs/model.md): l1 = 0.30 m,
l2 = 0.28 m.

The paper (Sect. 2) writes P_p = (Jᵀ)⁻¹θ_p and θ_d = Jᵀ P_d; that is loose notation
(docs/errata.md#e17).
Here P_p is the forward kinematics of θ_p and θ_d the analytic inverse kinematics of P_d, with
one elbow branch chosen and kept (``elbow_sign``), so θ_d is continuous along a path.

Scalar math (``math``) is used inside: with 2-element arrays it is much faster than numpy, and
the outer loop calls these functions every 1 ms step. Inputs may be any length-2 sequence.
"""
from __future__ import annotations

import math

import numpy as np

DEFAULT_L1 = 0.30
DEFAULT_L2 = 0.28

# Below this |det J| = l1·l2·|sin θ2| the arm is treated as singular (stretched or folded):
# J⁻¹ would blow up, and the analytic IK's branch is undefined.
_SINGULAR_DET = 1e-9


def _check_lengths(l1: float, l2: float) -> None:
    if not (math.isfinite(l1) and math.isfinite(l2) and l1 > 0.0 and l2 > 0.0):
        raise ValueError(f"link lengths must be finite and > 0, got l1={l1!r}, l2={l2!r}")


def fk_xy(t1: float, t2: float, l1: float, l2: float) -> tuple[float, float]:
    """Scalar forward kinematics: endpoint (x, y) in m. See :func:`forward_kinematics`."""
    t12 = t1 + t2
    return (l1 * math.cos(t1) + l2 * math.cos(t12), l1 * math.sin(t1) + l2 * math.sin(t12))


def forward_kinematics(theta, l1: float = DEFAULT_L1, l2: float = DEFAULT_L2) -> np.ndarray:
    """Endpoint P = [l1 cosθ1 + l2 cos(θ1+θ2), l1 sinθ1 + l2 sin(θ1+θ2)] in m (Sect. 2: P_p)."""
    x, y = fk_xy(float(theta[0]), float(theta[1]), l1, l2)
    return np.array([x, y])


def jacobian_tuple(t1: float, t2: float, l1: float, l2: float):
    """Scalar Jacobian entries (j11, j12, j21, j22) of ∂P/∂θ."""
    return _trig_and_jacobian(t1, t2, l1, l2)[4]


def jacobian(theta, l1: float = DEFAULT_L1, l2: float = DEFAULT_L2) -> np.ndarray:
    """Endpoint Jacobian J(θ) = ∂P/∂θ, shape (2, 2); det J = l1·l2·sin θ2."""
    j11, j12, j21, j22 = jacobian_tuple(float(theta[0]), float(theta[1]), l1, l2)
    return np.array([[j11, j12], [j21, j22]])


def ik_angles(x: float, y: float, l1: float, l2: float, elbow_sign: int = 1) -> tuple[float, float]:
    """Scalar analytic inverse kinematics; see :func:`inverse_kinematics`."""
    _check_lengths(l1, l2)
    if elbow_sign not in (1, -1):
        raise ValueError(f"elbow_sign must be +1 or -1, got {elbow_sign!r}")
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"point ({x!r}, {y!r}) is not finite")
    r2 = x * x + y * y
    c2 = (r2 - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    # A point exactly on the workspace boundary (within rounding) is reachable with θ2 = 0 or π.
    tol = 1e-12
    if c2 > 1.0 + tol or c2 < -1.0 - tol:
        raise ValueError(
            f"point ({x:g}, {y:g}) m is unreachable: its distance {math.sqrt(r2):g} m from the "
            f"shoulder is outside [{abs(l1 - l2):g}, {l1 + l2:g}] m (l1={l1:g}, l2={l2:g})")
    # Clamp into [-1, 1] (c2 is finite here); conditionals, not min/max: this runs every step.
    c2 = 1.0 if c2 > 1.0 else -1.0 if c2 < -1.0 else c2
    s2 = elbow_sign * math.sqrt(1.0 - c2 * c2)  # |c2| <= 1: c2·c2 <= 1, never negative
    t2 = math.atan2(s2, c2)
    t1 = math.atan2(y, x) - math.atan2(l2 * s2, l1 + l2 * c2)
    # Wrap θ1 into (−π, π] so the same point always gives the same angles.
    t1 = math.atan2(math.sin(t1), math.cos(t1))
    return t1, t2


def inverse_kinematics(point, l1: float = DEFAULT_L1, l2: float = DEFAULT_L2,
                       elbow_sign: int = 1) -> np.ndarray:
    """Analytic IK of endpoint ``point`` (x, y) in m → θ = [θ1, θ2] rad (docs/errata.md#e17: θ_d).

    One branch is kept: sign(θ2) = ``elbow_sign`` (θ2 ∈ (0, π) for +1, (−π, 0) for −1; θ2 = 0 or
    π on the workspace boundary). θ1 is wrapped into (−π, π]. Raises ValueError naming the point
    when it lies outside the annulus |l1 − l2| ≤ |P| ≤ l1 + l2.
    """
    t1, t2 = ik_angles(float(point[0]), float(point[1]), l1, l2, elbow_sign)
    return np.array([t1, t2])


def _solve(j11: float, j12: float, j21: float, j22: float, bx: float, by: float):
    det = j11 * j22 - j12 * j21
    if not abs(det) > _SINGULAR_DET:
        raise ValueError(f"Jacobian is singular (det = {det:g}): the arm is stretched or folded")
    return ((j22 * bx - j12 * by) / det, (-j21 * bx + j11 * by) / det)


def joint_velocity_tuple(t1: float, t2: float, vx: float, vy: float, l1: float, l2: float):
    """Scalar θ̇ = J⁻¹ ṗ."""
    return _solve(*jacobian_tuple(t1, t2, l1, l2), vx, vy)


def _trig_and_jacobian(t1: float, t2: float, l1: float, l2: float):
    """(sin θ1, cos θ1, sin θ12, cos θ12, (j11, j12, j21, j22)): J and the terms of J̇θ̇."""
    s1, c1 = math.sin(t1), math.cos(t1)
    s12, c12 = math.sin(t1 + t2), math.cos(t1 + t2)
    return s1, c1, s12, c12, (-l1 * s1 - l2 * s12, -l2 * s12, l1 * c1 + l2 * c12, l2 * c12)


def _acceleration(s1: float, c1: float, s12: float, c12: float, j, w1: float, w2: float,
                  ax: float, ay: float, l1: float, l2: float):
    w12 = w1 + w2
    # J̇ θ̇ = centripetal terms: −l1 ω1² (cosθ1, sinθ1) − l2 (ω1+ω2)² (cos θ12, sin θ12).
    jdot_x = -l1 * c1 * w1 * w1 - l2 * c12 * w12 * w12
    jdot_y = -l1 * s1 * w1 * w1 - l2 * s12 * w12 * w12
    return _solve(*j, ax - jdot_x, ay - jdot_y)


def joint_acceleration_tuple(t1: float, t2: float, w1: float, w2: float, ax: float, ay: float,
                             l1: float, l2: float):
    """Scalar θ̈ = J⁻¹(p̈ − J̇ θ̇)."""
    return _acceleration(*_trig_and_jacobian(t1, t2, l1, l2), w1, w2, ax, ay, l1, l2)


def joint_rates_tuple(t1: float, t2: float, vx: float, vy: float, ax: float, ay: float,
                      l1: float, l2: float):
    """Scalar (θ̇1, θ̇2, θ̈1, θ̈2): θ̇ = J⁻¹ ṗ and θ̈ = J⁻¹(p̈ − J̇ θ̇) in one go, sharing J's sines
    and cosines (the same values as joint_velocity_tuple and joint_acceleration_tuple)."""
    s1, c1, s12, c12, j = _trig_and_jacobian(t1, t2, l1, l2)
    w1, w2 = _solve(*j, vx, vy)
    return (w1, w2, *_acceleration(s1, c1, s12, c12, j, w1, w2, ax, ay, l1, l2))


def joint_velocity(theta, endpoint_velocity, l1: float = DEFAULT_L1,
                   l2: float = DEFAULT_L2) -> np.ndarray:
    """Joint velocity θ̇ = J(θ)⁻¹ ṗ in rad/s; raises ValueError at a singular configuration."""
    w = joint_velocity_tuple(float(theta[0]), float(theta[1]), float(endpoint_velocity[0]),
                             float(endpoint_velocity[1]), l1, l2)
    return np.array(w)


def joint_acceleration(theta, theta_dot, endpoint_acceleration, l1: float = DEFAULT_L1,
                       l2: float = DEFAULT_L2) -> np.ndarray:
    """Joint acceleration θ̈ = J(θ)⁻¹(p̈ − J̇(θ, θ̇) θ̇) in rad/s²; ValueError when singular."""
    a = joint_acceleration_tuple(float(theta[0]), float(theta[1]), float(theta_dot[0]),
                                 float(theta_dot[1]), float(endpoint_acceleration[0]),
                                 float(endpoint_acceleration[1]), l1, l2)
    return np.array(a)
