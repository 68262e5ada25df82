"""What the plant shows a viewer (no rclpy): the robot description of both arms, the link frames
from joint angles, and the geometry of the markers (straps, endpoint trail).

Frames (REP 105 / REP 103: metres, radians, x forward, y left, z up; the arm plane is z = 0 of
the fixed ``world`` frame, both shoulders at its origin, as in the plant model)::

    world ─(static)─ {arm}_base ─{arm}_shoulder (θ1 about z)─ {arm}_upper_arm
          ─{arm}_elbow (x = l1, θ2 about z)─ {arm}_forearm ─(static, x = l2)─ {arm}_endpoint

for ``arm`` in ``exo``, ``patient``. Joint names are those of the joint-state topics
(``exo_shoulder`` ...). The ``{arm}_endpoint`` origin is the forward kinematics of Sect. 2:
composing the transforms gives P_p = FK(θ_p) exactly (see :func:`compose`).

The URDF's visuals are primitives only (nothing to fetch): the exoskeleton as a wide translucent
blue shell around the patient's narrower orange arm (they overlap: in the plant both arms share
the shoulder and the straps hold them within milliradians). No ``<inertial>`` or collision: the
physics has its own URDFs (:mod:`ulpes_sim.urdf`); this one is for display only.
"""
from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import NamedTuple

from ulpes_common.cdr_messages import TFMessageEncoder

# Marker bytes live in ulpes_common (the outer loop draws the path with them too).
from ulpes_common.markers import (  # noqa: F401
    CYLINDER,
    LINE_LIST,
    LINE_STRIP,
    SPHERE,
    TEXT_VIEW_FACING,
    MarkerSpec,
    encode_marker_array,
)

WORLD_FRAME = "world"
ARMS = ("exo", "patient")

#: Display colours (r, g, b, a), 0-1.
EXO_RGBA = (0.20, 0.45, 0.90, 0.45)
PATIENT_RGBA = (0.95, 0.55, 0.20, 1.0)
_LINK_RADIUS = {"exo": 0.028, "patient": 0.016}
_JOINT_RADIUS = {"exo": 0.034, "patient": 0.024}

#: Where along each link the strap (cuff) sits, as a fraction of the link length (the plant's
#: straps are joint-space springs (2.3); for display the upper-arm cuff carries τ_s,1 and the
#: forearm cuff τ_s,2).
STRAP_FRACTION = 0.5


class Transform(NamedTuple):
    """``child`` in ``parent``: translation (x, y, z) m, rotation quaternion (x, y, z, w)."""

    parent: str
    child: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]


def frame(arm: str, part: str) -> str:
    """Frame (= URDF link) name, e.g. ``frame("exo", "forearm")`` -> ``exo_forearm``."""
    return f"{arm}_{part}"


def yaw_quaternion(angle: float) -> tuple[float, float, float, float]:
    """Rotation by ``angle`` rad about +z as a unit quaternion (x, y, z, w)."""
    return (0.0, 0.0, math.sin(0.5 * angle), math.cos(0.5 * angle))


# ----- robot description -----------------------------------------------------------------------
def _g(x: float) -> str:
    return repr(float(x))


def _rgba(c) -> str:
    return " ".join(_g(v) for v in c)


def _link_xml(name: str, arm: str, length: float | None, rgba) -> str:
    """A link with a sphere at its joint and, if ``length``, a cylinder along its +x axis."""
    mat = f'<material name="{arm}_colour"><color rgba="{_rgba(rgba)}"/></material>'
    parts = [f'    <visual><geometry><sphere radius="{_g(_JOINT_RADIUS[arm])}"/></geometry>{mat}'
             '</visual>']
    if length:
        parts.append(
            f'    <visual><origin xyz="{_g(length / 2)} 0 0" rpy="0 {_g(math.pi / 2)} 0"/>'
            f'<geometry><cylinder radius="{_g(_LINK_RADIUS[arm])}" length="{_g(length)}"/>'
            f'</geometry>{mat}</visual>')
    return f'  <link name="{name}">\n' + "\n".join(parts) + "\n  </link>\n"


