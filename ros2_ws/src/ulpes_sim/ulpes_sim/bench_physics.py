"""The floor under the plant model: what its physics-engine calls cost alone (a benchmark helper
of ``scripts/bench_plant.py`` and ``bench_graph.py``'s per-step budget; timings, never a test)."""
from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any

import pybullet as p

from .plant_model import Plant


def physics_calls_us(plant_params: Mapping[str, Any] | None = None, steps: int = 5000) -> float:
    """µs per plant step of what ``Plant.apply_and_step`` asks of pybullet on every substep (set
    the four joint torques, step, read the four joint states), in the same positional form and
    on the same body, with none of the plant's Python around them. No change of our Python can
    make a plant step cheaper than this."""
    plant = Plant(plant_params)
    try:
        # The plant's own handles: the calls are exactly those of apply_and_step's substeps.
        c, body, joints, substeps = plant.client, plant.body, plant._joints, plant._substeps
        set_torques, step, get_states = (p.setJointMotorControlArray, p.stepSimulation,
                                         p.getJointStates)
        torque_mode, unused, forces = p.TORQUE_CONTROL, (0.0, 0.0, 0.0, 0.0), (0.1,) * 4
        t0 = time.perf_counter()
        for _ in range(steps * substeps):
            set_torques(body, joints, torque_mode, unused, unused, forces, unused, unused, c)
            step(c)
            get_states(body, joints, c)
        return (time.perf_counter() - t0) / steps * 1e6
    finally:
        plant.close()
