"""``bench.py compiled``: would compiling the per-step model make the direct loop faster?

The per-step modules (the plant step, both controllers, their laws, filters, funnels and the
kinematics) are copied to a temporary folder and compiled there with Cython, in one or both of
two variants:

* ``compiled``: the modules as they are (``annotation_typing=False``: the type hints stay hints);
* ``typed``: the same, with ``@cython.locals`` declaring the scalar locals of the hottest
  functions C doubles (the plant's ``apply_and_step``, ``InnerLoopController.update``, UPTAC,
  the TDE, the auxiliary system, the admittance filter and the funnels).

``cpow=True`` keeps Python's ``**`` semantics. Then ``bench.py graph``'s direct loop runs in a child
process per variant (the copies first on ``PYTHONPATH``), the variants alternated round by round
so a change of the machine's speed falls on all of them; printed: each variant's median µs per
step and its median paired ratio to the pure-Python loop, and whether its final state is the pure
loop's to the last bit. Nothing in the repository is compiled or changed.

Cython comes from the package registry into ``<venv>/bench-cython`` on the first run. Timings:
a benchmark, never a test.
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

CYTHON = "cython==3.1.4"
PACKAGES = ("ulpes_common", "ulpes_control", "ulpes_sim")
#: The modules a step runs through (package-relative).
MODULES = ("ulpes_common/kinematics.py", "ulpes_sim/plant_model.py", "ulpes_sim/arm_model.py",
           "ulpes_sim/patient.py", "ulpes_control/inner_loop.py", "ulpes_control/outer_loop.py",
           "ulpes_control/tde.py", "ulpes_control/funnels.py", "ulpes_control/admittance.py",
           "ulpes_control/trajectory.py", "ulpes_control/laws/base.py",
           "ulpes_control/laws/uptac.py")
VARIANTS = ("compiled", "typed")  # each timed against "pure", the code as it ships


def _doubles(*names: str, **others: str) -> str:
    return "@cython.locals(" + ", ".join(
        [f"{n}=cython.double" for n in names] + [f"{k}={v}" for k, v in others.items()]) + ")"


#: The typed variant: {module: {a function's first line: the decorator put above it}}.
TYPED_LOCALS = {
    "ulpes_sim/plant_model.py": {
        "    def apply_and_step(self, motor_command=None, desired_position=None,": _doubles(
            "c1", "c2", "dv0", "dv1", "dp0", "dp1", "lim1", "lim2", "ks1", "ks2", "bs1", "bs2",
            "kp1", "kp2", "bp1", "bp2", "j1", "j2", "m11c", "m22c", "ac", "two_ac", "a22",
            "gravity", "m1", "m2", "t0", "dts", "t_last", "piece_start", "piece_end", "km_value",
            "km_slope", "km_knot", "qe0", "qe1", "ve0", "ve1", "qp0", "qp1", "vp0", "vp1", "r1",
            "r2", "t", "s1", "s2", "km", "p1", "p2", "e1", "e2", "cos2", "ac_sin2", "a12", "a11",
            "h1", "h2", "g1", "g2", "b1", "b2", "det", "speed_limit", k="cython.int",
            substeps="cython.int", active="cython.bint", in_piece="cython.bint",
            armature="cython.bint", given="cython.bint")},
    "ulpes_control/laws/uptac.py": {
        "    def torque_given_auxiliary(self, joint: int, auxiliary: float,": _doubles(
            "auxiliary", "velocity_change", "g", "g_rate", "e_rate", "base", "lam2", "w_star",
            "comp1", "comp2", "alpha_phi", "alpha_g", "g_rate_e", "z2_over_g", "z2", "s2",
            "abs_s2", "ramp1", "ramp2", "q_comp", "drive"),
        "    def update(self, inputs: LawInputs) -> LawOutput:": _doubles(
            "dt", "limit", "leak", "z", "rate", "g", "g_rate", "alpha_g", "clip", "clip_ratio",
            "k_barrier", "k_s1", "k_lam", "k_s2", "k_adapt", "k_comp1_s1", "k_comp2_s1", "k_c3",
            "k_c5", "comp1_gain", "c2_gain", "c3_ratio", "c3_base", "c5_gain", "inv_eta",
            "slope_lower", "slope_upper", "lambda0", "c5_inner", "c1", "half_lambda0",
            "alpha_phi", "e", "e_rate", "z1", "mu", "slope", "ratio", "x", "cos_x", "xi",
            "abs_s1", "lam_term", "lam1", "lam1_pow", "w_star", "c2", "c3", "c4", "c5", "lam2",
            "comp1", "comp2", "base", "tau", "s2", j="cython.Py_ssize_t", violated="cython.bint")},
    "ulpes_control/tde.py": {
        "def saturate(torque: float, limit: float) -> float:": _doubles("torque", "limit"),
        "    def update(self, time: float, velocity: Sequence[float],": _doubles(
            "time", "cutoff", "t0", "t1", "inv_dt", "alpha"),
        "    def advance(self, dt: float, torque_unsaturated: Sequence[float],": _doubles(
            "dt", "q", "phi", "decay", "limit", "tau_v0", "accel", "q_end", j="cython.Py_ssize_t"),
        "    def _advance_saturated(self, j: int, q: float, dt: float, phi: float, limit: float,":
            _doubles("q", "dt", "phi", "limit", "accel", "h", "velocity_change", "tau_v", "f",
                     "slope", "dq", n="cython.int")},
    "ulpes_control/admittance.py": {
        "    def update(self, patient_position: Sequence[float], "
        "patient_velocity: Sequence[float],":
            _doubles("dt", "u0", "u1", "v0", "v1", "x0", "x1", "up0", "up1", "vp0", "vp1",
                     "inv_dt", "a0", "b00", "b10", "a1", "b01", "b11", "k0", "k1", "b0", "b1",
                     "x0_dot", "x1_dot", "x0_ddot", "x1_ddot")},
    "ulpes_control/funnels.py": {
        "    def value_and_rate(self, t: float) -> tuple[tuple[float, ...], tuple[float, ...]]:":
            _doubles("t", "td", "w", "decay", "shape", "slope"),
        "    def value_and_rate(self, t: float) -> tuple[float, float]:": _doubles("t", "ramp")},
    "ulpes_control/inner_loop.py": {
        "    def update(self, time: float, exo_position: Sequence[float], exo_velocity: "
        "Sequence[float],": _doubles(
            "time", "qe0", "qe1", "we0", "we1", "qp0", "qp1", "wp0", "wp1", "ta0", "ta1", "td0",
            "td1", "dt", "alpha")},
}


class CompileError(RuntimeError):
    """A variant could not be made; the message says why."""


def add_typed_locals(root: Path) -> None:
    """Put ``TYPED_LOCALS``' decorators into the copies under ``root`` (and ``import cython``)."""
    for rel, edits in TYPED_LOCALS.items():
        path = root / rel
        src = path.read_text()
        future = "from __future__ import annotations\n"
        if future not in src:
            raise CompileError(f"{rel}: no `{future.strip()}` to put `import cython` after")
        src = src.replace(future, future + "\nimport cython\n", 1)
        for line, decorator in edits.items():
            if src.count(line + "\n") != 1:
                raise CompileError(f"{rel}: the line {line.strip()!r} is not there once; "
                                   "TYPED_LOCALS in ulpes_bench/compiled.py follows "
                                   "the source")
            indent = line[: len(line) - len(line.lstrip())]
            src = src.replace(line + "\n", f"{indent}{decorator}\n{line}\n")
        path.write_text(src)


