"""Bag reader (no ROS graph): Bag.columns value for value against rosbags over random messages of
every kind of field (NaN payloads, ±Inf, -0.0, empty and long arrays, non-ASCII strings) written
with the project's bag writer; the columnar path against the per-message decoder, dtype for
dtype; the summary-section paths (attachments, metadata, counts, time ranges) against a
front-to-back scan; truncated and damaged files; the column cache; a run's bag with payloads
that do not decode mixed in (an outside publisher's, as the recorder stores them)."""
from __future__ import annotations

import shutil
import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from record_synth import Messages, stamp
from reference_columns import assert_columns_match, read_with_rosbags
from ulpes_common import wire
from ulpes_record import bag_reader
from ulpes_record.bag_reader import Bag, repair
from ulpes_record.bag_writer import BagWriter, message_definition, write_messages
from ulpes_record.cdr_columns import compile_flat_decoder, rows_to_columns
from ulpes_record.metrics import PER_STEP_TOPICS, compute_metrics

SEP = "=" * 80
EVERYTHING = "ulpes_test/msg/Everything"
COLLIDE = "ulpes_test/msg/Collide"
TIME_DEF = SEP + "\nMSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n"
DEFINITIONS = {
    EVERYTHING: "\n".join([
        "builtin_interfaces/Time stamp", "bool flag", "byte octet", "char letter", "int8 i8",
        "uint8 u8", "int16 i16", "uint16 u16", "int32 i32", "uint32 u32", "int64 i64",
        "uint64 u64", "float32 f32", "float64 f64", "string text", "float64[3] triple",
        "float32[] floats", "float64[] doubles", "int16[] shorts", "bool[] flags",
        "uint8[] octets", "uint64[] bigs", "string[] names", "string[2] pair", "Inner inner",
        "Inner[2] inners"]) + "\n" + SEP + "\nMSG: ulpes_test/Inner\nint32 count\n"
        "float64 value\nstring label\n" + TIME_DEF,
    COLLIDE: "string s\nint16[] seq\n",
}
# float64 bit patterns a reader must not change: NaNs with payloads (quiet, signalling,
# negative), ±Inf, -0.0, the smallest subnormal, the largest finite value.
F64_BITS = (0x7FF8000000000000, 0x7FF0000000000001, 0xFFF8DEADBEEF0001, 0x7FF4000000000000,
            0x7FF0000000000000, 0xFFF0000000000000, 0x8000000000000000, 0x0000000000000001,
            0x7FEFFFFFFFFFFFFF)
F32_BITS = (0x7FC00000, 0x7F800001, 0xFFC00001, 0x7F800000, 0xFF800000, 0x80000000, 0x00000001)
SPECIAL_F64 = [struct.unpack("<d", struct.pack("<Q", b))[0] for b in F64_BITS]
SPECIAL_F32 = [np.uint32(b).view(np.float32) for b in F32_BITS]
# Strings of one UTF-8 length (6 bytes) but different text: same layout, different values.
SAME_LENGTH = ["abcdef", "åäö", "日本", "ab€c", "\u00e9\u00e9\u00e9"]
ODD_STRINGS = ["", "a", "é", "日本語のテキスト", "emoji 🙂 here", "x" * 300, "tab\tand\nnewline"]


class Store:
    def __init__(self):
        self.store = get_typestore(Stores.EMPTY)
        for name, text in DEFINITIONS.items():
            self.store.register(get_types_from_msg(text, name))
        self.types = self.store.types

    def cdr(self, msg, little_endian=True) -> bytes:
        return bytes(self.store.serialize_cdr(msg, msg.__msgtype__, little_endian=little_endian))


def _f64s(rng, n: int) -> np.ndarray:
    """Random float64 over the whole range, about a third of them special values."""
    values = rng.normal(size=n) * 10.0 ** rng.integers(-300, 300, n)
    special = rng.random(n) < 0.3
    values[special] = np.array(SPECIAL_F64)[rng.integers(len(SPECIAL_F64), size=special.sum())]
    return values


def _f32s(rng, n: int) -> np.ndarray:
    values = (rng.normal(size=n) * 10.0 ** rng.integers(-30, 30, n)).astype(np.float32)
    special = rng.random(n) < 0.3
    values[special] = np.array(SPECIAL_F32)[rng.integers(len(SPECIAL_F32), size=special.sum())]
    return values


def _f64(rng) -> float:
    return float(_f64s(rng, 1)[0])


