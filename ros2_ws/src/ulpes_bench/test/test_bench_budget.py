"""The per-step budget of ``bench.py graph`` (ulpes_bench.graph.step_budget / format_budget):
how the parts are made from the measured rows and that a part of a part is not counted twice."""
import pytest

from ulpes_bench import graph as bench

#: bench_cdr rows: every message costs 1 µs to encode, 2 µs to publish to no reader and 3 µs
#: with one in-process reader.
_COSTS = {case: {"encode": 1.0, "bytes/none": 2.0, "bytes/1 local": 3.0}
          for case in set(bench._CASE_OF.values())}


def test_the_parts_add_up_to_the_recorded_step_and_the_physics_rows_are_inside_the_model():
    parts = bench.step_budget(100.0, 300.0, 350.0, 2.0, 1000, _COSTS, physics_us=50.0,
                              physics_in_loop_us=60.0)
    names = [name for name, _ in parts]
    assert names[1].startswith(bench.SUB_ROW), "the physics calls sit under the model"
    assert names[2].startswith(bench.SUB_ROW)
    assert [us for _, us in parts[1:3]] == [60.0, 50.0], "in the loop first, then alone"
    us = dict(parts)
    assert us["building and publishing the per-step messages"] == pytest.approx(7 * 3.0)
    # 1 µs a reader: the plant's per-step topics read by the hosted nodes (topics.SUBSCRIBED)
    delivery = us["in-process delivery (per reader)"]
    assert delivery == pytest.approx(round(delivery)) and delivery >= 5
    assert us["recording, on the graph's thread"] == pytest.approx(50.0)
    assert us["recording elsewhere (bag writer process, CPU)"] == pytest.approx(2000.0)
    on_thread = sum(v for k, v in parts if not k.startswith(bench.SUB_ROW)
                    and "elsewhere" not in k)
    assert on_thread == pytest.approx(350.0)
    text = bench.format_budget(parts)
    assert text.splitlines()[-1].split()[-1] == "350.0"
    assert "the physics engine's calls" in text


def test_without_the_physics_figure_there_is_no_physics_row():
    parts = bench.step_budget(100.0, 300.0, 350.0, None, 1000, _COSTS)
    assert not any(k.startswith(bench.SUB_ROW) for k, _ in parts)
    assert bench.format_budget(parts).splitlines()[-1].split()[-1] == "350.0"
