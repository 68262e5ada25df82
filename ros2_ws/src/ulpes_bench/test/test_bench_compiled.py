"""``bench.py compiled`` (ulpes_bench.compiled): the typed variant's decorators still find
their functions in today's sources, and the summary pairs each variant with the pure run of the
same round. Nothing is compiled here (timings and Cython stay in the benchmark)."""
import pytest

from ulpes_bench import compiled as bench_compiled


def test_the_typed_locals_go_above_functions_that_exist_once_in_the_sources(tmp_path):
    root = bench_compiled.copy_packages(tmp_path)
    bench_compiled.add_typed_locals(root)
    for rel, edits in bench_compiled.TYPED_LOCALS.items():
        src = (root / rel).read_text()
        assert "\nimport cython\n" in src, rel
        for line, decorator in edits.items():
            assert f"{decorator}\n{line}\n" in src, (rel, line)
    assert all(rel in bench_compiled.MODULES for rel in bench_compiled.TYPED_LOCALS)


def test_a_function_that_moved_is_named_in_the_error(tmp_path):
    root = bench_compiled.copy_packages(tmp_path)
    plant = root / "ulpes_sim" / "plant_model.py"
    plant.write_text(plant.read_text().replace("def apply_and_step(", "def step_once("))
    with pytest.raises(bench_compiled.CompileError, match="apply_and_step"):
        bench_compiled.add_typed_locals(root)


def _run(us: float, final=(1.0, 2.0)) -> dict:
    return {"us_per_step": us, "physics_in_loop_us": us / 2, "final": {"exo_position": final}}


def test_the_summary_takes_ratios_round_by_round_and_compares_the_final_states():
    runs = {"pure": [_run(100.0), _run(200.0), _run(100.0)],
            "typed": [_run(90.0), _run(220.0), _run(150.0, final=(1.0, 2.0000000001))]}
    rows = {r["variant"]: r for r in bench_compiled.summarise(runs)}
    assert rows["pure"]["ratio_to_pure"] == 1.0 and rows["pure"]["same_final_state"]
    # paired: 0.9, 1.1, 1.5 -> 1.1 (the medians unpaired would give 150 / 100)
    assert rows["typed"]["ratio_to_pure"] == pytest.approx(1.1)
    assert rows["typed"]["us_per_step"] == 150.0
    assert not rows["typed"]["same_final_state"]
