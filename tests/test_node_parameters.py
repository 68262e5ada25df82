"""Every node stops at start on a bad parameter, naming it, its value and the allowed range."""
import subprocess

import pytest

from start_node import node_command

pytestmark = pytest.mark.integration

CASES = [  # node, parameter override, text the message must contain
    ("plant", "exo.mass:=[-1.0, 1.0]", ["exo.mass", "(0, inf)"]),
    ("plant", "mode:=turbo", ["mode", "one of: lockstep, realtime"]),
    ("outer_loop", "task.k_min:=7.0", ["task.k_min", "7.0", "less than task.k_max"]),
    ("outer_loop", "impedance.stiffness:=[1.0]", ["impedance.stiffness", "2 values"]),
    ("inner_loop", "law:=pid", ["law", "one of:", "uptac"]),
    ("inner_loop", "uptac.epsilon:=0.5", ["uptac.epsilon", "0.5"]),
    ("inner_loop", "funnel.predefined_time:=-0.5", ["funnel.predefined_time", "(0, inf)"]),
    ("recorder", "bag.compression:=gzip", ["bag.compression", "zstd"]),
    # undeclared names: refused, with the new name of a renamed one or the closest declared one
    ("inner_loop", "alpha:=2.0", ["alpha", "renamed to tde.alpha"]),
    ("plant", "strap.stifness:=[150.0, 150.0]", ["strap.stifness", "did you mean strap.stiffness"]),
    ("outer_loop", "time_step:=0.002", ["time_step", "renamed to model.time_step"]),
    ("recorder", "output_dir:=x", ["output_dir", "renamed to bag.output_dir"]),
]


@pytest.mark.parametrize("node,override,expected", CASES, ids=[f"{c[0]}:{c[1]}" for c in CASES])
def test_bad_parameter_stops_node(node, override, expected, ros_env, tmp_path):
    extra = ["-p", override]
    if node == "recorder":
        extra += ["-p", f"bag.output_dir:={tmp_path / 'bag'}"]
    out = subprocess.run(node_command(node, ros_args=extra), env=ros_env, capture_output=True,
                         text=True, timeout=60)
    text = out.stdout + out.stderr
    assert out.returncode == 2, text
    for piece in expected:
        assert piece in text, f"'{piece}' not in:\n{text}"
    assert "Traceback" not in text, text
