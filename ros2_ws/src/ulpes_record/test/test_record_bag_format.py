"""Bag format (no ROS graph): what BagWriter / BagSink write is what independent readers
(rosbags, mcap_ros2) decode, field by field; crash-truncated files stay readable."""
from __future__ import annotations

import os
import shutil
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap.records import Message
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from record_synth import Messages, stamp
from ulpes_record.bag_reader import Bag, repair
from ulpes_record.bag_sink import BagSink, first_field_type, leading_time_ns, stamp_rule
from ulpes_record.bag_writer import (
    BagExistsError,
    BagWriter,
    interface_file,
    message_definition,
    qos_profile_dict,
    write_messages,
)
from ulpes_record.cdr_columns import compile_flat_decoder

INTERACTION = "ulpes_msgs/msg/Interaction"
JOINT_STATE = "sensor_msgs/msg/JointState"
STATE = "ulpes_msgs/msg/InnerLoopState"
DIAG = "diagnostic_msgs/msg/DiagnosticArray"
STRING = "std_msgs/msg/String"
CLOCK = "rosgraph_msgs/msg/Clock"
SEP = "=" * 80


@pytest.fixture(scope="module")
def msgs():
    return Messages(INTERACTION, JOINT_STATE, STATE, DIAG, STRING, CLOCK)


def _interaction_values(k: int) -> dict:
    return {"header": {"stamp": stamp(k * 1e-3), "frame_id": f"f{k % 3}"},
            "assist_torque": [0.5 * k, -0.25 * k], "muscle_torque": [1.0 + k, 2.0],
            "tremor_torque": [0.0, -k * 1e-3],
            "endpoint": {"x": 0.3 + k * 1e-4, "y": -0.1, "z": 0.0},
            "motor_torque": [3.0, -4.0 * k], "movement_capability": 1.0 / (k + 1),
            "command_accepted": k % 2 == 0}


def _joint_values(k: int) -> dict:
    n = 1 + k % 3  # varying sequence lengths
    return {"header": {"stamp": stamp(k * 1e-3), "frame_id": ""},
            "name": [f"j{i}" for i in range(n)], "position": [k + 0.1 * i for i in range(n)],
            "velocity": [-1.0 * i for i in range(n)], "effort": []}


def _diag_values(k: int) -> dict:
    return {"header": {"stamp": stamp(k * 1e-3)},
            "status": [{"level": b"\x01"[0], "name": "ulpes_sim: plant", "message": "m",
                        "hardware_id": "hw",
                        "values": [{"key": "steps", "value": str(k)}, {"key": "x", "value": "y"}]}]}


def _expected_interaction_definition() -> str:
    """rosbag2's rule written out by hand for Interaction: deps sorted, depth first, once."""
    read = lambda t: interface_file(t).read_text()  # noqa: E731
    return (read(INTERACTION)
            + "\n" + SEP + "\nMSG: geometry_msgs/Point\n" + read("geometry_msgs/msg/Point")
            + "\n" + SEP + "\nMSG: std_msgs/Header\n" + read("std_msgs/msg/Header")
            + "\n" + SEP + "\nMSG: builtin_interfaces/Time\n" + read("builtin_interfaces/msg/Time"))


def test_schema_is_the_full_concatenated_definition():
    assert message_definition(INTERACTION) == _expected_interaction_definition()
    # Each nested type exactly once, even when used by several fields (Header -> Time).
    diag = message_definition(DIAG)
    assert diag.count("MSG: ") == 4
    assert sorted(line for line in diag.splitlines() if line.startswith("MSG: ")) == [
        "MSG: builtin_interfaces/Time", "MSG: diagnostic_msgs/DiagnosticStatus",
        "MSG: diagnostic_msgs/KeyValue", "MSG: std_msgs/Header"]


@pytest.fixture(scope="module")
def written_bag(tmp_path_factory, msgs):
    """A bag of 400 steps on three types plus a type with a nested sequence, small chunks."""
    folder = tmp_path_factory.mktemp("fmt") / "roundtrip"
    values = {"/inter": [], "/joints": [], "/diag": []}
    rows = []
    for k in range(400):
        v = _interaction_values(k)
        values["/inter"].append(v)
        rows.append(("/inter", INTERACTION, k * 1_000_000, msgs.cdr(INTERACTION, **v)))
        j = _joint_values(k)
        values["/joints"].append(j)
        rows.append(("/joints", JOINT_STATE, k * 1_000_000, msgs.cdr(JOINT_STATE, **j)))
        if k % 50 == 0:
            d = _diag_values(k)
            values["/diag"].append(d)
            rows.append(("/diag", DIAG, k * 1_000_000, msgs.cdr(DIAG, **d)))
    qos = {"/inter": [qos_profile_dict(depth=1000, durability="transient_local")]}
    write_messages(folder, rows, qos=qos, chunk_size=8192,
                   run_metadata={"ulpes_sim.run": {"scenario_name": "fmt", "law": "ipd"}},
                   attachments=[("scenario.yaml", b"inner_loop:\n  ros__parameters: {}\n",
                                 "application/yaml")])
    return folder, rows, values


