"""Control laws: torques for hand-computed inputs, registry, parameter checks, NaN-freedom.

The expected torques are re-derived here from the paper's formulas (with the corrections of
docs/errata.md, as coded in doc/inner_loop.md), not by calling the laws' helpers.
"""
import math
import random

import pytest

from ulpes_common.paramspec import ParameterError, ParamSpec
from ulpes_control.laws import ControlLaw, LawInputs, available_laws, make_law, register_law
from ulpes_control.laws import base as laws_base


def sig(x, a):
    return math.copysign(abs(x) ** a, x)


def sec2(x):
    return 1.0 / math.cos(math.pi * x / 2) ** 2


def inputs(e, e_rate, *, t=0.7, dt=0.001, ref=(0.1, -0.2), ref_vel=(0.05, 0.03),
           ref_acc=(0.2, 0.1), f_hat=(0.7, -0.3), q=(0.0, 0.0), lower=(7.5e-4, 5e-4),
           upper=(5e-4, 5e-4), g=1.0, g_rate=0.0):
    pos = tuple(r + x for r, x in zip(ref, e, strict=True))
    vel = tuple(r + x for r, x in zip(ref_vel, e_rate, strict=True))
    return LawInputs(t, dt, pos, vel, ref, ref_vel, ref_acc, f_hat, q, lower, upper,
                     (0.0, 0.0), (0.0, 0.0), g, g_rate)


# ---------------------------------------------------------------- registry


def test_builtin_laws_are_registered():
    assert {"uptac", "tde_smc", "blf_smc", "ipd"} <= set(available_laws())


def test_unknown_law_raises_naming_law():
    with pytest.raises(ParameterError) as err:
        make_law("no_such_law")
    assert err.value.name == "law"


@pytest.fixture
def user_law():
    name = "test_user_pd"

    @register_law(name)
    class UserPd(ControlLaw):
        PARAMS = (ParamSpec(f"{name}.kp", 100.0, "stiffness", "1/s^2", 0.0, math.inf),)

        def update(self, inp):
            kp = self.params[f"{name}.kp"]
            return self.output(inp, tuple(-kp * (inp.exo_position[j] - inp.reference_position[j])
                                          for j in range(2)))

    yield name, UserPd
    laws_base._REGISTRY.pop(name)


def test_a_user_law_is_one_registered_class(user_law):
    from ulpes_control.inner_loop import InnerLoopController, inner_loop_params
    name, cls = user_law
    assert name in available_laws()
    specs = {s.name: s for s in inner_loop_params()}
    assert name in specs["law"].choices and f"{name}.kp" in specs
    law = make_law(name, {f"{name}.kp": 50.0})
    out = law.update(inputs((0.01, -0.02), (0.0, 0.0)))
    assert out.torque == pytest.approx((-0.5, 1.0))
    ctrl = InnerLoopController({"law": name, f"{name}.kp": 10.0})
    o = ctrl.update(0.0, (0.1, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0), (0.0, 0.0))
    assert o.law == name and o.torque_unsaturated == pytest.approx((-1.0, 0.0))
    with pytest.raises(ParameterError) as err:
        make_law(name, {f"{name}.kq": 1.0})                 # typo in its own namespace
    assert err.value.name == f"{name}.kq"


def test_registering_a_second_class_under_a_taken_name_fails(user_law):
    name, _ = user_law
    with pytest.raises(ValueError):
        @register_law(name)
        class Other(ControlLaw):
            pass


def test_law_parameters_must_carry_the_law_prefix():
    with pytest.raises(ValueError):
        @register_law("test_bad_prefix")
        class Bad(ControlLaw):
            PARAMS = (ParamSpec("kp", 1.0, "x"),)
    assert "test_bad_prefix" not in available_laws()


# ------------------------------------------------------ iPD (4.3), sign of docs/errata.md#e11


def test_ipd_torque_by_hand():
    law = make_law("ipd", {"tde.alpha": 0.5})
    inp = inputs((0.01, -0.002), (0.1, -0.3))
    out = law.update(inp)
    # tau = -(F_hat - theta_r'' + Kp e + Kd e')/alpha
    expected = (-(0.7 - 0.2 + 4000 * 0.01 + 50 * 0.1) / 0.5,
                -(-0.3 - 0.1 + 4000 * -0.002 + 50 * -0.3) / 0.5)
    assert out.torque == pytest.approx(expected, rel=1e-12)
    assert out.adaptive_estimate == (0.0, 0.0)


