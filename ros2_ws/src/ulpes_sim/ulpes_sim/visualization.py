"""The plant's visual topics (ROS wiring; the geometry is :mod:`ulpes_sim.visual`).

* ``/robot_description`` (std_msgs/String, reliable + transient-local, depth 1): the URDF of
  both arms, published once at start (what robot_state_publisher offers);
* ``/tf_static`` (tf2_msgs/TFMessage, transient-local, depth 1): world → bases, forearms →
  endpoints, once;
* ``/tf`` (tf2_msgs/TFMessage): shoulder and elbow of both arms (true angles, not the noisy
  measurements), every ``visualization.rate`` Hz of sim time;
* ``/ulpes/visualization/markers`` (visualization_msgs/MarkerArray), same rate: the straps as
  cuffs coloured by |τ_s| (green 0 → red at the joint's torque limit μ_τ), the patient's endpoint
  trail, the desired endpoint P_d (from the step's AssistReference) and a status text.

The plant calls :meth:`PlantVisualization.after_step` once per step *after* it has published
the new state (the controllers are already working on it); all but one step in
``1 / (rate·Δ)`` return after one integer test. /tf and the markers are published as CDR bytes
(``cdr_messages.TFMessageEncoder``, ``markers.encode_marker_array``).
/tf and the markers are transient-local (depth 100) so a recorder that matches a little late
still gets the first ones; a volatile subscriber (the ROS default) matches them as well.
"""
from __future__ import annotations

from geometry_msgs.msg import TransformStamped
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from ulpes_common import cdr_messages, topics
from ulpes_common.paramspec import ParamSpec

from . import visual

#: The plant node's visualisation parameters (declared with its NODE_PARAMS).
VISUALIZATION_PARAMS = (
    ParamSpec("visualization.rate", 50.0, "sim-time rate of /tf and the markers (0: no "
              "/robot_description, /tf or markers at all)", "Hz", low=0.0, high=1000.0),
    ParamSpec("visualization.trail_duration", 2.0, "sim time of the patient endpoint trail "
              "marker (0: no trail)", "s", low=0.0, high=60.0),
)


def _publisher(node, msg_type, topic: str):
    # QoS from the graph's topic table (ulpes_common.topics.PUBLISHED).
    return topics.create_table_publisher(node, msg_type, topic)


def _fill_transform(msg: TransformStamped, t: visual.Transform) -> None:
    msg.header.frame_id, msg.child_frame_id = t.parent, t.child
    tr, q = msg.transform.translation, msg.transform.rotation
    tr.x, tr.y, tr.z = t.translation
    q.x, q.y, q.z, q.w = t.rotation


