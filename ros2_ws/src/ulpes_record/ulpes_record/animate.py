"""An animation of a recorded run from the bag alone (no ROS): the two arms in the plane, the
straps coloured by |τ_s|, the desired path and endpoint P_d, the patient's endpoint trail, the
time and k_d. ``inspect_bag.py animate`` is the front end.

Sources (per-step topics, so any bag of the graph animates, with or without /tf):
joint angles from ``/ulpes/{exo,patient}/joint_states`` (the measured angles: in Case 3 they carry
the ±1e-4 rad noise), τ_s and k_m from ``/ulpes/plant/interaction``, P_d and k_d from
``/ulpes/outer/assist_reference`` (the path: the outer loop's path marker, else every P_d of the
run); link lengths and torque limits (the colour scale of the
straps) from the scenario stored in the bag. Frame i shows the last step at or before
t_from + i·speed/fps.

GIF through matplotlib's Pillow writer; MP4 needs the ``ffmpeg`` program.
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

import numpy as np

from ulpes_common import kinematics, topics

from .bag_reader import Bag

DEFAULT_FPS = 25
TRAIL_SECONDS = 2.0
_EXO_COLOUR, _PATIENT_COLOUR, _DESIRED_COLOUR = "#3373e6", "#f28c33", "#1abf33"


class AnimationError(RuntimeError):
    """Something the user can fix (no such topic, an empty range, no ffmpeg)."""


def frame_times(t_start: float, t_end: float, speed: float, fps: float) -> np.ndarray:
    """Sim times of the frames: every speed/fps s from t_start up to and including t_end."""
    if speed <= 0 or fps <= 0:
        raise AnimationError(f"speed and fps must be > 0 (got {speed}, {fps})")
    if t_end < t_start:
        raise AnimationError(f"empty time range: from {t_start:g} s to {t_end:g} s")
    step = speed / fps
    n = int(np.floor((t_end - t_start) / step + 1e-9)) + 1
    return t_start + step * np.arange(n)


class _Run:
    """The columns the animation needs, indexed by sim time."""

    def __init__(self, bag: Bag):
        wanted = (topics.EXO_JOINT_STATES, topics.PATIENT_JOINT_STATES, topics.INTERACTION,
                  topics.ASSIST_REFERENCE)
        missing = [t for t in wanted[:2] if t not in bag.topics or not bag.topics[t].count]
        if missing:
            raise AnimationError(f"the bag has no messages on {', '.join(missing)}")
        cols = bag.columns([t for t in wanted if t in bag.topics and bag.topics[t].count])
        exo, pat = cols[topics.EXO_JOINT_STATES], cols[topics.PATIENT_JOINT_STATES]
        self.t = np.asarray(exo["header.stamp"], dtype=float)
        self.qe = np.column_stack([exo["position[0]"], exo["position[1]"]])
        pat_t = np.asarray(pat["header.stamp"], dtype=float)
        self.qp = np.column_stack([pat["position[0]"], pat["position[1]"]])[
            self._index(pat_t, self.t)]
        inter = cols.get(topics.INTERACTION)
        if inter is not None:
            idx = self._index(np.asarray(inter["header.stamp"], dtype=float), self.t)
            tau = np.column_stack([inter["assist_torque[0]"], inter["assist_torque[1]"]])
            self.tau_s = tau[idx]
            self.k_m = np.asarray(inter["movement_capability"])[idx]
        else:
            self.tau_s, self.k_m = np.zeros((len(self.t), 2)), None
        ref = cols.get(topics.ASSIST_REFERENCE)
        if ref is not None:
            idx = self._index(np.asarray(ref["header.stamp"], dtype=float), self.t)
            self.p_d = np.column_stack([ref["endpoint_desired.x"], ref["endpoint_desired.y"]])
            self.path = self.p_d  # every P_d of the run: the path (3.1), whatever its k_d
            self.p_d = self.p_d[idx]
            self.k_d = np.asarray(ref["cycle_duration"])[idx]
        else:
            self.p_d = self.path = self.k_d = None
        path = self._path_marker(bag)
        if path is not None:
            self.path = path
        self.exo_l = tuple(bag.parameter("plant", "exo.length",
                                         (kinematics.DEFAULT_L1, kinematics.DEFAULT_L2)))
        self.pat_l = tuple(bag.parameter("plant", "patient.length",
                                         (kinematics.DEFAULT_L1, kinematics.DEFAULT_L2)))
        self.limits = tuple(bag.parameter("plant", "exo.torque_limit", (20.0, 10.0)))
        self.title = " — ".join(str(v) for v in (bag.scenario_name,
                                                  bag.run_info.get("law", "")) if v)

    @staticmethod
    def _path_marker(bag: Bag):
        """The outer loop's closed path line (/ulpes/visualization/path), if recorded."""
        info = bag.topics.get(topics.PATH_MARKERS)
        if info is None or not info.count:
            return None
        for _, _, msg in bag.messages([topics.PATH_MARKERS]):
            for marker in msg.markers:
                if marker.points:
                    return np.array([(p.x, p.y) for p in marker.points])
        return None

    @staticmethod
    def _index(source_t: np.ndarray, target_t: np.ndarray) -> np.ndarray:
        """For each target time, the last source sample at or before it (or the first)."""
        i = np.searchsorted(source_t, target_t + 1e-12, side="right") - 1
        return np.clip(i, 0, len(source_t) - 1)


