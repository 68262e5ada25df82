"""Read a bag (folder with metadata.yaml, or a bare .mcap) without ROS: topics, counts, run
information, decoded messages and per-topic numpy columns.

Messages are decoded from the ``ros2msg`` schemas stored in the bag itself (columns: compiled
struct readers, :mod:`ulpes_record.cdr_columns`; objects and the rest: mcap_ros2), so a copied
bag reads on a machine with no ROS and no ulpes_msgs. Files are read front to back; a file cut
off by a crash (no summary, no footer, a half-written last chunk) yields every complete chunk
and sets :attr:`Bag.truncated`.

    >>> bag = Bag("runs/case1")                              # doctest: +SKIP
    >>> bag.topics["/ulpes/inner/state"].count
    >>> cols = bag.columns(["/ulpes/inner/state"])["/ulpes/inner/state"]
    >>> cols["tracking_error[0]"], cols["header.stamp"]      # numpy arrays, stamps in s
"""
from __future__ import annotations

import io
import json
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lz4.frame
import numpy as np
import yaml
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from .cdr_columns import compile_flat_decoder, rows_to_columns

RUN_METADATA = "ulpes_sim.run"
RECORDING_METADATA = "ulpes_sim.recording"
SCENARIO_ATTACHMENT = "scenario.yaml"

# What a half-written last record can raise (short read, garbage length, broken zstd frame).
_TRUNCATION_ERRORS = (McapError, EOFError, struct.error, ValueError, zstandard.ZstdError,
                      RuntimeError, MemoryError)


@dataclass
class TopicInfo:
    name: str
    type: str
    count: int = 0
    offered_qos_profiles: list = field(default_factory=list)
    definition: str = ""


def find_mcap(path: str | Path) -> Path:
    """The .mcap of a bag folder (as listed in metadata.yaml), or ``path`` if it is a file."""
    path = Path(path)
    if path.is_file():
        return path
    if not path.is_dir():
        raise FileNotFoundError(f"no bag at {path}")
    meta = path / "metadata.yaml"
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            for rel in info.get("relative_file_paths") or []:
                if (path / rel).is_file():
                    return path / rel
        except (yaml.YAMLError, KeyError, TypeError):
            pass  # a damaged metadata.yaml: look for the file itself
    files = sorted(path.glob("*.mcap"))
    if not files:
        raise FileNotFoundError(f"{path} holds no .mcap file")
    return files[0]


def flatten_parameters(tree: dict, prefix: str = "") -> dict[str, Any]:
    """Nested YAML dicts -> dotted ROS parameter names (``funnel: {settling_time: 1}`` ->
    ``funnel.settling_time``)."""
    out: dict[str, Any] = {}
    for key, value in (tree or {}).items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten_parameters(value, name + "."))
        else:
            out[name] = value
    return out


def parse_params_file(text: str) -> dict[str, dict[str, Any]]:
    """A ROS 2 params file -> {node name: {dotted parameter: value}}.

    Node keys may carry a namespace (``/ulpes/plant``) or be a wildcard (``/**``); they are keyed
    by their last name component, wildcard entries under ``"*"``."""
    doc = yaml.safe_load(text) or {}
    out: dict[str, dict[str, Any]] = {}
    if not isinstance(doc, dict):
        return out
    for node_key, section in doc.items():
        if not isinstance(section, dict):
            continue
        params = section.get("ros__parameters", section)
        if not isinstance(params, dict):
            continue
        name = str(node_key).strip("/").split("/")[-1]
        name = "*" if name in ("**", "*", "") else name
        out.setdefault(name, {}).update(flatten_parameters(params))
    return out


def _is_time(obj: Any) -> bool:
    slots = getattr(obj, "__slots__", None)
    return slots is not None and tuple(slots) == ("sec", "nanosec")


