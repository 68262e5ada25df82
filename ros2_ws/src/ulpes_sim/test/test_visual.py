"""Display geometry (ulpes_sim.visual): the URDF, the frames from joint angles, markers' bytes."""
import math
import xml.etree.ElementTree as ET

import pytest

from ulpes_common.kinematics import fk_xy
from ulpes_sim import visual

EXO_L, PAT_L = (0.31, 0.27), (0.30, 0.28)
POSES = [(0.0, 0.0), (0.3, 1.1), (-1.2, 2.6), (2.0, -0.7), (0.5, math.pi), (-3.0, -2.9)]


def test_urdf_has_both_arms_with_the_joint_state_names():
    root = ET.fromstring(visual.robot_description(EXO_L, PAT_L))
    links = {e.get("name") for e in root.findall("link")}
    assert links == {"world"} | {f"{a}_{p}" for a in visual.ARMS
                                 for p in ("base", "upper_arm", "forearm", "endpoint")}
    joints = {e.get("name"): e for e in root.findall("joint")}
    assert set(joints) == {f"{a}_{j}" for a in visual.ARMS
                           for j in ("base_joint", "shoulder", "elbow", "endpoint_joint")}
    for arm, (l1, l2) in (("exo", EXO_L), ("patient", PAT_L)):
        sh, el = joints[f"{arm}_shoulder"], joints[f"{arm}_elbow"]
        assert sh.get("type") == el.get("type") == "continuous"
        assert sh.find("axis").get("xyz") == el.find("axis").get("xyz") == "0 0 1"
        assert (sh.find("parent").get("link"), sh.find("child").get("link")) == (
            f"{arm}_base", f"{arm}_upper_arm")
        assert (el.find("parent").get("link"), el.find("child").get("link")) == (
            f"{arm}_upper_arm", f"{arm}_forearm")
        assert float(el.find("origin").get("xyz").split()[0]) == l1
        end = joints[f"{arm}_endpoint_joint"]
        assert end.get("type") == "fixed" and float(end.find("origin").get("xyz").split()[0]) == l2
        assert joints[f"{arm}_base_joint"].find("parent").get("link") == "world"
    # Primitives only, and each arm in its own colour.
    geometries = {g.tag for v in root.iter("visual") for g in v.find("geometry")}
    assert geometries == {"cylinder", "sphere"}
    colours = {link.get("name").split("_")[0]: {c.get("rgba") for c in link.iter("color")}
               for link in root.findall("link") if link.get("name") != "world"}
    assert len(colours["exo"]) == len(colours["patient"]) == 1
    assert colours["exo"] != colours["patient"]
    # Cylinder lengths are the link lengths.
    cyl = {link.get("name"): float(link.find(".//cylinder").get("length"))
           for link in root.findall("link") if link.find(".//cylinder") is not None}
    assert cyl == {"exo_upper_arm": EXO_L[0], "exo_forearm": EXO_L[1],
                   "patient_upper_arm": PAT_L[0], "patient_forearm": PAT_L[1]}


@pytest.mark.parametrize("theta", POSES)
def test_composed_frames_give_the_forward_kinematics(theta):
    tfs = (visual.static_transforms(EXO_L, PAT_L)
           + list(visual.arm_transforms("exo", theta, EXO_L[0]))
           + list(visual.arm_transforms("patient", theta, PAT_L[0])))
    for arm, (l1, l2) in (("exo", EXO_L), ("patient", PAT_L)):
        (x, y, z), q = visual.compose(tfs, f"{arm}_endpoint")
        ex, ey = fk_xy(theta[0], theta[1], l1, l2)
        assert (x, y, z) == pytest.approx((ex, ey, 0.0), abs=1e-14)
        # orientation: yaw θ1 + θ2
        yaw = 2 * math.atan2(q[2], q[3])
        assert math.cos(yaw) == pytest.approx(math.cos(sum(theta)), abs=1e-12)
        assert math.sin(yaw) == pytest.approx(math.sin(sum(theta)), abs=1e-12)
        (ex2, ey2, _), _ = visual.compose(tfs, f"{arm}_forearm")
        assert (ex2, ey2) == pytest.approx((l1 * math.cos(theta[0]), l1 * math.sin(theta[0])),
                                           abs=1e-14)
        assert visual.link_points(theta, (l1, l2))[2] == pytest.approx((ex, ey), abs=1e-14)


def test_compose_names_a_missing_frame():
    with pytest.raises(KeyError):
        visual.compose(visual.static_transforms(EXO_L, PAT_L), "patient_endpoint")


def test_strap_points_are_at_the_link_middles():
    (ux, uy), (fx, fy) = visual.strap_points((math.pi / 2, -math.pi / 2), (0.3, 0.28))
    assert (ux, uy) == pytest.approx((0.0, 0.15), abs=1e-15)
    assert (fx, fy) == pytest.approx((0.14, 0.3), abs=1e-15)


def test_along_link_quaternion_points_the_cylinder_axis_along_the_link():
    for angle in (0.0, 0.7, -2.5):
        q = visual.along_link_quaternion(angle)
        z_axis = visual._rotate(q, (0.0, 0.0, 1.0))
        assert z_axis == pytest.approx((math.cos(angle), math.sin(angle), 0.0), abs=1e-12)


def test_torque_colour_runs_green_to_red_and_saturates():
    assert visual.torque_colour(0.0, 10.0)[:2] == (0.0, 0.8)
    assert visual.torque_colour(-5.0, 10.0)[:2] == (1.0, 0.8)
    assert visual.torque_colour(10.0, 10.0)[:2] == (1.0, 0.0)
    assert visual.torque_colour(1e3, 10.0) == visual.torque_colour(10.0, 10.0)


