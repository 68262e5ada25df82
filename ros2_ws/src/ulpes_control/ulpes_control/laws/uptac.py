"""UPTAC: the ULM-based predefined-time controller (3.45) with the adaptive law (3.47).

Per joint i (index dropped), with [x]^a = |x|^a·sgn(x), r2 = r1 - eps, r3 = r2 - eps:

* tracking error e = theta_e - theta_r (3.9), e' = theta_e' - theta_r'
* shifting errors (3.15), corrected (docs/errata.md#e4): z1 = g_s·e, z2 = g_s·(e' - alpha·q),
  so that z1' = g_s'·e + z2 + alpha·g_s·q exactly as in (3.16)
* s1 = [z1]^(sigma/r1); a = 1 (lower funnel mu_el) for z1 <= 0, a = 0 (upper mu_eu) for z1 > 0
* barrier factor Xi = sec^2(pi·x/2), x = (|z1|/mu)^((2p+eps)/r1) clipped to ``funnel.barrier_clip``
  (Psi_1 for a = 1, Psi_2 for a = 0; (3.19))
* lambda1 = lambda0 + 2·(mu_M/mu_m)·|s1|^(eps/sigma) with mu_M = max|mu'| = 2·mu0/T_d and
  mu_m = mu_inf of the active side (Assumption 3.3, (3.25))
* virtual control z2* = -lambda1·[s1]^(r2/sigma); s2 = [z2]^(sigma/r2) - [z2*]^(sigma/r2)
* c1 = 2^(-r2/sigma)·(r2/p)·((2p-r2)·2^(2-r2/sigma)/(p·lambda0))^((2p-r2)/r2)   (3.32)
* c2 = |d(lambda1^(sigma/r2))/dz1 · z1|
     = (sigma/r2)·lambda1^(sigma/r2-1)·2(mu_M/mu_m)·(eps/r1)·|z1|^(eps/r1)       (3.34)
* b1 = c2, b2 = c2·lambda1 (3.37);
  c3 = b1·(r2/(sigma-eps))·(b1·(sigma-r1)/(sigma-eps))^((sigma-r1)/r2)
  (3.38, exponent corrected, see below); c4 = b2 + 1 (3.39)
* c5 = 2^(1-r2/sigma)·((2p-r3)/sigma)·c4·((2p+eps-sigma)/(2p))
       ·(2^(2-r2/sigma)·(2p-r3)·(sigma-eps)·c4/(lambda0·sigma·p))^((sigma-eps)/(2p+eps-sigma))
  (3.41)
* c6 = c5 + ((2p-r3)/sigma)·2^(1-r2/sigma)·c3 (3.42); lambda2 = c1 + c6 + lambda0/2 (3.45)
* control (3.45), corrected (docs/errata.md#e5, #e6):
  tau_v = -(1/alpha)·( F_hat - theta_r'' + alpha·phi·q + zeta_hat
          + (1/g_s)·(lambda2·[s2]^(r3/sigma) + g_s'·(e' - alpha·q))
          + (1/g_s)·( ((2p-r3)/sigma)·2^(1-r2/sigma)·c2·|s1|^(1-r1/sigma)·|s2|^(r2/sigma-1)
                    + |s1|^((2p-r2)/sigma)·|s2|^((r3-2p)/sigma) )·sgn(s2)·|g_s'·e + alpha·g_s·q| )
* adaptive law (3.47): zeta_hat' = (1/eta)·g_s·Xi·[s2]^((2p-r3)/sigma)

Choices where the paper has typos or gaps (also in doc/inner_loop.md):

1. z2 = g_s·(e' - alpha·q) (docs/errata.md#e4).
2. The g_s' term: with this z2, z2' = g_s·(F - theta_r'' + alpha·tau_v + alpha·phi·q)
   + g_s'·(e' - alpha·q). The printed (1/g_s)·g_s'·z2 would leave g_s'·z2·(1/g_s - 1) uncancelled,
   so the term inside the (1/g_s)(...) bracket is g_s'·(e' - alpha·q) (= g_s'·z2/g_s): it cancels
   exactly (docs/errata.md#e5).
3. |g_s'·z1 + g_s·q| -> |g_s'·e + alpha·g_s·q| (the z1' term of (3.16)), and the whole
   q-compensation term is multiplied by sgn(s2) (docs/errata.md#e6: needed for (3.44) ->
   (3.46)). Its factors |s2|^(negative) are floored: sgn(s2)·|s2|^k becomes s2·f^(k-1) for |s2| < f
   (``uptac.s2_floor``), i.e. a linear ramp through 0 that meets sgn(s2)·|s2|^k at |s2| = f.
   This keeps the term bounded and continuous (a plain sgn with a floor would still switch by
   the full floored magnitude at s2 = 0 and chatter).
4. c2 as defined under (3.34), derived analytically (above). Note (3.34)'s bound drops the
   lambda1^(sigma/r2)·d[s1]/dz1 part of d[z2*]^(sigma/r2)/dz1; we implement c2 as printed.
5. c3: Young's inequality (Lemma 3.2) with exponents y1 = (sigma-r1)/sigma, y2 = r2/sigma gives
   the power (sigma-r1)/r2 = y1/y2, not the printed (sigma-r2)/r2. With the printed power c3 = 0
   when sigma = r1 (the paper's Case 1), which drops the b1·|s2|^(r2/sigma) term entirely; the
   corrected power gives c3 = b1 there (0^0 = 1), which is what the inequality needs.
6. The barrier argument is clipped (``funnel.barrier_clip``) and the clip flagged as a
   violation; Xi appears only in the adaptive law, so the clip bounds zeta_hat's rate.
7. (3.47) is integrated by explicit Euler exactly as printed (no leakage by default);
   ``uptac.adaptive_leakage`` (default 0, i.e. off) adds -leakage·zeta_hat, and
   ``uptac.adaptive_limit`` projects zeta_hat onto [-limit, limit] so it can never wind up to
   non-finite values. Both are documented deviations, inactive at their defaults in normal runs.
"""
from __future__ import annotations