def flatten_message(msg: Any, prefix: str = "", out: dict | None = None) -> dict[str, Any]:
    """A decoded message -> {``field.sub[i]``: leaf value}. builtin_interfaces Time/Duration
    become float seconds (``header.stamp``); arrays are indexed (``position[0]``)."""
    if out is None:
        out = {}
    if _is_time(msg):
        out[prefix] = (msg.sec * 1_000_000_000 + msg.nanosec) / 1e9
        return out
    slots = getattr(msg, "__slots__", None)
    if slots is not None:
        for name in slots:
            flatten_message(getattr(msg, name), f"{prefix}.{name}" if prefix else name, out)
        return out
    if isinstance(msg, (list, tuple, np.ndarray)) and not isinstance(msg, (bytes, bytearray)):
        for i, item in enumerate(msg):
            flatten_message(item, f"{prefix}[{i}]", out)
        return out
    if isinstance(msg, (bytes, bytearray)):
        for i, item in enumerate(msg):
            out[f"{prefix}[{i}]"] = item
        return out
    out[prefix] = msg
    return out


def _column(values: list) -> np.ndarray:
    """One column from per-message values (None where a message lacked the field)."""
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, (bool, np.bool_)) for v in present):
        if len(present) == len(values):
            return np.array(values, dtype=bool)
        return np.array([np.nan if v is None else float(v) for v in values])
    if present and all(isinstance(v, (int, float, np.integer, np.floating)) for v in present):
        if len(present) == len(values) and all(isinstance(v, (int, np.integer)) for v in present):
            return np.array(values, dtype=np.int64)
        return np.array([np.nan if v is None else float(v) for v in values], dtype=float)
    return np.array(["" if v is None else v for v in values], dtype=object)