def robot_description(exo_lengths: Sequence[float], patient_lengths: Sequence[float],
                      name: str = "ulpes") -> str:
    """URDF text of both arms on one ``world`` link (what ``/robot_description`` carries).

    Joints ``{arm}_shoulder`` and ``{arm}_elbow`` are ``continuous`` about +z (the plant's sign
    convention), the bases and endpoints are ``fixed``."""
    out = [f'<?xml version="1.0"?>\n<robot name="{name}">\n', f'  <link name="{WORLD_FRAME}"/>\n']
    for arm, (l1, l2), rgba in (("exo", exo_lengths, EXO_RGBA),
                                ("patient", patient_lengths, PATIENT_RGBA)):
        out.append(_link_xml(frame(arm, "base"), arm, None, rgba))
        out.append(_link_xml(frame(arm, "upper_arm"), arm, l1, rgba))
        out.append(_link_xml(frame(arm, "forearm"), arm, l2, rgba))
        out.append(_link_xml(frame(arm, "endpoint"), arm, None, rgba))
        joints = (("base_joint", "fixed", WORLD_FRAME, "base", 0.0),
                  ("shoulder", "continuous", frame(arm, "base"), "upper_arm", 0.0),
                  ("elbow", "continuous", frame(arm, "upper_arm"), "forearm", l1),
                  ("endpoint_joint", "fixed", frame(arm, "forearm"), "endpoint", l2))
        for jname, jtype, parent, child, x in joints:
            axis = '<axis xyz="0 0 1"/>' if jtype == "continuous" else ""
            out.append(f'  <joint name="{frame(arm, jname)}" type="{jtype}">'
                       f'<parent link="{parent}"/>'
                       f'<child link="{frame(arm, child)}"/><origin xyz="{_g(x)} 0 0"/>{axis}'
                       '</joint>\n')
    out.append("</robot>\n")
    return "".join(out)


# ----- transforms ------------------------------------------------------------------------------
_IDENTITY = (0.0, 0.0, 0.0, 1.0)


def static_transforms(exo_lengths: Sequence[float],
                      patient_lengths: Sequence[float]) -> list[Transform]:
    """The fixed joints (``/tf_static``): world → bases, forearms → endpoints."""
    out = []
    for arm, (_, l2) in (("exo", exo_lengths), ("patient", patient_lengths)):
        out.append(Transform(WORLD_FRAME, frame(arm, "base"), (0.0, 0.0, 0.0), _IDENTITY))
        out.append(Transform(frame(arm, "forearm"), frame(arm, "endpoint"), (float(l2), 0.0, 0.0),
                             _IDENTITY))
    return out


def arm_transforms(arm: str, theta: Sequence[float], l1: float) -> tuple[Transform, Transform]:
    """The moving joints of one arm (``/tf``): shoulder (θ1) and elbow (θ2, at x = l1)."""
    return (Transform(frame(arm, "base"), frame(arm, "upper_arm"), (0.0, 0.0, 0.0),
                      yaw_quaternion(theta[0])),
            Transform(frame(arm, "upper_arm"), frame(arm, "forearm"), (float(l1), 0.0, 0.0),
                      yaw_quaternion(theta[1])))


def _qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def _rotate(q, v):
    x, y, z, w = q
    vx, vy, vz = v
    # v + 2w(q×v) + 2q×(q×v)
    tx, ty, tz = 2 * (y * vz - z * vy), 2 * (z * vx - x * vz), 2 * (x * vy - y * vx)
    return (vx + w * tx + y * tz - z * ty, vy + w * ty + z * tx - x * tz,
            vz + w * tz + x * ty - y * tx)


def compose(transforms: Sequence[Transform], target: str, root: str = WORLD_FRAME
            ) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    """Pose (translation, quaternion) of frame ``target`` in ``root`` from a set of transforms
    (each child has one parent, as in tf2). KeyError if ``target`` does not reach ``root``."""
    by_child = {t.child: t for t in transforms}
    chain = []
    f = target
    while f != root:
        t = by_child[f]
        chain.append(t)
        f = t.parent
    pos, rot = (0.0, 0.0, 0.0), _IDENTITY
    for t in reversed(chain):  # root → target: p = p + R t; R = R r
        d = _rotate(rot, t.translation)
        pos = (pos[0] + d[0], pos[1] + d[1], pos[2] + d[2])
        rot = _qmul(rot, t.rotation)
    return pos, rot


