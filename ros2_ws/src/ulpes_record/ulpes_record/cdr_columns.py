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
"""
from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from rosbags.interfaces import Nodetype
from rosbags.typesys import get_types_from_msg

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


@dataclass
class FlatDecoder:
    """``decode(cdr) -> list`` of leaf values (None for a big-endian payload); ``names[i]`` and
    ``kinds[i]`` describe value i. Kind ``f``/``i``/``b``/``s`` is a scalar; ``F``/``I``/``B``/
    ``S`` is a variable-length sequence (a tuple, expanded to ``name[j]`` columns)."""

    type_name: str
    names: list[str]
    kinds: list[str]
    decode: Callable[[bytes], list | None]
    source: str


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
            self.emit(f"n_ = {self.st('I')}.unpack_from(b, o)[0]; o += 4")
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


def compile_flat_decoder(type_name: str, definition: str) -> FlatDecoder | None:
    """A fast decoder for ``type_name`` (definition: the bag's ros2msg schema), or None."""
    try:
        types = get_types_from_msg(definition, type_name)
        gen = _Gen(types)
        gen.message(type_name, "")
    except (Unsupported, Exception):  # rosbags parse errors are plain exceptions too
        return None
    body = "\n".join(gen.lines) or "    pass"
    source = ("def decode(data):\n"
              "    if not data[1] & 1:\n        return None\n"
              "    b = memoryview(data)[4:]\n    o = 0\n    x = []\n    a = x.append\n"
              f"{body}\n    return x\n")
    env = dict(gen.structs, U32=struct.Struct("<I").unpack_from, unpack_from=struct.unpack_from)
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
                block = np.array(values, dtype=_dtype(kind.lower())).reshape(len(values), width)
            else:
                block = np.full((len(values), width), np.nan)
                for r, v in enumerate(values):
                    block[r, :len(v)] = v
            for j in range(width):
                out[f"{name}[{j}]"] = block[:, j]
    return out


def _dtype(kind: str):
    return {"f": float, "i": np.int64, "b": bool, "s": object}[kind]
