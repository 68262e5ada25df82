"""Admittance controller (3.5)-(3.6): exoskeleton reference from patient motion and desired assist.

theta_r = theta_p + Delta_theta (3.5), (B_s·s + K_s)·Delta_theta = tau_da per joint (3.6).

Discretisation (exact, no numerical differentiation of Delta_theta):

* Delta_theta is the first-order filter integrated *exactly* under a first-order hold of tau_da
  (tau_da linear between samples), so a step or ramp input gives the continuous-time response at
  the sample instants, without the one-sample lag of a zero-order hold:
  x_k = a·x_{k-1} + b0·u_k + b1·u_{k-1}, a = e^{-h/T}, T = B_s/K_s,
  b0 = (1 - (T/h)(1 - a))/K_s, b1 = ((T/h)(1 - a) - a)/K_s.
* Delta_theta' = (tau_da - K_s·Delta_theta)/B_s: the filter's own ODE, exact at the sample.
* Delta_theta'' = (tau_da' - K_s·Delta_theta')/B_s with tau_da' = (u_k - u_{k-1})/h, the slope of
  the hold segment (the same assumption as the integration).
* theta_p'' by backward difference of the measured (exact) patient velocity.

The filter starts at rest (Delta_theta = 0) with tau_da constant before the first sample, so the
first step has tau_da' = 0 and theta_p'' = 0.
"""
from __future__ import annotations

import math
from collections.abc import Sequence

from ulpes_common.paramspec import ParamSpec

ADMITTANCE_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("model.strap_stiffness", [200.0, 200.0],
              "K_s in (2.3)/(3.6): strap stiffness per joint (default: docs/model.md#straps)",
              "N*m/rad",
              0.0, math.inf, low_open=True, length=2),
    ParamSpec("model.strap_damping", [20.0, 20.0],
              "B_s in (2.3)/(3.6): strap damping per joint (default: docs/model.md#straps); the "
              "filter time constant is B_s/K_s", "N*m*s/rad", 0.0, math.inf, low_open=True,
              length=2),
)


# Step lengths whose coefficients are kept (a 40 s run at 1 kHz has 15 distinct ones).
_CACHED_STEPS = 64


class AdmittanceFilter:
    """(3.5)-(3.6) per joint [shoulder, elbow] with exact first-order-hold discretisation (module
    docstring). Two joints: the per-step update is written out for them (plain floats, ~3x
    faster than a loop over joints)."""

    def __init__(self, stiffness: Sequence[float], damping: Sequence[float]):
        self.stiffness = tuple(float(v) for v in stiffness)
        self.damping = tuple(float(v) for v in damping)
        if len(self.stiffness) != len(self.damping):
            raise ValueError("stiffness and damping need one value per joint")
        if len(self.stiffness) != 2:
            raise ValueError(f"two joints [shoulder, elbow], got {len(self.stiffness)}")
        self._coeffs: dict[float, tuple[float, ...]] = {}
        self.reset()

    def reset(self) -> None:
        """Zero offset Delta_theta and forget the last input (the next update starts afresh)."""
        n = len(self.stiffness)
        self.offset = (0.0,) * n           # Delta_theta
        self._last_torque = None           # u_{k-1}
        self._last_patient_velocity = None

    def _coefficients(self, dt: float) -> tuple[float, ...]:
        """(a, b0, b1) of joint 0, then of joint 1, for step dt; cached per dt (steps of one
        period differ in the last bits, as differences of time stamps, but take few values)."""
        coeffs = self._coeffs.get(dt)
        if coeffs is None:
            if len(self._coeffs) >= _CACHED_STEPS:
                self._coeffs.clear()
            coeffs = []
            for k, b in zip(self.stiffness, self.damping, strict=True):
                tc = b / k
                a = math.exp(-dt / tc)
                ratio = (tc / dt) * (1.0 - a)   # in (0, 1) for any dt > 0
                coeffs += (a, (1.0 - ratio) / k, (ratio - a) / k)
            coeffs = self._coeffs[dt] = tuple(coeffs)
        return coeffs

    def update(self, patient_position: Sequence[float], patient_velocity: Sequence[float],
               assist_torque_desired: Sequence[float], dt: float
               ) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
        """Advance by dt (time since the previous sample; ignored on the first) and return
        (theta_r, theta_r', theta_r'') per joint."""
        u = tuple(assist_torque_desired)
        u0, u1 = u
        v0, v1 = patient_velocity
        x0, x1 = self.offset
        if self._last_torque is None or dt <= 0.0:
            # first sample (or no time passed): state unchanged, no difference quotients
            up0, up1, vp0, vp1, inv_dt = u0, u1, v0, v1, 0.0
        else:
            (up0, up1), (vp0, vp1) = self._last_torque, self._last_patient_velocity
            inv_dt = 1.0 / dt
            a0, b00, b10, a1, b01, b11 = self._coefficients(dt)
            x0 = a0 * x0 + b00 * u0 + b10 * up0
            x1 = a1 * x1 + b01 * u1 + b11 * up1
        (k0, k1), (b0, b1) = self.stiffness, self.damping
        x0_dot = (u0 - k0 * x0) / b0
        x1_dot = (u1 - k1 * x1) / b1
        x0_ddot = ((u0 - up0) * inv_dt - k0 * x0_dot) / b0
        x1_ddot = ((u1 - up1) * inv_dt - k1 * x1_dot) / b1
        self.offset = (x0, x1)
        self._last_torque = u
        self._last_patient_velocity = (v0, v1)
        return ((patient_position[0] + x0, patient_position[1] + x1),
                (v0 + x0_dot, v1 + x1_dot),
                ((v0 - vp0) * inv_dt + x0_ddot, (v1 - vp1) * inv_dt + x1_ddot))