def everything(s: Store, rng, k: int, *, fixed: bool, high: bool = False):
    """One random Everything message; ``fixed``: every length the same as in any other fixed
    message (one layout), else random lengths (empty, long, non-ASCII strings)."""
    T = s.types
    u64 = lambda: int(rng.integers(1 << 63, (1 << 64) - 1, dtype=np.uint64)) if high else (  # noqa: E731
        int(rng.integers(0, 1 << 63, dtype=np.uint64)))

    def n(fixed_n, high_n=40):  # random lengths: empty, short, now and then long
        if fixed:
            return fixed_n
        return 1000 if rng.random() < 0.02 else int(rng.choice([0, 1, 2, rng.integers(high_n)]))

    def text(i=0):
        return SAME_LENGTH[(k + i) % len(SAME_LENGTH)] if fixed else str(rng.choice(ODD_STRINGS))

    def inner(i):
        return T["ulpes_test/msg/Inner"](count=int(rng.integers(-2**31, 2**31)),
                                          value=_f64(rng), label=text(i) if not fixed else "lbl")
    return T[EVERYTHING](
        stamp=T["builtin_interfaces/msg/Time"](sec=int(rng.integers(0, 2**31)),
                                               nanosec=int(rng.integers(0, 10**9))),
        # byte and char: 0..127, where the decoders agree (rosbags reads byte as int8, mcap_ros2
        # a big-endian char as int8; ROS 2 has both 0..255).
        flag=bool(rng.integers(2)), octet=int(rng.integers(128)), letter=int(rng.integers(128)),
        i8=int(rng.integers(-128, 128)), u8=int(rng.integers(256)),
        i16=int(rng.integers(-2**15, 2**15)), u16=int(rng.integers(2**16)),
        i32=int(rng.integers(-2**31, 2**31)), u32=int(rng.integers(2**32)),
        i64=int(rng.integers(-2**63, 2**63 - 1)), u64=u64(), f32=_f32s(rng, 1)[0],
        f64=_f64(rng), text=text(), triple=_f64s(rng, 3), floats=_f32s(rng, n(3)),
        doubles=_f64s(rng, n(2)),
        shorts=rng.integers(-2**15, 2**15, n(1)).astype(np.int16),
        flags=rng.integers(0, 2, n(2)).astype(bool),
        octets=rng.integers(0, 256, n(4)).astype(np.uint8),
        bigs=np.array([u64() for _ in range(n(2))], dtype=np.uint64),
        names=[text(i) for i in range(n(2, 5))], pair=[text(1), text(2)],
        inner=inner(0), inners=[inner(1), inner(2)])


def collide(s: Store, _rng, k: int):
    """Two layouts of one payload size: ("a", 2 shorts) and ("abcde", no short)."""
    C = s.types[COLLIDE]
    if k % 2:
        return C(s="abcde", seq=np.zeros(0, dtype=np.int16))
    return C(s="a", seq=np.array([k, -k], dtype=np.int16))


def write_bag(folder: Path, compression="zstd", chunk_size=16384, steps=200, seed=1,
              pool: int | None = None, drawn: dict | None = None) -> Path:
    """Topics: /fixed (one layout, special floats), /high (uint64 >= 2**63), /variable (random
    lengths), /collide (two layouts, one size), /endian (some big-endian messages), /sparse
    (few messages); metadata records and attachments (one name twice: the first counts).
    ``pool``: draw that many random messages per topic and write them in turn (a big bag,
    quickly); ``drawn``: the payloads of an earlier call with the same arguments (the same
    messages in another compression)."""
    s = Store()
    rng = np.random.default_rng(seed)
    drawn = {} if drawn is None else drawn

    def cdr(topic, k, make, little_endian=True, **kwargs):
        key = (topic, k % pool if pool else k)
        if key not in drawn:
            drawn[key] = s.cdr(make(s, rng, k, **kwargs), little_endian=little_endian)
        return drawn[key]

    with BagWriter(folder, compression=compression, chunk_size=chunk_size) as bag:
        bag.add_metadata("ulpes_sim.run", {"scenario_name": "synthetic", "law": "ipd",
                                           "run_info": '{"seed": 7}'})
        bag.add_attachment("scenario.yaml", b"inner_loop:\n  ros__parameters: {}\n",
                           "application/yaml")
        bag.add_metadata("extra", {"k": "v"})
        ch = {t: bag.add_topic(t, EVERYTHING, definition=DEFINITIONS[EVERYTHING])
              for t in ("/fixed", "/high", "/variable", "/endian", "/sparse")}
        ch["/collide"] = bag.add_topic("/collide", COLLIDE, definition=DEFINITIONS[COLLIDE])
        bag.add_topic("/silent", COLLIDE, definition=DEFINITIONS[COLLIDE])  # no message
        for k in range(steps):
            t = 1_000_000_000 + k * 1_000_000
            bag.write(ch["/fixed"], t, cdr("f", k, everything, fixed=True))
            bag.write(ch["/high"], t, cdr("h", k, everything, fixed=True, high=True))
            bag.write(ch["/variable"], t, cdr("v", k, everything, fixed=False))
            bag.write(ch["/collide"], t, cdr("c", k, collide))
            bag.write(ch["/endian"], t, cdr("e", k, everything, fixed=True,
                                            little_endian=k % 7 != 3))
            if k % 97 == 0:
                bag.write(ch["/sparse"], t, cdr("s", k, everything, fixed=True))
            if k == steps // 2:
                bag.add_attachment("scenario.yaml", b"second: copy\n", "application/yaml")
                bag.add_attachment("notes.txt", "é\n".encode(), "text/plain")
    return folder


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    root = tmp_path_factory.mktemp("reader")
    drawn: dict = {}
    return {c: write_bag(root / c, compression=c, drawn=drawn) for c in ("zstd", "lz4", "none")}


