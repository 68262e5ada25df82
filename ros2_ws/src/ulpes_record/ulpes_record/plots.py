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

Lines are drawn at display resolution: a curve of more samples than its figure has pixel
columns is cut to :func:`envelope`'s samples (per pixel column the first, lowest, highest and
last one), which draws the same pixels, so a one-step spike (a cycle change) stays; matplotlib's
path simplification does the rest. matplotlib is imported only when a figure is drawn, so the
topic list (:data:`PLOT_TOPICS`) costs nothing to import.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ulpes_common import topics as graph

from .bag_reader import Bag, open_bag
from .metrics import JOINTS, settling_time, torque_limits

if TYPE_CHECKING:
    from matplotlib.figure import Figure

PLOT_TOPICS = (graph.INNER_STATE, graph.ASSIST_REFERENCE, graph.INTERACTION, graph.CYCLE_REPORT,
               graph.EXO_JOINT_STATES)
KINDS = ("a_cycles", "b_tracking", "c_assist_torque", "d_endpoint", "e_motor_torque")
_DPI = 120
#: What the figures draw with, whatever a user's matplotlibrc says: simplified paths (merging
#: segments that differ by less than 1/9 of a pixel).
_RC = {"path.simplify": True, "path.simplify_threshold": 1 / 9}


def envelope(x, y=None, columns: int = 1000) -> np.ndarray:
    """Indices of the samples that draw a curve at ``columns`` pixel columns: per column the
    first, the lowest, the highest and the last sample, in sample order.

    ``envelope(t, v)`` of a curve over a non-decreasing t (a time series): columns along t,
    extremes of v. Otherwise (a path in the plane, ``envelope(x, y)``, or one series,
    ``envelope(v)``): columns along the sample index, extremes of every coordinate. The line
    through these samples covers, in each column, the span the line through all of them covers
    (a single-sample spike is the extreme of its column) and enters and leaves the column
    where that one does. A NaN (a break in the line) keeps the first NaN of its column. A curve
    of at most ``4 * columns`` samples is returned whole."""
    x = np.asarray(x, dtype=float)
    n = len(x)
    if n <= 4 * columns:
        return np.arange(n)
    values = [x] if y is None else [x, np.asarray(y, dtype=float)]
    span = x[-1] - x[0]
    if y is not None and np.isfinite(span) and span > 0 and np.all(np.diff(x) >= 0):
        values = values[1:]  # a time series: t only says the column
        column = np.minimum(((x - x[0]) * (columns / span)).astype(np.int64), columns - 1)
    else:
        column = np.arange(n) * columns // n
    starts = np.flatnonzero(np.r_[True, column[1:] != column[:-1]])
    group = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, n]))
    picked = [starts, np.r_[starts[1:], n] - 1]
    for v in values:
        for extreme in (np.fmin.reduceat(v, starts), np.fmax.reduceat(v, starts)):
            picked.append(_first_in_group(v == extreme[group], group))
        picked.append(_first_in_group(np.isnan(v), group))
    return np.unique(np.concatenate(picked))


def _first_in_group(mask: np.ndarray, group: np.ndarray) -> np.ndarray:
    """Per group (non-decreasing ids), the first index where ``mask`` holds (none if nowhere)."""
    hits = np.flatnonzero(mask)
    if not len(hits):
        return hits
    return hits[np.r_[True, group[hits][1:] != group[hits][:-1]]]


def _line(ax, x, y, *args, **kwargs):
    """``ax.plot(x, y, ...)`` of the samples that show at the figure's resolution (its width
    in pixels: no axes of it has more columns); every sample where each gets a marker."""
    x, y = np.asarray(x), np.asarray(y)
    fmt = str(args[0]) if args else ""
    if "marker" in kwargs or any(c in fmt for c in "os^v<>*+xdDph"):  # a marker a sample
        return ax.plot(x, y, *args, **kwargs)
    keep = envelope(x, y, int(np.ceil(ax.figure.get_figwidth() * _DPI)))
    return ax.plot(x[keep], y[keep], *args, **kwargs)


