"""CI for my controller: drive the ULPES-Sim plant with it, headless, and check the run.

    python3 <ULPES-Sim>/scripts/run_tests.py path/to/my_controller/ --junitxml=report.xml

The ``ulpes_graph`` fixture comes from the ulpes_testing pytest plugin, which the ULPES-Sim
environment loads by itself (nothing to import for the fixtures).
"""
import sys
from pathlib import Path

import numpy as np
import pytest

from ulpes_testing import assert_below_limits, assert_ok

HERE = Path(__file__).resolve().parent
pytestmark = pytest.mark.integration


def test_my_controller_drives_the_plant_in_lockstep(ulpes_graph):
    # The plant and the recorder of the graph, on a ROS domain reserved for this test; the
    # plant's first step waits for my controller's publisher.
    with ulpes_graph(nodes=["plant", "recorder"], duration=1.0) as g:
        g.start_process([sys.executable, str(HERE / "my_controller.py"),
                         "--ros-args", "-p", "kp:=40.0", "-p", "kd:=4.0"])
        g.wait_for_step(100, timeout=60)   # the plant steps: my commands are heard
        g.wait_for_end()                   # the plant reached its duration
    run = g.run                            # the graph stopped: status, logs, metrics, bag
    assert_ok(run)
    assert run.metrics["deadline_misses"] == 0, "a step waited for my command in vain"
    assert run.metrics["rejected_commands"] == 0
    assert run.metrics["commands_not_accepted"] == 0, "a step went without my command"
    # every recorded command answers a state: it carries that state's stamp
    states = run.columns("/ulpes/exo/joint_states")["header.stamp"]
    commands = run.columns("/ulpes/exo/torque_command")["header.stamp"]
    assert len(states) == 1001 and np.isin(commands, states).all()
    # the exoskeleton follows the patient: under a milliradian apart after the first 0.2 s
    exo = run.columns("/ulpes/exo/joint_states")
    patient = run.columns("/ulpes/patient/joint_states")
    late = exo["header.stamp"] >= 0.2
    for j in (0, 1):
        gap = np.abs(exo[f"position[{j}]"] - patient[f"position[{j}]"])[late]
        assert gap.max() < 1e-3, f"joint {j}: the exoskeleton is {gap.max():.2e} rad off"
    assert_below_limits(run, max_fraction=0.0)   # never at the 20/10 N·m limits
