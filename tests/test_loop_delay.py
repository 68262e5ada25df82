"""The plant's loop delay ``command.delay_steps`` end to end, checked from recorded bags."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO

pytestmark = pytest.mark.integration
RUN_SIM = str(REPO / "scripts" / "run_sim.py")
PER_STEP = ("/clock", "/ulpes/exo/joint_states", "/ulpes/patient/joint_states",
            "/ulpes/plant/interaction", "/ulpes/exo/torque_command",
            "/ulpes/outer/assist_reference", "/ulpes/inner/state")
LIMIT = np.array([20.0, 10.0])  # Case 1 μ_τ


def _run(out: Path, env, *extra, duration=1.0) -> Path:
    args = [sys.executable, RUN_SIM, "--scenario", "case1", "--law", "tde_smc", "--duration",
            str(duration), "--out", str(out), "--quiet", "--no-plots", "--domain",
            env["ROS_DOMAIN_ID"], *extra]
    res = subprocess.run(args, env=env, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stdout + res.stderr
    return out / "bag"


def _per_step_bytes(bag: Path) -> dict:
    """{topic: [CDR payload of every message, in log order]} of the per-step topics."""
    from mcap.reader import make_reader

    from ulpes_record.bag_reader import find_mcap

    out = {t: [] for t in PER_STEP}
    with open(find_mcap(bag), "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(PER_STEP)):
            out[channel.topic].append(bytes(message.data))
    return out


def _by_stamp(msgs, field):
    """{stamp ns: tuple(field)} of rosbags-decoded messages with a header."""
    return {m.header.stamp.sec * 10**9 + m.header.stamp.nanosec: tuple(getattr(m, field))
            for _, m in msgs}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    from conftest import TEST_DOMAINS
    from ulpes_testing.domain import reserve

    root = tmp_path_factory.mktemp("delay")
    with reserve(TEST_DOMAINS) as domain:  # host-wide: never a domain another test holds
        env = domain.env
        return {"plain": _run(root / "plain", env),
                "d0": _run(root / "d0", env, "--set", "plant.command.delay_steps=0"),
                "d2": _run(root / "d2", env, "--set", "plant.command.delay_steps=2")}


def test_zero_delay_is_bit_identical_to_no_parameter(runs):
    plain, d0 = _per_step_bytes(runs["plain"]), _per_step_bytes(runs["d0"])
    for topic in PER_STEP:
        assert len(plain[topic]) >= 1000, topic
        assert plain[topic] == d0[topic], f"{topic}: d = 0 differs from a run without it"


def test_delay_of_two_applies_the_command_of_step_k_minus_2(runs):
    from test_run_sim import _read_with_rosbags

    msgs = _read_with_rosbags(runs["d2"])
    sent = _by_stamp(msgs["/ulpes/exo/torque_command"], "effort")
    applied = _by_stamp(msgs["/ulpes/plant/interaction"], "motor_torque")
    effort = _by_stamp(msgs["/ulpes/exo/joint_states"], "effort")
    dt = 10**6
    stamps = sorted(applied)
    assert len(stamps) >= 1000 and stamps[0] == 0
    assert applied[0] == (0.0, 0.0) and applied[dt] == (0.0, 0.0)  # first d steps: safe command
    nonzero = 0
    for s in stamps[2:]:
        want = np.clip(np.array(sent[s - 2 * dt]), -LIMIT, LIMIT)
        np.testing.assert_array_equal(np.array(applied[s]), want, err_msg=f"stamp {s}")
        nonzero += bool(np.any(want != 0))
        if s + dt in effort:  # the joint-state effort reports the torque applied over the step
            assert effort[s + dt] == applied[s]
    assert nonzero > 900  # the controller really commanded something
    # the delay changes the run: it is not the undelayed one
    plain = _by_stamp(_read_with_rosbags(runs["plain"])["/ulpes/plant/interaction"],
                      "motor_torque")
    assert any(plain[s] != applied[s] for s in stamps[2:100])


def test_the_old_flat_name_is_refused_with_its_new_one(tmp_path):
    env = dict(os.environ, ROS_DOMAIN_ID="47", ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    res = subprocess.run([sys.executable, RUN_SIM, "--scenario", "case1", "--duration", "1",
                          "--out", str(tmp_path / "x"), "--quiet", "--set",
                          "plant.command_delay_steps=2"], env=env, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode != 0
    assert "renamed to command.delay_steps" in res.stdout + res.stderr
