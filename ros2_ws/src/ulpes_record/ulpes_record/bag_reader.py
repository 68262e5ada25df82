"""Read a bag (folder with metadata.yaml, or a bare .mcap) without ROS: topics, counts, run
information, decoded messages and per-topic numpy columns.

Messages are decoded from the ``ros2msg`` schemas stored in the bag itself, so a copied bag reads
on a machine with no ROS and no ulpes_msgs.

How a complete file is read: the summary section at its end (found from the footer) gives the
schemas, channels, message counts and time span (statistics), where each chunk is (chunk
indexes) and where each attachment and metadata record is (their indexes): nothing else is read
to answer :attr:`Bag.topics`, :attr:`Bag.run_info` or :attr:`Bag.scenario_yaml`. The message
indexes after each chunk give every message's log time and offset in its decompressed chunk.
:meth:`Bag.columns` decompresses each chunk that holds a wanted topic once (zstd or lz4, native
codecs), gathers each topic's payloads into one array with numpy (their records found by those
offsets), and reads a topic whose messages share one CDR layout with one structured dtype
(:class:`ulpes_record.cdr_columns.FixedLayout`); a topic of variable layout (strings or
sequences whose lengths change) is decoded message by message (compiled struct readers, or
mcap_ros2 for sequences of messages). Columns are kept: asking again for a topic reads nothing.

A message that does not decode (the recorder stores what came, an outside publisher's garbage
too: too short or long for its layout, not plain CDR, a string or sequence past its end, more
bytes after it than padding) is dropped from the columns and counted (:attr:`Bag.undecodable`);
the others keep their layout's one structured array (those of another size or byte order that
do decode are decoded one by one and put in their places).

A file cut off by a crash (no summary, no footer, a half-written last chunk) is read front to
back instead: every complete chunk, and :attr:`Bag.truncated` says so (with
:attr:`Bag.truncation_error`); so is a file whose summary is missing, inconsistent or points at
damage.

    >>> bag = Bag("runs/case1")                              # doctest: +SKIP
    >>> bag.topics["/ulpes/inner/state"].count
    >>> cols = bag.columns(["/ulpes/inner/state"])["/ulpes/inner/state"]
    >>> cols["tracking_error[0]"], cols["header.stamp"]      # numpy arrays, stamps in s
"""
from __future__ import annotations

import dataclasses
import io
import json
import os
import struct
import zlib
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
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap_ros2.decoder import DecoderFactory

from .cdr_columns import DECODE_ERRORS, common_layout, compile_flat_decoder, rows_to_columns

RUN_METADATA = "ulpes_sim.run"
RECORDING_METADATA = "ulpes_sim.recording"
SCENARIO_ATTACHMENT = "scenario.yaml"

# libyaml's parser where PyYAML has it (same constructor and resolver, so the same values; the
# stored scenario's parse is ~15x faster), else PyYAML's own.
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def _yaml(text: str):
    return yaml.load(text, Loader=_YAML_LOADER)  # noqa: S506 (a safe loader)


# What a damaged or half-written record can raise (short read, garbage length, broken zstd or
# lz4 frame, an offset outside its chunk).
_TRUNCATION_ERRORS = (McapError, EOFError, struct.error, ValueError, zstandard.ZstdError,
                      RuntimeError, MemoryError, IndexError)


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
            info = _yaml(meta.read_text())["rosbag2_bagfile_information"]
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
    doc = _yaml(text) or {}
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


def lookup_parameter(params: dict[str, dict[str, Any]], node: str, name: str,
                     default: Any = None) -> Any:
    """A node's parameter in a parsed parameter file: its section, then ``/**``, else default."""
    for section in (node, "*"):
        if name in params.get(section, {}):
            return params[section][name]
    return default


def run_info_of(metadata: dict[str, dict[str, str]]) -> dict[str, Any]:
    """The run metadata (``ulpes_sim.run``) of a bag's metadata records: the recorder's keys,
    then the run_info JSON."""
    raw = dict(metadata.get(RUN_METADATA, {}))
    text = raw.pop("run_info", "")
    out: dict[str, Any] = dict(raw)
    try:
        extra = json.loads(text) if text else {}
    except ValueError:
        extra = {}
    if isinstance(extra, dict):
        out.update(extra)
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


# --- MCAP records ---------------------------------------------------------------------------------
MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_ATTACHMENT, _OP_ATTACHMENT_INDEX = 7, 8, 9, 10
_OP_STATISTICS, _OP_METADATA, _OP_METADATA_INDEX = 11, 12, 13
_OP_SUMMARY_OFFSET, _OP_DATA_END = 14, 15
_RECORD_CLASSES = {_OP_HEADER: Header, _OP_FOOTER: Footer, _OP_SCHEMA: Schema,
                   _OP_CHANNEL: Channel, _OP_MESSAGE_INDEX: MessageIndex,
                   _OP_CHUNK_INDEX: ChunkIndex, _OP_ATTACHMENT: Attachment,
                   _OP_ATTACHMENT_INDEX: AttachmentIndex, _OP_STATISTICS: Statistics,
                   _OP_METADATA: Metadata, _OP_METADATA_INDEX: MetadataIndex,
                   _OP_SUMMARY_OFFSET: SummaryOffset, _OP_DATA_END: DataEnd}
_RECORD_HEAD = struct.Struct("<BQ")  # opcode, body length
# Message record: opcode, length, channel id, sequence, log time, publish time; then the data.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_DATA = _MESSAGE_HEAD.size  # 31: offset of the payload in a message record
_CHUNK_HEAD = struct.Struct("<QQQII")  # start, end, uncompressed size, crc, compression length
_FOOTER_SIZE = 9 + 20  # opcode, length, summary start, summary offset start, summary crc
_U16 = struct.Struct("<H").unpack_from
_U64 = struct.Struct("<Q").unpack_from
_INDEX_ENTRY = np.dtype([("log_time", "<u8"), ("offset", "<u8")])
_MESSAGE_RECORD = np.dtype({"names": ["opcode", "length", "channel", "log_time"],
                            "formats": ["u1", "<u8", "<u2", "<u8"], "offsets": [0, 1, 9, 15],
                            "itemsize": _MESSAGE_DATA})
_SKIPPED_IN_SCAN = frozenset({_OP_MESSAGE_INDEX, _OP_CHUNK_INDEX, _OP_ATTACHMENT_INDEX,
                              _OP_STATISTICS, _OP_METADATA_INDEX, _OP_SUMMARY_OFFSET,
                              _OP_DATA_END})