def _arm_xy(q, lengths):
    l1, l2 = lengths
    t12 = q[0] + q[1]
    e = (l1 * np.cos(q[0]), l1 * np.sin(q[0]))
    return np.array([[0.0, e[0], e[0] + l2 * np.cos(t12)], [0.0, e[1], e[1] + l2 * np.sin(t12)]])


def _cuff_segment(q, lengths, joint: int, half_width: float = 0.035):
    """A short bar across link ``joint`` at its middle (the strap as seen from above)."""
    xy = _arm_xy(q, lengths)
    a, b = xy[:, joint], xy[:, joint + 1]
    mid, d = 0.5 * (a + b), b - a
    n = np.array([-d[1], d[0]]) / (np.hypot(*d) or 1.0)
    return np.array([mid - half_width * n, mid + half_width * n])


def _progress(i: int, n: int) -> None:
    done = int(30 * (i + 1) / n)
    line = f"animate: [{'#' * done}{'-' * (30 - done)}] {i + 1}/{n} frames"
    if sys.stderr.isatty():
        sys.stderr.write("\r" + line + ("\n" if i + 1 == n else ""))
    elif (10 * (i + 1)) // n != (10 * i) // n or i == 0:  # a log: one line per tenth
        sys.stderr.write(line + "\n")
    sys.stderr.flush()