# ---------------------------------------------------------------- TDE-SMC (4.1)


def test_tde_smc_torque_by_hand():
    law = make_law("tde_smc", {"tde.alpha": 1.25})
    inp = inputs((0.01, 5e-5), (0.2, -0.01))
    out = law.update(inp)
    r1, r2, k, mu1, mu2, beta, gamma, e0 = 50, 1, 0.25, 100, 10, 0.8, 0.5, 1e-4
    # joint 0 outside the band: rho = sig(e)^gamma
    e, ed = 0.01, 0.2
    rho, drho = e ** gamma, gamma * e ** (gamma - 1)
    s = ed + r1 * e + r2 * rho
    omega = r1 * ed + r2 * drho * ed
    tau0 = (0.2 - 0.7 - omega - mu1 * s - mu2 * s ** beta - k * abs(omega)) / 1.25
    # joint 1 inside the band: rho = l1 e + l2 e|e|
    e, ed = 5e-5, -0.01
    l1, l2 = (2 - gamma) * e0 ** (gamma - 1), (gamma - 1) * e0 ** (gamma - 2)
    rho, drho = l1 * e + l2 * e * abs(e), l1 + 2 * l2 * abs(e)
    s = ed + r1 * e + r2 * rho
    omega = r1 * ed + r2 * drho * ed
    tau1 = (0.1 + 0.3 - omega - mu1 * s - mu2 * sig(s, beta)
            - k * abs(omega) * math.copysign(1, s)) / 1.25
    assert out.torque == pytest.approx((tau0, tau1), rel=1e-12)


def test_tde_smc_terminal_term_is_c1_at_the_band_edge():
    law = make_law("tde_smc")
    e0 = 1e-4
    for edge in (e0, -e0):
        inside, outside = law.terminal(edge * (1 - 1e-12)), law.terminal(edge)
        assert inside[0] == pytest.approx(outside[0], rel=1e-9)
        assert inside[1] == pytest.approx(outside[1], rel=1e-9)
    assert law.terminal(0.0) == (0.0, pytest.approx(1.5 * e0 ** -0.5))   # finite slope at 0


# ---------------------------------------------------------------- BLF-SMC (4.2)


def test_blf_smc_torque_by_hand():
    law = make_law("blf_smc")
    inp = inputs((-2e-4, 3e-4), (0.01, -0.05))
    out = law.update(inp)
    r1, r2, r3, a, beta1, beta2, gh = 1, 8 / 9, 7 / 9, 1, 10, 100, 10
    expected = []
    for e, ed, mu in ((-2e-4, 0.01, 7.5e-4), (3e-4, -0.05, 5e-4)):   # lower for e<=0, upper e>0
        phi = sec2((abs(e) / mu) ** 2)
        xi = sig(ed, a / r2) + beta1 ** (a / r2) * sig(e, a / r1)
        expected.append(-beta2 * phi * sig(xi, r3 / a) - gh * math.copysign(1, xi))
    assert out.torque == pytest.approx(tuple(expected), rel=1e-12)
    assert out.funnel_violation == (False, False)

    with_tde = make_law("blf_smc", {"blf_smc.use_tde": True, "tde.alpha": 2.0}).update(inp)
    assert with_tde.torque == pytest.approx(
        ((0.2 - 0.7 + expected[0]) / 2.0, (0.1 + 0.3 + expected[1]) / 2.0), rel=1e-12)


def test_blf_smc_at_the_funnel_is_clipped_and_flagged():
    law = make_law("blf_smc")
    out = law.update(inputs((-7.5e-4, 0.3), (0.0, 0.0)))
    assert out.funnel_violation == (True, True)
    phi = sec2(0.995)
    assert out.torque[0] == pytest.approx(-100 * phi * sig(10 ** (9 / 8) * -7.5e-4, 7 / 9) + 10)
    assert all(math.isfinite(t) for t in out.torque)