# ----- marker geometry -------------------------------------------------------------------------
def link_points(theta: Sequence[float], lengths: Sequence[float]):
    """Shoulder, elbow and endpoint of a planar 2-link arm in the arm plane, m."""
    t1, t12 = theta[0], theta[0] + theta[1]
    l1, l2 = lengths
    ex, ey = l1 * math.cos(t1), l1 * math.sin(t1)
    return (0.0, 0.0), (ex, ey), (ex + l2 * math.cos(t12), ey + l2 * math.sin(t12))


def strap_points(theta: Sequence[float], lengths: Sequence[float],
                 fraction: float = STRAP_FRACTION):
    """Cuff points (x, y) on the upper arm and the forearm at ``fraction`` of each link."""
    s, e, w = link_points(theta, lengths)
    return ((s[0] + fraction * (e[0] - s[0]), s[1] + fraction * (e[1] - s[1])),
            (e[0] + fraction * (w[0] - e[0]), e[1] + fraction * (w[1] - e[1])))


def torque_colour(magnitude: float, scale: float) -> tuple[float, float, float, float]:
    """Green (0) → yellow (scale/2) → red (≥ scale) for |τ_s|, opaque (r, g, b, a)."""
    u = 0.0 if not scale > 0 else min(1.0, max(0.0, abs(magnitude) / scale))
    if u <= 0.5:
        return (2.0 * u, 0.8, 0.1, 1.0)
    return (1.0, 0.8 * (2.0 - 2.0 * u), 0.1, 1.0)


class Trail:
    """The last ``length`` endpoint positions (oldest first): the patient's endpoint trail."""

    def __init__(self, length: int):
        if length < 1:
            raise ValueError(f"trail length must be >= 1, got {length}")
        self._points: deque = deque(maxlen=int(length))

    def add(self, x: float, y: float) -> None:
        self._points.append((float(x), float(y)))

    @property
    def points(self) -> list[tuple[float, float]]:
        return list(self._points)

    def __len__(self) -> int:
        return len(self._points)


def decimation(rate: float, dt: float) -> int | None:
    """Steps between visual updates for ``rate`` Hz of sim time at step Δ = ``dt`` (None: off).
    At least 1: a rate above 1/Δ publishes every step."""
    if rate <= 0:
        return None
    return max(1, int(round(1.0 / (rate * dt))))


def along_link_quaternion(angle: float) -> tuple[float, float, float, float]:
    """Orientation whose z axis points along a link at ``angle`` rad in the arm plane (a marker
    CYLINDER's axis is its z): a quarter turn about y, then ``angle`` about z."""
    h = math.sqrt(0.5)
    return _qmul(yaw_quaternion(angle), (0.0, h, 0.0, h))