@pytest.fixture(scope="module")
def reference(bags):
    return read_with_rosbags(bags["zstd"])


def _mcap(folder: Path) -> Path:
    return folder / f"{folder.name}_0.mcap"


def _per_message_reference(folder: Path, topic: str) -> dict:
    """The columns the per-message decoder makes of a topic (rosbags reads the payloads)."""
    with RosbagsReader(folder) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        decoder = compile_flat_decoder(conns[0].msgtype, conns[0].msgdef.data)
        times, rows = [], []
        for _conn, t, raw in reader.messages(connections=conns):
            times.append(t)
            rows.append(decoder.decode(raw))
    return {"log_time": np.array(times, dtype=np.int64) / 1e9, **rows_to_columns(decoder, rows)}


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    if a.dtype.kind == "f":
        return np.array_equal(a.view(np.uint64), b.view(np.uint64))
    return a.tolist() == b.tolist()


def test_columns_equal_rosbags_value_for_value(bags, reference):
    cols = Bag(bags["zstd"]).columns(None)
    assert set(cols) == {t for t, msgs in reference.items() if msgs}
    for topic, messages in reference.items():
        assert_columns_match(topic, cols.get(topic, {}), messages)


@pytest.mark.parametrize("compression", ["lz4", "none"])
def test_every_chunk_compression_reads_the_same(bags, compression):
    want = Bag(bags["zstd"]).columns(None)
    got = Bag(bags[compression]).columns(None)
    assert list(got) == list(want)
    for topic, cols in want.items():
        assert list(got[topic]) == list(cols)
        assert all(_same(got[topic][n], cols[n]) for n in cols), topic


def test_columnar_path_equals_the_per_message_decoder_dtype_for_dtype(bags, monkeypatch):
    per_message = []
    original = Bag._columns_per_message

    def spy(self, topic, *args):
        per_message.append(topic)
        return original(self, topic, *args)

    monkeypatch.setattr(Bag, "_columns_per_message", spy)
    cols = Bag(bags["zstd"]).columns(["/fixed", "/high", "/variable", "/collide", "/sparse"])
    # One layout: one structured array; lengths that change (or collide): message by message.
    assert sorted(per_message) == ["/collide", "/variable"]
    per_message.clear()  # big-endian messages among little-endian ones: put in their places
    assert len(Bag(bags["zstd"]).columns(["/endian"])["/endian"]["log_time"]) == 200
    assert per_message == []
    for topic, got in cols.items():
        want = _per_message_reference(bags["zstd"], topic)
        assert list(got) == list(want), topic  # the same columns in the same order
        for name in want:
            assert _same(got[name], want[name]), (topic, name, got[name].dtype, want[name].dtype)
    assert cols["/high"]["u64"].dtype == np.uint64 and cols["/fixed"]["u64"].dtype == np.int64


def test_nan_payloads_and_signed_zeros_are_kept_bit_for_bit(bags, reference):
    cols = Bag(bags["zstd"]).columns(["/fixed"])["/fixed"]
    written = [m.f64 for _t, m in reference["/fixed"]]
    bits = cols["f64"].view(np.uint64).tolist()
    assert bits == [struct.unpack("<Q", struct.pack("<d", v))[0] for v in written]
    for pattern in F64_BITS:  # every special pattern occurred and came back as written
        assert pattern in bits, hex(pattern)
    f32 = cols["f32"]  # float32 widened exactly: the sign and the NaN-ness stay
    want = np.array([m.f32 for _t, m in reference["/fixed"]], dtype=np.float32).astype(float)
    assert np.array_equal(np.signbit(f32), np.signbit(want))
    assert np.array_equal(np.isnan(f32), np.isnan(want)) and np.isnan(f32).any()


def test_big_endian_messages_among_little_endian_ones(bags, reference):
    cols = Bag(bags["zstd"]).columns(["/endian"])["/endian"]
    assert_columns_match("/endian", cols, reference["/endian"])


