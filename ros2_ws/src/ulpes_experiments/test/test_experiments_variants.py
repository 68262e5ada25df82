"""Scenario variants, content hashes and the parameter-name table (pure)."""
import pytest

from ulpes_experiments import names, sweep
from ulpes_experiments.variants import content_hash, load_scenario, scenario_variant, write_scenario


def test_scenario_variant_overrides_sections_and_leaves_the_base_alone(scenarios_dir):
    base = load_scenario("case1", scenarios_dir)
    doc = scenario_variant(base, {"plant": {"exo.armature": (0.5, 0.5),
                                            "initial.exo_offset": [5e-3, 5e-3]},
                                  "inner_loop": {"alpha": 2.0},
                                  "outer_loop": {"handover.enabled": True}})
    plant = doc["plant"]["ros__parameters"]
    assert plant["exo.armature"] == [0.5, 0.5]  # tuples become YAML lists
    assert plant["initial.exo_offset"] == [5e-3, 5e-3]
    assert plant["strap.stiffness"] == [200.0, 200.0]  # the rest is kept
    assert doc["inner_loop"]["ros__parameters"]["alpha"] == 2.0
    assert doc["outer_loop"]["ros__parameters"]["handover.enabled"] is True
    assert base["plant"]["ros__parameters"]["exo.armature"] == [1.0, 1.0]
    assert "initial.exo_offset" not in base["plant"]["ros__parameters"]
    with pytest.raises(ValueError, match="unknown node section"):
        scenario_variant(base, {"planet": {"x": 1}})
    with pytest.raises(FileNotFoundError, match="known: case1"):
        load_scenario("case9", scenarios_dir)


def test_written_variant_is_a_valid_plant_parameter_set(tmp_path, scenarios_dir):
    import yaml

    from ulpes_sim.plant_model import PlantConfig

    doc = scenario_variant(load_scenario("case1", scenarios_dir),
                           sweep.make_point("uptac", 0.25, 0.5, 0.2, 5e-3)["overrides"])
    path = write_scenario(doc, tmp_path / "v.yaml")
    plant = yaml.safe_load(path.read_text())["plant"]["ros__parameters"]
    keys = {k: v for k, v in plant.items() if k not in ("use_sim_time", "mode", "duration",
                                                          "seed")}
    cfg = PlantConfig.from_params(keys)  # every plant key is a declared, valid parameter
    assert cfg.exo.armature == (0.25, 0.25) and cfg.initial_exo_offset == (5e-3, 5e-3)


def test_every_study_parameter_names_a_parameter_of_the_scenarios(scenarios_dir):
    # the names table is the one place parameter names live: each role must exist in case1 or
    # be one the studies add or read (exo offset, hand-over switch, loop delay, the random
    # draws of Case 3 are node defaults not in case1); every one is declared by its node
    from ulpes_bringup.scenario import effective_scenario

    case1 = load_scenario("case1", scenarios_dir)
    declared = effective_scenario("case1", scenarios_dir=scenarios_dir).values
    optional = {"exo_offset", "handover", "command_delay", "mass_spread", "angle_noise",
                "velocity_noise"}
    for role, (node, name) in names.PARAMETERS.items():
        assert name in declared[node], (role, node, name)
        if role not in optional:
            assert names.value(case1, role) is not None, (role, node, name)
    assert names.override(tde_alpha=2.0, exo_armature=[1, 1]) == {
        "inner_loop": {names.PARAMETERS["tde_alpha"][1]: 2.0},
        "plant": {names.PARAMETERS["exo_armature"][1]: [1, 1]}}
    with pytest.raises(KeyError, match="unknown study parameter"):
        names.override(alfa=1.0)
    assert names.merge({"plant": {"a": 1}}, {"plant": {"b": 2}, "inner_loop": {"c": 3}}) == {
        "plant": {"a": 1, "b": 2}, "inner_loop": {"c": 3}}


def test_content_hash_sees_content_not_formatting(scenarios_dir):
    base = load_scenario("case1", scenarios_dir)
    reordered = {k: base[k] for k in reversed(list(base))}
    assert content_hash(reordered) == content_hash(base)
    changed = scenario_variant(base, {"plant": {"strap.stiffness": [201.0, 200.0]}})
    assert content_hash(changed) != content_hash(base)
    assert content_hash(load_scenario("case3", scenarios_dir)) != content_hash(base)