def ensure_cython(target: Path) -> Path:
    """A folder with ``CYTHON`` in it (installed there from the registry when missing)."""
    if not (target / "Cython").is_dir():
        res = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--target",
                              str(target), "--no-deps", CYTHON], capture_output=True, text=True)
        if res.returncode != 0:
            raise CompileError(f"pip could not install {CYTHON}:\n{res.stderr[-2000:]}")
    return target


def copy_packages(root: Path) -> Path:
    """Plain copies of the installed ``PACKAGES`` (symlinks of ``--symlink-install`` followed)
    under ``root``."""
    for pkg in PACKAGES:
        source = Path(importlib.import_module(pkg).__file__).resolve().parent
        shutil.copytree(source, root / pkg, symlinks=False,
                        ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    return root


def make_variant(variant: str, into: Path, cython_dir: Path) -> Path:
    """Copies of ``PACKAGES`` in ``into/variant``, their ``MODULES`` compiled in place."""
    root = copy_packages(into / variant)
    if variant == "typed":
        add_typed_locals(root)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(cython_dir), os.environ.get("PYTHONPATH", "")]))
    res = subprocess.run([sys.executable, "-m", "Cython.Build.Cythonize", "-i", "-3", "-j", "2",
                          "-X", "language_level=3", "-X", "annotation_typing=False",
                          "-X", "cpow=True", *MODULES], cwd=root, env=env,
                         capture_output=True, text=True)
    built = [rel for rel in MODULES
             if list((root / rel).parent.glob(Path(rel).stem + ".*.so"))]
    if res.returncode != 0 or len(built) != len(MODULES):
        raise CompileError(f"cythonize of the {variant} variant failed (status {res.returncode}, "
                           f"{len(built)} of {len(MODULES)} modules built):\n"
                           + (res.stdout + res.stderr)[-3000:])
    return root