class RunData:
    """The columns the figures need, with the run's name, law and limits."""

    def __init__(self, bag_path, label: str | None = None):
        bag = open_bag(bag_path)
        self.bag: Bag = bag
        cols = bag.columns(list(PLOT_TOPICS))  # one pass (or the bag's columns already read)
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
    import matplotlib

    with matplotlib.rc_context(_RC):  # the figure is drawn here
        fig.savefig(path, dpi=_DPI)
    return path


def load_matplotlib() -> None:
    """Import what drawing needs (matplotlib's Figure and its Agg canvas, ~0.3-0.5 s): run_sim
    does it in a thread while its graph shuts down; drawing does it anyway."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.figure  # noqa: F401


def _figure(**kwargs) -> Figure:
    from matplotlib.figure import Figure  # here: importing this module needs no matplotlib

    return Figure(layout="constrained", **kwargs)


def _new(rows: int, cols: int, height: float = 3.0,
         width: float = 11.0) -> tuple[Figure, np.ndarray]:
    fig = _figure(figsize=(width, height * rows))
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
        _line(ax[0, 0], _t(run.inter), run.inter["movement_capability"], lw=1.2, label="k_m")
    if run.cycle:
        for start in run.cycle["start_time"]:
            ax[0, 0].axvline(start, color="0.7", lw=0.6, ls=":")
        idx = np.arange(len(run.cycle["duration"]))
        ax[1, 0].bar(idx, run.cycle["duration"], color="tab:blue", label="k_d used")
        _line(ax[1, 0], idx, run.cycle["next_duration"], "o--", color="tab:orange",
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
        _line(a, t, run.joint(run.inner, "reference_position", j), lw=1.2,
              label="θ_r (reference)")
        pos = run.joint(run.exo, "position", j)
        if pos is not None:
            _line(a, _t(run.exo), pos, lw=1.0, ls="--", label="θ_e (exoskeleton)")
        a.set(xlabel="time [s]", ylabel="angle [rad]", title=f"{name}: reference tracking")
        a.legend(loc="best")
        b = ax[1, j]
        _line(b, t, run.joint(run.inner, "tracking_error", j), lw=1.0, label="e = θ_e − θ_r")
        _line(b, t, -run.joint(run.inner, "funnel_lower", j), color="k", lw=0.8, ls="--",
              label="−μ_el (lower funnel)")
        _line(b, t, run.joint(run.inner, "funnel_upper", j), color="0.4", lw=0.8, ls="-.",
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
        _line(a, _t(run.ref), run.joint(run.ref, "assist_torque", j), lw=1.2,
              label="τ_da (desired)")
        _line(a, _t(run.inter), run.joint(run.inter, "assist_torque", j), lw=1.0, ls="--",
              label="τ_a (delivered)")
        a.set(xlabel="time [s]", ylabel="torque [N·m]", title=f"{name}: assistive torque")
        a.legend(loc="best")
    fig.suptitle(run.title("Assistive-torque tracking"))
    return _save(fig, path)


def plot_endpoint(run: RunData, path: Path) -> Path | None:
    if not run.ref or not run.inter:
        return None
    fig = _figure(figsize=(12, 4.5))
    ax = fig.subplots(1, 3)
    for i, axis in enumerate("xy"):
        _line(ax[i], _t(run.ref), run.ref[f"endpoint_desired.{axis}"], lw=1.2,
              label="P_d (desired)")
        _line(ax[i], _t(run.inter), run.inter[f"endpoint.{axis}"], lw=1.0, ls="--",
              label="P_p (patient)")
        ax[i].set(xlabel="time [s]", ylabel=f"{axis} [m]", title=f"endpoint {axis}")
        ax[i].legend(loc="best")
    _line(ax[2], run.ref["endpoint_desired.x"], run.ref["endpoint_desired.y"], lw=1.2, label="P_d")
    _line(ax[2], run.inter["endpoint.x"], run.inter["endpoint.y"], lw=1.0, ls="--", label="P_p")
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
            _line(a, _t(run.inner), run.joint(run.inner, "torque_unsaturated", j), lw=0.8,
                  color="0.6", label="τ_c (before saturation)")
        _line(a, _t(run.inter), run.joint(run.inter, "motor_torque", j), lw=1.0,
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


#: What each figure costs to draw, relative to the others (the share-out between processes).
_DRAWING_COST = {"a_cycles": 1.0, "b_tracking": 2.2, "c_assist_torque": 1.0, "d_endpoint": 1.6,
                 "e_motor_torque": 1.0}
#: Wall seconds a drawing process may take before its figures are drawn here instead.
_DRAWING_TIMEOUT = 120.0


def write_plots(bag_path, out_dir, kinds: tuple[str, ...] = KINDS,
                jobs: int | None = None) -> list[Path]:
    """Draw the figures of one bag into ``out_dir``; returns the PNG files written (in
    ``kinds``' order; a figure whose topics the bag lacks is skipped).

    The columns are read once (:class:`RunData`, one ``Bag.columns`` call). matplotlib spends
    ~0.3 s of a core on a figure whatever its data, so the figures are shared out among
    ``jobs`` processes (default: one per core this process may use, at most one per figure):
    this one and copies of it made by ``fork`` (they share the columns, nothing is copied or
    read again) that only draw and exit. A copy that fails or hangs has its figures drawn here.
    With other threads running in this process, all are drawn here: ``fork`` copies the calling
    thread only, and a lock another thread held would never be released in the copy."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    run = RunData(bag_path)
    groups = _share_out(kinds, _drawing_jobs(jobs, len(kinds)))
    children = [(_fork_drawing(run, out, group), group) for group in groups[1:]]
    drawn = _draw(run, out, groups[0])
    for child, group in children:
        got = _collect(child) if child is not None else None
        drawn.update(got if got is not None else _draw(run, out, group))
    return [drawn[k] for k in kinds if drawn.get(k) is not None]


def _draw(run: RunData, out: Path, kinds) -> dict[str, Path | None]:
    return {kind: _SINGLE[kind](run, out / f"{kind}.png") for kind in kinds}


def _drawing_jobs(jobs: int | None, figures: int) -> int:
    import os
    import threading

    if not hasattr(os, "fork") or threading.active_count() > 1:
        return 1
    if jobs is None:
        jobs = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else 1
    return max(1, min(int(jobs), figures))


def _share_out(kinds, jobs: int) -> list[list[str]]:
    """``kinds`` in ``jobs`` groups of about equal drawing cost (the costliest first, each to
    the least loaded group), each group in ``kinds``' order."""
    groups: list[list[str]] = [[] for _ in range(jobs)]
    load = [0.0] * jobs
    for kind in sorted(kinds, key=lambda k: -_DRAWING_COST.get(k, 1.0)):
        i = load.index(min(load))
        groups[i].append(kind)
        load[i] += _DRAWING_COST.get(kind, 1.0)
    return [[k for k in kinds if k in g] for g in groups]


def _fork_drawing(run: RunData, out: Path, kinds) -> tuple[int, int] | None:
    """(pid, read end of a pipe) of a forked copy of this process that draws ``kinds``, sends
    back which files it wrote and exits; None if it could not be started."""
    import json
    import os
    import sys

    for stream in (sys.stdout, sys.stderr):  # nothing buffered is written twice
        stream.flush()
    try:
        read, write = os.pipe()
        pid = os.fork()
    except OSError:
        return None
    if pid == 0:  # the copy: draw, report, leave without running any of the parent's exit code
        code = 1
        try:
            os.close(read)
            drawn = _draw(run, out, kinds)
            data = json.dumps({k: None if p is None else str(p) for k, p in drawn.items()})
            view = memoryview(data.encode())
            while view:
                view = view[os.write(write, view):]
            code = 0
        finally:
            os._exit(code)
    os.close(write)
    return pid, read


def _collect(child: tuple[int, int]) -> dict[str, Path | None] | None:
    """What a drawing copy wrote, once it exited; None if it failed or took too long."""
    import json
    import os
    import select
    import signal
    import time

    pid, read = child
    chunks, deadline = [], time.monotonic() + _DRAWING_TIMEOUT
    try:
        while True:
            ready, _, _ = select.select([read], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:  # hung: kill it
                os.kill(pid, signal.SIGKILL)
                break
            chunk = os.read(read, 65536)
            if not chunk:
                break
            chunks.append(chunk)
    finally:
        os.close(read)
        _, status = os.waitpid(pid, 0)
    if not (os.WIFEXITED(status) and os.WEXITSTATUS(status) == 0):
        return None
    try:
        return {k: None if p is None else Path(p)
                for k, p in json.loads(b"".join(chunks)).items()}
    except ValueError:
        return None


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
                _line(ax[0, 0], _t(r.inter), r.inter["movement_capability"], lw=1.0,
                      label=r.label)
            if r.cycle:
                _line(ax[1, 0], np.arange(len(r.cycle["duration"])), r.cycle["duration"], "o-",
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
                    _line(a, _t(r.inner), r.joint(r.inner, "tracking_error", j), lw=0.9,
                          label=r.label)
            t = _t(first.inner)
            _line(a, t, -first.joint(first.inner, "funnel_lower", j), "k--", lw=0.7,
                  label=f"funnels ({first.label})")
            _line(a, t, first.joint(first.inner, "funnel_upper", j), "k--", lw=0.7)
            a.set(xlabel="time [s]", ylabel="error [rad]", title=f"{name}: tracking error")
            a.legend(loc="best", fontsize="small")
        finish(fig, "Tracking error", "b_tracking")

    if "c_assist_torque" in kinds and any(r.inter and r.ref for r in runs):
        fig, ax = _new(1, 2)
        first = next(r for r in runs if r.ref)
        for j, name in enumerate(JOINTS):
            a = ax[0, j]
            _line(a, _t(first.ref), first.joint(first.ref, "assist_torque", j), "k", lw=1.2,
                  label=f"τ_da ({first.label})")
            for r in runs:
                if r.inter:
                    _line(a, _t(r.inter), r.joint(r.inter, "assist_torque", j), lw=0.9, ls="--",
                          label=f"τ_a {r.label}")
            a.set(xlabel="time [s]", ylabel="torque [N·m]", title=f"{name}: assistive torque")
            a.legend(loc="best", fontsize="small")
        finish(fig, "Assistive-torque tracking", "c_assist_torque")

    if "d_endpoint" in kinds and any(r.inter for r in runs):
        fig = _figure(figsize=(6.5, 6))
        a = fig.subplots(1, 1)
        first = next((r for r in runs if r.ref), None)
        if first is not None:
            _line(a, first.ref["endpoint_desired.x"], first.ref["endpoint_desired.y"], "k",
                  lw=1.4, label=f"P_d ({first.label})")
        for r in runs:
            if r.inter:
                _line(a, r.inter["endpoint.x"], r.inter["endpoint.y"], lw=0.9, ls="--",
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
                    _line(a, _t(r.inter), r.joint(r.inter, "motor_torque", j), lw=0.9,
                          label=r.label)
            limit = runs[0].limits[j]
            a.axhline(limit, color="tab:red", ls="--", lw=0.8, label="±μ_τ")
            a.axhline(-limit, color="tab:red", ls="--", lw=0.8)
            a.set(xlabel="time [s]", ylabel="torque [N·m]", title=f"{name}: control input τ_m")
            a.legend(loc="best", fontsize="small")
        finish(fig, "Control inputs", "e_motor_torque")
    return written
