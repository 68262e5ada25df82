"""Fast CDR -> flat row decoding for column extraction (no rclpy).

Decoding each message into objects (mcap_ros2) and then flattening them costs ~60 us per
message in Python; a 60 s run at 1 kHz has ~250k messages on the topics the metrics need. This
module compiles, per message type, one straight-line Python function (from the ``ros2msg``
definition stored in the bag, parsed by rosbags' typesys) that walks the little-endian CDR
payload with ``struct`` and returns the leaf values in column order: ~10x faster.

Covered: every primitive, strings, fixed arrays (of anything covered), sequences of primitives
and strings, nested messages; builtin_interfaces Time/Duration become float seconds. Not covered
(``compile_flat_decoder`` returns None and the caller falls back to generic decoding):
sequences of messages (e.g. DiagnosticArray), wstrings, big-endian payloads (decoder returns None).
A payload that is no message of the type (not plain CDR, a string or sequence past its end, more
bytes after the message than padding explains: the rule of ``ulpes_common.wire``'s readers)
raises :class:`Undecodable` (or ``struct.error`` where it ends inside a field).

:class:`FixedLayout` is the columnar path over the same definitions: every message of a per-step
topic has the same CDR layout (the same string lengths and sequence counts), so the payloads of
one topic, gathered into one buffer, are one numpy structured array whose fields are the
columns. The layout is taken from one message (``compile_fixed_layout``) and holds for the rest
when their length prefixes equal that message's (:meth:`FixedLayout.matches` says which do;
:meth:`FixedLayout.columns` returns None unless all do). Its columns are those of the flat
decoder, value for value and dtype for dtype. :func:`common_layout` finds the layout most of a
topic's payloads share when some do not (a recorded outside publisher's garbage).
"""
from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import get_types_from_msg

# The padding a payload may carry after its message (DDS's to a multiple of 4, rclpy's 4 more
# per empty sequence): one rule with the graph's own readers.
from ulpes_common.wire import _TAIL, _TAIL_PER_EMPTY_SEQUENCE

# type -> (struct code, size, column kind)
_PRIMITIVES = {
    "bool": ("?", 1, "b"), "byte": ("B", 1, "i"), "char": ("B", 1, "i"),
    "int8": ("b", 1, "i"), "uint8": ("B", 1, "i"), "int16": ("h", 2, "i"),
    "uint16": ("H", 2, "i"), "int32": ("i", 4, "i"), "uint32": ("I", 4, "i"),
    "int64": ("q", 8, "i"), "uint64": ("Q", 8, "i"), "float32": ("f", 4, "f"),
    "float64": ("d", 8, "f"),
}
_TIME_TYPES = ("builtin_interfaces/msg/Time", "builtin_interfaces/msg/Duration")


class Unsupported(Exception):
    pass


class Undecodable(ValueError):
    """A payload that is no CDR message of the decoder's type."""


#: What a flat decoder raises on a payload that is no message of its type.
DECODE_ERRORS = (Undecodable, struct.error, IndexError)
_CDR_LE = 0x0100  # the encapsulation 00 01 (plain CDR, little endian) read as a uint16


@dataclass
class FlatDecoder:
    """``decode(cdr) -> list`` of leaf values (None for a big-endian payload; a payload that is
    no message of the type raises one of :data:`DECODE_ERRORS`); ``names[i]`` and ``kinds[i]``
    describe value i. Kind ``f``/``i``/``b``/``s`` is a scalar; ``F``/``I``/``B``/``S`` is a
    variable-length sequence (a tuple, expanded to ``name[j]`` columns)."""

    type_name: str
    names: list[str]
    kinds: list[str]
    decode: Callable[[bytes], list | None]
    source: str

    def decodes(self, cdr: bytes) -> bool:
        """Whether ``cdr`` is a little-endian message of the type."""
        try:
            return self.decode(cdr) is not None
        except DECODE_ERRORS:
            return False

    def as_dict(self, row: list) -> dict:
        """One decoded row by column name, as :func:`rows_to_columns` names the columns."""
        out = {}
        for name, kind, value in zip(self.names, self.kinds, row, strict=True):
            if kind in "fibs":
                out[name] = value
            else:
                for j, v in enumerate(value):
                    out[f"{name}[{j}]"] = v
        return out


