import math

import pytest

from ulpes_common.paramspec import ParameterError, ParamSpec, doc_table, require, validate

SPECS = (
    ParamSpec("gain", 1.0, "a gain", "1/s", low=0.0, low_open=True),
    ParamSpec("limit", (20.0, 10.0), "torque limit", "N*m", low=0.0, low_open=True, length=2),
    ParamSpec("law", "uptac", "law name", choices=("uptac", "ipd")),
    ParamSpec("steps", 3, "an integer", low=1, high=10),
    ParamSpec("gui", False, "a flag"),
    ParamSpec("names", ("a",), "some strings"),
)


def test_defaults_and_overrides():
    v = validate(SPECS, {"gain": 2, "limit": [40, 20]})
    assert v["gain"] == 2.0 and isinstance(v["gain"], float)
    assert v["limit"] == (40.0, 20.0)
    assert v["law"] == "uptac" and v["steps"] == 3 and v["gui"] is False


@pytest.mark.parametrize("name,value,allowed", [
    ("gain", 0.0, "(0, inf) 1/s"),
    ("gain", math.nan, "(0, inf) 1/s"),
    ("limit", [1.0], "2 values, each in (0, inf) N*m"),
    ("limit", [1.0, -1.0], "2 values, each in (0, inf) N*m"),
    ("law", "pid", "one of: uptac, ipd"),
    ("steps", 11, "[1, 10]"),
    ("steps", 2.5, "[1, 10]"),
    ("gui", 1, "true or false"),
])
def test_bad_values_name_parameter_value_and_range(name, value, allowed):
    with pytest.raises(ParameterError) as err:
        validate(SPECS, {name: value})
    msg = str(err.value)
    assert f"'{name}'" in msg and allowed in msg and repr(value) in msg


def test_unknown_parameter_is_rejected():
    with pytest.raises(ParameterError, match="'gian'"):
        validate(SPECS, {"gian": 1.0})


def test_require_and_doc_table():
    with pytest.raises(ParameterError, match="p >= sigma"):
        require(False, "p", 0.5, "p >= sigma")
    table = doc_table(SPECS)
    assert table.count("\n") == len(SPECS) + 1 and "`limit`" in table
