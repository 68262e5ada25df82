"""PNG figures of a run from its bag, like the paper's Figs. 4-9 (no ROS, no pyplot state).

``write_plots(bag, out_dir)`` draws, for one bag:

* ``a_cycles.png``: movement capability k_m over time and the cycle durations k_d per cycle;
* ``b_tracking.png``: θ_r against the exoskeleton's θ_e, and the tracking error e inside its
  funnels (−μ_el, μ_eu), per joint;
* ``c_assist_torque.png``: desired assistive torque τ_da against the delivered τ_a, per joint;
* ``d_endpoint.png``: endpoint x(t), y(t) (P_d against P_p) and the path in the arm plane;
* ``e_motor_torque.png``: control input τ_m with the actuator limits ±μ_τ, per joint.

``overlay_plots({label: bag}, out_dir)`` draws the same kinds with one curve per bag (several
laws on one scenario). Figures whose topics are missing from a bag are skipped.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from ulpes_common import topics as graph

from .bag_reader import Bag, open_bag
from .metrics import JOINTS, settling_time, torque_limits

PLOT_TOPICS = (graph.INNER_STATE, graph.ASSIST_REFERENCE, graph.INTERACTION, graph.CYCLE_REPORT,
               graph.EXO_JOINT_STATES)
KINDS = ("a_cycles", "b_tracking", "c_assist_torque", "d_endpoint", "e_motor_torque")
_DPI = 120


class RunData:
    """The columns the figures need, with the run's name, law and limits."""

    def __init__(self, bag_path, label: str | None = None):
        bag = open_bag(bag_path)
        self.bag: Bag = bag
        cols = bag.columns(list(PLOT_TOPICS))
        self.inner, self.ref, self.inter, self.cycle, self.exo = (cols[t] for t in PLOT_TOPICS)
        run = bag.run_info
        self.scenario = str(run.get("scenario") or run.get("scenario_name") or bag.path.name)
        law = run.get("law")
        if not law and self.inner.get("law") is not None and len(self.inner["law"]):
            law = self.inner["law"][0]
        self.law = str(law or "?")
        self.label = label or self.law
        self.limits = torque_limits(bag)
        self.settling_time = settling_time(bag)

    def title(self, what: str) -> str:
        return f"{what} — scenario {self.scenario}, law {self.law}"

    def joint(self, cols: dict, field: str, j: int) -> np.ndarray | None:
        key = f"{field}[{j}]"
        return cols.get(key) if cols else None


def _save(fig: Figure, path: Path) -> Path:
    fig.savefig(path, dpi=_DPI)
    return path


def _new(rows: int, cols: int, height: float = 3.0,
         width: float = 11.0) -> tuple[Figure, np.ndarray]:
    fig = Figure(figsize=(width, height * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols, squeeze=False))
    return fig, axes


def _t(cols: dict) -> np.ndarray:
    return cols["header.stamp"]


# ------------------------------------------------------------------------------ single bag ----
def plot_cycles(run: RunData, path: Path) -> Path | None:
    if not run.inter and not run.cycle:
        return None
    fig, ax = _new(2, 1)
    if run.inter:
        ax[0, 0].plot(_t(run.inter), run.inter["movement_capability"], lw=1.2, label="k_m")
    if run.cycle:
        for start in run.cycle["start_time"]:
            ax[0, 0].axvline(start, color="0.7", lw=0.6, ls=":")
        idx = np.arange(len(run.cycle["duration"]))
        ax[1, 0].bar(idx, run.cycle["duration"], color="tab:blue", label="k_d used")
        ax[1, 0].plot(idx, run.cycle["next_duration"], "o--", color="tab:orange",
                      label="k_d chosen for the next cycle")
        ax[1, 0].set_xticks(idx)
    ax[0, 0].set(xlabel="time [s]", ylabel="k_m [-]", title="movement capability")
    ax[0, 0].legend(loc="best")
    ax[1, 0].set(xlabel="cycle index", ylabel="cycle duration k_d [s]", title="cycle durations")
    if run.cycle:
        ax[1, 0].legend(loc="best")
    fig.suptitle(run.title("Movement capability and cycle durations"))
    return _save(fig, path)