class _Gen:
    def __init__(self, types):
        self.types = types
        self.lines: list[str] = []
        self.names: list[str] = []
        self.kinds: list[str] = []
        self.structs: dict[str, struct.Struct] = {}
        self.tmp = 0

    def st(self, fmt: str) -> str:
        name = "S_" + "".join(c if c.isalnum() else "_" for c in fmt)
        self.structs.setdefault(name, struct.Struct("<" + fmt))
        return name

    def emit(self, line: str) -> None:
        self.lines.append("    " + line)

    def align(self, size: int) -> None:
        if size > 1:
            self.emit(f"o = (o + {size - 1}) & -{size}")

    def leaf(self, name: str, kind: str) -> None:
        self.names.append(name)
        self.kinds.append(kind)

    def message(self, type_name: str, prefix: str) -> None:
        if type_name in _TIME_TYPES:
            self.align(4)
            self.emit(f"s_, n_ = {self.st('iI')}.unpack_from(b, o); o += 8")
            self.emit("a((s_ * 1000000000 + n_) / 1e9)")  # correctly rounded, like log_time
            self.leaf(prefix, "f")
            return
        if type_name not in self.types:
            raise Unsupported(f"no definition of {type_name}")
        _consts, fields = self.types[type_name]
        for fname, desc in fields:
            self.field(desc, f"{prefix}.{fname}" if prefix else fname)

    def field(self, desc, name: str) -> None:
        node, detail = desc
        if node == Nodetype.BASE:
            self.base(detail[0], name)
        elif node == Nodetype.NAME:
            self.message(detail, name)
        elif node == Nodetype.ARRAY:
            sub, length = detail
            if sub[0] == Nodetype.BASE and sub[1][0] in _PRIMITIVES:
                code, size, kind = _PRIMITIVES[sub[1][0]]
                self.align(size)
                self.emit(f"x.extend({self.st(f'{length}{code}')}.unpack_from(b, o)); "
                          f"o += {length * size}")
                for i in range(length):
                    self.leaf(f"{name}[{i}]", kind)
            else:
                for i in range(length):
                    self.field(sub, f"{name}[{i}]")
        elif node == Nodetype.SEQUENCE:
            sub = detail[0]
            if sub[0] != Nodetype.BASE:
                raise Unsupported(f"sequence of messages ({name})")
            self.align(4)
            self.emit(f"n_ = {self.st('I')}.unpack_from(b, o)[0]; o += 4; z_ += not n_")
            typ = sub[1][0]
            if typ == "string":
                self.emit("t_ = []")
                self.emit("for _ in range(n_):")
                self.emit("    o = (o + 3) & -4; m_ = U32(b, o)[0]; o += 4")
                self.emit("    t_.append(str(b[o:o + m_ - 1], 'utf-8', 'replace')); o += m_")
                self.emit("a(tuple(t_))")
                self.leaf(name, "S")
            elif typ in _PRIMITIVES:
                code, size, kind = _PRIMITIVES[typ]
                if size > 1:
                    self.emit(f"if n_: o = (o + {size - 1}) & -{size}")
                self.emit(f"a(unpack_from('<%d{code}' % n_, b, o)); o += n_ * {size}")
                self.leaf(name, kind.upper())
            else:
                raise Unsupported(f"sequence of {typ}")
        else:
            raise Unsupported(f"node type {node}")

    def base(self, typ: str, name: str) -> None:
        if typ == "string":
            self.align(4)
            self.emit("m_ = U32(b, o)[0]; o += 4")
            self.emit("a(str(b[o:o + m_ - 1], 'utf-8', 'replace')); o += m_")
            self.leaf(name, "s")
        elif typ in _PRIMITIVES:
            code, size, kind = _PRIMITIVES[typ]
            self.align(size)
            self.emit(f"a({self.st(code)}.unpack_from(b, o)[0]); o += {size}")
            self.leaf(name, kind)
        else:
            raise Unsupported(f"type {typ}")


@lru_cache(maxsize=256)
def _types(definition: str, type_name: str) -> dict:
    """rosbags' parse of a ros2msg definition (cached: one parse per type and bag; read only)."""
    return get_types_from_msg(definition, type_name)