#: Up to this size decompressed, a Bag keeps its decompressed chunks (a 40 s run's bag: ~50 MB),
#: so the figures after the metrics decompress nothing again; a larger bag is decompressed again
#: at each read.
CHUNK_CACHE_BYTES = 256 << 20


def _parse(cls, body):
    return cls.read(ReadDataStream(io.BytesIO(body)))


def _items(buf: bytes, size: int) -> np.ndarray:
    """``buf`` as ``size``-byte items starting at every byte offset: indexing it with offsets
    copies those bytes out, one item a record (numpy copies each item whole)."""
    return np.ndarray((len(buf) - size + 1,), dtype=f"V{size}", buffer=buf, strides=(1,))


@dataclass
class _ChunkRef:
    """Where a chunk's records are in the file (``offset``, ``length``: compressed bytes) and
    what they decompress to. The scan of a file with messages outside chunks adds one for the
    whole file, uncompressed: those messages' offsets are file offsets."""

    offset: int
    length: int
    compression: str
    size: int


def _chunk_ref(body: bytes, body_offset: int) -> _ChunkRef:
    """The _ChunkRef of a Chunk record whose body starts at file offset ``body_offset``."""
    _start, _end, size, _crc, name_length = _CHUNK_HEAD.unpack_from(body, 0)
    pos = _CHUNK_HEAD.size + name_length
    compression = str(body[_CHUNK_HEAD.size:pos], "utf-8")
    (length,) = _U64(body, pos)
    if pos + 8 + length > len(body):
        raise McapError("chunk data overruns its record")
    return _ChunkRef(body_offset + pos + 8, length, compression, size)


def _decompress(ref: _ChunkRef, data, zstd: zstandard.ZstdDecompressor) -> bytes:
    if ref.compression == "zstd":
        out = zstd.decompress(data, max_output_size=ref.size)
    elif ref.compression == "lz4":
        out = lz4.frame.decompress(data)
    elif ref.compression == "":
        out = bytes(data)
    else:
        raise McapError(f"unsupported chunk compression {ref.compression!r}")
    if len(out) != ref.size:
        raise McapError(f"a chunk decompressed to {len(out)} bytes, its record says {ref.size}")
    return out


class _WalkState:
    complete = False
    error: str | None = None


def _file_records(f, size: int, state: _WalkState, skip: frozenset = frozenset()
                  ) -> Iterator[tuple[int, int, bytes | None]]:
    """``(opcode, file offset, body)`` front to back up to the footer (body None for opcodes in
    ``skip``: not read). Where the file ends early or a length is impossible, stops and says
    why in ``state.error``; ``state.complete`` once the footer is read."""
    if f.read(8) != MAGIC:
        state.error = "not an MCAP file (its first bytes are not the MCAP magic)"
        return
    pos = 8
    while True:
        head = f.read(9)
        if len(head) < 9:
            state.error = (f"no footer: the file ends at byte {pos} (the writer did not close "
                           f"it)" if not head else f"the file ends inside the record at {pos}")
            return
        op, n = _RECORD_HEAD.unpack(head)
        if pos + 9 + n > size:
            state.error = (f"the record at byte {pos} (opcode 0x{op:02x}, {n} bytes) runs past "
                           f"the end of the file ({size} bytes)")
            return
        if op in skip:
            f.seek(n, 1)
            body = None
        else:
            body = f.read(n)
        yield op, pos, body
        pos += 9 + n
        if op == _OP_FOOTER:
            state.complete = True
            return


class _Index:
    """Where everything in the file is: from its summary section (``source`` "summary") or from
    a front-to-back scan ("scan"). ``entries``: per channel id, the chunk numbers, record
    offsets in the decompressed chunk and log times of its messages, in file order (None until
    read: the summary path reads the message indexes only when messages are asked for)."""

    def __init__(self, source: str):
        self.source = source
        self.header: Header | None = None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.counts: dict[int, int] = {}
        self.start: int | None = None
        self.end: int | None = None
        self.chunks: list[_ChunkRef] = []
        self.chunk_indexes: list[ChunkIndex] = []
        self.entries: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] | None = None
        self.metadata: dict[str, dict[str, str]] | None = None
        self.metadata_indexes: list[MetadataIndex] = []
        self.attachments: dict[str, Attachment] | None = None
        self.attachment_indexes: list[AttachmentIndex] = []
        self.complete = True
        self.error: str | None = None

    def set_entries(self, per: dict[int, list]) -> None:
        """``per``: channel id -> list of (chunk number, offsets, log times) parts."""
        entries = {}
        for cid, parts in per.items():
            chunk = np.repeat(np.array([p[0] for p in parts], dtype=np.int64),
                              [len(p[1]) for p in parts])
            offset = np.concatenate([np.asarray(p[1], dtype=np.int64) for p in parts])
            times = np.concatenate([np.asarray(p[2], dtype=np.uint64) for p in parts])
            step_chunk, step_offset = np.diff(chunk), np.diff(offset)
            if not np.all((step_chunk > 0) | ((step_chunk == 0) & (step_offset > 0))):
                order = np.lexsort((offset, chunk))  # indexes need not be in file order
                chunk, offset, times = chunk[order], offset[order], times[order]
            entries[cid] = (chunk, offset, times.astype(np.int64))
        self.entries = entries


def _walk_chunk(buf: bytes, k: int, index: _Index, per: dict[int, list]) -> str | None:
    """Record the messages of decompressed chunk ``k`` in ``per`` (as _Index.set_entries takes
    them) and its schemas and channels in ``index``; what stopped the walk, or None."""
    lists: dict[int, tuple[list, list]] = {}
    pos, end = 0, len(buf)
    error = None
    while pos + 9 <= end:
        op = buf[pos]
        nxt = pos + 9 + _U64(buf, pos + 1)[0]
        if nxt > end:
            error = "chunk record overruns its chunk"
            break
        if op == _OP_MESSAGE:
            cid = _U16(buf, pos + 9)[0]
            entry = lists.get(cid)
            if entry is None:
                if cid not in index.channels:
                    error = f"message on unknown channel {cid}"
                    break
                entry = lists[cid] = ([], [])
            entry[0].append(pos)
            entry[1].append(_U64(buf, pos + 15)[0])
        elif op == _OP_SCHEMA:
            schema = _parse(Schema, buf[pos + 9:nxt])
            index.schemas.setdefault(schema.id, schema)
        elif op == _OP_CHANNEL:
            channel = _parse(Channel, buf[pos + 9:nxt])
            index.channels.setdefault(channel.id, channel)
        pos = nxt
    for cid, (offsets, times) in lists.items():
        per.setdefault(cid, []).append((k, offsets, times))
    return error


