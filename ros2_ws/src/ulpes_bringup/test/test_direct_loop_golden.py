"""The model's outputs, step by step, pinned: the plant, the outer loop and the inner loop run in
the direct loop of ``ulpes_bench.graph`` (no middleware) and every value they return at every
step is compared, bit for bit, with ``direct_loop_golden.json`` (made from the code before the
model was optimised).

A speed-up of the model must leave this test green; a change of the model's numbers must come
with a regenerated golden file and a word on why (``python3 scripts/run_tests.py`` prints the
first differing step). Regenerate, in the venv with the workspace sourced::

    python ros2_ws/src/ulpes_bringup/test/test_direct_loop_golden.py

Each run's digest is the sha256 of every step's values packed as IEEE doubles (so a difference
in the last bit shows); checkpoints every ``CHECKPOINT_STEPS`` steps keep the values themselves
to say where and by how much a run departs.
"""
from __future__ import annotations

import hashlib
import json
import math
import struct
from pathlib import Path

import pytest

GOLDEN = Path(__file__).with_name("direct_loop_golden.json")
SCENARIOS = Path(__file__).resolve().parents[4] / "scenarios"
CHECKPOINT_STEPS = 500

#: (name, scenario, law, simulated seconds, extra inner-loop parameters). Case 1 runs its full
#: 40 s with UPTAC so the outer loop's cycle durations (3.2) over the whole run are pinned too.
RUNS = (
    ("case1_uptac", "case1", "uptac", 40.0),
    ("case1_tde_smc", "case1", "tde_smc", 1.0),
    ("case1_blf_smc", "case1", "blf_smc", 1.0),
    ("case1_ipd", "case1", "ipd", 1.0),
    ("case3_uptac_seed0", "case3", "uptac", 2.0),
)

_MEASUREMENT = ("time", "step_index", "exo_position", "exo_velocity", "patient_position",
                "patient_velocity", "true_exo_position", "true_exo_velocity",
                "true_patient_position", "true_patient_velocity", "endpoint")
_RECORD = ("time", "step_index", "motor_torque", "saturated", "assist_torque", "muscle_torque",
           "tremor_torque", "movement_capability", "endpoint", "command_given")
_REFERENCE = ("cycle", "cycle_duration", "cycle_time", "endpoint_desired", "position",
              "velocity", "acceleration", "assist_torque")
_INNER = ("reference_position", "reference_velocity", "reference_acceleration",
          "tracking_error", "funnel_lower", "funnel_upper", "shifting", "auxiliary",
          "lumped_estimate", "adaptive_estimate", "torque_unsaturated", "torque_saturated",
          "funnel_violation", "violation_count")
_CYCLE = ("cycle", "start_time", "duration", "mean_assist", "next_duration")


def _flatten(obj, fields, into: list) -> None:
    """The numbers of ``obj``'s ``fields`` (scalars or pairs) appended to ``into`` as floats."""
    for name in fields:
        v = getattr(obj, name)
        if isinstance(v, (tuple, list)):
            into.extend(float(x) for x in v)
        else:
            into.append(float(v))


def run_direct(scenario: str, law: str, duration: float, inner_overrides=None) -> dict:
    """The direct loop of ulpes_bench.graph (same order of calls and values) for ``duration``
    simulated seconds; {'digest', 'steps', 'checkpoints', 'cycles', 'final'}."""
    from ulpes_bringup.scenario import effective_scenario
    from ulpes_control.inner_loop import InnerLoopController, inner_loop_params
    from ulpes_control.outer_loop import OUTER_LOOP_PARAMS, OuterLoopController
    from ulpes_sim.plant_model import PLANT_PARAMS, Plant

    p = effective_scenario(SCENARIOS / f"{scenario}.yaml", sets=[("inner_loop", "law", law)]).values
    inner_values = dict(p["inner_loop"], **(inner_overrides or {}))

    def pick(values, specs):
        names = {s.name for s in specs}
        return {k: v for k, v in values.items() if k in names}

    plant = Plant(pick(p["plant"], PLANT_PARAMS), seed=int(p["plant"].get("seed", 0)))
    outer = OuterLoopController(pick(p["outer_loop"], OUTER_LOOP_PARAMS))
    inner = InnerLoopController(pick(inner_values, inner_loop_params()))
    dt_ns = int(round(plant.dt * 1e9))
    steps = int(round(duration / plant.dt))
    digest = hashlib.sha256()
    checkpoints, cycles = {}, []
    applied_motor = (0.0, 0.0)
    previous = None
    try:
        for k in range(steps):
            t = (k * dt_ns) * 1e-9
            m = plant.measure()
            if previous is not None:
                outer.record_interaction(previous.assist_torque, previous.muscle_torque)
            ref = outer.update(t, m.patient_position, m.patient_velocity)
            out = inner.update(t, m.exo_position, m.exo_velocity, applied_motor,
                               m.patient_position, m.patient_velocity, ref.assist_torque)
            previous = plant.apply_and_step(out.torque_saturated, tuple(ref.position),
                                            tuple(ref.velocity))
            applied_motor = previous.motor_torque
            values: list[float] = []
            _flatten(m, _MEASUREMENT, values)
            _flatten(ref, _REFERENCE, values)
            _flatten(out, _INNER, values)
            _flatten(previous, _RECORD, values)
            if ref.cycle_report is not None:
                row: list[float] = []
                _flatten(ref.cycle_report, _CYCLE, row)
                cycles.append(row)
                values.extend(row)
            digest.update(struct.pack(f"<{len(values)}d", *values))
            if k % CHECKPOINT_STEPS == 0:
                checkpoints[str(k)] = values
        final: list[float] = []
        _flatten(plant.measure(), _MEASUREMENT, final)
    finally:
        plant.close()
    return {"digest": digest.hexdigest(), "steps": steps, "checkpoints": checkpoints,
            "cycles": cycles, "final": final}