# ----- what the plant's visualisation publishes --------------------------------------------------
class VisualFrames:
    """The bytes of the plant's display topics for one plant model (``ulpes_sim.plant_model``):
    the robot description and the fixed frames at start, then every ``every`` steps the link
    frames (/tf) and the markers (straps coloured by |τ_s|, the desired endpoint, a status text,
    the endpoint trail). The plant node's :class:`~ulpes_sim.visualization.PlantVisualization`
    publishes them; the direct engine (``ulpes_bringup.direct``) records the same bytes.

    ``rate`` and ``trail_duration``: the plant's ``visualization.rate`` (0: nothing at all,
    ``every`` None) and ``visualization.trail_duration``."""

    def __init__(self, plant, rate: float, trail_duration: float):
        self.every = decimation(rate, plant.dt)
        self._plant = plant
        if self.every is None:
            return
        self._exo_l = plant.exo_arm.lengths
        self._pat_l = plant.patient_arm.lengths
        self._limits = plant.config.torque_limit
        self._dt_ns = int(round(plant.dt * 1e9))
        n_trail = int(round(trail_duration / (self.every * plant.dt)))
        self._trail = Trail(n_trail) if n_trail >= 2 else None
        # /tf as exact CDR bytes (rclpy's conversion of the 4 transforms cost more than the rest
        # of a visual frame's /tf); the frames are fixed, the angles change.
        frames = (arm_transforms("exo", (0.0, 0.0), self._exo_l[0])
                  + arm_transforms("patient", (0.0, 0.0), self._pat_l[0]))
        self._tf_encoder = TFMessageEncoder([(t.parent, t.child) for t in frames])
        self._cuffs = [MarkerSpec("straps", i, CYLINDER, (0.075, 0.075, 0.03)) for i in (0, 1)]
        self._links = MarkerSpec("straps", 2, LINE_LIST, (0.006, 0.0, 0.0))
        self._desired = MarkerSpec("desired_endpoint", 0, SPHERE, (0.03, 0.03, 0.03),
                                   (0.1, 0.75, 0.2, 0.9))
        self._text = MarkerSpec("status", 0, TEXT_VIEW_FACING, (0.0, 0.0, 0.035))
        self._text.position = (-0.1, 0.45, 0.0)
        self._markers = self._cuffs + [self._links, self._desired, self._text]
        if self._trail is not None:
            self._trail_marker = MarkerSpec("trail", 0, LINE_STRIP, (0.005, 0.0, 0.0),
                                            PATIENT_RGBA[:3] + (0.8,))
            self._markers.append(self._trail_marker)

    def description(self) -> str:
        """``/robot_description``: the URDF of both arms."""
        return robot_description(self._exo_l, self._pat_l)

    def static_frames(self) -> list[Transform]:
        """``/tf_static``: world → bases, forearms → endpoints."""
        return static_transforms(self._exo_l, self._pat_l)

    def frame(self, step: int, record, reference) -> tuple[bytes, bytes] | None:
        """(/tf, markers) once the state of ``step`` is the plant's, every ``every`` steps (None
        in between): ``record`` = the StepRecord of the step before, whose strap torque acted
        over [t_{k−1}, t_k]; ``reference`` = the AssistReference applied then (a wire view), or
        None."""
        if self.every is None or step % self.every:
            return None
        m = self._plant.measure()
        stamp_ns = step * self._dt_ns
        qe, qp = m.true_exo_position, m.true_patient_position
        moving = (arm_transforms("exo", qe, self._exo_l[0])
                  + arm_transforms("patient", qp, self._pat_l[0]))
        tf = self._tf_encoder.encode(stamp_ns, [(t.translation, t.rotation) for t in moving])
        return tf, self._marker_bytes(stamp_ns, qe, qp, record, reference)

    def _marker_bytes(self, stamp_ns, qe, qp, record, reference) -> bytes:
        exo_cuffs = strap_points(qe, self._exo_l)
        pat_cuffs = strap_points(qp, self._pat_l)
        tau = record.assist_torque if record is not None else (0.0, 0.0)
        angles = (qp[0], qp[0] + qp[1])
        link_pts, link_colours = [], []
        for i, cuff in enumerate(self._cuffs):
            rgba = torque_colour(tau[i], self._limits[i])
            (ex, ey), (px, py) = exo_cuffs[i], pat_cuffs[i]
            cuff.color = rgba
            cuff.position = (0.5 * (ex + px), 0.5 * (ey + py), 0.0)
            cuff.orientation = along_link_quaternion(angles[i])
            link_pts += [(ex, ey, 0.0), (px, py, 0.0)]
            link_colours += [rgba, rgba]
        self._links.points, self._links.colors = link_pts, link_colours
        if reference is not None:
            d = reference.endpoint_desired
            self._desired.position = (d.x, d.y, 0.0)
            k_d = f"   k_d = {reference.cycle_duration:.2f} s   cycle {reference.cycle}"
        else:
            k_d = ""
        km = f"   k_m = {record.movement_capability:.2f}" if record is not None else ""
        self._text.text = f"t = {stamp_ns * 1e-9:.2f} s{k_d}{km}"
        if self._trail is not None:
            x, y = link_points(qp, self._pat_l)[2]
            self._trail.add(x, y)
            self._trail_marker.points = [(px, py, 0.0) for px, py in self._trail.points]
        # Wire bytes: rclpy's conversion of this MarkerArray costs ~130 µs, these ~20 µs.
        return encode_marker_array(self._markers, stamp_ns)