def plot_tracking(run: RunData, path: Path) -> Path | None:
    if not run.inner:
        return None
    fig, ax = _new(2, 2)
    t = _t(run.inner)
    for j, name in enumerate(JOINTS):
        a = ax[0, j]
        a.plot(t, run.joint(run.inner, "reference_position", j), lw=1.2, label="θ_r (reference)")
        pos = run.joint(run.exo, "position", j)
        if pos is not None:
            a.plot(_t(run.exo), pos, lw=1.0, ls="--", label="θ_e (exoskeleton)")
        a.set(xlabel="time [s]", ylabel="angle [rad]", title=f"{name}: reference tracking")
        a.legend(loc="best")
        b = ax[1, j]
        b.plot(t, run.joint(run.inner, "tracking_error", j), lw=1.0, label="e = θ_e − θ_r")
        b.plot(t, -run.joint(run.inner, "funnel_lower", j), color="k", lw=0.8, ls="--",
               label="−μ_el (lower funnel)")
        b.plot(t, run.joint(run.inner, "funnel_upper", j), color="0.4", lw=0.8, ls="-.",
               label="μ_eu (upper funnel)")
        b.axvline(t[0] + run.settling_time, color="tab:red", lw=0.6, ls=":", label="T_d")
        b.set(xlabel="time [s]", ylabel="error [rad]", title=f"{name}: tracking error and funnels")
        b.legend(loc="best", fontsize="small")
    fig.suptitle(run.title("Exoskeleton tracking"))
    return _save(fig, path)


def plot_assist_torque(run: RunData, path: Path) -> Path | None:
    if not run.ref or not run.inter:
        return None
    fig, ax = _new(1, 2)
    for j, name in enumerate(JOINTS):
        a = ax[0, j]
        a.plot(_t(run.ref), run.joint(run.ref, "assist_torque", j), lw=1.2, label="τ_da (desired)")
        a.plot(_t(run.inter), run.joint(run.inter, "assist_torque", j), lw=1.0, ls="--",
               label="τ_a (delivered)")
        a.set(xlabel="time [s]", ylabel="torque [N·m]", title=f"{name}: assistive torque")
        a.legend(loc="best")
    fig.suptitle(run.title("Assistive-torque tracking"))
    return _save(fig, path)


def plot_endpoint(run: RunData, path: Path) -> Path | None:
    if not run.ref or not run.inter:
        return None
    fig = Figure(figsize=(12, 4.5), layout="constrained")
    ax = fig.subplots(1, 3)
    for i, axis in enumerate("xy"):
        ax[i].plot(_t(run.ref), run.ref[f"endpoint_desired.{axis}"], lw=1.2, label="P_d (desired)")
        ax[i].plot(_t(run.inter), run.inter[f"endpoint.{axis}"], lw=1.0, ls="--",
                   label="P_p (patient)")
        ax[i].set(xlabel="time [s]", ylabel=f"{axis} [m]", title=f"endpoint {axis}")
        ax[i].legend(loc="best")
    ax[2].plot(run.ref["endpoint_desired.x"], run.ref["endpoint_desired.y"], lw=1.2, label="P_d")
    ax[2].plot(run.inter["endpoint.x"], run.inter["endpoint.y"], lw=1.0, ls="--", label="P_p")
    ax[2].set(xlabel="x [m]", ylabel="y [m]", title="path in the arm plane", aspect="equal")
    ax[2].legend(loc="best")
    fig.suptitle(run.title("Endpoint"))
    return _save(fig, path)


def plot_motor_torque(run: RunData, path: Path) -> Path | None:
    if not run.inter:
        return None
    fig, ax = _new(1, 2)
    for j, name in enumerate(JOINTS):
        a = ax[0, j]
        if run.inner:
            a.plot(_t(run.inner), run.joint(run.inner, "torque_unsaturated", j), lw=0.8,
                   color="0.6", label="τ_c (before saturation)")
        a.plot(_t(run.inter), run.joint(run.inter, "motor_torque", j), lw=1.0,
               label="τ_m (applied)")
        for sign in (1, -1):
            a.axhline(sign * run.limits[j], color="tab:red", lw=0.8, ls="--",
                      label="±μ_τ (limit)" if sign > 0 else None)
        a.set(xlabel="time [s]", ylabel="torque [N·m]", title=f"{name}: control input")
        a.legend(loc="best")
    fig.suptitle(run.title("Control inputs"))
    return _save(fig, path)


_SINGLE = {"a_cycles": plot_cycles, "b_tracking": plot_tracking,
           "c_assist_torque": plot_assist_torque, "d_endpoint": plot_endpoint,
           "e_motor_torque": plot_motor_torque}


