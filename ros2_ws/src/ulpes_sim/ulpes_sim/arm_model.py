"""Closed-form rigid-body model of a planar 2-link arm (exoskeleton or patient; no ROS).

Eqs. (2.1)/(2.2) of the paper: M(θ)θ̈ + C(θ, θ̇)θ̇ + G(θ) = τ, θ = [shoulder, elbow] in rad,
θ1 from +x, θ2 relative to the upper arm, both counter-clockwise about +z (the shared convention of
``ulpes_common.kinematics``). The arm moves in the horizontal x–y plane, so G = 0 unless gravity
is put into the plane (then it points along −y).

Parameters the paper leaves out (../doc/plant.md, docs/model.md):

* masses: Table 1;
* centre of mass: on the link axis, at ``com`` m from the link's proximal joint (mid-link by
  default) -- Table 1's COM coordinates are in a SolidWorks world frame and cannot be used;
* inertia about the joint (z) axis through the COM: the **largest of the three moments of
  inertia** in Table 2 (kg·mm² × 1e-6). The two large moments per link are the transverse ones;
  the products of inertia are ignored because Table 2 does not say their order or sign
  convention, and the eigenvalues of the full tensor differ by < 1 % for three links and by up to
  24 % for the exo forearm, which is negligible next to the reflected actuator inertia J_r;
* the exoskeleton's reflected actuator inertia J_r (``armature``, 1 kg·m² per joint by default)
  adds to the diagonal of its joint-space inertia: M_e,eff(θ) = M_e(θ) + diag(J_r).

All functions use plain floats (with 2-element arrays, math on floats is ~10× faster than
numpy); matrices are returned as ``((m11, m12), (m21, m22))``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

# Table 1: link masses (kg).
TABLE1_MASS_KG = {
    "exo_upper_arm": 2.357,
    "exo_forearm": 1.177,
    "patient_upper_arm": 1.530,
    "patient_forearm": 1.084,
}

# Table 2: moments of inertia (Ixx, Iyy, Izz) about the COM, kg·mm².
TABLE2_MOMENTS_KG_MM2 = {
    "exo_upper_arm": (2054.30, 17954.81, 17625.12),
    "exo_forearm": (2686.60, 14117.72, 14474.28),
    "patient_upper_arm": (11897.13, 1423.72, 12059.21),
    "patient_forearm": (583.10, 10046.14, 10145.05),
}

DEFAULT_LENGTHS_M = (0.30, 0.28)  # docs/model.md: upper arm, forearm (exo = patient)
DEFAULT_REFLECTED_INERTIA = (1.0, 1.0)  # docs/model.md: J_r per exo joint, kg·m²


def joint_axis_inertia_from_table2(moments_kg_mm2) -> float:
    """Link inertia about the joint axis through its COM, kg·m²: max of Table 2's moments × 1e-6.

    See the module docstring for why the largest moment (not a full-tensor eigenvalue)."""
    return round(max(moments_kg_mm2) * 1e-6, 12)  # round: 0.01205921, not ...209999999


def table_inertias(arm: str) -> tuple[float, float]:
    """(upper arm, forearm) COM inertias about z for ``arm`` = "exo" or "patient"."""
    return (joint_axis_inertia_from_table2(TABLE2_MOMENTS_KG_MM2[f"{arm}_upper_arm"]),
            joint_axis_inertia_from_table2(TABLE2_MOMENTS_KG_MM2[f"{arm}_forearm"]))


def table_masses(arm: str) -> tuple[float, float]:
    """(upper arm, forearm) masses of Table 1 for ``arm`` = "exo" or "patient"."""
    return TABLE1_MASS_KG[f"{arm}_upper_arm"], TABLE1_MASS_KG[f"{arm}_forearm"]


@dataclass(frozen=True)
class LinkParams:
    """One rigid link: ``mass`` kg, ``length`` m (joint to next joint / endpoint), ``com`` m from
    its proximal joint along the link, ``inertia`` kg·m² about the z axis through the COM."""

    mass: float
    length: float
    com: float
    inertia: float

    def inertia_about_joint(self) -> float:
        """I + m·lc² (parallel-axis theorem)."""
        return self.inertia + self.mass * self.com * self.com


@dataclass(frozen=True)
class ArmParams:
    """A planar 2-link arm: upper arm, forearm, and reflected actuator inertia J_r per joint
    (``armature``, kg·m², added to the joint-space inertia's diagonal; zero for the patient)."""

    upper: LinkParams
    fore: LinkParams
    armature: tuple[float, float] = (0.0, 0.0)

    @property
    def lengths(self) -> tuple[float, float]:
        """(l_1, l_2): upper-arm and forearm lengths, m."""
        return self.upper.length, self.fore.length

    @property
    def masses(self) -> tuple[float, float]:
        """(m_1, m_2): upper-arm and forearm masses, kg."""
        return self.upper.mass, self.fore.mass

    def with_mass_factors(self, factors) -> ArmParams:
        """Masses scaled by ``factors`` (upper, fore), COM inertias scaled by the same factor
        (Table 4's uncertainty: a denser or lighter link of the same shape)."""
        f1, f2 = float(factors[0]), float(factors[1])
        return replace(self,
                       upper=replace(self.upper, mass=self.upper.mass * f1,
                                     inertia=self.upper.inertia * f1),
                       fore=replace(self.fore, mass=self.fore.mass * f2,
                                    inertia=self.fore.inertia * f2))


def make_arm(masses, lengths, com_ratios, inertias, armature=(0.0, 0.0)) -> ArmParams:
    """Arm from per-joint arrays; COM at ``com_ratio``·length from the proximal joint."""
    links = [LinkParams(mass=float(masses[i]), length=float(lengths[i]),
                        com=float(com_ratios[i]) * float(lengths[i]), inertia=float(inertias[i]))
             for i in (0, 1)]
    return ArmParams(upper=links[0], fore=links[1],
                     armature=(float(armature[0]), float(armature[1])))


def default_exo_arm() -> ArmParams:
    """Exoskeleton arm with Table 1–2 values, docs/model.md lengths, mid-link COM, J_r = 1."""
    return make_arm(table_masses("exo"), DEFAULT_LENGTHS_M, (0.5, 0.5), table_inertias("exo"),
                    DEFAULT_REFLECTED_INERTIA)


def default_patient_arm() -> ArmParams:
    """Patient arm with Table 1–2 values, docs/model.md lengths, mid-link COM, no armature."""
    return make_arm(table_masses("patient"), DEFAULT_LENGTHS_M, (0.5, 0.5),
                    table_inertias("patient"))


def mass_matrix(arm: ArmParams, theta, include_armature: bool = True):
    """Joint-space inertia M(θ) (Eq. 2.1/2.2), plus diag(J_r) when ``include_armature``.

    M11 = I1 + I2 + m1 lc1² + m2 (l1² + lc2² + 2 l1 lc2 cos θ2) + J_r1,
    M12 = M21 = I2 + m2 (lc2² + l1 lc2 cos θ2),  M22 = I2 + m2 lc2² + J_r2."""
    u, f = arm.upper, arm.fore
    a = f.mass * u.length * f.com * math.cos(theta[1])
    m22 = f.inertia + f.mass * f.com * f.com
    m12 = m22 + a
    m11 = u.inertia_about_joint() + m22 + f.mass * u.length * u.length + 2.0 * a
    if include_armature:
        m11 += arm.armature[0]
        m22 += arm.armature[1]
    return (m11, m12), (m12, m22)


def coriolis_vector(arm: ArmParams, theta, theta_dot) -> tuple[float, float]:
    """Coriolis/centrifugal torques C(θ, θ̇)θ̇ (Eq. 2.1/2.2), N·m.

    With h = m2 l1 lc2 sin θ2: [−h(2θ̇1θ̇2 + θ̇2²), h θ̇1²]."""
    h = arm.fore.mass * arm.upper.length * arm.fore.com * math.sin(theta[1])
    w1, w2 = theta_dot[0], theta_dot[1]
    return -h * (2.0 * w1 * w2 + w2 * w2), h * w1 * w1


def gravity_vector(arm: ArmParams, theta, gravity_in_plane: float = 0.0) -> tuple[float, float]:
    """G(θ), N·m, for gravity ``gravity_in_plane`` m/s² along −y of the arm plane (0: horizontal
    plane, the default, where gravity is along the joint axes and G = 0)."""
    if gravity_in_plane == 0.0:
        return 0.0, 0.0
    u, f = arm.upper, arm.fore
    c1, c12 = math.cos(theta[0]), math.cos(theta[0] + theta[1])
    g2 = f.mass * f.com * gravity_in_plane * c12
    return (u.mass * u.com + f.mass * u.length) * gravity_in_plane * c1 + g2, g2


def solve2(m, b) -> tuple[float, float]:
    """x = m⁻¹ b for a symmetric positive-definite 2×2 ``m`` (Cramer's rule)."""
    (m11, m12), (m21, m22) = m
    det = m11 * m22 - m12 * m21
    return (m22 * b[0] - m12 * b[1]) / det, (m11 * b[1] - m21 * b[0]) / det


def bias_vector(arm: ArmParams, theta, theta_dot, gravity_in_plane: float = 0.0):
    """h(θ, θ̇) = C(θ, θ̇)θ̇ + G(θ), N·m."""
    c1, c2 = coriolis_vector(arm, theta, theta_dot)
    g1, g2 = gravity_vector(arm, theta, gravity_in_plane)
    return c1 + g1, c2 + g2


def forward_dynamics(arm: ArmParams, theta, theta_dot, tau,
                     gravity_in_plane: float = 0.0) -> tuple[float, float]:
    """θ̈ = (M(θ) + diag(J_r))⁻¹ (τ − C(θ, θ̇)θ̇ − G(θ)), rad/s²."""
    h1, h2 = bias_vector(arm, theta, theta_dot, gravity_in_plane)
    return solve2(mass_matrix(arm, theta), (tau[0] - h1, tau[1] - h2))