# ---------------------------------------------------------------- UPTAC (3.45), p = sigma = r1 = 1


def uptac_by_hand(e, ed, q, g, gd, f_hat, acc, lam0, k, alpha, phi, zeta=0.0, floor=1e-3):
    """(3.45) with p = sigma = r1 = 1, eps = 1/9 (r2 = 8/9, r3 = 7/9), docs/errata.md E4-E7."""
    z1 = g * e
    z2 = g * (ed - alpha * q)
    lam1 = lam0 + k * abs(z1) ** (1 / 9)
    z2_star = -lam1 * sig(z1, 8 / 9)
    s2 = sig(z2, 9 / 8) - sig(z2_star, 9 / 8)
    c1 = 2 ** (-8 / 9) * (8 / 9) * ((10 / 9) * 2 ** (10 / 9) / lam0) ** (5 / 4)
    c2 = (9 / 8) * lam1 ** (1 / 8) * k * (1 / 9) * abs(z1) ** (1 / 9)
    c3 = c2                        # sigma = r1: b1·(r2/(sigma - eps))·(0)^0 = b1
    c4 = c2 * lam1 + 1
    c5 = (2 ** (1 / 9) * (11 / 9) * c4 * (10 / 9) / 2
          * (2 ** (10 / 9) * (11 / 9) * (8 / 9) * c4 / lam0) ** 0.8)
    c6 = c5 + (11 / 9) * 2 ** (1 / 9) * c3
    lam2 = c1 + c6 + lam0 / 2
    if abs(s2) >= floor:
        m1, m2 = sig(s2, -1 / 9), sig(s2, -11 / 9)
    else:
        m1, m2 = s2 * floor ** (-10 / 9), s2 * floor ** (-20 / 9)
    comp = (((11 / 9) * 2 ** (1 / 9) * c2 * m1 + abs(z1) ** (10 / 9) * m2)
            * abs(gd * e + alpha * g * q))
    tau = -(f_hat - acc + alpha * phi * q + zeta
            + (lam2 * sig(s2, 7 / 9) + gd * (ed - alpha * q)) / g + comp / g) / alpha
    return tau, s2


# slopes 2·mu_M/mu_m of lambda1, mu_M = 2·mu0/T_d (T_d = 0.5), mu_m = mu_inf (Case 1 funnels)
K_LOWER_SHOULDER = 2 * (2 * 2e-3 / 0.5) / 7.5e-4
K_UPPER_ELBOW = 2 * (2 * 2e-3 / 0.5) / 5e-4


def test_uptac_torque_by_hand_case1_exponents():
    law = make_law("uptac", {"tde.alpha": 0.8, "uptac.lambda0": [10.0, 6.0]})
    g, gd = 0.41, 2.0                       # t = 0.2: g = t/T_s + c, g' = 1/T_s
    e, ed, q = (-3e-4, 5e-4), (0.01, -0.02), (0.01, -0.02)
    out = law.update(inputs(e, ed, q=q, g=g, g_rate=gd, lower=(1.5e-3, 1.6e-3),
                            upper=(1.4e-3, 1.2e-3)))
    tau0, s20 = uptac_by_hand(e[0], ed[0], q[0], g, gd, 0.7, 0.2, 10.0, K_LOWER_SHOULDER, 0.8, 100)
    tau1, s21 = uptac_by_hand(e[1], ed[1], q[1], g, gd, -0.3, 0.1, 6.0, K_UPPER_ELBOW, 0.8, 100)
    assert abs(s20) > 1e-3 and abs(s21) > 1e-3          # the power branch of the floor
    assert out.torque == pytest.approx((tau0, tau1), rel=1e-10)
    assert out.funnel_violation == (False, False)
    # the law's torque for another auxiliary state, as used by the auxiliary substeps
    tau_q, _ = uptac_by_hand(e[0], ed[0], 0.05, g, gd, 0.7, 0.2, 10.0, K_LOWER_SHOULDER, 0.8, 100)
    assert law.torque_given_auxiliary(0, 0.05) == pytest.approx(tau_q, rel=1e-10)