def write_plots(bag_path, out_dir, kinds: tuple[str, ...] = KINDS) -> list[Path]:
    """Draw the figures of one bag into ``out_dir``; returns the PNG files written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run = RunData(bag_path)
    written = []
    for kind in kinds:
        path = _SINGLE[kind](run, out / f"{kind}.png")
        if path is not None:
            written.append(path)
    return written


# ------------------------------------------------------------------------------ overlays ------
def overlay_plots(bags: Mapping[str, str | Path], out_dir, kinds: tuple[str, ...] = KINDS
                  ) -> list[Path]:
    """One figure per kind with a curve per bag (label -> bag path); returns the PNGs."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = [RunData(path, label) for label, path in bags.items()]
    if not runs:
        return []
    scenario = ", ".join(sorted({r.scenario for r in runs}))
    labels = ", ".join(r.label for r in runs)
    written = []

    def finish(fig: Figure, what: str, name: str) -> None:
        fig.suptitle(f"{what} — scenario {scenario}: {labels}")
        written.append(_save(fig, out / f"overlay_{name}.png"))

    if "a_cycles" in kinds and any(r.cycle or r.inter for r in runs):
        fig, ax = _new(2, 1)
        for r in runs:
            if r.inter:
                ax[0, 0].plot(_t(r.inter), r.inter["movement_capability"], lw=1.0, label=r.label)
            if r.cycle:
                ax[1, 0].plot(np.arange(len(r.cycle["duration"])), r.cycle["duration"], "o-",
                              label=r.label)
        ax[0, 0].set(xlabel="time [s]", ylabel="k_m [-]", title="movement capability")
        ax[1, 0].set(xlabel="cycle index", ylabel="k_d [s]", title="cycle durations")
        for a in ax[:, 0]:
            a.legend(loc="best")
        finish(fig, "Movement capability and cycle durations", "a_cycles")

    if "b_tracking" in kinds and any(r.inner for r in runs):
        fig, ax = _new(1, 2)
        first = next(r for r in runs if r.inner)
        for j, name in enumerate(JOINTS):
            a = ax[0, j]
            for r in runs:
                if r.inner:
                    a.plot(_t(r.inner), r.joint(r.inner, "tracking_error", j), lw=0.9,
                           label=r.label)
            t = _t(first.inner)
            a.plot(t, -first.joint(first.inner, "funnel_lower", j), "k--", lw=0.7,
                   label=f"funnels ({first.label})")
            a.plot(t, first.joint(first.inner, "funnel_upper", j), "k--", lw=0.7)
            a.set(xlabel="time [s]", ylabel="error [rad]", title=f"{name}: tracking error")
            a.legend(loc="best", fontsize="small")
        finish(fig, "Tracking error", "b_tracking")

    if "c_assist_torque" in kinds and any(r.inter and r.ref for r in runs):
        fig, ax = _new(1, 2)
        first = next(r for r in runs if r.ref)
        for j, name in enumerate(JOINTS):
            a = ax[0, j]
            a.plot(_t(first.ref), first.joint(first.ref, "assist_torque", j), "k", lw=1.2,
                   label=f"τ_da ({first.label})")
            for r in runs:
                if r.inter:
                    a.plot(_t(r.inter), r.joint(r.inter, "assist_torque", j), lw=0.9, ls="--",
                           label=f"τ_a {r.label}")
            a.set(xlabel="time [s]", ylabel="torque [N·m]", title=f"{name}: assistive torque")
            a.legend(loc="best", fontsize="small")
        finish(fig, "Assistive-torque tracking", "c_assist_torque")

    if "d_endpoint" in kinds and any(r.inter for r in runs):
        fig = Figure(figsize=(6.5, 6), layout="constrained")
        a = fig.subplots(1, 1)
        first = next((r for r in runs if r.ref), None)
        if first is not None:
            a.plot(first.ref["endpoint_desired.x"], first.ref["endpoint_desired.y"], "k", lw=1.4,
                   label=f"P_d ({first.label})")
        for r in runs:
            if r.inter:
                a.plot(r.inter["endpoint.x"], r.inter["endpoint.y"], lw=0.9, ls="--",
                       label=f"P_p {r.label}")
        a.set(xlabel="x [m]", ylabel="y [m]", title="endpoint path in the arm plane",
              aspect="equal")
        a.legend(loc="best")
        finish(fig, "Endpoint", "d_endpoint")

    if "e_motor_torque" in kinds and any(r.inter for r in runs):
        fig, ax = _new(1, 2)
        for j, name in enumerate(JOINTS):
            a = ax[0, j]
            for r in runs:
                if r.inter:
                    a.plot(_t(r.inter), r.joint(r.inter, "motor_torque", j), lw=0.9, label=r.label)
            limit = runs[0].limits[j]
            a.axhline(limit, color="tab:red", ls="--", lw=0.8, label="±μ_τ")
            a.axhline(-limit, color="tab:red", ls="--", lw=0.8)
            a.set(xlabel="time [s]", ylabel="torque [N·m]", title=f"{name}: control input τ_m")
            a.legend(loc="best", fontsize="small")
        finish(fig, "Control inputs", "e_motor_torque")
    return written
