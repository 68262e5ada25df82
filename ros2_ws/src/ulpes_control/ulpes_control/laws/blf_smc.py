"""BLF-SMC (4.2): barrier-Lyapunov-function sliding-mode control (comparison law, Case 1).

Printed (4.2), per joint:
  u = -beta2(s1)·Phi(s1)·[ [s2]^(a/r2) + beta1(s1)^(a/r2)·[s1]^(a/r1) ]^(r3/a)
      - (G(x)/H)·sgn([s2]^(a/r2) + beta1(s1)^(a/r2)·[s1]^(a/r1)).

Symbols the paper leaves undefined (docs/errata.md#e13); our choices:
* s1 = e = theta_e - theta_r, s2 = e' (no shifting function: that is the paper's point of contrast).
* Phi(s1) = sec^2(pi·x/2), x = (|e|/mu)^k, the tan-type barrier factor on the *same* funnels
  (mu = mu_el for e <= 0, mu_eu for e > 0), k = ``blf_smc.barrier_exponent`` (default 2, the
  quadratic tan-BLF tan(pi·e^2/(2·mu^2))); x is clipped to ``funnel.barrier_clip`` and the clip
  flagged as a violation.
* beta1, beta2 constant positive gains (``blf_smc.beta1``, ``blf_smc.beta2``); G(x)/H a constant
  switching gain (G = 10, H = 1 as printed).
* u is the joint torque (N·m) as printed: the law is model-free and uses no TDE. With
  ``blf_smc.use_tde`` true it is placed in the ultra-local model instead,
  tau = (theta_r'' - F_hat + u)/alpha (u then read as an acceleration); off by default.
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

_HALF_PI = 0.5 * math.pi


@register_law("blf_smc")
class BlfSmc(ControlLaw):
    """BLF-SMC (4.2) with constant beta1, beta2, G/H and the sec^2 barrier factor."""

    PARAMS = (
        ParamSpec("blf_smc.r1", 1.0, "r1 in (4.2): power of s1", "", 0.0, math.inf,
                  low_open=True),
        ParamSpec("blf_smc.r2", 8.0 / 9.0, "r2 in (4.2): power of s2", "", 0.0, math.inf,
                  low_open=True),
        ParamSpec("blf_smc.r3", 7.0 / 9.0, "r3 in (4.2): power of the sliding variable", "",
                  0.0, math.inf, low_open=True),
        ParamSpec("blf_smc.a", 1.0, "a in (4.2): homogeneity exponent", "", 0.0, math.inf,
                  low_open=True),
        ParamSpec("blf_smc.beta1", 10.0, "beta1(s1) in (4.2), taken constant: surface gain "
                  "(on it e' = -beta1·[e]^(r2/r1))", "", 0.0, math.inf, low_open=True),
        ParamSpec("blf_smc.beta2", 100.0, "beta2(s1) in (4.2), taken constant: feedback gain",
                  "N*m", 0.0, math.inf, low_open=True),
        ParamSpec("blf_smc.switching_gain", 10.0, "G(x) in (4.2), taken constant", "N*m",
                  0.0, math.inf),
        ParamSpec("blf_smc.input_gain", 1.0, "H in (4.2): input-gain bound dividing G", "",
                  0.0, math.inf, low_open=True),
        ParamSpec("blf_smc.barrier_exponent", 2.0, "k in the barrier argument (|e|/mu)^k of Phi",
                  "", 0.0, math.inf, low_open=True),
        ParamSpec("blf_smc.use_tde", False, "place (4.2) in the ultra-local model with TDE "
                  "(tau = (theta_r'' - F_hat + u)/alpha) instead of using u as the torque", ""),
    )
    #: the gains a tuner may change (scripts/tune.py); the powers r1-r3, a, the barrier exponent
    #: are the law's structure, and H only scales G (G/H), so G alone is searched
    TUNABLE = (
        Tunable("blf_smc.beta1", 0.5, 500.0, "log"),
        Tunable("blf_smc.beta2", 1.0, 1e4, "log"),
        Tunable("blf_smc.switching_gain", 0.01, 100.0, "log"),
    )

    def __init__(self, params, common):
        super().__init__(params, common)
        pr = self.params
        a = pr["blf_smc.a"]
        self._k_s1 = a / pr["blf_smc.r1"]
        self._k_s2 = a / pr["blf_smc.r2"]
        self._k_out = pr["blf_smc.r3"] / a
        self._beta1_pow = pr["blf_smc.beta1"] ** self._k_s2
        self._beta2 = pr["blf_smc.beta2"]
        self._switch = pr["blf_smc.switching_gain"] / pr["blf_smc.input_gain"]
        self._k_barrier = pr["blf_smc.barrier_exponent"]
        self._clip_ratio = common.barrier_clip ** (1.0 / self._k_barrier)
        self._use_tde = pr["blf_smc.use_tde"]
        self._inv_alpha = 1.0 / common.alpha

    def update(self, inputs: LawInputs) -> LawOutput:
        """tau_c of (4.2) per joint for one control step."""
        clip = self.context.barrier_clip
        torques, violations = [], []
        for j in range(self.joints):
            e = inputs.exo_position[j] - inputs.reference_position[j]
            e_rate = inputs.exo_velocity[j] - inputs.reference_velocity[j]
            mu = inputs.funnel_lower[j] if e <= 0.0 else inputs.funnel_upper[j]
            ratio = abs(e) / mu
            violated = ratio >= self._clip_ratio   # x = ratio^k >= clip, without overflow
            x = clip if violated else ratio ** self._k_barrier
            cos_x = math.cos(_HALF_PI * x)
            barrier = 1.0 / (cos_x * cos_x)
            xi = (math.copysign(abs(e_rate) ** self._k_s2, e_rate)
                  + self._beta1_pow * math.copysign(abs(e) ** self._k_s1, e))
            sgn_xi = (xi > 0.0) - (xi < 0.0)
            u = (-self._beta2 * barrier * math.copysign(abs(xi) ** self._k_out, xi)
                 - self._switch * sgn_xi)
            if self._use_tde:
                u = self._inv_alpha * (inputs.reference_acceleration[j]
                                       - inputs.lumped_estimate[j] + u)
            torques.append(u)
            violations.append(violated)
        return self.output(inputs, torques, violation=violations)