class PlantVisualization:
    """Publishers and per-update message filling for one plant node (``node.plant``)."""

    def __init__(self, node, plant, params: dict):
        self._every = visual.decimation(params["visualization.rate"], plant.dt)
        self._plant = plant
        if self._every is None:
            return
        self._exo_l = plant.exo_arm.lengths
        self._pat_l = plant.patient_arm.lengths
        self._limits = plant.config.torque_limit
        self._dt_ns = int(round(plant.dt * 1e9))
        n_trail = int(round(params["visualization.trail_duration"] / (self._every * plant.dt)))
        self._trail = visual.Trail(n_trail) if n_trail >= 2 else None

        latched = _publisher(node, String, topics.ROBOT_DESCRIPTION)
        latched.publish(String(data=visual.robot_description(self._exo_l, self._pat_l)))
        static = _publisher(node, TFMessage, topics.TF_STATIC)
        msgs = []
        for t in visual.static_transforms(self._exo_l, self._pat_l):
            m = TransformStamped()
            _fill_transform(m, t)
            msgs.append(m)
        static.publish(TFMessage(transforms=msgs))
        self._keep = (latched, static)  # a transient-local publisher must live to serve
        self._pub_tf = _publisher(node, TFMessage, topics.TF)
        self._pub_markers = _publisher(node, MarkerArray, topics.VISUALIZATION_MARKERS)

        # /tf as exact CDR bytes (rclpy's conversion of the 4 transforms cost more than the rest
        # of a visual frame's /tf); the frames are fixed, the angles change.
        frames = (visual.arm_transforms("exo", (0.0, 0.0), self._exo_l[0])
                  + visual.arm_transforms("patient", (0.0, 0.0), self._pat_l[0]))
        self._tf_encoder = cdr_messages.TFMessageEncoder([(t.parent, t.child) for t in frames])
        V = visual
        self._cuffs = [V.MarkerSpec("straps", i, V.CYLINDER, (0.075, 0.075, 0.03)) for i in (0, 1)]
        self._links = V.MarkerSpec("straps", 2, V.LINE_LIST, (0.006, 0.0, 0.0))
        self._desired = V.MarkerSpec("desired_endpoint", 0, V.SPHERE, (0.03, 0.03, 0.03),
                                     (0.1, 0.75, 0.2, 0.9))
        self._text = V.MarkerSpec("status", 0, V.TEXT_VIEW_FACING, (0.0, 0.0, 0.035))
        self._text.position = (-0.1, 0.45, 0.0)
        self._markers = self._cuffs + [self._links, self._desired, self._text]
        if self._trail is not None:
            self._trail_marker = V.MarkerSpec("trail", 0, V.LINE_STRIP, (0.005, 0.0, 0.0),
                                              visual.PATIENT_RGBA[:3] + (0.8,))
            self._markers.append(self._trail_marker)

    @property
    def enabled(self) -> bool:
        return self._every is not None

    def after_step(self, step: int, record, reference) -> None:
        """The state of ``step`` has been published: every ``1/(rate·Δ)`` steps publish its link
        frames and markers (``record`` = the StepRecord of the step before, whose strap torque
        acted over [t_{k−1}, t_k]; ``reference`` = the AssistReference applied then, or None)."""
        if self._every is None or step % self._every:
            return
        m = self._plant.measure()
        stamp_ns = step * self._dt_ns
        qe, qp = m.true_exo_position, m.true_patient_position
        moving = (visual.arm_transforms("exo", qe, self._exo_l[0])
                  + visual.arm_transforms("patient", qp, self._pat_l[0]))
        self._pub_tf.publish(self._tf_encoder.encode(
            stamp_ns, [(t.translation, t.rotation) for t in moving]))
        self._publish_markers(stamp_ns, qe, qp, record, reference)

    def _publish_markers(self, stamp_ns, qe, qp, record, reference) -> None:
        exo_cuffs = visual.strap_points(qe, self._exo_l)
        pat_cuffs = visual.strap_points(qp, self._pat_l)
        tau = record.assist_torque if record is not None else (0.0, 0.0)
        angles = (qp[0], qp[0] + qp[1])
        link_points, link_colours = [], []
        for i, cuff in enumerate(self._cuffs):
            rgba = visual.torque_colour(tau[i], self._limits[i])
            (ex, ey), (px, py) = exo_cuffs[i], pat_cuffs[i]
            cuff.color = rgba
            cuff.position = (0.5 * (ex + px), 0.5 * (ey + py), 0.0)
            cuff.orientation = visual.along_link_quaternion(angles[i])
            link_points += [(ex, ey, 0.0), (px, py, 0.0)]
            link_colours += [rgba, rgba]
        self._links.points, self._links.colors = link_points, link_colours
        if reference is not None:
            d = reference.endpoint_desired
            self._desired.position = (d.x, d.y, 0.0)
            k_d = f"   k_d = {reference.cycle_duration:.2f} s   cycle {reference.cycle}"
        else:
            k_d = ""
        km = f"   k_m = {record.movement_capability:.2f}" if record is not None else ""
        self._text.text = f"t = {stamp_ns * 1e-9:.2f} s{k_d}{km}"
        if self._trail is not None:
            x, y = visual.link_points(qp, self._pat_l)[2]
            self._trail.add(x, y)
            self._trail_marker.points = [(px, py, 0.0) for px, py in self._trail.points]
        # Wire bytes: rclpy's conversion of this MarkerArray costs ~130 µs, these ~20 µs.
        self._pub_markers.publish(visual.encode_marker_array(self._markers, stamp_ns))
