"""ulpes_msgs: every message round-trips through rclpy's CDR serialisation, field by field."""
import math

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from ulpes_msgs.msg import (
    AssistReference,
    CycleReport,
    InnerLoopState,
    Interaction,
    JointTorqueCommand,
)

# The contract (issue 2): these names must exist; arrays of the 2 joints are fixed-size float64[2].
CONTRACT = {
    JointTorqueCommand: ["header", "effort"],
    AssistReference: ["header", "cycle", "cycle_duration", "endpoint_desired", "position",
                      "velocity", "acceleration", "assist_torque"],
    InnerLoopState: ["header", "law", "reference_position", "reference_velocity",
                     "reference_acceleration", "tracking_error", "funnel_lower", "funnel_upper",
                     "shifting", "auxiliary", "lumped_estimate", "adaptive_estimate",
                     "torque_unsaturated", "torque_saturated", "funnel_violation"],
    Interaction: ["header", "assist_torque", "muscle_torque", "endpoint", "motor_torque"],
    CycleReport: ["header", "cycle", "start_time", "duration", "mean_assist", "next_duration"],
}


def _fill(msg, seed: int):
    """Give every field a distinct, non-default value; returns the expected flat dict."""
    rng = np.random.default_rng(seed)
    expected = {}
    for name, typ in msg.get_fields_and_field_types().items():
        if name == "header":
            msg.header.stamp.sec, msg.header.stamp.nanosec = 12, 345678901
            msg.header.frame_id = "ulpes"
            expected[name] = (12, 345678901, "ulpes")
        elif typ == "double[2]":
            v = rng.normal(size=2)
            setattr(msg, name, v)
            expected[name] = tuple(v)
        elif typ == "boolean[2]":
            setattr(msg, name, [True, False])
            expected[name] = (True, False)
        elif typ == "double":
            v = float(rng.normal())
            setattr(msg, name, v)
            expected[name] = v
        elif typ in ("uint32", "uint64"):
            setattr(msg, name, 7 + seed)
            expected[name] = 7 + seed
        elif typ == "string":
            setattr(msg, name, f"text-{seed}")
            expected[name] = f"text-{seed}"
        elif typ == "boolean":
            setattr(msg, name, True)
            expected[name] = True
        elif typ == "geometry_msgs/Point":
            p = getattr(msg, name)
            p.x, p.y, p.z = 0.1 + seed, -0.2, 0.3
            expected[name] = (p.x, p.y, p.z)
        else:
            raise AssertionError(f"{type(msg).__name__}.{name}: untested field type {typ}")
    return expected


def _flat(msg):
    out = {}
    for name, typ in msg.get_fields_and_field_types().items():
        v = getattr(msg, name)
        if name == "header":
            out[name] = (v.stamp.sec, v.stamp.nanosec, v.frame_id)
        elif typ == "geometry_msgs/Point":
            out[name] = (v.x, v.y, v.z)
        elif typ.endswith("[2]"):
            out[name] = tuple(v.tolist() if hasattr(v, "tolist") else v)
        else:
            out[name] = v
    return out


@pytest.mark.parametrize("msg_type", list(CONTRACT), ids=lambda t: t.__name__)
def test_contract_fields_and_roundtrip(msg_type):
    fields = msg_type.get_fields_and_field_types()
    for name in CONTRACT[msg_type]:
        assert name in fields, f"{msg_type.__name__} lacks contract field {name}"
    assert fields["header"] == "std_msgs/Header"
    for name, typ in fields.items():
        if typ.startswith("double[") or typ.startswith("boolean["):
            assert typ.endswith("[2]"), f"{name}: joint arrays are fixed-size [2], got {typ}"
    msg = msg_type()
    expected = _fill(msg, seed=len(fields))
    back = deserialize_message(serialize_message(msg), msg_type)
    got = _flat(back)
    assert set(got) == set(expected)
    for name in expected:
        assert got[name] == expected[name], name
    assert all(math.isfinite(x) for k, v in got.items() if isinstance(v, tuple)
               for x in v if isinstance(x, float))


def test_every_field_documented_with_unit_or_symbol():
    from pathlib import Path

    from ament_index_python.packages import get_package_share_directory
    share = Path(get_package_share_directory("ulpes_msgs")) / "msg"
    for msg_type in CONTRACT:
        lines = (share / f"{msg_type.__name__}.msg").read_text().splitlines()
        for i, line in enumerate(lines):
            if line.strip() and not line.startswith("#"):
                assert i > 0 and lines[i - 1].startswith("#"), \
                    f"{msg_type.__name__}: field '{line}' has no comment above it"