def test_metadata_yaml_is_rosbag2_version_9(written_bag):
    folder, rows, _ = written_bag
    info = yaml.safe_load((folder / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["roundtrip_0.mcap"]
    assert (folder / "roundtrip_0.mcap").is_file()
    assert info["message_count"] == len(rows)
    assert info["starting_time"]["nanoseconds_since_epoch"] == 0
    assert info["duration"]["nanoseconds"] == 399_000_000
    counts = {t["topic_metadata"]["name"]: t["message_count"]
              for t in info["topics_with_message_count"]}
    assert counts == {"/inter": 400, "/joints": 400, "/diag": 8}
    inter = next(t["topic_metadata"] for t in info["topics_with_message_count"]
                 if t["topic_metadata"]["name"] == "/inter")
    assert inter["type"] == INTERACTION and inter["serialization_format"] == "cdr"
    assert inter["offered_qos_profiles"][0]["durability"] == "transient_local"
    assert inter["type_description_hash"].startswith("RIHS01_")


def test_rosbags_reads_every_field(written_bag):
    folder, rows, values = written_bag
    store = get_typestore(Stores.EMPTY)
    seen = {"/inter": [], "/joints": [], "/diag": []}
    with RosbagsReader(folder) as reader:
        for conn in reader.connections:
            assert conn.msgdef.data == message_definition(conn.msgtype)  # from the bag itself
            store.register(get_types_from_msg(conn.msgdef.data, conn.msgtype))
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
        assert qos["/inter"][0].depth == 1000
        for conn, t, raw in reader.messages():
            seen[conn.topic].append((t, store.deserialize_cdr(raw, conn.msgtype)))
    assert [len(v) for v in seen.values()] == [400, 400, 8]
    for k, (t, m) in enumerate(seen["/inter"]):
        v = values["/inter"][k]
        assert t == k * 1_000_000
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (v["header"]["stamp"]["sec"],
                                                                v["header"]["stamp"]["nanosec"])
        assert m.header.frame_id == v["header"]["frame_id"]
        for f in ("assist_torque", "muscle_torque", "tremor_torque", "motor_torque"):
            assert list(getattr(m, f)) == v[f]
        assert (m.endpoint.x, m.endpoint.y) == (v["endpoint"]["x"], v["endpoint"]["y"])
        assert m.movement_capability == v["movement_capability"]
        assert m.command_accepted == v["command_accepted"]
    for k, (_t, m) in enumerate(seen["/joints"]):
        assert list(m.name) == values["/joints"][k]["name"]
        assert list(m.position) == values["/joints"][k]["position"]
    assert [m.status[0].values[0].value for _t, m in seen["/diag"]] == [
        str(k) for k in range(0, 400, 50)]


def test_mcap_ros2_reads_every_field_and_file_layout(written_bag):
    folder, rows, values = written_bag
    with open(folder / "roundtrip_0.mcap", "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        assert header.profile == "ros2" and header.library.startswith("ulpes_record/")
        summary = reader.get_summary()
        assert len(summary.chunk_indexes) > 5 and all(c.compression == "zstd"
                                                      for c in summary.chunk_indexes)
        assert {s.name: s.encoding for s in summary.schemas.values()} == {
            INTERACTION: "ros2msg", JOINT_STATE: "ros2msg", DIAG: "ros2msg"}
        assert all(c.message_encoding == "cdr" and "offered_qos_profiles" in c.metadata
                   for c in summary.channels.values())
        decoded = [(c.topic, m) for _s, c, _r, m in reader.iter_decoded_messages(
            log_time_order=False)]
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        att = {a.name: a.data for a in reader.iter_attachments()}
    inter = [m for t, m in decoded if t == "/inter"]
    assert len(inter) == 400
    for k, m in enumerate(inter):
        v = values["/inter"][k]
        assert list(m.motor_torque) == v["motor_torque"]
        assert m.endpoint.x == v["endpoint"]["x"] and m.command_accepted == v["command_accepted"]
    assert meta["ulpes_sim.run"] == {"scenario_name": "fmt", "law": "ipd"}
    assert "serialized_metadata" in meta["rosbag2"]  # rosbag2's own record
    assert att["scenario.yaml"].startswith(b"inner_loop:")


def test_bag_reader_columns_match_the_published_values(written_bag):
    folder, _rows, values = written_bag
    bag = Bag(folder)
    assert not bag.truncated
    assert {n: t.count for n, t in bag.topics.items()} == {"/inter": 400, "/joints": 400,
                                                           "/diag": 8}
    assert bag.run_info == {"scenario_name": "fmt", "law": "ipd"}
    assert bag.scenario_parameters == {"inner_loop": {}}
    cols = bag.columns(["/inter", "/joints", "/diag", "/absent"])
    inter, joints, diag = cols["/inter"], cols["/joints"], cols["/diag"]
    assert cols["/absent"] == {}
    v = values["/inter"]
    np.testing.assert_array_equal(inter["header.stamp"], [k / 1000 for k in range(400)])
    np.testing.assert_array_equal(inter["log_time"], [k / 1000 for k in range(400)])
    np.testing.assert_array_equal(inter["motor_torque[1]"], [x["motor_torque"][1] for x in v])
    np.testing.assert_array_equal(inter["endpoint.x"], [x["endpoint"]["x"] for x in v])
    np.testing.assert_array_equal(inter["command_accepted"], [x["command_accepted"] for x in v])
    assert list(inter["header.frame_id"][:4]) == ["f0", "f1", "f2", "f0"]
    # Variable-length sequences: one column per index, NaN / '' where a message was shorter.
    assert joints["position[2]"][2] == 2.2 and np.isnan(joints["position[2]"][0])
    assert list(joints["name[1]"][:3]) == ["", "j1", "j1"]
    assert "effort[0]" not in joints
    # Sequence of messages: generic decoding path, same naming.
    assert list(diag["status[0].values[0].value"]) == [str(k) for k in range(0, 400, 50)]
    assert diag["status[0].level"][0] == 1


def test_flat_decoder_equals_mcap_ros2_on_every_field(msgs):
    from ulpes_record.bag_reader import flatten_message
    definition = message_definition(STATE)
    fast = compile_flat_decoder(STATE, definition)
    assert compile_flat_decoder(DIAG, message_definition(DIAG)) is None  # falls back
    from mcap.records import Schema
    slow = DecoderFactory().decoder_for(
        "cdr", Schema(id=1, name=STATE, encoding="ros2msg", data=definition.encode()))
    data = msgs.cdr(STATE, header={"stamp": stamp(2.25), "frame_id": "abc"}, law="blf_smc",
                    reference_position=[0.1, -0.2], tracking_error=[1e-3, -2e-3],
                    funnel_lower=[0.5, 0.25], shifting=0.75, funnel_violation=[True, False],
                    torque_saturated=[19.0, -9.5])
    assert dict(zip(fast.names, fast.decode(data), strict=True)) == flatten_message(slow(data))


def test_writer_refuses_an_existing_bag(tmp_path):
    write_messages(tmp_path / "b", [])
    with pytest.raises(BagExistsError):
        BagWriter(tmp_path / "b")


def _truncated_copy(src: Path, dst: Path, size: int) -> Path:
    """A copy of bag ``src`` whose .mcap ends after ``size`` bytes (what a SIGKILL leaves)."""
    dst.mkdir()
    shutil.copy(src / "metadata.yaml", dst / "metadata.yaml")
    data = (src / f"{src.name}_0.mcap").read_bytes()[:size]
    (dst / f"{src.name}_0.mcap").write_bytes(data)  # the name metadata.yaml lists
    return dst


def summary_start(folder: Path) -> int:
    """Offset of the summary section, from the footer (last 8 + 29 bytes of the file)."""
    data = (folder / f"{folder.name}_0.mcap").read_bytes()
    footer = data[-(8 + 29):-8]
    assert footer[0] == 0x02  # footer opcode
    return struct.unpack_from("<Q", footer, 9)[0]


def _messages_in_chunk(path: Path, chunk_index) -> int:
    with open(path, "rb") as f:
        f.seek(chunk_index.chunk_start_offset)
        chunk = next(StreamReader(f, skip_magic=True, emit_chunks=True).records)
    return sum(isinstance(r, Message) for r in breakup_chunk(chunk))


def test_truncated_file_yields_all_complete_chunks(written_bag, tmp_path):
    folder, rows, _ = written_bag
    path = folder / "roundtrip_0.mcap"
    with open(path, "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    last = chunks[-1]
    in_last = _messages_in_chunk(path, last)
    assert len(chunks) >= 5 and 0 < in_last < len(rows)
    cases = {"mid_last_chunk": (last.chunk_start_offset + last.chunk_length // 2,
                                len(rows) - in_last),
             "no_summary": (summary_start(folder), len(rows)),
             "no_footer": (path.stat().st_size - 20, len(rows))}
    for label, (cut, expected) in cases.items():
        bag = Bag(_truncated_copy(folder, tmp_path / label, cut))
        got = list(bag.raw_messages())
        assert bag.truncated, label
        assert got == [(t, ty, lt, d) for t, ty, lt, d in rows[:expected]], label
        assert bag.message_count == expected
        assert bag.run_info["law"] == "ipd"  # the metadata record is at the start
        assert bag.scenario_yaml.startswith("inner_loop:")
    assert not Bag(folder).truncated


def test_repair_makes_a_truncated_bag_complete_for_rosbags(written_bag, tmp_path):
    folder, rows, _ = written_bag
    cut = _truncated_copy(folder, tmp_path / "cut", summary_start(folder) - 10)
    fixed = repair(cut, tmp_path / "fixed")
    with RosbagsReader(fixed) as reader:
        assert reader.message_count == Bag(cut).message_count
        assert {c.topic for c in reader.connections} == {"/inter", "/joints", "/diag"}
    assert Bag(fixed).run_info["law"] == "ipd" and not Bag(fixed).truncated


def test_sink_log_times_are_sim_time_and_monotonic(tmp_path, msgs):
    bag = BagWriter(tmp_path / "sink", chunk_size=4096)
    sink = BagSink(bag, idle_sleep=0.001)
    sink.start()
    defs = {t: message_definition(t) for t in (CLOCK, INTERACTION, STRING)}
    k_clock = sink.register("/clock", CLOCK, defs[CLOCK])
    k_inter = sink.register("/inter", INTERACTION, defs[INTERACTION])
    k_str = sink.register("/str", STRING, defs[STRING])
    sink.put((k_str, msgs.cdr(STRING, data="before any clock")))
    for k, t in enumerate((1.0, 1.001, 1.002)):
        sink.put_clock((k_clock, msgs.cdr(CLOCK, clock=stamp(t))))
        sink.put((k_inter, msgs.cdr(INTERACTION, header={"stamp": stamp(t - 0.5)})))
        sink.put((k_str, msgs.cdr(STRING, data=str(k))))
    sink.put((k_inter, msgs.cdr(INTERACTION, header={"stamp": stamp(0.1)})))  # goes back
    counts = sink.close()
    assert counts == {"/clock": 3, "/inter": 4, "/str": 4}
    got: dict[str, list[int]] = {}
    for topic, _type, t, _data in Bag(tmp_path / "sink").raw_messages():
        got.setdefault(topic, []).append(t)
    assert got["/clock"] == [1_000_000_000, 1_001_000_000, 1_002_000_000]
    assert got["/inter"] == [500_000_000, 501_000_000, 502_000_000, 502_000_000]  # clamped
    assert got["/str"] == [0, 1_000_000_000, 1_001_000_000, 1_002_000_000]  # latest /clock


def test_stamp_rules_and_time_parsing(msgs):
    assert stamp_rule(CLOCK, message_definition(CLOCK)) == "clock"
    assert stamp_rule(INTERACTION, message_definition(INTERACTION)) == "header"
    assert stamp_rule("rcl_interfaces/msg/Log", message_definition("rcl_interfaces/msg/Log")) \
        == "latest_clock"  # first field is a Time, not a Header; constants skipped
    assert first_field_type(message_definition("rcl_interfaces/msg/Log")) == \
        "builtin_interfaces/Time"
    le = msgs.cdr(INTERACTION, header={"stamp": {"sec": 7, "nanosec": 5}})
    assert leading_time_ns(le) == 7_000_000_005
    be = b"\x00\x00\x00\x00" + (7).to_bytes(4, "big") + (5).to_bytes(4, "big")
    assert leading_time_ns(be) == 7_000_000_005
    assert leading_time_ns(b"\x00\x01\x00\x00") is None


def test_bag_tools_need_neither_rclpy_nor_a_ros_environment(written_bag, tmp_path):
    """Reading, metrics and plots on a copied bag in a process where rclpy cannot be imported
    and AMENT_PREFIX_PATH is unset (the definitions come from the bag itself)."""
    folder, _rows, _ = written_bag
    copy = tmp_path / "copy"
    shutil.copytree(folder, copy)
    code = (
        "import sys; sys.modules['rclpy'] = None\n"
        "from ulpes_record.bag_reader import Bag\n"
        "from ulpes_record.metrics import compute_metrics\n"
        "from ulpes_record.plots import write_plots\n"
        f"bag = Bag({str(copy)!r})\n"
        "cols = bag.columns(['/inter'])['/inter']\n"
        "m = compute_metrics(bag)\n"
        f"files = write_plots(bag, {str(tmp_path / 'p')!r})\n"
        "print(len(cols['motor_torque[0]']), m['message_counts']['/inter'], len(files))\n"
        "assert not any(k == 'rclpy' or k.startswith('rclpy.') for k, v in sys.modules.items()"
        " if v is not None)\n")
    env = {k: v for k, v in os.environ.items() if k != "AMENT_PREFIX_PATH"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["400", "400", "0"]  # no control topics: no figure
