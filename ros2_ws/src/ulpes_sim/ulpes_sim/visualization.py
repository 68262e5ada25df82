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
``1 / (rate·Δ)`` return after one integer test. /tf and the markers are published as CDR
bytes, built by :class:`ulpes_sim.visual.VisualFrames` (``cdr_messages.TFMessageEncoder``,
``markers.encode_marker_array``), which the direct engine records too.
/tf and the markers are transient-local (depth 100) so a recorder that matches a little late
still gets the first ones; a volatile subscriber (the ROS default) matches them as well.
"""
from __future__ import annotations

from geometry_msgs.msg import TransformStamped
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import MarkerArray

from ulpes_common import topics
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
    """Publishers of one plant node's display topics; the bytes are
    :class:`ulpes_sim.visual.VisualFrames`'s (``node.plant``)."""

    def __init__(self, node, plant, params: dict):
        self._frames = visual.VisualFrames(plant, params["visualization.rate"],
                                           params["visualization.trail_duration"])
        self._every = self._frames.every
        if self._every is None:
            return
        latched = _publisher(node, String, topics.ROBOT_DESCRIPTION)
        latched.publish(String(data=self._frames.description()))
        static = _publisher(node, TFMessage, topics.TF_STATIC)
        msgs = []
        for t in self._frames.static_frames():
            m = TransformStamped()
            _fill_transform(m, t)
            msgs.append(m)
        static.publish(TFMessage(transforms=msgs))
        self._keep = (latched, static)  # a transient-local publisher must live to serve
        self._pub_tf = _publisher(node, TFMessage, topics.TF)
        self._pub_markers = _publisher(node, MarkerArray, topics.VISUALIZATION_MARKERS)

    @property
    def enabled(self) -> bool:
        return self._every is not None

    def after_step(self, step: int, record, reference) -> None:
        """The state of ``step`` has been published: every ``1/(rate·Δ)`` steps publish its link
        frames and markers (``record`` = the StepRecord of the step before, whose strap torque
        acted over [t_{k−1}, t_k]; ``reference`` = the AssistReference applied then, or None)."""
        if self._every is None or step % self._every:  # most steps: one integer test
            return
        tf, markers = self._frames.frame(step, record, reference)
        self._pub_tf.publish(tf)
        self._pub_markers.publish(markers)