def test_column_order_and_absent_topics(bags):
    bag = Bag(bags["zstd"])
    first_seen = list(dict.fromkeys(topic for topic, *_ in bag.raw_messages()))
    assert list(bag.columns(None)) == first_seen
    cols = bag.columns(["/absent", "/sparse", "/silent", "/fixed"])
    assert list(cols) == ["/fixed", "/sparse", "/absent", "/silent"]  # file order, then absent
    assert cols["/absent"] == {} and cols["/silent"] == {}


class _CountingOpen:
    """bag_reader's ``open``, counting files opened and bytes read."""

    def __init__(self):
        self.opened = 0
        self.bytes = 0

    def __call__(self, *args, **kwargs):
        f = open(*args, **kwargs)  # noqa: SIM115 (wrapped, closed by its caller)
        self.opened += 1
        counter = self

        class Reader:
            def __getattr__(self, name):
                return getattr(f, name)

            def read(self, *a):
                data = f.read(*a)
                counter.bytes += len(data)
                return data

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                f.close()
        return Reader()


def test_counts_metadata_and_attachments_come_from_the_summary(bags, monkeypatch):
    folder = write_bag(bags["zstd"].parent / "big", steps=1500, pool=20)
    size = _mcap(folder).stat().st_size
    counting = _CountingOpen()
    monkeypatch.setattr(bag_reader, "open", counting, raising=False)
    bag = Bag(folder)
    info = (bag.topics, bag.message_count, bag.start_ns, bag.end_ns, bag.run_info,
            bag.metadata_records, bag.attachments, bag.scenario_yaml, bag.truncated)
    assert not bag.truncated and info[1] == 5 * 1500 + 16
    assert counting.bytes < size * 0.05, (counting.bytes, size)  # no scan of the file
    with open(_mcap(folder), "rb") as f:  # mcap's own reader of the same summary
        reader = make_reader(f)
        stats = reader.get_summary().statistics
        attachments = {}
        for a in reader.iter_attachments():
            attachments.setdefault(a.name, a.data)
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert bag.message_count == stats.message_count
    assert (bag.start_ns, bag.end_ns) == (stats.message_start_time, stats.message_end_time)
    assert bag.attachments == attachments and bag.metadata_records == metadata
    assert bag.scenario_yaml.startswith("inner_loop:")  # the first of the two


def _summary_start(path: Path) -> int:
    data = path.read_bytes()
    return struct.unpack_from("<Q", data, len(data) - 8 - 29 + 9)[0]


def _copy(folder: Path, dst: Path, data: bytes) -> Path:
    dst.mkdir()
    shutil.copy(folder / "metadata.yaml", dst / "metadata.yaml")
    (dst / f"{folder.name}_0.mcap").write_bytes(data)  # the name metadata.yaml lists
    return dst


def test_summary_paths_equal_a_front_to_back_scan(bags, tmp_path):
    folder = bags["zstd"]
    data = _mcap(folder).read_bytes()
    scanned = Bag(_copy(folder, tmp_path / "nosummary", data[:_summary_start(_mcap(folder))]))
    bag = Bag(folder)
    assert not bag.truncated and scanned.truncated and "no footer" in scanned.truncation_error
    assert {n: (t.type, t.count, t.definition, t.offered_qos_profiles)
            for n, t in bag.topics.items()} == {
        n: (t.type, t.count, t.definition, t.offered_qos_profiles)
        for n, t in scanned.topics.items()}
    for name in ("message_count", "start_ns", "end_ns", "duration_s", "metadata_records",
                 "attachments", "run_info", "scenario_parameters"):
        assert getattr(bag, name) == getattr(scanned, name), name
    for topic in bag.topics:
        assert bag.time_range_ns(topic) == scanned.time_range_ns(topic), topic
    assert bag.header.library == scanned.header.library
    assert list(bag.raw_messages()) == list(scanned.raw_messages())
    a, b = bag.columns(None), scanned.columns(None)
    assert list(a) == list(b)
    for topic in a:
        assert list(a[topic]) == list(b[topic])
        assert all(_same(a[topic][n], b[topic][n]) for n in a[topic]), topic
    assert ([(t, n, type(m).__name__) for t, n, m in bag.messages(["/sparse"])]
            == [(t, n, type(m).__name__) for t, n, m in scanned.messages(["/sparse"])])


