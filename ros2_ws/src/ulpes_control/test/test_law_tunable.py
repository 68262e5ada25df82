"""The tunable gains each law declares (``TUNABLE``): inside the parameters' valid ranges, and
refused at registration when they are not (a user's plug-in law declares them the same way)."""
import math

import pytest

from ulpes_common.paramspec import ParamSpec
from ulpes_control.laws import ControlLaw, Tunable, available_laws, law_class, register_law
from ulpes_control.laws import base as laws_base


@pytest.mark.parametrize("name", available_laws())
def test_every_search_range_lies_inside_the_valid_range(name):
    cls = law_class(name)
    specs = {s.name: s for s in cls.PARAMS}
    for t in cls.TUNABLE:
        spec = specs[t.name]
        assert t.scale in ("log", "linear")
        assert t.low < t.high and (t.scale == "linear" or t.low > 0)
        for x in (t.low, t.high):  # check() raises outside the valid range (open ends too)
            spec.check([x] * spec.length if spec.is_array else x)


@pytest.mark.parametrize("name", ["uptac", "tde_smc", "blf_smc", "ipd"])
def test_the_built_in_laws_declare_gains_around_their_defaults(name):
    cls = law_class(name)
    assert cls.TUNABLE
    specs = {s.name: s for s in cls.PARAMS}
    for t in cls.TUNABLE:
        default = specs[t.name].default
        for v in (default if isinstance(default, (list, tuple)) else [default]):
            assert t.low < v < t.high, (t, v)


def _law(name, tunable, params=None):
    params = params or (ParamSpec(f"{name}.kp", 100.0, "stiffness", "1/s^2", 0.0, math.inf),
                        ParamSpec(f"{name}.mode", "a", "a choice", choices=("a", "b")),
                        ParamSpec(f"{name}.pair", [1.0, 2.0], "per joint", "", 0.0, 10.0,
                                  low_open=True, length=2))

    class Law(ControlLaw):
        PARAMS = params
        TUNABLE = tunable
    Law.__qualname__ = f"Law_{name}"
    return register_law(name)(Law)


def test_a_plugin_law_declares_its_gains_the_same_way():
    cls = _law("test_tunable_ok", (Tunable("test_tunable_ok.kp", 1.0, 1e4),
                                   Tunable("test_tunable_ok.pair", 0.5, 10.0, "linear")))
    try:
        assert law_class("test_tunable_ok") is cls
        assert [t.scale for t in cls.TUNABLE] == ["log", "linear"]
    finally:
        laws_base._REGISTRY.pop("test_tunable_ok")


@pytest.mark.parametrize("tunable,message", [
    (Tunable("x_law.kd", 1.0, 2.0), "not one of the law's PARAMS"),
    (Tunable("x_law.kp", -1.0, 2.0), "outside the valid range"),
    (Tunable("x_law.pair", 0.0, 2.0, "linear"), "outside the valid range"),  # low is open
    (Tunable("x_law.pair", 1.0, 20.0), "outside the valid range"),
    (Tunable("x_law.kp", 0.0, 2.0), "log scale needs low > 0"),
    (Tunable("x_law.kp", 3.0, 2.0), "low < high"),
    (Tunable("x_law.kp", 1.0, 2.0, "exp"), "scale 'exp'"),
    (Tunable("x_law.mode", 1.0, 2.0), "only float parameters"),
    ("x_law.kp", "must be a Tunable"),
])
def test_a_bad_declaration_is_refused_at_registration(tunable, message):
    with pytest.raises(ValueError, match=message):
        _law("x_law", (tunable,))
    assert "x_law" not in available_laws()


def test_a_gain_is_declared_once():
    with pytest.raises(ValueError, match="declared twice"):
        _law("x_law", (Tunable("x_law.kp", 1.0, 2.0), Tunable("x_law.kp", 1.0, 3.0)))