def direct_run(path: Path | None, duration: float, scenario_file: Path) -> dict:
    """bench_graph's direct loop in a child process, ``path`` first on PYTHONPATH."""
    from .graph import direct_child

    env = dict(os.environ)
    if path is not None:
        env["PYTHONPATH"] = os.pathsep.join([str(path), env.get("PYTHONPATH", "")])
    d = direct_child(duration, scenario_file, env)
    d["us_per_step"] = d["wall_s"] / d["steps"] * 1e6
    return d


def summarise(runs: dict[str, list[dict]]) -> list[dict]:
    """Per variant: median µs per step, median paired ratio to pure (same round), same final."""
    pure = runs["pure"]
    out = []
    for variant, rows in runs.items():
        ratios = [r["us_per_step"] / p["us_per_step"] for r, p in zip(rows, pure, strict=True)]
        out.append({"variant": variant,
                    "us_per_step": statistics.median(r["us_per_step"] for r in rows),
                    "ratio_to_pure": statistics.median(ratios),
                    "physics_in_loop_us": statistics.median(r["physics_in_loop_us"]
                                                            for r in rows),
                    "same_final_state": all(r["final"] == p["final"]
                                            for r, p in zip(rows, pure, strict=True))})
    return out


def main(argv=None, repo: Path | None = None) -> int:
    from .common import REPO, finish, provenance_line, stamp

    repo = Path(repo or REPO)
    ap = argparse.ArgumentParser(prog="bench.py compiled", description=__doc__.split("\n")[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated s a run (default 10)")
    ap.add_argument("--rounds", type=int, default=5, help="alternated rounds (default 5)")
    ap.add_argument("--variants", default="compiled,typed",
                    help="comma-separated of compiled, typed (default both)")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = ap.parse_args(argv)
    variants = ["pure"] + [v.strip() for v in args.variants.split(",") if v.strip()]
    bad = [v for v in variants[1:] if v not in VARIANTS]
    if bad:
        raise SystemExit(f"bench_compiled_model: unknown variant(s) {bad}; known: compiled, typed")
    head = stamp("compiled", argv, repo)
    print(f"bench_compiled_model: {provenance_line(head)}", flush=True)
    scenario_file = repo / "scenarios" / "case1.yaml"
    with tempfile.TemporaryDirectory(prefix="bench_compiled_") as tmp:
        try:
            cython_dir = ensure_cython(Path(sys.prefix) / "bench-cython")
            paths = {"pure": None}
            for v in variants[1:]:
                print(f"compiling the {v} variant ...", flush=True)
                paths[v] = make_variant(v, Path(tmp), cython_dir)
        except CompileError as exc:
            raise SystemExit(f"bench_compiled_model: {exc}") from None
        runs: dict[str, list[dict]] = {v: [] for v in variants}
        for k in range(args.rounds):
            for v in variants:
                runs[v].append(direct_run(paths[v], args.duration, scenario_file))
            print(f"round {k + 1}: " + ", ".join(
                f"{v} {runs[v][-1]['us_per_step']:.1f}" for v in variants) + " µs/step",
                flush=True)
    rows = summarise(runs)
    print(f"\n{'variant':10s} {'µs/step':>8s} {'× pure':>7s} {'physics in loop':>16s} "
          f"{'final state = pure':>19s}")
    for r in rows:
        print(f"{r['variant']:10s} {r['us_per_step']:8.1f} {r['ratio_to_pure']:7.3f} "
              f"{r['physics_in_loop_us']:16.1f} {'yes' if r['same_final_state'] else 'NO':>19s}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({**finish(head), "duration_s": args.duration,
                                         "rounds": args.rounds, "rows": rows, "runs": runs},
                                        indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