import math

from ulpes_common.paramspec import ParamSpec, require
from ulpes_control.laws.base import (
    ControlLaw,
    LawInputs,
    LawOutput,
    Tunable,
    register_law,
)

_HALF_PI = 0.5 * math.pi
_copysign, _cos, _isfinite = math.copysign, math.cos, math.isfinite  # bound once: per-step calls


@register_law("uptac")
class Uptac(ControlLaw):
    """UPTAC (3.45) + adaptive law (3.47); see the module docstring for every term and choice."""

    USES_AUXILIARY = True
    PARAMS = (
        ParamSpec("uptac.p", 1.0, "p in (3.17)-(3.47): homogeneity power; p >= sigma >= r1", "",
                  0.0, math.inf, low_open=True),
        ParamSpec("uptac.sigma", 1.0, "sigma in (3.19)-(3.47): s1 = [z1]^(sigma/r1); "
                  "p >= sigma >= r1", "", 0.0, math.inf, low_open=True),
        ParamSpec("uptac.r1", 1.0, "r1 in (3.17): r2 = r1 - eps, r3 = r2 - eps; "
                  "sigma >= r1 > 3·eps (so r1 > r2 > r3 > eps > 0)", "", 0.0, math.inf,
                  low_open=True),
        ParamSpec("uptac.epsilon", 1.0 / 9.0, "eps in (3.17): exponent step; r1 > 3·eps > 0 "
                  "(docs/errata.md#n3: 1/5 is markedly gentler than the paper's 1/9)", "", 0.0,
                  math.inf, low_open=True),
        ParamSpec("uptac.lambda0", [10.0, 10.0], "lambda_0,i in (3.25): base gain per joint",
                  "", 0.0, math.inf, low_open=True, length=2),
        ParamSpec("uptac.eta", 1.0, "eta in (3.27)/(3.47): adaptation rate 1/eta", "",
                  0.0, math.inf, low_open=True),
        ParamSpec("uptac.s2_floor", 1e-3, "floor f of |s2| in the negative powers of the "
                  "q-compensation term of (3.45) (docs/errata.md#e6); linear ramp through 0 "
                  "below it",
                  "(rad/s)^(sigma/r2)", 0.0, math.inf, low_open=True),
        ParamSpec("uptac.adaptive_leakage", 0.0, "leakage k in zeta_hat' = (3.47) - k·zeta_hat; "
                  "0 = as printed (a deviation when > 0)", "1/s", 0.0, math.inf),
        ParamSpec("uptac.adaptive_limit", 1000.0, "projection bound |zeta_hat| <= limit of the "
                  "adaptive estimate (3.47) (safety net against wind-up)", "rad/s^2",
                  0.0, math.inf, low_open=True),
    )
    #: the gains a tuner may change (scripts/tune.py): the base gain and the adaptation rate;
    #: the homogeneity powers p, sigma, r1, eps (coupled by p >= sigma >= r1 > 3 eps) and the
    #: safety settings (s2 floor, leakage, projection) are the law's structure, not gains
    TUNABLE = (
        Tunable("uptac.lambda0", 0.5, 500.0, "log"),
        Tunable("uptac.eta", 0.01, 100.0, "log"),
    )

    def __init__(self, params, common):
        super().__init__(params, common)
        p, sigma = self.params["uptac.p"], self.params["uptac.sigma"]
        r1, eps = self.params["uptac.r1"], self.params["uptac.epsilon"]
        require(p >= sigma, "uptac.p", p, f">= uptac.sigma = {sigma:g} (p >= sigma >= r1)")
        require(sigma >= r1, "uptac.sigma", sigma, f">= uptac.r1 = {r1:g} (p >= sigma >= r1)")
        require(r1 > 3.0 * eps, "uptac.epsilon", eps,
                f"(0, r1/3) = (0, {r1 / 3.0:g}) so that r1 > r2 > r3 > eps > 0")
        r2, r3 = r1 - eps, r1 - 2.0 * eps
        self.r2, self.r3 = r2, r3
        self._inv_alpha = 1.0 / common.alpha
        # exponents
        self._k_barrier = (2.0 * p + eps) / r1
        self._clip_ratio = common.barrier_clip ** (1.0 / self._k_barrier)
        self._k_s1 = sigma / r1
        self._k_lam = eps / sigma
        self._k_s2 = sigma / r2
        self._k_ctrl = r3 / sigma
        self._k_adapt = (2.0 * p - r3) / sigma
        self._k_comp1_s1 = 1.0 - r1 / sigma
        self._k_comp1_s2 = r2 / sigma - 1.0          # < 0
        self._k_comp2_s1 = (2.0 * p - r2) / sigma
        self._k_comp2_s2 = (r3 - 2.0 * p) / sigma    # < 0
        self._k_c3 = (sigma - r1) / r2
        self._k_c5 = (sigma - eps) / (2.0 * p + eps - sigma)
        # constant factors
        two_a = 2.0 ** (1.0 - r2 / sigma)
        self._comp1_gain = (2.0 * p - r3) / sigma * two_a        # also the c3 factor in c6
        self._c2_gain = (sigma / r2) * (eps / r1)
        self._c3_ratio = r2 / (sigma - eps)
        self._c3_base = (sigma - r1) / (sigma - eps)
        self._c5_gain = two_a * (2.0 * p - r3) / sigma * (2.0 * p + eps - sigma) / (2.0 * p)
        lambda0 = self.params["uptac.lambda0"]
        self._lambda0 = tuple(lambda0)
        self._c1 = tuple(2.0 ** (-r2 / sigma) * (r2 / p)
                         * ((2.0 * p - r2) * 2.0 ** (2.0 - r2 / sigma) / (p * l0))
                         ** ((2.0 * p - r2) / r2) for l0 in lambda0)
        self._c5_inner = tuple(2.0 ** (2.0 - r2 / sigma) * (2.0 * p - r3) * (sigma - eps)
                               / (l0 * sigma * p) for l0 in lambda0)
        # lambda1 slopes 2·mu_M/mu_m (Assumption 3.3: mu_M = 2·mu0/T_d, mu_m = mu_inf)
        lo, up = common.funnel_lower, common.funnel_upper
        self._slope_lower = tuple(float(2.0 * m / n)
                                  for m, n in zip(lo.rate_bound, lo.lower_bound, strict=True))
        self._slope_upper = tuple(float(2.0 * m / n)
                                  for m, n in zip(up.rate_bound, up.lower_bound, strict=True))
        floor = self.params["uptac.s2_floor"]
        self._s2_floor = floor
        self._floor_comp1 = floor ** (self._k_comp1_s2 - 1.0)
        self._floor_comp2 = floor ** (self._k_comp2_s2 - 1.0)
        self._inv_eta = 1.0 / self.params["uptac.eta"]
        self._leakage = self.params["uptac.adaptive_leakage"]
        self._zeta_limit = self.params["uptac.adaptive_limit"]
        # Products the step would form anew each time (the same values: a·b is a·b).
        self._alpha = common.alpha
        # Per joint: (slope_lower, slope_upper, lambda0, c5_inner, c1, lambda0/2, alpha·phi).
        self._joint_constants = tuple(zip(
            self._slope_lower, self._slope_upper, self._lambda0, self._c5_inner, self._c1,
            (0.5 * l0 for l0 in lambda0), (common.alpha * phi for phi in common.phi),
            strict=True))
        self._step_constants = (
            self._k_barrier, self._k_s1, self._k_lam, self._k_s2, self._k_adapt,
            self._k_comp1_s1, self._k_comp2_s1, self._k_c3, self._k_c5, self._comp1_gain,
            self._c2_gain, self._c3_ratio, self._c3_base, self._c5_gain, self._inv_eta)
        self.reset()

    def reset(self) -> None:
        """Zero the adaptive estimates of (3.47) and forget the frozen step terms."""
        self.adaptive_estimate = (0.0,) * self.joints
        self._adaptive_rate = (0.0,) * self.joints
        self._frozen = [None] * self.joints
        self.gain_lambda2 = (0.0,) * self.joints   # last lambda2 per joint (for inspection)
        self.last_s2 = 0.0   # s2 of the last torque_given_auxiliary

    def torque_given_auxiliary(self, joint: int, auxiliary: float,
                               velocity_change: float = 0.0) -> float:
        """tau_v of (3.45) for ``joint`` at q = ``auxiliary`` and error rate e' +
        ``velocity_change``, with the joint's terms frozen by the last update (see ControlLaw);
        its s2 is left in ``last_s2`` (update needs it for the adaptive law)."""
        (g, g_rate, e_rate, base, lam2, w_star, comp1, comp2, alpha_phi, alpha_g,
         g_rate_e) = self._frozen[joint]
        z2_over_g = e_rate + velocity_change - self._alpha * auxiliary   # z2/g_s = e' - alpha·q
        z2 = g * z2_over_g
        s2 = _copysign(abs(z2) ** self._k_s2, z2) - w_star
        abs_s2 = abs(s2)
        if abs_s2 >= self._s2_floor:
            ramp1 = _copysign(abs_s2 ** self._k_comp1_s2, s2)
            ramp2 = _copysign(abs_s2 ** self._k_comp2_s2, s2)
        else:  # floored: linear through 0, continuous at |s2| = floor
            ramp1 = s2 * self._floor_comp1
            ramp2 = s2 * self._floor_comp2
        q_comp = (comp1 * ramp1 + comp2 * ramp2) * abs(g_rate_e + alpha_g * auxiliary)
        drive = lam2 * _copysign(abs_s2 ** self._k_ctrl, s2) + g_rate * z2_over_g
        self.last_s2 = s2
        return -self._inv_alpha * (base + alpha_phi * auxiliary + (drive + q_comp) / g)

    def update(self, inputs: LawInputs) -> LawOutput:
        """tau_v of (3.45) per joint; first advances the adaptive law (3.47) over the last dt."""
        dt = inputs.dt
        if dt > 0.0:  # explicit Euler of (3.47) over the interval that just ended
            limit, leak = self._zeta_limit, self._leakage
            zeta = []
            for z, rate in zip(self.adaptive_estimate, self._adaptive_rate, strict=True):
                z += dt * (rate - leak * z)
                zeta.append(limit if z > limit else -limit if z < -limit else z)
            self.adaptive_estimate = tuple(zeta)
        g, g_rate = inputs.shifting, inputs.shifting_rate
        alpha_g = self._alpha * g
        clip, clip_ratio = self.context.barrier_clip, self._clip_ratio
        (k_barrier, k_s1, k_lam, k_s2, k_adapt, k_comp1_s1, k_comp2_s1, k_c3, k_c5, comp1_gain,
         c2_gain, c3_ratio, c3_base, c5_gain, inv_eta) = self._step_constants
        exo_position, exo_velocity = inputs.exo_position, inputs.exo_velocity
        ref_position, ref_velocity = inputs.reference_position, inputs.reference_velocity
        ref_acceleration, lumped = inputs.reference_acceleration, inputs.lumped_estimate
        lower, upper, auxiliary = inputs.funnel_lower, inputs.funnel_upper, inputs.auxiliary
        zeta, frozen_terms, torque = (self.adaptive_estimate, self._frozen,
                                      self.torque_given_auxiliary)
        torques, violations, rates, gains = [], [], [], []
        for j, (slope_lower, slope_upper, lambda0, c5_inner, c1, half_lambda0,
                alpha_phi) in enumerate(self._joint_constants):
            e = exo_position[j] - ref_position[j]
            e_rate = exo_velocity[j] - ref_velocity[j]
            z1 = g * e
            if z1 <= 0.0:
                mu, slope = lower[j], slope_lower
            else:
                mu, slope = upper[j], slope_upper
            ratio = abs(z1) / mu
            violated = ratio >= clip_ratio   # x = ratio^k >= clip, without overflow
            x = clip if violated else ratio ** k_barrier
            cos_x = _cos(_HALF_PI * x)
            xi = 1.0 / (cos_x * cos_x)
            abs_s1 = abs(z1) ** k_s1
            lam_term = slope * abs_s1 ** k_lam
            lam1 = lambda0 + lam_term
            lam1_pow = lam1 ** k_s2
            w_star = -_copysign(lam1_pow * abs_s1, z1)     # [z2*]^(sigma/r2)
            c2 = c2_gain * lam1_pow / lam1 * lam_term
            c3 = c2 * c3_ratio * (c2 * c3_base) ** k_c3
            c4 = c2 * lam1 + 1.0
            c5 = c5_gain * c4 * (c5_inner * c4) ** k_c5
            lam2 = c1 + c5 + comp1_gain * c3 + half_lambda0
            comp1 = comp1_gain * c2 * abs_s1 ** k_comp1_s1
            comp2 = abs_s1 ** k_comp2_s1
            base = lumped[j] - ref_acceleration[j] + zeta[j]
            frozen_terms[j] = (g, g_rate, e_rate, base, lam2, w_star, comp1, comp2, alpha_phi,
                               alpha_g, g_rate * e)
            tau = torque(j, auxiliary[j])
            s2 = self.last_s2
            torques.append(tau)
            violations.append(violated)
            gains.append(lam2)
            rates.append(inv_eta * g * xi * _copysign(abs(s2) ** k_adapt, s2))
        self._adaptive_rate = tuple([r if _isfinite(r) else 0.0 for r in rates])
        self.gain_lambda2 = tuple(gains)
        return self.output(inputs, torques, zeta, violations)
