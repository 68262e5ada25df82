"""The floor under the plant model: what its physics-engine calls cost alone and inside the running
model (a helper of ``python3 scripts/bench.py plant`` and of ``bench.py graph``'s per-step budget,
``ulpes_bench``; timings, never a test).

It stays beside the plant, not in ``ulpes_bench``, because it needs the plant's internals: it
replays ``Plant.apply_and_step``'s own pybullet calls on the plant's body with its private joint
indices and substep count (``plant._joints``, ``plant._substeps``), and ``timed_physics`` swaps
this package's ``plant_model.p`` for a timed proxy. Kept here, a change of the plant step and of
its floor are one change (``test/test_bench_physics.py`` checks the proxy changes nothing)."""
from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator, Mapping
from typing import Any

import pybullet as p

from . import plant_model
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


class TimedPhysics:
    """pybullet with the three calls of a plant substep timed; every other name passed through.
    ``ns`` is their summed wall time in ns (the timer's own ~0.1 µs a call inside it)."""

    def __init__(self):
        self.ns = 0
        clock = time.perf_counter_ns

        def timed(call):
            def wrapper(*args, **kwargs):
                t0 = clock()
                try:
                    return call(*args, **kwargs)
                finally:
                    self.ns += clock() - t0
            return wrapper

        self.setJointMotorControlArray = timed(p.setJointMotorControlArray)
        self.stepSimulation = timed(p.stepSimulation)
        self.getJointStates = timed(p.getJointStates)

    def __getattr__(self, name: str):
        return getattr(p, name)


@contextlib.contextmanager
def timed_physics() -> Iterator[TimedPhysics]:
    """Within the block, ``Plant.apply_and_step`` calls pybullet through a :class:`TimedPhysics`
    (it looks its three calls up on the module each step), so what they cost *inside* the running
    model, with the controllers' code between them in the caches, is measured. Benchmarks only:
    it swaps a module global."""
    timed = TimedPhysics()
    plant_model.p = timed
    try:
        yield timed
    finally:
        plant_model.p = p