def test_trail_keeps_the_latest_points_in_order():
    trail = visual.Trail(3)
    for i in range(5):
        trail.add(i, -i)
    assert trail.points == [(2.0, -2.0), (3.0, -3.0), (4.0, -4.0)]
    with pytest.raises(ValueError):
        visual.Trail(0)


def test_decimation():
    assert visual.decimation(50.0, 0.001) == 20
    assert visual.decimation(0.0, 0.001) is None
    assert visual.decimation(5000.0, 0.001) == 1


def test_marker_array_bytes_decode_with_rclpy():
    serialization = pytest.importorskip("rclpy.serialization")
    from visualization_msgs.msg import MarkerArray

    strip = visual.MarkerSpec("trail", 0, visual.LINE_STRIP, (0.005, 0.0, 0.0), (1, 0.5, 0.25, 0.8))
    strip.points = [(0.1 * i, -0.2 * i, 0.0) for i in range(7)]
    lines = visual.MarkerSpec("straps", 2, visual.LINE_LIST, (0.006, 0, 0))
    lines.points = [(1.0, 2.0, 3.0), (4.0, 5.0, 6.0)]
    lines.colors = [(0.0, 0.8, 0.1, 1.0), (1.0, 0.0, 0.1, 1.0)]
    text = visual.MarkerSpec("status", 0, visual.TEXT_VIEW_FACING, (0, 0, 0.035))
    text.text, text.position = "t = 1.23 s  k_d = 6.00 s", (-0.1, 0.45, 0.0)
    cyl = visual.MarkerSpec("straps", 1, visual.CYLINDER, (0.075, 0.075, 0.03))
    cyl.orientation = visual.along_link_quaternion(0.3)
    data = visual.encode_marker_array([strip, lines, text, cyl], 12_345_678_901)
    msg = serialization.deserialize_message(data, MarkerArray)
    assert len(msg.markers) == 4
    m0, m1, m2, m3 = msg.markers
    assert (m0.header.stamp.sec, m0.header.stamp.nanosec, m0.header.frame_id) == (12, 345_678_901,
                                                                                 "world")
    assert (m0.ns, m0.id, m0.type, m0.action) == ("trail", 0, 4, 0)
    assert [(p.x, p.y, p.z) for p in m0.points] == strip.points
    assert m0.color.a == pytest.approx(0.8) and m0.scale.x == 0.005
    assert [(c.r, c.g) for c in m1.colors] == [pytest.approx((0.0, 0.8)), pytest.approx((1.0, 0.0))]
    assert m2.text == text.text and m2.pose.position.y == 0.45
    q = m3.pose.orientation
    assert (q.x, q.y, q.z, q.w) == pytest.approx(cyl.orientation)
    assert m3.lifetime.sec == 0 and not m3.frame_locked and m3.mesh_file.filename == ""
    # rclpy writes the same number of bytes (its padding bytes may be uninitialised garbage).
    again = serialization.serialize_message(msg)
    assert len(data) <= len(again) <= len(data) + 8
    assert serialization.deserialize_message(again, MarkerArray) == msg


def test_visualization_parameters_are_the_plant_nodes():
    pytest.importorskip("tf2_msgs.msg")
    from ulpes_sim.plant_node import NODE_PARAMS
    from ulpes_sim.visualization import VISUALIZATION_PARAMS

    assert all(s in NODE_PARAMS for s in VISUALIZATION_PARAMS)
    assert all(s.name.startswith("visualization.") for s in VISUALIZATION_PARAMS)


def _marker_array_field_by_field(markers, stamp_ns):
    """The reference: every field through CdrWriter, in the order of visualization_msgs/Marker."""
    from ulpes_common.cdr import CdrWriter

    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    w = CdrWriter()
    w.u32(len(markers))
    for m in markers:
        w.time(sec, nsec)
        w.string(m.frame_id)
        w.string(m.ns)
        w.i32(m.id)
        w.i32(m.type)
        w.i32(0)
        w.f64s(*m.position, *m.orientation, *m.scale)
        w.f32s(*m.color)
        w.time(0, 0)
        w.boolean(False)
        w.u32(len(m.points))
        if m.points:
            w.f64_records([c for p in m.points for c in p])
        w.u32(len(m.colors))
        if m.colors:
            w.f32s(*[c for rgba in m.colors for c in rgba])
        w.string("")
        w.time(0, 0)
        w.string("")
        w.string("")
        w.octets(b"")
        w.u32(0)
        w.string(m.text)
        w.string("")
        w.string("")
        w.octets(b"")
        w.boolean(False)
    return w.bytes()


def test_marker_array_bytes_equal_a_field_by_field_writer_for_any_strings_and_lengths():
    import random

    rng = random.Random(7)
    names = ["", "a", "ab", "abc", "world", "straps", "desired_endpoint", "x" * 70]
    for _ in range(300):
        markers = []
        for i in range(rng.randrange(0, 5)):
            m = visual.MarkerSpec(rng.choice(names), i, rng.choice((2, 3, 4, 5, 9)),
                                  (rng.random(), 0.0, rng.random()),
                                  (rng.random(), 0.5, 0.25, 1.0), frame_id=rng.choice(names))
            m.position = (rng.random(), -rng.random(), 0.0)
            m.points = [(rng.random(), rng.random(), 0.0) for _ in range(rng.randrange(0, 4))]
            m.colors = [(1.0, 0.0, rng.random(), 1.0) for _ in range(rng.randrange(0, 3))]
            m.text = rng.choice(names)
            markers.append(m)
        stamp = rng.randrange(0, 2**31 * 10**9)
        assert (visual.encode_marker_array(markers, stamp)
                == _marker_array_field_by_field(markers, stamp))