class _Payloads:
    """One topic's messages gathered from the chunks, in file order: log times, channel ids and
    the payloads: those of the most common size as numpy void items of that size (``rows``,
    messages number ``at``), the others as bytes (``others``: (message number, payload))."""

    def __init__(self, times: np.ndarray, cids: np.ndarray, rows: np.ndarray | None = None,
                 at: np.ndarray | None = None, others: list[tuple[int, bytes]] | None = None):
        self.times, self.cids = times, cids
        self.rows, self.at = rows, at
        self.others = others or []

    def payloads(self) -> list[bytes]:
        out: list = [None] * len(self.times)
        if self.rows is not None:
            for i, row in zip(self.at.tolist(), self.rows, strict=True):
                out[i] = row.tobytes()
        for i, data in self.others:
            out[i] = data
        return out


def _placed(column: np.ndarray, at: np.ndarray, values: list, extra_at: np.ndarray, n: int
            ) -> np.ndarray | None:
    """``column`` (a layout's, of the messages ``at``) with ``values`` (decoded one by one) at
    ``extra_at``: the column the per-message decoder makes of them all, or None where that is
    not sure (integers that would change its dtype: the caller decodes message by message)."""
    dtype = column.dtype
    if dtype == np.int64:
        if not all(type(v) is int and -(1 << 63) <= v < 1 << 63 for v in values):
            return None
    elif dtype.kind not in "fbO":
        return None  # uint64: the per-message decoder's dtype depends on every value
    out = np.empty(n, dtype=dtype)
    out[at] = column
    extra = np.empty(len(values), dtype=dtype)
    extra[:] = values
    out[extra_at] = extra
    return out