@lru_cache(maxsize=256)
def compile_flat_decoder(type_name: str, definition: str) -> FlatDecoder | None:
    """A fast decoder for ``type_name`` (definition: the bag's ros2msg schema), or None (cached:
    one compilation per type and definition)."""
    try:
        types = _types(definition, type_name)
        gen = _Gen(types)
        gen.message(type_name, "")
    except (Unsupported, Exception):  # rosbags parse errors are plain exceptions too
        return None
    body = "\n".join(gen.lines) or "    pass"
    # A string's slice stops at the payload's end: a length past it shows in the end offset.
    source = ("def decode(data):\n"
              "    if data[0] or data[1] > 1:\n"
              "        raise Undecodable('not plain CDR')\n"
              "    if not data[1]:\n        return None\n"
              "    b = memoryview(data)[4:]\n    o = 0\n    z_ = 0\n    x = []\n"
              "    a = x.append\n"
              f"{body}\n"
              "    if o > len(b) or len(b) - o > TAIL + TAIL_SEQ * z_:\n"
              "        raise Undecodable(f'{len(b) + 4} bytes, the message {o + 4}')\n"
              "    return x\n")
    env = dict(gen.structs, U32=struct.Struct("<I").unpack_from, unpack_from=struct.unpack_from,
               Undecodable=Undecodable, TAIL=_TAIL, TAIL_SEQ=_TAIL_PER_EMPTY_SEQUENCE)
    exec(compile(source, f"<cdr decoder {type_name}>", "exec"), env)  # noqa: S102 (our own code)
    return FlatDecoder(type_name, gen.names, gen.kinds, env["decode"], source)


def rows_to_columns(decoder: FlatDecoder, rows: list[list]) -> dict[str, np.ndarray]:
    """Rows of one FlatDecoder -> {column name: numpy array}; sequences expand to name[j],
    padded with NaN (numbers) or '' (strings) where a message's sequence was shorter."""
    out: dict[str, np.ndarray] = {}
    if not rows:
        for name, kind in zip(decoder.names, decoder.kinds, strict=True):
            if kind in "fibs":
                out[name] = np.array([], dtype=_dtype(kind))
        return out
    columns = zip(*rows, strict=True)  # every row has one value per name
    for name, kind, values in zip(decoder.names, decoder.kinds, columns, strict=True):
        if kind == "i":
            out[name] = np.asarray(values)  # int64, or uint64 beyond its range
        elif kind in "fb":
            out[name] = np.array(values, dtype=_dtype(kind))
        elif kind == "s":
            out[name] = np.array(values, dtype=object)
        else:
            width = max((len(v) for v in values), default=0)
            if kind == "S":
                for j in range(width):
                    out[f"{name}[{j}]"] = np.array(
                        [v[j] if j < len(v) else "" for v in values], dtype=object)
                continue
            if all(len(v) == width for v in values):
                # Integers as np.asarray makes them (int64; uint64 when all are >= 2**63).
                block = (np.asarray(values) if kind == "I" else
                         np.array(values, dtype=_dtype(kind.lower()))).reshape(len(values), width)
            else:
                block = np.full((len(values), width), np.nan)
                for r, v in enumerate(values):
                    block[r, :len(v)] = v
            for j in range(width):
                out[f"{name}[{j}]"] = block[:, j]
    return out


def _dtype(kind: str):
    return {"f": float, "i": np.int64, "b": bool, "s": object}[kind]


# --- the columnar path: one structured dtype per topic ------------------------------------------
# type -> (numpy type, column kind); bool is read as a byte (struct's "?": any non-zero is True).
_NUMPY = {"bool": ("u1", "b"), "byte": ("u1", "i"), "char": ("u1", "i"), "int8": ("i1", "i"),
          "uint8": ("u1", "i"), "int16": ("<i2", "i"), "uint16": ("<u2", "i"),
          "int32": ("<i4", "i"), "uint32": ("<u4", "i"), "int64": ("<i8", "i"),
          "uint64": ("<u8", "i"), "float32": ("<f4", "f"), "float64": ("<f8", "f")}
_HIGH_U64 = np.uint64(1 << 63)