def columns_from_rows(rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    keys: dict[str, None] = {}
    for row in rows:
        for k in row:
            keys.setdefault(k, None)
    return {k: _column([row.get(k) for row in rows]) for k in keys}


_U16 = struct.Struct("<H").unpack_from
_U64 = struct.Struct("<Q").unpack_from
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE = 0x03, 0x04, 0x05


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        return zstandard.ZstdDecompressor().decompress(chunk.data,
                                                       max_output_size=chunk.uncompressed_size)
    if chunk.compression == "lz4":
        return lz4.frame.decompress(chunk.data)
    if chunk.compression == "":
        return chunk.data
    raise McapError(f"unsupported chunk compression {chunk.compression!r}")


class Bag:
    """A recorded bag (see module docstring). Reads lazily; every message query rescans the
    file (cheap next to decoding)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.mcap_path = find_mcap(self.path)
        self.folder = self.path if self.path.is_dir() else None
        self._scanned = False
        self._truncated = False
        self._truncation_error: str | None = None
        self.header: Header | None = None
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._counts: dict[int, int] = {}
        self._ranges: dict[int, list[int]] = {}
        self._start: int | None = None
        self._end: int | None = None
        self._metadata: dict[str, dict[str, str]] = {}
        self._attachments: dict[str, Attachment] = {}
        self._decoders = DecoderFactory()

    # --- scanning ------------------------------------------------------------------------------
    def events(self, topics: Iterable[str] | None = None) -> Iterator[tuple]:
        """The file front to back as ``("message", channel, log_time_ns, cdr | None)`` (cdr only
        for ``topics``; all if None), ``("schema", Schema)``, ``("channel", Channel)`` and
        ``("record", other record)``. Chunks are split here with ``struct`` (not one Python object
        per message: ~10x faster). Stops quietly where a crashed writer's file ends and sets
        :attr:`truncated`."""
        wanted = None if topics is None else set([topics] if isinstance(topics, str) else topics)
        channels: dict[int, Channel] = {}
        keep: set[int] = set()
        complete = False
        error = None

        def add_channel(ch: Channel) -> None:
            if ch.id not in channels:
                channels[ch.id] = ch
                if wanted is None or ch.topic in wanted:
                    keep.add(ch.id)

        with open(self.mcap_path, "rb") as f:
            try:
                for record in StreamReader(f, emit_chunks=True, record_size_limit=1 << 31).records:
                    if isinstance(record, Chunk):
                        buf = _decompress(record)
                        pos, end = 0, len(buf)
                        while pos + 9 <= end:
                            op = buf[pos]
                            body = pos + 9
                            nxt = body + _U64(buf, pos + 1)[0]
                            if nxt > end:
                                raise McapError("chunk record overruns its chunk")
                            if op == _OP_MESSAGE:
                                cid = _U16(buf, body)[0]
                                ch = channels.get(cid)
                                if ch is None:
                                    raise McapError(f"message on unknown channel {cid}")
                                yield ("message", ch, _U64(buf, body + 6)[0],
                                       buf[body + 22:nxt] if cid in keep else None)
                            elif op == _OP_SCHEMA:
                                schema = Schema.read(ReadDataStream(io.BytesIO(buf[body:nxt])))
                                yield ("schema", schema)
                            elif op == _OP_CHANNEL:
                                ch = Channel.read(ReadDataStream(io.BytesIO(buf[body:nxt])))
                                add_channel(ch)
                                yield ("channel", ch)
                            pos = nxt
                    elif isinstance(record, Message):  # an unchunked file
                        ch = channels.get(record.channel_id)
                        if ch is None:
                            raise McapError(f"message on unknown channel {record.channel_id}")
                        yield ("message", ch, record.log_time,
                               record.data if ch.id in keep else None)
                    elif isinstance(record, Schema):
                        yield ("schema", record)
                    elif isinstance(record, Channel):
                        add_channel(record)
                        yield ("channel", record)
                    else:
                        if isinstance(record, Footer):
                            complete = True
                        yield ("record", record)
            except _TRUNCATION_ERRORS as exc:
                error = f"{type(exc).__name__}: {exc}"
        self._truncated, self._truncation_error = not complete, error

    def _scan(self) -> None:
        if self._scanned:
            return
        counts: dict[int, int] = {}
        ranges: dict[int, list[int]] = {}
        for event in self.events(()):
            kind = event[0]
            if kind == "message":
                cid, t = event[1].id, event[2]
                counts[cid] = counts.get(cid, 0) + 1
                r = ranges.get(cid)
                if r is None:
                    ranges[cid] = [t, t]
                elif t < r[0]:
                    r[0] = t
                elif t > r[1]:
                    r[1] = t
            elif kind == "schema":
                self._schemas.setdefault(event[1].id, event[1])
            elif kind == "channel":
                self._channels.setdefault(event[1].id, event[1])
            else:
                record = event[1]
                if isinstance(record, Metadata):
                    self._metadata.setdefault(record.name, dict(record.metadata))
                elif isinstance(record, Attachment):
                    self._attachments.setdefault(record.name, record)
                elif isinstance(record, Header):
                    self.header = record
        self._counts, self._ranges = counts, ranges
        self._start = min((r[0] for r in ranges.values()), default=None)
        self._end = max((r[1] for r in ranges.values()), default=None)
        self._scanned = True

    @property
    def truncated(self) -> bool:
        """True if the file has no footer (the writer was killed): read up to the damage."""
        self._scan()
        return self._truncated

    @property
    def truncation_error(self) -> str | None:
        """What stopped the reading of a truncated file (None if it just ended)."""
        self._scan()
        return self._truncation_error

    def time_range_ns(self, topic: str) -> tuple[int, int] | None:
        """(first, last) log time of a topic's messages, or None."""
        self._scan()
        spans = [self._ranges[c] for c, ch in self._channels.items()
                 if ch.topic == topic and c in self._ranges]
        if not spans:
            return None
        return min(s[0] for s in spans), max(s[1] for s in spans)

    # --- what is in the bag --------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, TopicInfo]:
        self._scan()
        out: dict[str, TopicInfo] = {}
        for cid, ch in self._channels.items():
            schema = self._schemas.get(ch.schema_id)
            info = out.get(ch.topic)
            if info is None:
                qos_text = ch.metadata.get("offered_qos_profiles", "")
                try:
                    qos = (yaml.safe_load(qos_text) or []) if qos_text else []
                except yaml.YAMLError:
                    qos = []
                info = out[ch.topic] = TopicInfo(
                    ch.topic, schema.name if schema else "", 0, qos,
                    schema.data.decode(errors="replace") if schema else "")
            info.count += self._counts.get(cid, 0)
        return out

    @property
    def message_count(self) -> int:
        self._scan()
        return sum(self._counts.values())

    @property
    def start_ns(self) -> int | None:
        self._scan()
        return self._start

    @property
    def end_ns(self) -> int | None:
        self._scan()
        return self._end

    @property
    def duration_s(self) -> float:
        self._scan()
        return 0.0 if self._start is None else (self._end - self._start) / 1e9

    @property
    def metadata_records(self) -> dict[str, dict[str, str]]:
        self._scan()
        return dict(self._metadata)

    @property
    def attachments(self) -> dict[str, bytes]:
        self._scan()
        return {name: a.data for name, a in self._attachments.items()}

    @property
    def run_info(self) -> dict[str, Any]:
        """The run metadata (``ulpes_sim.run``): the recorder's keys, then the run_info JSON."""
        raw = dict(self.metadata_records.get(RUN_METADATA, {}))
        text = raw.pop("run_info", "")
        out: dict[str, Any] = dict(raw)
        try:
            extra = json.loads(text) if text else {}
        except ValueError:
            extra = {}
        if isinstance(extra, dict):
            out.update(extra)
        return out

    @property
    def recording_info(self) -> dict[str, str]:
        """Written by the recorder at a clean close (absent after a crash)."""
        return self.metadata_records.get(RECORDING_METADATA, {})

    @property
    def scenario_yaml(self) -> str | None:
        data = self.attachments.get(SCENARIO_ATTACHMENT)
        return None if data is None else data.decode(errors="replace")

    @property
    def scenario_parameters(self) -> dict[str, dict[str, Any]]:
        text = self.scenario_yaml
        if not text:
            return {}
        try:
            return parse_params_file(text)
        except yaml.YAMLError:
            return {}

    def parameter(self, node: str, name: str, default: Any = None) -> Any:
        """A node's parameter from the stored scenario (node section, then ``/**``), or default."""
        params = self.scenario_parameters
        for section in (node, "*"):
            if name in params.get(section, {}):
                return params[section][name]
        return default

    @property
    def scenario_name(self) -> str:
        return str(self.run_info.get("scenario_name") or self.run_info.get("scenario") or "")

    @property
    def metadata_yaml(self) -> dict | None:
        if self.folder is None or not (self.folder / "metadata.yaml").is_file():
            return None
        try:
            return yaml.safe_load((self.folder / "metadata.yaml").read_text())
        except yaml.YAMLError:
            return None

    # --- messages ------------------------------------------------------------------------------
    def raw_messages(self, topics: Iterable[str] | None = None
                     ) -> Iterator[tuple[str, str, int, bytes]]:
        """``(topic, type, log_time_ns, cdr)`` in file order."""
        schemas: dict[int, Schema] = {}
        for event in self.events(topics):
            if event[0] == "message":
                if event[3] is not None:
                    ch = event[1]
                    schema = schemas.get(ch.schema_id)
                    yield ch.topic, schema.name if schema else "", event[2], event[3]
            elif event[0] == "schema":
                schemas.setdefault(event[1].id, event[1])

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
        """``(topic, log_time_ns, decoded message)`` in file order (mcap_ros2 objects)."""
        schemas: dict[int, Schema] = {}
        decoders: dict[int, Any] = {}
        for event in self.events(topics):
            if event[0] == "message":
                ch, t, data = event[1], event[2], event[3]
                if data is None:
                    continue
                decode = decoders.get(ch.id)
                if decode is None:
                    decode = self._decoders.decoder_for(ch.message_encoding,
                                                        schemas.get(ch.schema_id))
                    if decode is None:
                        raise McapError(f"no ros2msg/cdr decoder for {ch.topic}")
                    decoders[ch.id] = decode
                yield ch.topic, t, decode(data)
            elif event[0] == "schema":
                schemas.setdefault(event[1].id, event[1])

    def columns(self, topics: Iterable[str] | None = None) -> dict[str, dict[str, np.ndarray]]:
        """Per topic: ``{"log_time": s, "<flattened field>": array, ...}`` (numpy arrays; Time
        fields as float s; strings as object arrays; NaN where a variable-length array was
        shorter). Topics asked for but absent map to ``{}``."""
        if isinstance(topics, str):
            topics = [topics]
        schemas: dict[int, Schema] = {}
        fast: dict[str, Any] = {}       # topic -> FlatDecoder | None
        rows: dict[str, list] = {}
        times: dict[str, list[int]] = {}
        slow: dict[str, list[tuple[int, bytes, Channel]]] = {}
        for event in self.events(topics):
            if event[0] == "message":
                ch, t, data = event[1], event[2], event[3]
                if data is None:
                    continue
                topic = ch.topic
                if topic not in fast:
                    schema = schemas.get(ch.schema_id)
                    fast[topic] = (compile_flat_decoder(schema.name, schema.data.decode())
                                   if schema is not None and schema.encoding == "ros2msg"
                                   and ch.message_encoding == "cdr" else None)
                    rows[topic], times[topic] = [], []
                decoder = fast[topic]
                row = decoder.decode(data) if decoder is not None else None
                if row is None:
                    slow.setdefault(topic, []).append((t, data, ch))
                else:
                    rows[topic].append(row)
                    times[topic].append(t)
            elif event[0] == "schema":
                schemas.setdefault(event[1].id, event[1])
        out: dict[str, dict[str, np.ndarray]] = {}
        for topic, decoder in fast.items():
            if topic in slow:  # unsupported type or a big-endian message: generic path
                out[topic] = self._slow_columns(topic, rows[topic], times[topic], decoder,
                                                slow[topic], schemas)
                continue
            cols = {"log_time": np.array(times[topic], dtype=np.int64) / 1e9}
            cols.update(rows_to_columns(decoder, rows[topic]))
            out[topic] = cols
        for topic in topics or []:
            out.setdefault(topic, {})
        return out

    def _slow_columns(self, topic, fast_rows, fast_times, decoder, slow, schemas):
        entries = []
        if decoder is not None:  # re-expand the rows the fast decoder handled
            cols = rows_to_columns(decoder, fast_rows)
            names = list(cols)
            for i, t in enumerate(fast_times):
                entries.append((t, {n: cols[n][i].item() if hasattr(cols[n][i], "item")
                                    else cols[n][i] for n in names}))
        for t, data, ch in slow:
            decode = self._decoders.decoder_for(ch.message_encoding, schemas.get(ch.schema_id))
            if decode is None:
                raise McapError(f"no ros2msg/cdr decoder for {topic}")
            entries.append((t, flatten_message(decode(data))))
        entries.sort(key=lambda e: e[0])  # file order of the two groups merged by log time
        out = {"log_time": np.array([e[0] for e in entries], dtype=np.int64) / 1e9}
        out.update(columns_from_rows([e[1] for e in entries]))
        return out

    def summary(self) -> dict[str, Any]:
        """What ``inspect_bag.py info`` prints, JSON-serialisable."""
        topics = self.topics
        return {
            "path": str(self.path), "file": str(self.mcap_path),
            "library": self.header.library if self.header else "",
            "complete": not self.truncated,
            **({"truncation": self.truncation_error} if self.truncated else {}),
            "start_s": None if self.start_ns is None else self.start_ns / 1e9,
            "end_s": None if self.end_ns is None else self.end_ns / 1e9,
            "duration_s": self.duration_s, "message_count": self.message_count,
            "topics": {t.name: {"type": t.type, "count": t.count} for t in topics.values()},
            "scenario_name": self.scenario_name, "run_info": self.run_info,
            "recording": self.recording_info,
            "attachments": {n: len(d) for n, d in self.attachments.items()},
        }


def open_bag(path: str | Path) -> Bag:
    return path if isinstance(path, Bag) else Bag(path)


def read_columns(path: str | Path | Bag, topics: Iterable[str] | None = None
                 ) -> dict[str, dict[str, np.ndarray]]:
    return open_bag(path).columns(topics)


def repair(src: str | Path, dst: str | Path) -> Path:
    """Copy a (possibly crash-truncated) bag into a new, complete bag folder ``dst`` (summary,
    footer, exact metadata.yaml) that rosbags, Foxglove and ``mcap`` tools open directly."""
    from .bag_writer import BagWriter  # writer imports only mcap/yaml, still ROS-free

    bag = Bag(src)
    topics = bag.topics
    channels: dict[str, int] = {}
    with BagWriter(dst) as out:
        for name, data in bag.metadata_records.items():
            if name != "rosbag2":
                out.add_metadata(name, data)
        for name, att in bag._attachments.items():
            out.add_attachment(name, att.data, att.media_type, att.log_time, att.create_time)
        run = bag.run_info
        out.set_custom_data({k: run[k] for k in ("scenario_name", "law", "seed") if k in run})
        for topic, type_name, t, data in bag.raw_messages():
            if topic not in channels:
                info = topics[topic]
                channels[topic] = out.add_topic(topic, type_name, info.offered_qos_profiles,
                                                definition=info.definition)
            out.write(channels[topic], t, data)
        for topic, info in topics.items():  # topics that never got a message
            if topic not in channels and info.type:
                channels[topic] = out.add_topic(topic, info.type, info.offered_qos_profiles,
                                                definition=info.definition)
    return Path(dst)