def animate(bag_path: str | Path, out: str | Path = "run.gif", *, speed: float = 1.0,
            t_from: float | None = None, t_to: float | None = None, fps: float = DEFAULT_FPS,
            dpi: float = 80, size: float = 5.0, progress: bool = True) -> tuple[Path, int]:
    """Write the animation of ``bag_path`` to ``out`` (.gif or .mp4; .png: one still frame at
    ``t_from``); returns (path, frames).

    ``speed``: sim seconds per second of animation; ``t_from``/``t_to``: sim-time window (default
    the whole run)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation
    from matplotlib.collections import LineCollection

    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in (".gif", ".mp4", ".png"):
        raise AnimationError(f"--out must end in .gif, .mp4 or .png (one still frame, at "
                             f"--from), got {out.name}")
    if suffix == ".mp4" and not (shutil.which("ffmpeg")
                                 and animation.writers.is_available("ffmpeg")):
        raise AnimationError("an .mp4 needs the ffmpeg program, which is not installed here "
                             "(e.g. apt-get install ffmpeg); write a .gif instead "
                             "(--out run.gif)")
    run = _Run(Bag(bag_path))
    t0 = run.t[0] if t_from is None else max(float(t_from), run.t[0])
    t1 = run.t[-1] if t_to is None else min(float(t_to), run.t[-1])
    times = frame_times(t0, t1, speed, fps) if suffix != ".png" else np.array([t0])
    idx = _Run._index(run.t, times)

    reach = max(sum(run.exo_l), sum(run.pat_l)) * 1.08
    fig, ax = plt.subplots(figsize=(size, size), dpi=dpi)
    ax.set_aspect("equal")
    ax.set_xlim(-0.35 * reach, reach)
    ax.set_ylim(-0.675 * reach, 0.675 * reach)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(alpha=0.3)
    ax.set_title(run.title or str(bag_path), fontsize=10)
    if run.path is not None:
        ax.plot(run.path[:, 0], run.path[:, 1], "--", color=_DESIRED_COLOUR, lw=1, alpha=0.6,
                label="desired path")
    exo_line, = ax.plot([], [], "-o", color=_EXO_COLOUR, lw=9, ms=12, alpha=0.35,
                        solid_capstyle="round", label="exoskeleton")
    pat_line, = ax.plot([], [], "-o", color=_PATIENT_COLOUR, lw=4, ms=6, label="patient")
    trail, = ax.plot([], [], "-", color=_PATIENT_COLOUR, lw=1, alpha=0.7)
    desired, = ax.plot([], [], "o", color=_DESIRED_COLOUR, ms=8, label="P_d")
    cmap = plt.get_cmap("RdYlGn_r")
    straps = LineCollection([], linewidths=5, cmap=cmap, norm=plt.Normalize(0.0, 1.0))
    ax.add_collection(straps)
    cbar = fig.colorbar(straps, ax=ax, fraction=0.04, pad=0.02)
    cbar.set_label(f"|τ_s| / μ_τ  (μ_τ = {run.limits[0]:g}, {run.limits[1]:g} N·m)", fontsize=8)
    text = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", family="monospace",
                   fontsize=9)
    ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    trail_steps = max(1, int(round(TRAIL_SECONDS / max(np.median(np.diff(run.t)), 1e-9))))

    def draw(i: int):
        k = idx[i]
        qe, qp = run.qe[k], run.qp[k]
        exo_line.set_data(*_arm_xy(qe, run.exo_l))
        pxy = _arm_xy(qp, run.pat_l)
        pat_line.set_data(*pxy)
        lo = max(0, k - trail_steps)
        ends = np.array([_arm_xy(q, run.pat_l)[:, 2] for q in run.qp[lo:k + 1:10]])
        trail.set_data(ends[:, 0], ends[:, 1])
        straps.set_segments([_cuff_segment(qp, run.pat_l, j) for j in (0, 1)])
        straps.set_array(np.abs(run.tau_s[k]) / np.asarray(run.limits, dtype=float))
        label = f"t   = {run.t[k]:6.2f} s"
        if run.p_d is not None:
            desired.set_data([run.p_d[k, 0]], [run.p_d[k, 1]])
            label += f"\nk_d = {run.k_d[k]:6.2f} s"
        if run.k_m is not None:
            label += f"\nk_m = {run.k_m[k]:6.2f}"
        text.set_text(label)
        return exo_line, pat_line, trail, desired, straps, text

    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".png":  # a still: the frame at t_from
        draw(0)
        fig.savefig(out)
        plt.close(fig)
        return out, 1
    anim = animation.FuncAnimation(fig, draw, frames=len(times), blit=False)
    writer = (animation.PillowWriter(fps=fps) if suffix == ".gif"
              else animation.FFMpegWriter(fps=fps))
    anim.save(str(out), writer=writer, progress_callback=_progress if progress else None)
    plt.close(fig)
    return out, len(times)