def test_uptac_torque_by_hand_inside_the_s2_floor():
    law = make_law("uptac")
    g, gd, e, q = 0.8, 2.0, 2e-4, 0.003
    z1 = g * e
    lam1 = 10 + 2 * (2 * 3e-3 / 0.5) / 5e-4 * abs(z1) ** (1 / 9)     # upper side, shoulder
    z2_star = -lam1 * sig(z1, 8 / 9)
    ed = q + z2_star / g * 1.001                                        # s2 just off 0
    out = law.update(inputs((e, e), (ed, ed), q=(q, q), g=g, g_rate=gd))
    tau0, s2 = uptac_by_hand(e, ed, q, g, gd, 0.7, 0.2, 10.0, 2 * (2 * 3e-3 / 0.5) / 5e-4, 1.0, 100)
    assert 0 < abs(s2) < 1e-3
    assert out.torque[0] == pytest.approx(tau0, rel=1e-10)


def test_uptac_adaptive_law_by_hand():
    law = make_law("uptac", {"uptac.eta": 0.5})
    e, ed = (-3e-4, 2e-4), (0.02, -0.01)
    lower, upper = (1e-3, 9e-4), (8e-4, 6e-4)
    first = law.update(inputs(e, ed, lower=lower, upper=upper, dt=0.0))
    assert first.adaptive_estimate == (0.0, 0.0)
    second = law.update(inputs(e, ed, lower=lower, upper=upper, dt=0.002))
    k_sides = (K_LOWER_SHOULDER, K_UPPER_ELBOW)
    for j, mu in enumerate((lower[0], upper[1])):
        _, s2 = uptac_by_hand(e[j], ed[j], 0.0, 1.0, 0.0, 0, 0, 10.0, k_sides[j], 1.0, 100)
        xi = sec2((abs(e[j]) / mu) ** (19 / 9))                   # (2p + eps)/r1 = 19/9
        # (3.47): dt·(1/eta)·g·Xi·[s2]^(11/9)
        expected = 0.002 * (1 / 0.5) * 1.0 * xi * sig(s2, 11 / 9)
        assert second.adaptive_estimate[j] == pytest.approx(expected, rel=1e-10)
        assert expected != 0.0
    # zeta_hat enters the torque: tau = ... - zeta_hat/alpha
    tau0, _ = uptac_by_hand(e[0], ed[0], 0.0, 1.0, 0.0, 0.7, 0.2, 10.0, K_LOWER_SHOULDER, 1.0,
                            100, zeta=second.adaptive_estimate[0])
    assert second.torque[0] == pytest.approx(tau0, rel=1e-10)


def test_uptac_at_the_funnel_is_clipped_flagged_and_finite():
    law = make_law("uptac")
    out = law.update(inputs((-7.5e-4, 2.0), (0.0, -5.0), lower=(7.5e-4, 5e-4)))
    assert out.funnel_violation == (True, True)
    assert all(math.isfinite(v) for v in out.torque)
    out = law.update(inputs((-7.5e-4, 2.0), (0.0, -5.0)))
    assert all(math.isfinite(v) for v in out.adaptive_estimate)


def test_uptac_torque_is_continuous_through_s2_zero():
    law = make_law("uptac")
    g, e, q = 1.0, 3e-4, 0.001
    z1 = g * e
    lam1 = 10 + 2 * (2 * 3e-3 / 0.5) / 5e-4 * abs(z1) ** (1 / 9)
    ed0 = q + (-lam1 * sig(z1, 8 / 9)) / g          # s2 = 0 here
    torques = [law.update(inputs((e, e), (ed0 + d, ed0 + d), q=(q, q), g=g)).torque[0]
               for d in (-1e-9, 0.0, 1e-9)]
    assert max(torques) - min(torques) < 1e-3


# ---------------------------------------------------------------- UPTAC, general exponents


GENERAL = {"uptac.p": 2.0, "uptac.sigma": 1.5, "uptac.r1": 1.2}


