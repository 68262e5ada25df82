"""Seeing the run: robot description, frames and markers in a recorded bag (read with rosbags,
not our code), the animation made from the bag alone, and the live Foxglove server."""
import math
import xml.etree.ElementTree as ET

import pytest

from conftest import REPO
from test_run_sim import _read_with_rosbags, _register_schema_types

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def two_second_run(ulpes_run):
    run = ulpes_run(scenario="case1", law="uptac", duration=2.0, timeout=240)
    assert run.exit_code == 0, run.output
    return run.folder / "bag", _read_with_rosbags(run.folder / "bag")


def _compose(transforms: dict, frame: str):
    """Pose of ``frame`` in world from {child: (parent, (tx, ty, tz), (qx, qy, qz, qw))},
    as 2-D rigid transforms (every rotation here is about z; checked)."""
    x = y = yaw = 0.0
    chain = []
    while frame != "world":
        parent, t, q = transforms[frame]
        assert abs(q[0]) < 1e-15 and abs(q[1]) < 1e-15 and abs(t[2]) < 1e-15
        chain.append((t, 2.0 * math.atan2(q[2], q[3])))
        frame = parent
    for (tx, ty, _), angle in reversed(chain):
        x += math.cos(yaw) * tx - math.sin(yaw) * ty
        y += math.sin(yaw) * tx + math.cos(yaw) * ty
        yaw += angle
    return x, y


def _transforms(msg) -> dict:
    return {t.child_frame_id: (t.header.frame_id,
                               (t.transform.translation.x, t.transform.translation.y,
                                t.transform.translation.z),
                               (t.transform.rotation.x, t.transform.rotation.y,
                                t.transform.rotation.z, t.transform.rotation.w))
            for t in msg.transforms}


def test_description_and_frames_decode_with_rosbags(two_second_run):
    _, msgs = two_second_run
    assert len(msgs["/robot_description"]) == 1
    root = ET.fromstring(msgs["/robot_description"][0][1].data)
    joints = {j.get("name"): j.get("type") for j in root.findall("joint")}
    for arm in ("exo", "patient"):
        assert joints[f"{arm}_shoulder"] == joints[f"{arm}_elbow"] == "continuous"
    assert {link.get("name") for link in root.findall("link")} >= {
        "world", "exo_upper_arm", "exo_forearm", "patient_upper_arm", "patient_forearm"}
    static = _transforms(msgs["/tf_static"][0][1])
    assert static["exo_base"][0] == static["patient_base"][0] == "world"
    assert static["patient_endpoint"][0] == "patient_forearm"
    # 50 Hz of sim time over 2 s: every 20th step from step 20 to the last state published
    tf = msgs["/tf"]
    stamps = [m.transforms[0].header.stamp.sec * 10**9 + m.transforms[0].header.stamp.nanosec
              for _, m in tf]
    assert stamps == [20_000_000 * k for k in range(1, len(stamps) + 1)]
    assert len(tf) == 99
    assert {t.child_frame_id for t in tf[0][1].transforms} == {
        "exo_upper_arm", "exo_forearm", "patient_upper_arm", "patient_forearm"}
    markers = msgs["/ulpes/visualization/markers"]
    assert len(markers) == len(tf)
    namespaces = {m.ns for m in markers[-1][1].markers}
    assert namespaces == {"straps", "trail", "desired_endpoint", "status"}
    path = msgs["/ulpes/visualization/path"][0][1].markers[0]
    xs = [p.x for p in path.points]
    assert path.ns == "desired_path" and min(xs) == pytest.approx(0.20) and max(xs) == \
        pytest.approx(0.50)


