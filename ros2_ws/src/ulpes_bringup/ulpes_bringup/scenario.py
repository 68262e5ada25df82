"""Scenario files (ROS 2 parameter YAML, a section per node) and the effective parameters of a run."""
from __future__ import annotations

import json
import sys
from pathlib import Path


def scenario_path(name: str, scenarios_dir: Path) -> Path:
    """A shipped scenario's file (``case1``) or a user's ``.yaml`` path."""
    p = Path(name)
    if p.suffix in (".yaml", ".yml"):
        if not p.is_file():
            raise SystemExit(f"run_sim: scenario file {name} does not exist")
        return p.resolve()
    p = scenarios_dir / f"{name}.yaml"
    if not p.is_file():
        known = ", ".join(sorted(f.stem for f in scenarios_dir.glob("*.yaml")))
        raise SystemExit(f"run_sim: unknown scenario '{name}' (known: {known}, or a .yaml path)")
    return p


def effective_parameters(scenario_file: Path, args, out: Path) -> dict:
    """The scenario's ROS 2 parameter file with the command line's overrides applied."""
    import yaml

    doc = yaml.safe_load(scenario_file.read_text()) or {}
    if not isinstance(doc, dict):
        raise SystemExit(f"run_sim: {scenario_file} is not a ROS 2 parameter file (a mapping of "
                         "node name -> ros__parameters)")

    def section(node: str) -> dict:
        return doc.setdefault(node, {}).setdefault("ros__parameters", {}) or {}

    everyone = section("/**")
    everyone["use_sim_time"] = True
    plant = section("plant")
    plant["use_sim_time"] = False  # the plant owns /clock
    if args.duration is not None:
        plant["duration"] = float(args.duration)
    if args.seed is not None:
        plant["seed"] = int(args.seed)
    plant["gui"] = bool(args.gui)
    # Start-up: step 0 waits for the controllers (deterministic start, no lost step).
    plant["startup.wait_for_publishers"] = ["/ulpes/exo/torque_command",
                                            "/ulpes/outer/assist_reference"]
    if not args.no_record:  # the recorder announces itself once it receives from every publisher
        plant["startup.wait_for_publishers"].append("/ulpes/recorder/ready")
    inner = section("inner_loop")
    if args.law:
        inner["law"] = args.law
    inner["startup.wait_for_publishers"] = ["/ulpes/outer/assist_reference"]
    rec = section("recorder")
    rec["output_dir"] = str(out / "bag")
    rec["scenario_name"] = args.scenario_name
    rec["scenario_file"] = str(out / "params.yaml")
    rec["run_info"] = json.dumps({"scenario": args.scenario_name, "law": inner.get("law", "uptac"),
                                  "seed": plant.get("seed", 0), "duration": plant.get("duration"),
                                  "command": " ".join(sys.argv)})
    for node in list(doc):  # empty sections confuse rcl's parser
        if not doc[node].get("ros__parameters"):
            doc[node]["ros__parameters"] = {}
    return doc