@dataclass
class FixedLayout:
    """The CDR layout of one message, as numpy structured-dtype fields.

    ``fields``: (field, byte offset in the payload, numpy type, shape); field ``e`` is the
    encapsulation (plain little-endian CDR: 00 01). ``checks``: the length prefixes (strings,
    sequence counts) and their values in the message the layout was taken from: another message
    has this layout if its prefixes are the same. ``leaves``: what each column is made of, in the
    flat decoder's column order."""

    type_name: str
    size: int
    fields: list[tuple[str, int, str, tuple[int, ...]]]
    checks: list[tuple[str, int]]
    leaves: list[tuple]

    def dtype(self) -> np.dtype:
        """The structured dtype of one payload (:attr:`size` bytes)."""
        return np.dtype({"names": [f[0] for f in self.fields],
                         "formats": [(f[2], f[3]) if f[3] else f[2] for f in self.fields],
                         "offsets": [f[1] for f in self.fields], "itemsize": self.size})

    def matches(self, records: np.ndarray) -> np.ndarray:
        """Which of ``records`` (an array of :meth:`dtype`) have this layout: plain
        little-endian CDR with the same length prefixes (a boolean mask)."""
        ok = records["e"] == _CDR_LE
        for name, value in self.checks:
            ok &= records[name] == value
        return ok

    def columns(self, records: np.ndarray) -> dict[str, np.ndarray] | None:
        """The columns of ``records`` (an array of :meth:`dtype`), or None when one of them has
        another layout or is big-endian: then decode message by message."""
        if not self.matches(records).all():
            return None
        n = len(records)
        out: dict[str, np.ndarray] = {}
        with np.errstate(invalid="ignore"):  # float32 NaN -> float64 is exact, no warning
            for leaf in self.leaves:
                what, name = leaf[0], leaf[1]
                if what == "num":
                    _, _, kind, field, index = leaf
                    values = records[field] if index is None else records[field][:, index]
                    out[name] = _number_column(values, kind)
                elif what == "time":  # exact integer ns, then one rounding, as the decoder
                    sec, nsec = records[leaf[2]].astype(np.int64), records[leaf[3]]
                    out[name] = (sec * 1_000_000_000 + nsec) / 1e9
                elif what == "str":
                    out[name] = _string_column(records, leaf[2], n)
                elif what == "seq":
                    _, _, kind, field, count = leaf
                    for j in range(count):
                        out[f"{name}[{j}]"] = _number_column(records[field][:, j], kind)
                else:  # "strseq": one column per element
                    for j, field in enumerate(leaf[2]):
                        out[f"{name}[{j}]"] = _string_column(records, field, n)
        return out


def _number_column(values: np.ndarray, kind: str) -> np.ndarray:
    """What rows_to_columns makes of the same values."""
    if kind == "f":
        return values.astype(np.float64)
    if kind == "b":
        return values != 0
    if values.dtype.kind == "u" and values.dtype.itemsize == 8:
        high = values >= _HIGH_U64
        if high.any():
            # np.asarray of Python ints: uint64 when all are >= 2**63, float64 when mixed.
            return values.copy() if high.all() else values.astype(np.float64)
    return values.astype(np.int64)


def _string_column(records: np.ndarray, field: str | None, n: int) -> np.ndarray:
    """Object array of str, decoded as the flat decoder does (UTF-8, errors replaced); each
    distinct value decoded once."""
    out = np.empty(n, dtype=object)
    if field is None:  # an empty string in every message
        out.fill("")
        return out
    raw = records[field]
    if np.all(raw == raw[0]):
        out.fill(str(raw[0].tobytes(), "utf-8", "replace"))
        return out
    keys = np.ascontiguousarray(raw).view(f"V{raw.shape[1]}").ravel()
    unique, inverse = np.unique(keys, return_inverse=True)
    texts = np.empty(len(unique), dtype=object)
    texts[:] = [str(u.tobytes(), "utf-8", "replace") for u in unique]
    return texts[inverse.ravel()]


