"""bench_physics.timed_physics: the timing proxy of bench_graph's budget changes nothing the plant
computes, sees every substep's three calls, and puts pybullet back (timings: never asserted)."""
import pybullet as p

from ulpes_sim import plant_model
from ulpes_sim.bench_physics import TimedPhysics, timed_physics
from ulpes_sim.plant_model import Plant


def _steps(plant: Plant, n: int) -> list:
    return [plant.apply_and_step((0.3, -0.2), (0.1, 0.2), (0.0, 0.0)) for _ in range(n)]


def test_a_timed_plant_steps_exactly_as_an_untimed_one_and_pybullet_comes_back():
    with Plant() as plant:
        plain = _steps(plant, 20), plant.measure()
    calls = []
    with timed_physics() as timed:
        assert isinstance(plant_model.p, TimedPhysics)
        step = timed.stepSimulation
        timed.stepSimulation = lambda *a: calls.append(a) or step(*a)
        with Plant() as plant:
            substeps = plant._substeps
            timed_run = _steps(plant, 20), plant.measure()
    assert plant_model.p is p
    assert timed_run == plain
    assert len(calls) == 20 * substeps
    assert timed.ns > 0


def test_pybullet_comes_back_when_the_block_raises():
    try:
        with timed_physics():
            raise RuntimeError("boom")
    except RuntimeError:
        pass
    assert plant_model.p is p