@pytest.mark.parametrize("layout", ["stock", "no message indexes", "no chunks", "no summary"])
def test_files_of_another_writer(tmp_path, layout):
    """Files of mcap's stock writer: with every index; chunks without message indexes (walked);
    messages outside chunks and no summary (read front to back)."""
    from mcap.writer import IndexType, Writer

    s = Store()
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        writer = Writer(f, chunk_size=2048, use_chunking=layout != "no chunks",
                        index_types=IndexType.ALL ^ IndexType.MESSAGE
                        if layout == "no message indexes" else IndexType.ALL,
                        use_summary_offsets=layout != "no summary",
                        use_statistics=layout != "no summary")
        writer.start(profile="ros2", library="test")
        schema = writer.register_schema(COLLIDE, "ros2msg", DEFINITIONS[COLLIDE].encode())
        a = writer.register_channel("/a", "cdr", schema)
        b = writer.register_channel("/b", "cdr", schema)
        written = []
        for k in range(300):
            for channel, topic in ((a, "/a"), (b, "/b")):
                if topic == "/b" and k % 3:
                    continue
                data = s.cdr(collide(s, None, k))
                writer.add_message(channel, log_time=k * 1000, data=data, publish_time=k * 1000)
                written.append((topic, COLLIDE, k * 1000, data))
        writer.add_attachment(0, 0, "scenario.yaml", "application/yaml", b"x: 1\n")
        writer.finish()
    bag = Bag(path)
    assert list(bag.raw_messages()) == written
    assert {t: i.count for t, i in bag.topics.items()} == {"/a": 300, "/b": 100}
    assert bag.time_range_ns("/b") == (0, 297_000) and bag.attachments == {"scenario.yaml":
                                                                           b"x: 1\n"}
    assert not bag.truncated
    assert bag._index().source == ("summary" if layout in ("stock", "no message indexes")
                                   else "scan")
    cols = bag.columns(["/a"])["/a"]
    assert cols["s"].tolist() == ["a" if k % 2 == 0 else "abcde" for k in range(300)]
    assert cols["seq[1]"][::2].tolist() == [-k for k in range(0, 300, 2)]