class _LayoutGen:
    """Walks a definition over one payload, as :class:`_Gen`'s decoder walks it (offsets and
    alignment relative to the CDR body after the 4-byte encapsulation header)."""

    def __init__(self, types, payload: bytes):
        self.types = types
        self.body = memoryview(payload)[4:]
        self.o = 0
        self.fields: list[tuple[str, int, str, tuple[int, ...]]] = [("e", 0, "<u2", ())]
        self.checks: list[tuple[str, int]] = []
        self.leaves: list[tuple] = []

    def align(self, size: int) -> None:
        if size > 1:
            self.o = (self.o + size - 1) & -size

    def add(self, typ: str, shape: tuple[int, ...] = ()) -> str:
        size = np.dtype(typ).itemsize * int(np.prod(shape, dtype=np.int64))
        if self.o + size > len(self.body):
            raise Unsupported("payload shorter than its layout")
        name = f"f{len(self.fields)}"
        self.fields.append((name, 4 + self.o, typ, shape))
        self.o += size
        return name

    def prefix(self) -> int:
        """A uint32 length prefix: its value in this payload, pinned by a check."""
        self.align(4)
        if self.o + 4 > len(self.body):
            raise Unsupported("payload shorter than its layout")
        value = struct.unpack_from("<I", self.body, self.o)[0]
        self.checks.append((self.add("<u4"), value))
        return value

    def string(self) -> str | None:
        length = self.prefix()  # with the terminating NUL
        if length == 0:
            raise Unsupported("string without its terminator")
        field = self.add("u1", (length - 1,)) if length > 1 else None
        if self.o + 1 > len(self.body):
            raise Unsupported("payload shorter than its layout")
        self.o += 1  # the NUL, not read (as the decoder)
        return field

    def message(self, type_name: str, prefix: str) -> None:
        if type_name in _TIME_TYPES:
            self.align(4)
            sec, nsec = self.add("<i4"), self.add("<u4")
            self.leaves.append(("time", prefix, sec, nsec))
            return
        if type_name not in self.types:
            raise Unsupported(f"no definition of {type_name}")
        _consts, fields = self.types[type_name]
        for fname, desc in fields:
            self.field(desc, f"{prefix}.{fname}" if prefix else fname)

    def field(self, desc, name: str) -> None:
        node, detail = desc
        if node == Nodetype.BASE:
            typ = detail[0]
            if typ == "string":
                self.leaves.append(("str", name, self.string()))
            elif typ in _NUMPY:
                np_type, kind = _NUMPY[typ]
                self.align(_PRIMITIVES[typ][1])
                self.leaves.append(("num", name, kind, self.add(np_type), None))
            else:
                raise Unsupported(f"type {typ}")
        elif node == Nodetype.NAME:
            self.message(detail, name)
        elif node == Nodetype.ARRAY:
            sub, length = detail
            if sub[0] == Nodetype.BASE and sub[1][0] in _NUMPY:
                np_type, kind = _NUMPY[sub[1][0]]
                self.align(_PRIMITIVES[sub[1][0]][1])
                if length:
                    field = self.add(np_type, (length,))
                    for i in range(length):
                        self.leaves.append(("num", f"{name}[{i}]", kind, field, i))
            else:
                for i in range(length):
                    self.field(sub, f"{name}[{i}]")
        elif node == Nodetype.SEQUENCE:
            sub = detail[0]
            if sub[0] != Nodetype.BASE:
                raise Unsupported(f"sequence of messages ({name})")
            typ = sub[1][0]
            count = self.prefix()
            if typ == "string":
                self.leaves.append(("strseq", name, [self.string() for _ in range(count)]))
            elif typ in _NUMPY:
                np_type, kind = _NUMPY[typ]
                field = None
                if count:  # the decoder aligns only a non-empty sequence
                    self.align(_PRIMITIVES[typ][1])
                    field = self.add(np_type, (count,))
                self.leaves.append(("seq", name, kind, field, count))
            else:
                raise Unsupported(f"sequence of {typ}")
        else:
            raise Unsupported(f"node type {node}")


def compile_fixed_layout(type_name: str, definition: str, payload: bytes) -> FixedLayout | None:
    """The layout of ``payload`` (one CDR message of ``type_name``), or None when the type is
    not covered (as :func:`compile_flat_decoder`) or the payload is not plain little-endian CDR
    or too short."""
    if len(payload) < 4 or payload[:2] != b"\x00\x01":
        return None
    try:
        gen = _LayoutGen(_types(definition, type_name), payload)
        gen.message(type_name, "")
    except (Unsupported, Exception):  # rosbags parse errors are plain exceptions too
        return None
    return FixedLayout(type_name, len(payload), gen.fields, gen.checks, gen.leaves)


def common_layout(type_name: str, definition: str, rows: np.ndarray,
                  decodes: Callable[[bytes], bool], attempts: int = 8
                  ) -> tuple[FixedLayout | None, np.ndarray | None]:
    """The layout that most of ``rows`` (payloads of one size as numpy void items) share, and a
    mask of the rows that have it; ``(None, None)`` when none of the tried rows gives one.

    The layout is taken from a row that ``decodes`` (a payload that is no message of the type,
    recorded from an outside publisher, has no layout to lend); the first row, then the first
    one no layout so far matches, until one layout holds more than half of the rows (at most
    ``attempts`` rows are tried): the most-matching one wins."""
    best, best_mask, best_count = None, None, 0
    unmatched = np.ones(len(rows), dtype=bool)
    for _ in range(attempts):
        left = np.flatnonzero(unmatched)
        if not len(left):
            break
        j = int(left[0])
        unmatched[j] = False
        payload = rows[j].tobytes()
        layout = compile_fixed_layout(type_name, definition, payload) if decodes(payload) else None
        if layout is None:
            continue
        mask = layout.matches(rows.view(layout.dtype()))
        unmatched &= ~mask
        count = int(mask.sum())
        if count > best_count:
            best, best_mask, best_count = layout, mask, count
        if 2 * count > len(rows):
            break
    return best, best_mask