@pytest.fixture(scope="module")
def golden() -> dict:
    return json.loads(GOLDEN.read_text())


def _first_difference(got: dict, want: dict) -> str:
    """Where a run departs from its golden one: the first checkpoint and value that differ."""
    for key in sorted(want["checkpoints"], key=int):
        a, b = got["checkpoints"].get(key), want["checkpoints"][key]
        if a != b:
            i = next((i for i, (x, y) in enumerate(zip(a, b, strict=True)) if x != y), None)
            if i is None:
                return f"checkpoint step {key}: {len(a)} values, golden {len(b)}"
            rel = abs(a[i] - b[i]) / max(abs(b[i]), 1e-300)
            return (f"first differing checkpoint: step {key}, value {i}: {a[i]!r} vs golden "
                    f"{b[i]!r} (relative {rel:.3g})")
    return "checkpoints equal; a step between them differs"


@pytest.mark.parametrize("name, scenario, law, duration", RUNS, ids=[r[0] for r in RUNS])
def test_direct_loop_outputs_are_unchanged(golden, name, scenario, law, duration):
    got = run_direct(scenario, law, duration)
    want = golden[name]
    assert got["steps"] == want["steps"]
    assert got["cycles"] == want["cycles"], "the outer loop's cycles (3.2) changed"
    assert got["final"] == want["final"], "the final state changed"
    assert got["digest"] == want["digest"], _first_difference(got, want)


def test_case1_cycle_durations_over_forty_seconds(golden):
    """The outer loop's cycle durations over the whole Case-1 run (Fig. 4b: 6 s at first, then
    shorter as k_m grows), as the golden run has them; the values themselves are pinned above."""
    cycles = golden["case1_uptac"]["cycles"]
    durations = [row[_CYCLE.index("duration")] for row in cycles]
    assert math.isclose(durations[0], 6.0, abs_tol=1e-9)
    assert all(3.0 <= d <= 6.0 for d in durations)
    assert durations[-1] < durations[0]


def test_a_perturbed_gain_changes_the_outputs(golden):
    """The comparison is real: a relative 1e-9 change of one UPTAC gain shows in the digest and
    at the first checkpoint, where the unperturbed run matches the golden one."""
    key = str(CHECKPOINT_STEPS)
    duration = (CHECKPOINT_STEPS + 1) * 0.001
    want = golden["case1_uptac"]["checkpoints"][key]
    same = run_direct("case1", "uptac", duration)
    perturbed = run_direct("case1", "uptac", duration, {"uptac.lambda0": [10.0 * (1 + 1e-9), 10.0]})
    assert same["checkpoints"][key] == want
    assert perturbed["checkpoints"][key] != want
    assert perturbed["digest"] != same["digest"]


def regenerate() -> None:
    """Write the golden file from the code as it is now."""
    data = {name: run_direct(scenario, law, duration)
            for name, scenario, law, duration in RUNS}
    GOLDEN.write_text(json.dumps(data, indent=1) + "\n")
    for name, run in data.items():
        print(f"{name}: {run['steps']} steps, {len(run['cycles'])} cycles, {run['digest']}")


if __name__ == "__main__":
    regenerate()