def test_forward_kinematics_of_the_recorded_frames_is_the_plant_endpoint(two_second_run):
    _, msgs = two_second_run
    static = _transforms(msgs["/tf_static"][0][1])
    endpoint = {}
    for _, m in msgs["/ulpes/plant/interaction"]:
        endpoint[m.header.stamp.sec * 10**9 + m.header.stamp.nanosec] = (m.endpoint.x,
                                                                          m.endpoint.y)
    checked = 0
    for _, m in msgs["/tf"]:
        stamp = m.transforms[0].header.stamp.sec * 10**9 + m.transforms[0].header.stamp.nanosec
        if stamp not in endpoint:  # the final state has no Interaction (the run ended there)
            continue
        x, y = _compose({**static, **_transforms(m)}, "patient_endpoint")
        ex, ey = endpoint[stamp]
        assert abs(x - ex) < 1e-9 and abs(y - ey) < 1e-9, (stamp, x - ex, y - ey)
        checked += 1
    assert checked >= 98


def test_animate_writes_a_gif_with_one_frame_per_25th_of_a_second(two_second_run, tmp_path):
    import shutil
    import subprocess
    import sys

    from PIL import Image

    bag, _ = two_second_run
    inspect = [sys.executable, str(REPO / "scripts" / "inspect_bag.py"), "animate", str(bag)]
    gif = tmp_path / "run.gif"
    r = subprocess.run(inspect + ["--out", str(gif)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "51/51 frames" in r.stderr  # the progress bar
    with Image.open(gif) as im:
        assert im.n_frames == 51  # 0, 0.04, ..., 2.00 s
        assert im.info["duration"] == 40  # ms per frame: 25 fps
    part = tmp_path / "part.gif"
    r = subprocess.run(inspect + ["--out", str(part), "--speed", "2", "--from", "0.5", "--to",
                                  "1.5", "--quiet"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    with Image.open(part) as im:
        assert im.n_frames == 13  # every 0.08 s sim from 0.5 to 1.46 s
    if shutil.which("ffmpeg") is None:
        r = subprocess.run(inspect + ["--out", str(tmp_path / "run.mp4")], capture_output=True,
                           text=True, timeout=60)
        assert r.returncode != 0 and "ffmpeg" in r.stderr and not (tmp_path / "run.mp4").exists()


@pytest.mark.parametrize("recorded", [True, False], ids=["from-the-recorder", "live-node"])
def test_live_view_serves_the_graph_over_foxglove_websocket(ulpes_run, recorded):
    """run_sim --live: a headless client gets the server info, every channel with its ros2msg
    schema, and data frames that rosbags decodes (from the advertised schemas alone). Recorded
    runs serve it from the recorder, --no-record runs from the live node."""
    import asyncio
    import json
    import socket
    import struct

    import websockets
    from rosbags.typesys import Stores, get_typestore

    with socket.socket() as s:  # a free port
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    # A run longer than the client needs, stopped once it has its frames (a short run could end
    # first on a loaded machine).
    running = ulpes_run.start(scenario="case1", law="uptac", duration=120.0, record=recorded,
                              args=["--live", str(port)])
    wanted = ("/ulpes/plant/interaction", "/tf", "/robot_description", "/ulpes/inner/state")

    async def client():
        deadline = asyncio.get_running_loop().time() + 60
        while True:
            try:
                ws = await websockets.connect(f"ws://127.0.0.1:{port}",
                                              subprotocols=["foxglove.sdk.v1"], max_size=None)
                break
            except OSError:
                if asyncio.get_running_loop().time() > deadline:
                    raise
                await asyncio.sleep(0.2)
        async with ws:
            info = json.loads(await ws.recv())
            channels = {}
            while len(channels) < len(wanted) or not set(wanted) <= set(channels):
                msg = json.loads(await asyncio.wait_for(ws.recv(), 30))
                if msg["op"] == "advertise":
                    channels.update({c["topic"]: c for c in msg["channels"]})
            subs = {i: channels[t] for i, t in enumerate(wanted)}
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": i, "channelId": c["id"]} for i, c in subs.items()]}))
            frames: dict[str, list] = {}
            loop = asyncio.get_running_loop()
            end = loop.time() + 30
            while loop.time() < end and not all(len(frames.get(t, [])) >= 3 for t in wanted[:2]) \
                    or "/robot_description" not in frames:
                data = await asyncio.wait_for(ws.recv(), 30)
                if isinstance(data, bytes) and data[0] == 1:
                    sub_id, log_time = struct.unpack_from("<IQ", data, 1)
                    frames.setdefault(subs[sub_id]["topic"], []).append((log_time, data[13:]))
            return info, channels, frames

    with running:
        info, channels, frames = asyncio.run(asyncio.wait_for(client(), 120))
        running.interrupt()
        run = running.result(timeout=120)
    assert info["op"] == "serverInfo"
    for topic in wanted:
        c = channels[topic]
        assert c["encoding"] == "cdr" and c["schemaEncoding"] == "ros2msg"
    assert channels["/tf"]["schemaName"] == "tf2_msgs/msg/TFMessage"
    assert channels["/ulpes/plant/interaction"]["schemaName"] == "ulpes_msgs/msg/Interaction"
    assert "MSG: geometry_msgs/TransformStamped" in channels["/tf"]["schema"]
    store = get_typestore(Stores.ROS2_JAZZY)
    for topic in wanted:
        if channels[topic]["schemaName"].startswith("ulpes_msgs"):
            _register_schema_types(store, channels[topic]["schemaName"],
                                   channels[topic]["schema"])
    # data frames decode with the advertised schemas; log times are sim time (within the run)
    for log_time, payload in frames["/ulpes/plant/interaction"]:
        m = store.deserialize_cdr(payload, "ulpes_msgs/msg/Interaction")
        assert log_time == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec <= 120 * 10**9
        assert 0.1 < math.hypot(m.endpoint.x, m.endpoint.y) < 0.6
    stamps = [t for t, _ in frames["/ulpes/plant/interaction"]]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    tf = store.deserialize_cdr(frames["/tf"][-1][1], "tf2_msgs/msg/TFMessage")
    assert {t.child_frame_id for t in tf.transforms} >= {"patient_upper_arm", "patient_forearm"}
    # published before we subscribed: replayed for the late client
    urdf = store.deserialize_cdr(frames["/robot_description"][0][1], "std_msgs/msg/String").data
    assert ET.fromstring(urdf).get("name") == "ulpes"
    assert run.exit_code == 130 and run.status == "interrupted", run.output
    logs = {p.name for p in (run.folder / "logs").iterdir()}
    assert ("live.log" in logs) != recorded
    if recorded:  # the live view did not disturb the recording
        msgs = _read_with_rosbags(run.folder / "bag")
        n = len(msgs["/ulpes/exo/joint_states"])
        assert n > 0 and abs(len(msgs["/ulpes/plant/interaction"]) - n) <= 1


def test_visualization_rate_zero_creates_no_visual_publisher():
    """visualization.rate = 0: no /robot_description, /tf or markers at all (and the hook is a
    no-op); the default creates them, transient-local so a late recorder gets the first ones."""
    import rclpy
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy

    from ulpes_sim.plant_model import Plant
    from ulpes_sim.visualization import VISUALIZATION_PARAMS, PlantVisualization

    defaults = {s.name: s.default for s in VISUALIZATION_PARAMS}
    rclpy.init()
    try:
        node = Node("vis_rate_test")
        with Plant() as plant:
            off = PlantVisualization(node, plant, {**defaults, "visualization.rate": 0.0})
            assert not off.enabled
            off.after_step(20, None, None)
            for topic in ("/tf", "/tf_static", "/robot_description",
                          "/ulpes/visualization/markers"):
                assert node.get_publishers_info_by_topic(topic) == [], topic
            on = PlantVisualization(node, plant, defaults)
            assert on.enabled
            infos = node.get_publishers_info_by_topic("/tf")
            assert len(infos) == 1
            assert infos[0].qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
            assert len(node.get_publishers_info_by_topic("/robot_description")) == 1
        node.destroy_node()
    finally:
        rclpy.shutdown()