class Bag:
    """A recorded bag (see module docstring). Reads lazily: the summary (or the scan of a
    truncated file) on first use, each topic's columns once."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.mcap_path = find_mcap(self.path)
        self.folder = self.path if self.path.is_dir() else None
        self._index_: _Index | None = None
        self._fallback: str | None = None
        self._columns_cache: dict[str, dict[str, np.ndarray]] = {}
        self._undecodable: dict[str, int] = {}
        self._buffer: np.ndarray | None = None  # the decompressed chunks, see _held
        self._start = self._stop = self._filled = None
        self._topics: dict[str, TopicInfo] | None = None
        self._scenario_parameters: dict[str, dict[str, Any]] | None = None
        self._zstd = zstandard.ZstdDecompressor()
        self._decoders = DecoderFactory()

    # --- the index ---------------------------------------------------------------------------
    def _index(self) -> _Index:
        if self._index_ is None:
            self._index_ = self._from_summary() or self._scan()
        return self._index_

    def _fall_back(self, exc: BaseException) -> None:
        """The summary pointed at damage: read the file front to back instead (up to it)."""
        self._fallback = f"{type(exc).__name__}: {exc}"
        self._buffer = None  # the scan numbers chunks its own way
        self._topics = None
        self._index_ = None
        self._index_ = self._scan()

    def _from_summary(self) -> _Index | None:
        """The index from the summary section, or None when the file has no usable one (no
        footer, no summary, a CRC or count that does not add up, no chunk indexes)."""
        try:
            with open(self.mcap_path, "rb") as f:
                size = os.fstat(f.fileno()).st_size
                if size < 2 * len(MAGIC) + 9 + _FOOTER_SIZE:
                    return None
                head = f.read(len(MAGIC) + 9)
                if head[:8] != MAGIC or head[8] != _OP_HEADER:
                    return None
                header_length = _U64(head, 9)[0]
                if header_length > size:
                    return None
                header = _parse(Header, f.read(header_length))
                f.seek(size - _FOOTER_SIZE - len(MAGIC))
                tail = f.read(_FOOTER_SIZE + len(MAGIC))
                if tail[_FOOTER_SIZE:] != MAGIC or tail[0] != _OP_FOOTER or _U64(tail, 1)[0] != 20:
                    return None
                summary_start, _offsets_start, crc = struct.unpack_from("<QQI", tail, 9)
                summary_end = size - _FOOTER_SIZE - len(MAGIC)
                if not 8 <= summary_start <= summary_end:
                    return None
                f.seek(summary_start)
                data = f.read(summary_end - summary_start)
            if crc and zlib.crc32(tail[:_FOOTER_SIZE - 4], zlib.crc32(data)) != crc:
                return None
            index = _Index("summary")
            index.header = header
            stats = None
            pos = 0
            while pos + 9 <= len(data):
                op, n = _RECORD_HEAD.unpack_from(data, pos)
                body = data[pos + 9:pos + 9 + n]
                if op == _OP_SCHEMA:
                    schema = _parse(Schema, body)
                    index.schemas.setdefault(schema.id, schema)
                elif op == _OP_CHANNEL:
                    channel = _parse(Channel, body)
                    index.channels.setdefault(channel.id, channel)
                elif op == _OP_STATISTICS:
                    stats = _parse(Statistics, body)
                elif op == _OP_CHUNK_INDEX:
                    index.chunk_indexes.append(_parse(ChunkIndex, body))
                elif op == _OP_ATTACHMENT_INDEX:
                    index.attachment_indexes.append(_parse(AttachmentIndex, body))
                elif op == _OP_METADATA_INDEX:
                    index.metadata_indexes.append(_parse(MetadataIndex, body))
                pos += 9 + n
        except (OSError, *_TRUNCATION_ERRORS):
            return None
        counts = {cid: n for cid, n in stats.channel_message_counts.items() if n} if stats else {}
        if (stats is None or len(index.chunk_indexes) != stats.chunk_count
                or sum(counts.values()) != stats.message_count
                or (stats.message_count and not index.chunk_indexes)
                or len(index.attachment_indexes) != stats.attachment_count
                or len(index.metadata_indexes) != stats.metadata_count
                or any(cid not in index.channels for cid in counts)
                or any(ch.schema_id and ch.schema_id not in index.schemas
                       for ch in index.channels.values())):
            return None  # a summary that does not describe the file: read the file itself
        index.chunk_indexes.sort(key=lambda c: c.chunk_start_offset)
        for ci in index.chunk_indexes:
            offset = (ci.chunk_start_offset + 9 + _CHUNK_HEAD.size + len(ci.compression.encode())
                      + 8)
            index.chunks.append(_ChunkRef(offset, ci.compressed_size, ci.compression,
                                          ci.uncompressed_size))
        index.counts = {cid: counts.get(cid, 0) for cid in index.channels}
        if stats.message_count:
            index.start, index.end = stats.message_start_time, stats.message_end_time
        index.attachment_indexes.sort(key=lambda a: a.offset)
        index.metadata_indexes.sort(key=lambda m: m.offset)
        return index

    def _scan(self) -> _Index:
        """The index from reading the file front to back, up to where it ends or is damaged."""
        index = _Index("scan")
        index.metadata, index.attachments = {}, {}
        per: dict[int, list] = {}
        state = _WalkState()
        loose = None  # the whole-file _ChunkRef of messages outside chunks
        kept: list[bytes | None] = []  # the decompressed chunks, while they fit the budget
        kept_bytes = 0
        with open(self.mcap_path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            try:
                for op, pos, body in _file_records(f, size, state, _SKIPPED_IN_SCAN):
                    if op == _OP_CHUNK:
                        ref = _chunk_ref(body, pos + 9)
                        start = ref.offset - pos - 9
                        buf = _decompress(ref, memoryview(body)[start:start + ref.length],
                                          self._zstd)
                        k = len(index.chunks)
                        index.chunks.append(ref)
                        kept_bytes += len(buf)
                        kept.append(buf if kept_bytes <= CHUNK_CACHE_BYTES else None)
                        error = _walk_chunk(buf, k, index, per)
                        if error:
                            raise McapError(error)
                    elif op == _OP_MESSAGE:
                        cid, t = _U16(body, 0)[0], _U64(body, 6)[0]
                        if cid not in index.channels:
                            raise McapError(f"message on unknown channel {cid}")
                        if loose is None:
                            loose = len(index.chunks)
                            index.chunks.append(_ChunkRef(0, size, "", size))
                            kept.append(None)
                        per.setdefault(cid, []).append((loose, [pos], [t]))
                    elif op == _OP_SCHEMA:
                        schema = _parse(Schema, body)
                        index.schemas.setdefault(schema.id, schema)
                    elif op == _OP_CHANNEL:
                        channel = _parse(Channel, body)
                        index.channels.setdefault(channel.id, channel)
                    elif op == _OP_HEADER:
                        index.header = _parse(Header, body)
                    elif op == _OP_METADATA:
                        record = _parse(Metadata, body)
                        index.metadata.setdefault(record.name, dict(record.metadata))
                    elif op == _OP_ATTACHMENT:
                        record = _parse(Attachment, body)
                        index.attachments.setdefault(record.name, record)
            except _TRUNCATION_ERRORS as exc:
                state.complete = False
                state.error = f"{type(exc).__name__}: {exc}"
        index.set_entries(per)
        index.counts = {cid: len(index.entries[cid][0]) if cid in index.entries else 0
                        for cid in index.channels}
        times = [e[2] for e in index.entries.values() if len(e[2])]
        if times:
            index.start = min(int(t.min()) for t in times)
            index.end = max(int(t.max()) for t in times)
        index.complete, index.error = state.complete, state.error
        self._index_ = index
        if self._held():  # what the scan decompressed, in place
            view = memoryview(self._buffer)
            for k, buf in enumerate(kept):
                if buf is not None:
                    view[self._start[k]:self._stop[k]] = buf
                    self._filled[k] = True
        return index

    def _entries(self) -> dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]:
        index = self._index()
        if index.entries is None:
            try:
                self._read_message_indexes(index)
            except (OSError, *_TRUNCATION_ERRORS) as exc:
                self._fall_back(exc)
                index = self._index()
        return index.entries

    def _read_message_indexes(self, index: _Index) -> None:
        """Every message's chunk, offset and log time from the message index records after each
        chunk (a chunk written without them is decompressed and walked)."""
        per: dict[int, list] = {}
        with open(self.mcap_path, "rb") as f:
            for k, ci in enumerate(index.chunk_indexes):
                if not ci.message_index_length:
                    error = _walk_chunk(self._chunk(k), k, index, per)
                    if error:
                        raise McapError(error)
                    continue
                f.seek(ci.chunk_start_offset + ci.chunk_length)
                data = f.read(ci.message_index_length)
                pos = 0
                while pos + 9 <= len(data):
                    op, n = _RECORD_HEAD.unpack_from(data, pos)
                    if op == _OP_MESSAGE_INDEX:
                        cid, length = struct.unpack_from("<HI", data, pos + 9)
                        entries = np.frombuffer(data, _INDEX_ENTRY, length // 16, pos + 15)
                        per.setdefault(cid, []).append(
                            (k, entries["offset"], entries["log_time"]))
                    pos += 9 + n
        index.set_entries(per)
        counts = {cid: len(e[0]) for cid, e in index.entries.items() if len(e[0])}
        if counts != {cid: n for cid, n in index.counts.items() if n}:
            raise McapError("the message indexes do not count what the statistics count")

    # --- chunks ------------------------------------------------------------------------------
    def _held(self) -> bool:
        """Whether the bag keeps its decompressed chunks: in one buffer (``_buffer``), laid out
        in file order, each chunk decompressed into its place the first time it is needed. A
        bag larger than CHUNK_CACHE_BYTES decompressed is decompressed at each read instead."""
        if self._buffer is None:
            sizes = np.array([c.size for c in self._index().chunks], dtype=np.int64)
            if sizes.sum() > CHUNK_CACHE_BYTES:
                return False
            self._buffer = np.empty(int(sizes.sum()), dtype=np.uint8)  # not zeroed: filled
            self._stop = np.cumsum(sizes)
            self._start = self._stop - sizes
            self._filled = np.zeros(len(sizes), dtype=bool)
        return True

    def _compressed(self, ref: _ChunkRef) -> bytes:
        with open(self.mcap_path, "rb") as f:
            f.seek(ref.offset)
            data = f.read(ref.length)
        if len(data) != ref.length:
            raise McapError(f"the file ends inside the chunk at byte {ref.offset}")
        return data

    def _fill(self, k: int) -> None:
        """Decompress chunk ``k`` into its place in ``_buffer``."""
        ref = self._index().chunks[k]
        data = self._compressed(ref)
        view = memoryview(self._buffer)[self._start[k]:self._stop[k]]
        if ref.compression == "zstd":  # straight into place, no copy
            with self._zstd.stream_reader(data) as reader:
                got = 0
                while got < ref.size:
                    n = reader.readinto(view[got:])
                    if not n:
                        break
                    got += n
                if got != ref.size or reader.read(1):
                    raise McapError(f"the chunk at byte {ref.offset} does not decompress to "
                                    f"the {ref.size} bytes its record says")
        else:
            view[:] = _decompress(ref, data, self._zstd)
        self._filled[k] = True

    def _chunk(self, k: int) -> bytes | memoryview:
        """Chunk ``k`` decompressed."""
        if not self._held():
            return _decompress(self._index().chunks[k], self._compressed(
                self._index().chunks[k]), self._zstd)
        if not self._filled[k]:
            self._fill(k)
        return memoryview(self._buffer)[self._start[k]:self._stop[k]]

    def _decompressed(self, ks: np.ndarray) -> tuple[bytes | np.ndarray, np.ndarray, np.ndarray]:
        """Chunks ``ks`` decompressed, end to end in one buffer, and where each chunk starts and
        stops in it (indexed by chunk number)."""
        if self._held():
            for k in ks:
                if not self._filled[k]:
                    self._fill(int(k))
            return self._buffer, self._start, self._stop
        parts = [self._chunk(int(k)) for k in ks]
        sizes = np.array([len(p) for p in parts], dtype=np.int64)
        start = np.zeros(len(self._index().chunks), dtype=np.int64)
        stop = np.zeros(len(self._index().chunks), dtype=np.int64)
        stop[ks] = np.cumsum(sizes)
        start[ks] = stop[ks] - sizes
        return b"".join(parts), start, stop

    def _selected(self, cids: Iterable[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(chunk numbers, offsets, channel ids) of the messages of channels ``cids``, in file
        order."""
        entries = self._entries()
        parts = [(entries[c][0], entries[c][1], np.full(len(entries[c][0]), c))
                 for c in cids if c in entries]
        if not parts:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty, empty
        chunk, offset, cid = (np.concatenate(p) for p in zip(*parts, strict=True))
        if len(parts) > 1:
            order = np.lexsort((offset, chunk))
            chunk, offset, cid = chunk[order], offset[order], cid[order]
        return chunk, offset, cid

    def _gather(self, topics: dict[str, list[int]]) -> dict[str, _Payloads]:
        """Each topic's messages. Every chunk that holds one is decompressed once and the chunks
        are laid end to end in one buffer; each topic's record headers are then read and checked
        and its payloads gathered by a few numpy operations over all its messages (a view of
        the buffer with one item at every byte offset, indexed by the records' offsets)."""
        selected = {t: self._selected(cids) for t, cids in topics.items()}
        wanted = [s[0] for s in selected.values() if len(s[0])]
        ks = np.unique(np.concatenate(wanted)) if wanted else np.zeros(0, dtype=np.int64)
        buf, start, stop = self._decompressed(ks)
        view = memoryview(buf)
        out = {}
        for topic, (chunk, offset, cid) in selected.items():
            if not len(chunk):
                out[topic] = _Payloads(np.zeros(0, dtype=np.int64), cid)
                continue
            offs, end = start[chunk] + offset, stop[chunk]
            if np.any(offset < 0) or np.any(offs + _MESSAGE_DATA > end):
                raise McapError(f"a message index of {topic} points outside its chunk")
            heads = _items(buf, _MESSAGE_DATA)[offs].view(_MESSAGE_RECORD)
            lengths = heads["length"].astype(np.int64)
            if (np.any(heads["opcode"] != _OP_MESSAGE) or np.any(heads["channel"] != cid)
                    or np.any(lengths < _MESSAGE_DATA - 9) or np.any(offs + 9 + lengths > end)):
                raise McapError(f"a message index of {topic} points at no message")
            times = heads["log_time"].astype(np.int64)
            sizes = lengths - (_MESSAGE_DATA - 9)
            size = int(sizes[0])
            same = sizes == size
            if not same.all():  # the most common size (a few others: an outside publisher's)
                values, counts = np.unique(sizes, return_counts=True)
                size = int(values[np.argmax(counts)])
                same = sizes == size
            if not size:
                same[:] = False
            at = np.flatnonzero(same)
            rows = _items(buf, size)[offs[at] + _MESSAGE_DATA] if len(at) else None
            others = [(i, bytes(view[o + _MESSAGE_DATA:o + _MESSAGE_DATA + n]))
                      for i, o, n in zip(np.flatnonzero(~same).tolist(), offs[~same].tolist(),
                                         sizes[~same].tolist(), strict=True)]
            out[topic] = _Payloads(times, cid, rows, at if rows is not None else None, others)
        return out

    # --- scanning ------------------------------------------------------------------------------
    def events(self, topics: Iterable[str] | None = None) -> Iterator[tuple]:
        """The file front to back as ``("message", channel, log_time_ns, cdr | None)`` (cdr only
        for ``topics``; all if None), ``("schema", Schema)``, ``("channel", Channel)`` and
        ``("record", other record)``. Stops quietly where a crashed writer's file ends."""
        wanted = None if topics is None else set([topics] if isinstance(topics, str) else topics)
        channels: dict[int, Channel] = {}

        def add_channel(ch: Channel) -> None:
            channels.setdefault(ch.id, ch)

        def message(cid: int, t: int, data) -> tuple:
            ch = channels.get(cid)
            if ch is None:
                raise McapError(f"message on unknown channel {cid}")
            return ("message", ch, t,
                    bytes(data) if wanted is None or ch.topic in wanted else None)

        state = _WalkState()
        with open(self.mcap_path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            try:
                for op, pos, body in _file_records(f, size, state):
                    if op == _OP_CHUNK:
                        ref = _chunk_ref(body, pos + 9)
                        start = ref.offset - pos - 9
                        buf = _decompress(ref, memoryview(body)[start:start + ref.length],
                                          self._zstd)
                        p, end = 0, len(buf)
                        while p + 9 <= end:
                            inner = buf[p]
                            nxt = p + 9 + _U64(buf, p + 1)[0]
                            if nxt > end:
                                raise McapError("chunk record overruns its chunk")
                            if inner == _OP_MESSAGE:
                                yield message(_U16(buf, p + 9)[0], _U64(buf, p + 15)[0],
                                              buf[p + _MESSAGE_DATA:nxt])
                            elif inner == _OP_SCHEMA:
                                yield ("schema", _parse(Schema, buf[p + 9:nxt]))
                            elif inner == _OP_CHANNEL:
                                ch = _parse(Channel, buf[p + 9:nxt])
                                add_channel(ch)
                                yield ("channel", ch)
                            p = nxt
                    elif op == _OP_MESSAGE:
                        yield message(_U16(body, 0)[0], _U64(body, 6)[0], body[22:])
                    elif op == _OP_SCHEMA:
                        yield ("schema", _parse(Schema, body))
                    elif op == _OP_CHANNEL:
                        ch = _parse(Channel, body)
                        add_channel(ch)
                        yield ("channel", ch)
                    elif op in _RECORD_CLASSES:
                        yield ("record", _parse(_RECORD_CLASSES[op], body))
            except _TRUNCATION_ERRORS:
                pass  # as far as the file goes (Bag.truncated says why)

    @property
    def truncated(self) -> bool:
        """True if the file has no footer (the writer was killed) or is damaged: read up to the
        damage, front to back."""
        return not self._index().complete

    @property
    def truncation_error(self) -> str | None:
        """What stopped the reading of a truncated file (None for a complete one)."""
        index = self._index()
        if index.complete:
            return None
        if self._fallback and index.error:
            return f"{self._fallback}; read front to back: {index.error}"
        return index.error

    @property
    def header(self) -> Header | None:
        return self._index().header

    def time_range_ns(self, topic: str) -> tuple[int, int] | None:
        """(first, last) log time of a topic's messages, or None."""
        entries = self._entries()
        index = self._index()
        times = [entries[c][2] for c, ch in index.channels.items()
                 if ch.topic == topic and c in entries and len(entries[c][2])]
        if not times:
            return None
        return min(int(t.min()) for t in times), max(int(t.max()) for t in times)

    # --- what is in the bag --------------------------------------------------------------------
    @property
    def topics(self) -> dict[str, TopicInfo]:
        if self._topics is None:
            index = self._index()
            out: dict[str, TopicInfo] = {}
            for cid, ch in index.channels.items():
                schema = index.schemas.get(ch.schema_id)
                info = out.get(ch.topic)
                if info is None:
                    qos_text = ch.metadata.get("offered_qos_profiles", "")
                    try:
                        qos = (_yaml(qos_text) or []) if qos_text else []
                    except yaml.YAMLError:
                        qos = []
                    info = out[ch.topic] = TopicInfo(
                        ch.topic, schema.name if schema else "", 0, qos,
                        schema.data.decode(errors="replace") if schema else "")
                info.count += index.counts.get(cid, 0)
            self._topics = out
        return {name: dataclasses.replace(info) for name, info in self._topics.items()}

    @property
    def message_count(self) -> int:
        return sum(self._index().counts.values())

    @property
    def start_ns(self) -> int | None:
        return self._index().start

    @property
    def end_ns(self) -> int | None:
        return self._index().end

    @property
    def duration_s(self) -> float:
        index = self._index()
        return 0.0 if index.start is None else (index.end - index.start) / 1e9

    def _read_record(self, offset: int, length: int, cls):
        with open(self.mcap_path, "rb") as f:
            f.seek(offset)
            data = f.read(length)
        if len(data) != length or length < 9 or data[0] != {Metadata: _OP_METADATA,
                                                          Attachment: _OP_ATTACHMENT}[cls]:
            raise McapError(f"no {cls.__name__} record at byte {offset}")
        return _parse(cls, data[9:])

    def _records_from_summary(self, what: str) -> None:
        """Metadata or attachment records, read where their summary indexes say they are."""
        index = self._index()
        try:
            if what == "metadata":
                records: dict = {}
                for m in index.metadata_indexes:
                    record = self._read_record(m.offset, m.length, Metadata)
                    records.setdefault(record.name, dict(record.metadata))
                index.metadata = records
            else:
                attachments: dict = {}
                for a in index.attachment_indexes:
                    attachments.setdefault(a.name, self._read_record(a.offset, a.length,
                                                                     Attachment))
                index.attachments = attachments
        except (OSError, *_TRUNCATION_ERRORS) as exc:
            self._fall_back(exc)

    @property
    def metadata_records(self) -> dict[str, dict[str, str]]:
        if self._index().metadata is None:
            self._records_from_summary("metadata")
        return {name: dict(data) for name, data in self._index().metadata.items()}

    def _attachment_records(self) -> dict[str, Attachment]:
        if self._index().attachments is None:
            self._records_from_summary("attachments")
        return dict(self._index().attachments)

    @property
    def attachments(self) -> dict[str, bytes]:
        return {name: a.data for name, a in self._attachment_records().items()}

    @property
    def run_info(self) -> dict[str, Any]:
        """The run metadata (``ulpes_sim.run``): the recorder's keys, then the run_info JSON."""
        return run_info_of(self.metadata_records)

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
        if self._scenario_parameters is None:  # parsed once
            text = self.scenario_yaml
            try:
                self._scenario_parameters = parse_params_file(text) if text else {}
            except yaml.YAMLError:
                self._scenario_parameters = {}
        return {node: dict(params) for node, params in self._scenario_parameters.items()}

    def parameter(self, node: str, name: str, default: Any = None) -> Any:
        """A node's parameter from the stored scenario (node section, then ``/**``), or default."""
        self.scenario_parameters  # noqa: B018 (parsed once)
        return lookup_parameter(self._scenario_parameters, node, name, default)

    @property
    def scenario_name(self) -> str:
        return str(self.run_info.get("scenario_name") or self.run_info.get("scenario") or "")

    @property
    def metadata_yaml(self) -> dict | None:
        if self.folder is None or not (self.folder / "metadata.yaml").is_file():
            return None
        try:
            return _yaml((self.folder / "metadata.yaml").read_text())
        except yaml.YAMLError:
            return None


    # --- messages ------------------------------------------------------------------------------
    def _wanted_channels(self, topics) -> list[int]:
        index = self._index()
        if topics is None:
            return list(index.channels)
        wanted = set([topics] if isinstance(topics, str) else topics)
        return [cid for cid, ch in index.channels.items() if ch.topic in wanted]

    def _records(self, topics) -> Iterator[tuple[Channel, int, bytes]]:
        """``(channel, log_time_ns, cdr)`` of ``topics`` (all if None) in file order. Where the
        summary's indexes lead to damage, the file is read front to back from then on (the
        messages already given are not given again)."""
        given = 0
        while True:
            self._entries()  # (a fall back to the scan happens here, before anything is given)
            index = self._index()
            try:
                chunk, offset, cid = self._selected(self._wanted_channels(topics))
                i = 0
                for k in np.unique(chunk):
                    buf = self._chunk(int(k))
                    end = len(buf)
                    a, b = np.searchsorted(chunk, [k, k + 1])
                    for o, c in zip(offset[a:b].tolist(), cid[a:b].tolist(), strict=True):
                        i += 1
                        if i <= given:
                            continue
                        op, n, channel_id, _seq, t, _pub = _MESSAGE_HEAD.unpack_from(buf, o)
                        if op != _OP_MESSAGE or channel_id != c or o + 9 + n > end:
                            raise McapError(f"a message index of chunk {k} points at no message")
                        given += 1
                        yield index.channels[c], t, bytes(buf[o + _MESSAGE_DATA:o + 9 + n])
                return
            except _TRUNCATION_ERRORS as exc:
                if index.source != "summary":
                    raise McapError(f"{self.mcap_path}: {exc}") from exc
                self._fall_back(exc)

    def raw_messages(self, topics: Iterable[str] | None = None
                     ) -> Iterator[tuple[str, str, int, bytes]]:
        """``(topic, type, log_time_ns, cdr)`` in file order."""
        schemas = self._index().schemas
        for ch, t, data in self._records(topics):
            schema = schemas.get(ch.schema_id)
            yield ch.topic, schema.name if schema else "", t, data

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, int, Any]]:
        """``(topic, log_time_ns, decoded message)`` in file order (mcap_ros2 objects)."""
        decoders: dict[int, Any] = {}
        for ch, t, data in self._records(topics):
            decode = decoders.get(ch.id)
            if decode is None:
                decode = self._decoders.decoder_for(
                    ch.message_encoding, self._index().schemas.get(ch.schema_id))
                if decode is None:
                    raise McapError(f"no ros2msg/cdr decoder for {ch.topic}")
                decoders[ch.id] = decode
            yield ch.topic, t, decode(data)

    def columns(self, topics: Iterable[str] | None = None) -> dict[str, dict[str, np.ndarray]]:
        """Per topic: ``{"log_time": s, "<flattened field>": array, ...}`` (numpy arrays; Time
        fields as float s; strings as object arrays; NaN where a variable-length array was
        shorter). Topics asked for but absent map to ``{}``, and so does a topic none of whose
        messages decodes. A message that does not decode is left out (:attr:`undecodable`).
        The arrays are kept by the bag (asking again costs nothing) and are read-only: copy one
        to change it."""
        if isinstance(topics, str):
            topics = [topics]
        elif topics is not None:
            topics = list(topics)
        entries = self._entries()
        index = self._index()
        by_topic: dict[str, list[int]] = {}
        for cid, ch in index.channels.items():
            if index.counts.get(cid):
                by_topic.setdefault(ch.topic, []).append(cid)
        wanted = list(by_topic) if topics is None else [t for t in dict.fromkeys(topics)
                                                         if t in by_topic]
        missing = {t: by_topic[t] for t in wanted if t not in self._columns_cache}
        if missing:
            self._read_columns(missing)
        # In file order of each topic's first message, as a front-to-back read finds them.
        first = {t: min((int(entries[c][0][0]), int(entries[c][1][0])) for c in by_topic[t])
                 for t in wanted}
        out = {t: dict(self._columns_cache[t]) for t in sorted(wanted, key=first.__getitem__)}
        for topic in topics or []:
            out.setdefault(topic, {})
        return out

    def _read_columns(self, topics: dict[str, list[int]]) -> None:
        try:
            gathered = self._gather(topics)
        except _TRUNCATION_ERRORS as exc:
            if self._index().source != "summary":
                raise McapError(f"{self.mcap_path}: {exc}") from exc
            self._fall_back(exc)
            index = self._index()
            topics = {t: [c for c, ch in index.channels.items() if ch.topic == t]
                      for t in topics}
            gathered = self._gather(topics)
        for topic, payloads in gathered.items():
            cols = self._topic_columns(topic, payloads)
            for array in cols.values():
                array.flags.writeable = False
            self._columns_cache[topic] = cols

    def _topic_columns(self, topic: str, p: _Payloads) -> dict[str, np.ndarray]:
        index = self._index()
        if not len(p.times):
            return {}
        first = index.channels[int(p.cids[0])]
        schema = index.schemas.get(first.schema_id)
        typed = (schema is not None and schema.encoding == "ros2msg"
                 and first.message_encoding == "cdr")
        if (typed and p.rows is not None
                and all(index.channels[int(c)].schema_id == first.schema_id
                        for c in np.unique(p.cids))):
            cols = self._layout_columns(topic, schema, p)
            if cols is not None:
                return cols
        return self._columns_per_message(topic, p.times, p.payloads(), p.cids,
                                         schema if typed else None)

    def _layout_columns(self, topic: str, schema: Schema, p: _Payloads
                        ) -> dict[str, np.ndarray] | None:
        """The columns of a topic whose messages share one CDR layout, but for some that do not
        decode (dropped, counted) or that decode one by one to the same columns (another size
        or byte order: put in their places); None when some have other columns (a variable
        layout: message by message)."""
        definition = schema.data.decode()
        decoder = compile_flat_decoder(schema.name, definition)
        if decoder is None:
            return None
        layout, good = common_layout(schema.name, definition, p.rows, decoder.decodes)
        if layout is None:
            return None
        if not p.others and good.all():  # every message of a run's per-step topic
            return {"log_time": p.times / 1e9, **layout.columns(p.rows.view(layout.dtype()))}
        cols = layout.columns(p.rows[good].view(layout.dtype()))
        rest = sorted(p.others + list(zip(p.at[~good].tolist(),
                                          (r.tobytes() for r in p.rows[~good]), strict=True)))
        extra_at, extra, dropped = [], [], 0
        for i, data in rest:
            row = self._decoded_row(decoder, data, int(p.cids[i]))
            if row is None:
                dropped += 1
            elif row.keys() != cols.keys():
                return None
            else:
                extra_at.append(i)
                extra.append(row)
        kept = np.sort(np.concatenate([p.at[good], np.array(extra_at, dtype=np.int64)]))
        at, extra_at = np.searchsorted(kept, p.at[good]), np.searchsorted(kept, extra_at)
        out = {"log_time": p.times[kept] / 1e9}
        for name, column in cols.items():
            out[name] = _placed(column, at, [row[name] for row in extra], extra_at, len(kept))
            if out[name] is None:
                return None
        self._count_undecodable(topic, dropped)
        return out

    def _decoded_row(self, decoder, data: bytes, cid: int) -> dict | None:
        """One message by column name (a big-endian one through mcap_ros2), None if it does not
        decode."""
        try:
            row = decoder.decode(data)
        except DECODE_ERRORS:
            return None
        if row is not None:
            return decoder.as_dict(row)
        ch = self._index().channels[cid]
        decode = self._decoders.decoder_for(ch.message_encoding,
                                            self._index().schemas.get(ch.schema_id))
        try:
            return flatten_message(decode(data))
        except Exception:  # noqa: BLE001 (whatever mcap_ros2 makes of bytes that are no message)
            return None

    def _count_undecodable(self, topic: str, n: int) -> None:
        if n:
            self._undecodable[topic] = n
        else:
            self._undecodable.pop(topic, None)

    def _columns_per_message(self, topic, times, payloads, cids, schema):
        """The columns of a topic of variable layout: compiled struct readers, message by
        message; a type or message they do not cover goes through mcap_ros2 (_slow_columns).
        A message that does not decode is dropped (counted)."""
        index = self._index()
        decoder = (compile_flat_decoder(schema.name, schema.data.decode())
                   if schema is not None else None)
        rows, row_times, slow = [], [], []
        dropped = 0
        for t, data, cid in zip(times.tolist(), payloads, cids.tolist(), strict=True):
            try:
                row = decoder.decode(data) if decoder is not None else None
            except DECODE_ERRORS:
                dropped += 1
                continue
            if row is None:
                slow.append((t, data, index.channels[cid]))
            else:
                rows.append(row)
                row_times.append(t)
        self._count_undecodable(topic, dropped)
        if slow:  # unsupported type or a big-endian message: generic path
            return self._slow_columns(topic, rows, row_times, decoder, slow, index.schemas)
        if not rows:
            return {}
        cols = {"log_time": np.array(row_times, dtype=np.int64) / 1e9}
        cols.update(rows_to_columns(decoder, rows))
        return cols

    @property
    def undecodable(self) -> dict[str, int]:
        """Per topic, the messages :meth:`columns` left out because they do not decode (bytes an
        outside publisher sent, stored as they came): of the topics read so far, those with
        any. :meth:`decoded_counts` reads the topics it takes to know."""
        return dict(self._undecodable)

    def decoded_counts(self, topics: Iterable[str] | None = None) -> dict[str, int]:
        """Per topic of the bag, its messages that decode: its count less :attr:`undecodable`.
        Reads (and keeps) the columns of ``topics``, by default of every topic the bag's own
        decoders read (every per-step topic among them); a topic not read (one that needs
        mcap_ros2, sequences of messages: /tf, markers, /diagnostics) keeps its count until
        its columns are read."""
        if topics is None:
            index = self._index()
            topics = {ch.topic for ch in index.channels.values()
                      if (schema := index.schemas.get(ch.schema_id)) is not None
                      and schema.encoding == "ros2msg" and ch.message_encoding == "cdr"
                      and compile_flat_decoder(schema.name, schema.data.decode()) is not None}
        self.columns(sorted(topics))
        return {name: info.count - self._undecodable.get(name, 0)
                for name, info in self.topics.items()}

    def to_pandas(self, topic: str):
        """One topic's columns as a pandas DataFrame (pandas is not a dependency of the project:
        install it to use this)."""
        try:
            import pandas
        except ImportError:
            raise ImportError("Bag.to_pandas needs pandas, which is not installed in this "
                              "environment (pip install pandas); Bag.columns gives the same "
                              "data as numpy arrays") from None
        return pandas.DataFrame(self.columns([topic])[topic])

    def _slow_columns(self, topic, fast_rows, fast_times, decoder, slow, schemas):
        entries = []
        if decoder is not None:  # re-expand the rows the fast decoder handled
            cols = rows_to_columns(decoder, fast_rows)
            names = list(cols)
            for i, t in enumerate(fast_times):
                entries.append((t, {n: cols[n][i].item() if hasattr(cols[n][i], "item")
                                    else cols[n][i] for n in names}))
        dropped = 0
        for t, data, ch in slow:
            decode = self._decoders.decoder_for(ch.message_encoding, schemas.get(ch.schema_id))
            if decode is None:
                raise McapError(f"no ros2msg/cdr decoder for {topic}")
            try:
                entries.append((t, flatten_message(decode(data))))
            except Exception:  # noqa: BLE001 (whatever mcap_ros2 makes of bytes that are no message)
                dropped += 1
        self._count_undecodable(topic, self._undecodable.get(topic, 0) + dropped)
        if not entries:
            return {}
        entries.sort(key=lambda e: e[0])  # file order of the two groups merged by log time
        out = {"log_time": np.array([e[0] for e in entries], dtype=np.int64) / 1e9}
        out.update(columns_from_rows([e[1] for e in entries]))
        return out

    def summary(self) -> dict[str, Any]:
        """What ``inspect_bag.py info`` prints, JSON-serialisable; ``undecodable`` (per topic,
        the messages that do not decode: :meth:`decoded_counts`) only when there are any."""
        try:  # first: a read that meets damage reads the file front to back
            self.decoded_counts()
        except McapError:  # damage no reading gets past: the rest is what the index says
            pass
        undecodable = self.undecodable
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
            **({"undecodable": undecodable} if undecodable else {}),
            "scenario_name": self.scenario_name, "run_info": self.run_info,
            "recording": self.recording_info,
            "attachments": {n: len(d) for n, d in self.attachments.items()},
        }




def open_bag(path) -> Bag:
    """``path`` opened as a :class:`Bag`; a Bag, or a run held in memory
    (``run_columns.RunColumns``), as it is."""
    if isinstance(path, (str, os.PathLike)):
        return Bag(path)
    return path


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
        for name, att in bag._attachment_records().items():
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