def test_truncated_bag_is_read_up_to_the_cut_and_repaired(bags, tmp_path):
    folder = bags["zstd"]
    with open(_mcap(folder), "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    last = chunks[-1]
    data = _mcap(folder).read_bytes()
    cut = Bag(_copy(folder, tmp_path / "cut", data[:last.chunk_start_offset
                                                   + last.chunk_length // 2]))
    full = Bag(folder)
    assert cut.truncated and "runs past the end of the file" in cut.truncation_error
    assert 0 < cut.message_count < full.message_count
    got, want = cut.columns(None), full.columns(None)
    assert set(got) == set(want)
    for topic, cols in got.items():
        n = len(cols["log_time"])
        assert n == cut.topics[topic].count <= full.topics[topic].count, topic
        for name, column in cols.items():
            assert _same(column, want[topic][name][:n]), (topic, name)
    assert cut.topics["/fixed"].count < full.topics["/fixed"].count
    assert cut.attachments["notes.txt"] == "é\n".encode()
    fixed = repair(cut.path, tmp_path / "fixed")
    again = Bag(fixed)
    assert not again.truncated and again.message_count == cut.message_count
    with RosbagsReader(fixed) as reader:
        assert reader.message_count == cut.message_count


def test_a_damaged_chunk_is_read_up_to_the_damage(bags, tmp_path):
    folder = bags["zstd"]
    with open(_mcap(folder), "rb") as f:
        chunks = sorted(make_reader(f).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    bad = chunks[len(chunks) // 2]
    data = bytearray(_mcap(folder).read_bytes())
    frame = bad.chunk_start_offset + 9 + 32 + len("zstd") + 8
    data[frame:frame + 4] = b"\0\0\0\0"  # not a zstd frame any more; summary and footer intact
    damaged = Bag(_copy(folder, tmp_path / "damaged", bytes(data)))
    cols = damaged.columns(["/fixed"])["/fixed"]  # the summary leads to the damage: scan
    assert damaged.truncated and "read front to back" in damaged.truncation_error
    full = Bag(folder).columns(["/fixed"])["/fixed"]
    n = len(cols["log_time"])
    assert 0 < n < len(full["log_time"])
    assert _same(cols["f64"], full["f64"][:n])
    # A fresh Bag whose first read is a generator: it goes on front to back, nothing twice.
    given = [t for _topic, _type, t, _d in Bag(damaged.path).raw_messages(["/fixed"])]
    assert given == [int(round(v * 1e9)) for v in cols["log_time"].tolist()]


def test_columns_are_kept_and_read_only(bags, monkeypatch):
    bag = Bag(bags["zstd"])
    first = bag.columns(["/fixed", "/variable"])
    counting = _CountingOpen()
    monkeypatch.setattr(bag_reader, "open", counting, raising=False)
    second = bag.columns(["/variable", "/fixed"])
    assert counting.opened == 0  # nothing read again
    assert all(second[t][n] is first[t][n] for t in first for n in first[t])
    with pytest.raises(ValueError):
        second["/fixed"]["f64"][0] = 1.0
    second["/fixed"]["mine"] = np.zeros(3)  # the caller's dict is its own
    assert "mine" not in bag.columns(["/fixed"])["/fixed"]


def test_to_pandas(bags):
    bag = Bag(bags["zstd"])
    try:
        import pandas  # noqa: F401
    except ImportError:
        with pytest.raises(ImportError, match="pip install pandas"):
            bag.to_pandas("/fixed")
        return
    frame = bag.to_pandas("/fixed")
    cols = bag.columns(["/fixed"])["/fixed"]
    assert list(frame.columns) == list(cols)
    assert np.array_equal(frame["f64"].to_numpy().view(np.uint64), cols["f64"].view(np.uint64))


def _cell(v) -> str:  # inspect_bag's CSV cell: floats by repr (they round-trip), else str
    return repr(v) if isinstance(v, float) else str(v)


def test_inspect_bag_export_csv_and_parquet(bags, tmp_path):
    """CSV: the documented format (header, one row a message, floats by repr), every column of
    a topic with numbers, NaN padding and non-ASCII strings; Parquet needs pyarrow."""
    import csv
    import importlib.util
    import subprocess
    import sys

    path = Path(__file__).resolve().parents[4] / "scripts" / "inspect_bag.py"
    out = subprocess.run([sys.executable, str(path), "export", str(bags["zstd"]), "--topic",
                          "/variable", "--out", str(tmp_path / "v.csv")],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    cols = Bag(bags["zstd"]).columns(["/variable"])["/variable"]
    with open(tmp_path / "want.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(list(cols))
        values = [c.tolist() for c in cols.values()]
        for i in range(len(cols["log_time"])):
            writer.writerow([_cell(c[i]) for c in values])
    assert (tmp_path / "v.csv").read_bytes() == (tmp_path / "want.csv").read_bytes()
    assert f"wrote {len(cols['log_time'])} rows x {len(cols)} columns" in out.stderr
    # Parquet, in this process (the script's bootstrap is a no-op inside the environment).
    spec = importlib.util.spec_from_file_location("inspect_bag_under_test", path)
    inspect_bag = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(inspect_bag)
    try:
        import pyarrow.parquet
    except ImportError:
        with pytest.raises(SystemExit, match="Parquet needs pyarrow"):
            inspect_bag._write_parquet(cols, str(tmp_path / "v.parquet"))
        return
    inspect_bag._write_parquet(cols, str(tmp_path / "v.parquet"))
    table = pyarrow.parquet.read_table(tmp_path / "v.parquet")
    assert table.column_names == list(cols)
    assert table.column("f64").to_pylist() == cols["f64"].tolist()


# --- a run's bag with payloads that do not decode mixed in -------------------------------------
RUN_TYPES = {"/clock": "rosgraph_msgs/msg/Clock",
             "/ulpes/exo/joint_states": "sensor_msgs/msg/JointState",
             "/ulpes/patient/joint_states": "sensor_msgs/msg/JointState",
             "/ulpes/outer/assist_reference": "ulpes_msgs/msg/AssistReference",
             "/ulpes/exo/torque_command": "ulpes_msgs/msg/JointTorqueCommand",
             "/ulpes/inner/state": "ulpes_msgs/msg/InnerLoopState",
             "/ulpes/plant/interaction": "ulpes_msgs/msg/Interaction",
             "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
             "/ulpes/outer/cycle": "ulpes_msgs/msg/CycleReport"}
#: The graph's own reader of each topic: the payloads injected below are those it refuses.
GRAPH_READERS = {"/clock": wire.clock_ns, "/ulpes/exo/joint_states": wire.arm_state,
                 "/ulpes/patient/joint_states": wire.arm_state,
                 "/ulpes/outer/assist_reference": wire.assist_reference,
                 "/ulpes/exo/torque_command": wire.torque_command,
                 "/ulpes/plant/interaction": wire.interaction}
INJECTED = (*GRAPH_READERS, "/ulpes/inner/state")  # (the last: no reader in the graph)
MALFORMED = ("truncated", "random", "random_body", "oversized", "big_endian", "not_cdr")
STEPS, EVERY = 600, 10


def _malformed(kind: str, valid: bytes, rng) -> bytes:
    """What tests/malformed_publisher.py sends (and an encapsulation that is no plain CDR)."""
    if kind == "truncated":  # short by 4 bytes or more, never empty
        return valid[:int(rng.integers(1, len(valid) - 3))]
    if kind == "random":
        return bytes([0x80 | int(rng.integers(128))]) + rng.bytes(len(valid) - 1)
    if kind == "random_body":
        return b"\x00\x01\x00\x00" + rng.bytes(len(valid) - 4)
    if kind == "oversized":
        return valid + rng.bytes(int(rng.integers(64, 512)))
    if kind == "big_endian":  # the right bytes behind a big-endian header
        return b"\x00\x00" + valid[2:]
    return b"\x00\x07" + valid[2:]  # an XCDR2 encapsulation


def _run_rows(m: Messages) -> list[tuple]:
    """A run of STEPS steps of the graph's per-step topics (and the plant's last /diagnostics,
    two cycle reports), as the recorder logs them."""
    rows = []
    for k in range(STEPS):
        st, ns, t = stamp(k / 1000), k * 1_000_000, k / 1000
        h = {"header": {"stamp": st}}
        q = [0.3 * np.sin(t), -0.2 * t]
        values = {
            "/clock": {"clock": st},
            "/ulpes/exo/joint_states": dict(h, name=["exo_shoulder", "exo_elbow"], position=q,
                                            velocity=[0.1, -0.2 * k], effort=[1.0, 2.0 + t]),
            "/ulpes/patient/joint_states": dict(h, name=["shoulder", "elbow"], position=q,
                                                velocity=[0.0, 0.5], effort=[-1.0, t]),
            "/ulpes/outer/assist_reference": dict(
                h, cycle=k // 300, cycle_duration=6.0, position=q, assist_torque=[t, -t],
                endpoint_desired={"x": 0.4 + t, "y": 0.1}),
            "/ulpes/exo/torque_command": dict(h, effort=[2 * t, -1.5]),
            "/ulpes/inner/state": dict(h, law="uptac", tracking_error=[0.01 * np.cos(t), 0.002],
                                       funnel_lower=[0.05, 0.05], funnel_upper=[0.04, 0.06],
                                       funnel_violation=[k % 97 == 5, False]),
            "/ulpes/plant/interaction": dict(h, assist_torque=[t + 0.01, -t],
                                             endpoint={"x": 0.4 + t, "y": 0.1 + 0.001 * k},
                                             motor_torque=[3 * t, -2.0],
                                             command_accepted=k != 7)}
        for topic, fields in values.items():
            rows.append((topic, RUN_TYPES[topic], ns, m.cdr(RUN_TYPES[topic], **fields)))
        if k in (299, 599):
            rows.append(("/ulpes/outer/cycle", RUN_TYPES["/ulpes/outer/cycle"], ns, m.cdr(
                RUN_TYPES["/ulpes/outer/cycle"], header={"stamp": st}, cycle=k // 300,
                duration=6.0 - k / 300)))
        if k == STEPS - 1:
            status = [{"name": "ulpes_sim: plant", "values": [
                {"key": key, "value": value} for key, value in (
                    ("steps", str(STEPS)), ("deadline_misses", "0"), ("rejected_commands", "0"),
                    ("saturation_shoulder", "2"), ("saturation_elbow", "0"))]}]
            rows.append(("/diagnostics", RUN_TYPES["/diagnostics"], ns, m.cdr(
                RUN_TYPES["/diagnostics"], header={"stamp": st}, status=status)))
    return rows


def _with_malformed(rows: list[tuple], rng) -> tuple[list[tuple], dict[str, int], list[int]]:
    """``rows`` with, after every EVERY-th step's message of each per-step topic, one payload of
    each kind that the graph's reader of the topic refuses, logged as the recorder logs a
    payload without a stamp of the run's (at its topic's previous log time). Returns the rows,
    the injected payloads per topic that do not decode, and where (row of the /clock columns)
    the big-endian Clocks are: valid CDR, so read (a Clock has no length to tell)."""
    out, refused, big_endian, clocks = [], {}, [], 0
    for topic, type_name, t, data in rows:
        out.append((topic, type_name, t, data))
        clocks += topic == "/clock"
        if topic not in INJECTED or (t // 1_000_000) % EVERY:
            continue
        read = GRAPH_READERS.get(topic)
        for kind in MALFORMED:
            if topic == "/clock" and kind == "random_body":
                continue  # any 8 bytes after a Clock's header are a Clock
            for _ in range(20):
                payload = _malformed(kind, data, rng)
                if read is None:
                    break
                try:
                    read(payload)
                except wire.WireError:
                    break
            else:
                raise AssertionError(f"no {kind} payload of {topic} that the graph refuses")
            out.append((topic, type_name, t, payload))
            if topic == "/clock" and kind == "big_endian":
                big_endian.append(clocks)
                clocks += 1
            else:
                refused[topic] = refused.get(topic, 0) + 1
    return out, refused, big_endian


@pytest.fixture(scope="module")
def malformed_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("malformed")
    rows = _run_rows(Messages(*set(RUN_TYPES.values())))
    meta = {"ulpes_sim.run": {"scenario_name": "synthetic", "run_info": '{"law": "uptac"}'}}
    clean = write_messages(root / "clean", rows, run_metadata=meta, chunk_size=32 * 1024)
    faulty_rows, refused, big_endian = _with_malformed(rows, np.random.default_rng(3))
    faulty = write_messages(root / "faulty", faulty_rows, run_metadata=meta,
                            chunk_size=32 * 1024)
    return clean, faulty, refused, big_endian


def test_payloads_that_do_not_decode_are_dropped_counted_and_the_layout_kept(malformed_run,
                                                                            monkeypatch):
    clean_path, faulty_path, refused, big_endian = malformed_run
    per_message = []
    original = Bag._columns_per_message

    def spy(self, topic, *args):
        per_message.append(topic)
        return original(self, topic, *args)

    monkeypatch.setattr(Bag, "_columns_per_message", spy)
    clean, faulty = Bag(clean_path), Bag(faulty_path)
    want, got = clean.columns(None), faulty.columns(None)
    assert clean.undecodable == {}
    assert faulty.undecodable == refused  # every one, per topic
    assert set(refused) == set(INJECTED)
    # The per-step topics stay one structured array each (only /diagnostics, a sequence of
    # messages, is decoded message by message, in both bags).
    assert set(per_message) == {"/diagnostics"}, per_message
    assert list(got) == list(want)
    for topic in want:
        cols = dict(got[topic])
        if topic == "/clock":  # the big-endian Clocks in their places, their own values
            keep = np.ones(len(cols["log_time"]), dtype=bool)
            keep[big_endian] = False
            swapped = [struct.unpack_from(">iI", d, 4) for _t, _ty, _lt, d in
                       faulty.raw_messages(["/clock"]) if d[:2] == b"\x00\x00"]
            assert cols["clock"][~keep].tolist() == [s + n / 1e9 for s, n in swapped]
            cols = {name: column[keep] for name, column in cols.items()}
        assert list(cols) == list(want[topic]), topic
        for name, column in want[topic].items():
            assert _same(cols[name], column), (topic, name)
    assert faulty.decoded_counts() == {t: i.count - refused.get(t, 0)
                                       for t, i in faulty.topics.items()}


def test_metrics_of_a_run_with_malformed_payloads_are_the_clean_runs(malformed_run):
    clean_path, faulty_path, _refused, big_endian = malformed_run
    want, got = compute_metrics(clean_path), compute_metrics(faulty_path)
    assert want["missing_steps"] == dict.fromkeys(PER_STEP_TOPICS, 0)
    assert want["steps"] == STEPS and want["inner_loop_steps"] == STEPS
    counts = got.pop("message_counts")  # the big-endian Clocks are Clocks
    assert counts == dict(want.pop("message_counts"),
                          **{"/clock": STEPS + len(big_endian)})
    assert got == want


def test_info_names_the_payloads_that_do_not_decode(malformed_run, capsys):
    import importlib.util

    clean_path, faulty_path, refused, _ = malformed_run
    assert "undecodable" not in Bag(clean_path).summary()
    summary = Bag(faulty_path).summary()
    assert summary["undecodable"] == refused
    assert summary["topics"]["/clock"]["count"] == Bag(faulty_path).topics["/clock"].count
    path = Path(__file__).resolve().parents[4] / "scripts" / "inspect_bag.py"
    spec = importlib.util.spec_from_file_location("inspect_bag_info_under_test", path)
    inspect_bag = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(inspect_bag)
    inspect_bag.main(["info", str(clean_path)])
    assert "do not decode" not in capsys.readouterr().out
    inspect_bag.main(["info", str(faulty_path)])
    out = capsys.readouterr().out
    section = out.split("do not decode")[1].splitlines()[1:]
    assert {line.split()[0]: int(line.split()[1]) for line in section if line.strip()} == refused


@pytest.mark.parametrize("type_name", ["sensor_msgs/msg/JointState",
                                       "ulpes_msgs/msg/Interaction"])
def test_the_flat_decoder_refuses_what_the_graphs_readers_refuse(type_name):
    """The padding a payload may carry (DDS's to 4 bytes, rclpy's 4 per empty sequence) and
    what is more than that: the same rule as ulpes_common.wire's."""
    m = Messages(type_name)
    read = {"sensor_msgs/msg/JointState": wire.joint_state,
            "ulpes_msgs/msg/Interaction": wire.interaction}[type_name]
    decoder = compile_flat_decoder(type_name, message_definition(type_name))
    values = ({"name": ["a"], "position": [1.0]} if type_name.startswith("sensor")
              else {"command_accepted": True})
    valid = m.cdr(type_name, header={"stamp": stamp(2.5), "frame_id": "base"}, **values)
    rng = np.random.default_rng(0)
    for tail in range(0, 24):
        for fill in (bytes(tail), rng.bytes(tail)):
            payload = valid + fill
            try:
                read(payload)
                graph_takes = True
            except wire.WireError:
                graph_takes = False
            assert decoder.decodes(payload) == graph_takes, (tail, fill)
    for payload in (valid[:-4], valid[:17], b"\x00\x07" + valid[2:], b"\x01" + valid[1:]):
        assert not decoder.decodes(payload)
    assert decoder.decode(valid) is not None and decoder.decode(b"\x00\x00" + valid[2:]) is None
