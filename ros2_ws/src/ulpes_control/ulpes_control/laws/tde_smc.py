"""TDE-SMC (4.1): time-delay-estimation nonsingular terminal sliding-mode control (comparison law).

Printed (4.1), with the cited paper's convention e = y_d - y:
  s = e' + r1·e + r2·rho(e),
  u = m_hat·(y_d'' + Omega + mu1·s + mu2·sig(s)^beta) + m_hat·k(sigma)·|Omega|·sgn(s)
      + u(t - Delta) - m_hat·y''(t - Delta).
In the ultra-local model (3.7) m_hat = 1/alpha and u(t - Delta) - m_hat·y''(t - Delta) =
-F_hat/alpha (3.8). Our error is e = theta_e - theta_r (3.9), the opposite sign; s, rho and Omega
are odd in e, so with our e the same law reads

  tau = (1/alpha)·( theta_r'' - F_hat - Omega - mu1·s - mu2·sig(s)^beta - k·|Omega|·sgn(s) ),

which gives s' = -mu1·s - mu2·sig(s)^beta - k·|Omega|·sgn(s) + (F - F_hat).

Symbols the paper leaves undefined (docs/errata.md#e12); our choices:
* Omega = r1·e' + r2·rho'(e)·e' (so that s' = e'' + Omega).
* rho(e) = sig(e)^gamma for |e| >= e0 and, inside the band |e| < e0, the C^1 odd polynomial
  l1·e + l2·e·|e| with l1 = (2 - gamma)·e0^(gamma-1), l2 = (gamma - 1)·e0^(gamma-2) (standard
  nonsingular terminal sliding mode: rho' stays finite at e = 0). gamma = ``tde_smc.gamma``
  (default 0.5), e0 = ``tde_smc.band`` (default 1e-4 rad).
* k(sigma) is the constant gain k = sigma (the paper's sigma = 0.25).
* sgn(0) = 0.
"""
from __future__ import annotations

import math

from ulpes_common.paramspec import ParamSpec
from ulpes_control.laws.base import (
    ControlLaw,
    LawInputs,
    LawOutput,
    Tunable,
    register_law,
)


@register_law("tde_smc")
class TdeSmc(ControlLaw):
    """TDE-SMC (4.1) in the ultra-local-model form (module docstring)."""

    PARAMS = (
        ParamSpec("tde_smc.r1", 50.0, "r1 in (4.1): linear sliding-surface gain", "1/s",
                  0.0, math.inf, low_open=True),
        ParamSpec("tde_smc.r2", 1.0, "r2 in (4.1): gain of the terminal term rho(e)",
                  "rad^(1-gamma)/s", 0.0, math.inf),
        ParamSpec("tde_smc.sigma", 0.25, "sigma in (4.1): k(sigma) = sigma, gain of the "
                  "|Omega|·sgn(s) robust term", "", 0.0, math.inf),
        ParamSpec("tde_smc.mu1", 100.0, "mu1 in (4.1): linear reaching gain", "1/s",
                  0.0, math.inf, low_open=True),
        ParamSpec("tde_smc.mu2", 10.0, "mu2 in (4.1): power reaching gain",
                  "(rad/s)^(1-beta)/s", 0.0, math.inf),
        ParamSpec("tde_smc.beta", 0.8, "beta in (4.1): power of the reaching term sig(s)^beta",
                  "", 0.0, 1.0, low_open=True, high_open=True),
        ParamSpec("tde_smc.gamma", 0.5, "gamma: power of the terminal term rho(e) = sig(e)^gamma "
                  "(not given by the paper)", "", 0.0, 1.0, low_open=True, high_open=True),
        ParamSpec("tde_smc.band", 1e-4, "e0: half-width of the band where rho(e) is the C^1 "
                  "polynomial blend (not given by the paper)", "rad", 0.0, math.inf,
                  low_open=True),
    )
    #: the gains a tuner may change (scripts/tune.py); the powers beta, gamma and the blend band
    #: are the law's structure
    TUNABLE = (
        Tunable("tde_smc.r1", 1.0, 1000.0, "log"),
        Tunable("tde_smc.r2", 0.01, 100.0, "log"),
        Tunable("tde_smc.sigma", 0.005, 10.0, "log"),
        Tunable("tde_smc.mu1", 1.0, 1e4, "log"),
        Tunable("tde_smc.mu2", 0.1, 1000.0, "log"),
    )

    def __init__(self, params, common):
        super().__init__(params, common)
        pr = self.params
        self.r1, self.r2 = pr["tde_smc.r1"], pr["tde_smc.r2"]
        self.k, self.mu1, self.mu2 = pr["tde_smc.sigma"], pr["tde_smc.mu1"], pr["tde_smc.mu2"]
        self.beta, self.gamma = pr["tde_smc.beta"], pr["tde_smc.gamma"]
        self.band = pr["tde_smc.band"]
        self._l1 = (2.0 - self.gamma) * self.band ** (self.gamma - 1.0)
        self._l2 = (self.gamma - 1.0) * self.band ** (self.gamma - 2.0)
        self._inv_alpha = 1.0 / common.alpha

    def terminal(self, e: float) -> tuple[float, float]:
        """(rho(e), d rho/de): sig(e)^gamma outside the band, C^1 polynomial inside."""
        a = abs(e)
        if a >= self.band:
            return math.copysign(a ** self.gamma, e), self.gamma * a ** (self.gamma - 1.0)
        return self._l1 * e + self._l2 * e * a, self._l1 + 2.0 * self._l2 * a

    def update(self, inputs: LawInputs) -> LawOutput:
        """tau_c of (4.1) per joint for one control step."""
        torques = []
        for j in range(self.joints):
            e = inputs.exo_position[j] - inputs.reference_position[j]
            e_rate = inputs.exo_velocity[j] - inputs.reference_velocity[j]
            rho, rho_slope = self.terminal(e)
            s = e_rate + self.r1 * e + self.r2 * rho
            omega = (self.r1 + self.r2 * rho_slope) * e_rate
            sgn_s = (s > 0.0) - (s < 0.0)
            accel = (inputs.reference_acceleration[j] - inputs.lumped_estimate[j] - omega
                     - self.mu1 * s - self.mu2 * math.copysign(abs(s) ** self.beta, s)
                     - self.k * abs(omega) * sgn_s)
            torques.append(self._inv_alpha * accel)
        return self.output(inputs, torques)