def test_uptac_general_exponents_oppose_the_error():
    law = make_law("uptac", GENERAL)
    zero = dict(f_hat=(0.0, 0.0), ref_acc=(0.0, 0.0))
    for e, ed in [(1e-4, 0.0), (-1e-4, 0.0), (0.0, 1e-3), (0.0, -1e-3), (5e-4, 2e-3)]:
        tau = law.update(inputs((e, e), (ed, ed), **zero)).torque
        assert all(math.isfinite(t) for t in tau)
        assert tau[0] * (e + ed) < 0 and tau[1] * (e + ed) < 0
    fresh = make_law("uptac", GENERAL)                  # zeta_hat = 0: no error, no torque
    assert fresh.update(inputs((0.0, 0.0), (0.0, 0.0), **zero)).torque == (0.0, 0.0)


def test_uptac_general_exponents_differ_from_case1():
    inp = inputs((2e-4, -1e-4), (0.003, 0.001))
    assert make_law("uptac", GENERAL).update(inp).torque != \
        pytest.approx(make_law("uptac").update(inp).torque, rel=1e-3)


# ---------------------------------------------------------------- parameters


@pytest.mark.parametrize("values,name", [
    ({"uptac.p": 0.9}, "uptac.p"),                                 # p < sigma
    ({"uptac.p": 2.0, "uptac.sigma": 0.8}, "uptac.sigma"),         # sigma < r1
    ({"uptac.epsilon": 0.34}, "uptac.epsilon"),                    # r3 <= eps
    ({"uptac.epsilon": 0.0}, "uptac.epsilon"),
    ({"uptac.lambda0": [10.0, 0.0]}, "uptac.lambda0"),
    ({"uptac.eta": -1.0}, "uptac.eta"),
    ({"auxiliary.phi": [1.0, 100.0]}, "auxiliary.phi"),            # phi > 1
    ({"tde.alpha": 0.0}, "tde.alpha"),
    ({"model.torque_limit": [20.0, -10.0]}, "model.torque_limit"),
    ({"funnel.upper_initial_excess": [3e-3, 4e-4]}, "funnel.upper_initial_excess"),
    ({"shifting.time": 0.8}, "shifting.time"),                     # T_s > T_d
])
def test_uptac_bad_parameters_raise_naming_the_parameter(values, name):
    with pytest.raises(ParameterError) as err:
        make_law("uptac", values)
    assert err.value.name == name and name in str(err.value)


@pytest.mark.parametrize("law,values,name", [
    ("tde_smc", {"tde_smc.beta": 1.0}, "tde_smc.beta"),
    ("tde_smc", {"tde_smc.band": 0.0}, "tde_smc.band"),
    ("blf_smc", {"blf_smc.input_gain": 0.0}, "blf_smc.input_gain"),
    ("ipd", {"ipd.kp": -1.0}, "ipd.kp"),
])
def test_comparison_law_bad_parameters(law, values, name):
    with pytest.raises(ParameterError) as err:
        make_law(law, values)
    assert err.value.name == name


def test_every_law_parameter_is_documented():
    for name in available_laws():
        for spec in laws_base.law_class(name).PARAMS:
            assert spec.description and spec.name.startswith(name + ".")


# ---------------------------------------------------------------- never NaN/inf


@pytest.mark.parametrize("name", ["uptac", "tde_smc", "blf_smc", "ipd"])
def test_laws_never_return_nan_or_inf(name):
    rng = random.Random(7)
    law = make_law(name, GENERAL if name == "uptac" else None)
    specials = [0.0, 1e-300, -1e-300, 5e-4, -7.5e-4, 1e-3, 3.0, -50.0, 1e6]

    def pick():
        if rng.random() < 0.3:
            return rng.choice(specials)
        return rng.uniform(-1, 1) * 10 ** rng.uniform(-8, 1)

    for _ in range(3000):
        g = rng.choice([0.01, 0.3, 1.0])
        out = law.update(inputs((pick(), pick()), (pick(), pick()), q=(pick(), pick()),
                                f_hat=(pick(), pick()), g=g, g_rate=2.0 if g < 1 else 0.0,
                                dt=rng.choice([0.0, 0.001])))
        values = out.torque + out.adaptive_estimate
        assert all(math.isfinite(v) for v in values), out
        if law.USES_AUXILIARY:
            assert math.isfinite(law.torque_given_auxiliary(0, pick()))
