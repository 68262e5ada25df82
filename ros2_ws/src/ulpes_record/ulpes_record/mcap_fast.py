"""mcap-python's chunked :class:`mcap.writer.Writer` with a message path ~5× cheaper, same bytes.

Why: the stock writer builds every Message record through a dataclass and six
``RecordBuilder`` calls (a ``struct.pack`` and a ``BytesIO`` write each), ~5–7 µs a message. The
recorder writes ~8 messages per 1 kHz step, so its writer process spent more CPU than the graph
it records could spare on 2 cores. Here a message is one precompiled ``struct`` header and one
``bytearray`` append, and the per-channel message index is a list of ``(log_time, offset)``.

Everything else (header, schemas, channels, metadata, attachments, chunk compression and CRC,
message indexes, statistics, summary, footer) is the stock writer's own code: this class only
replaces its chunk builder and ``add_message``. The output is byte for byte what the stock writer
writes for the same calls (``test_mcap_fast.py`` checks it), so every MCAP reader reads it as it
reads mcap-python's files.

The stock writer keeps its state in name-mangled attributes (``_Writer__...``); the byte-equality
test is what guards this coupling when ``mcap`` is upgraded.
"""
from __future__ import annotations

import struct

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import Writer

# Message record: opcode, record length, channel id, sequence, log time, publish time, data.
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = _MESSAGE_HEAD.size - 9  # the fixed part of the record's length
_INDEX_HEAD = struct.Struct("<HI")  # MessageIndex: channel id, byte length of its entries


class _MessageIndex(MessageIndex):
    """A MessageIndex record written with one ``struct.pack`` (the stock one packs each field)."""

    def write(self, stream: RecordBuilder) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write(_INDEX_HEAD.pack(self.channel_id, len(self.records) * 16))
        flat = [value for entry in self.records for value in entry]
        stream.write(struct.pack(f"<{len(flat)}Q", *flat))
        stream.finish_record()


class _ChunkBuilder:
    """Duck type of ``mcap._chunk_builder.ChunkBuilder`` over a ``bytearray``; messages are
    added by :meth:`FastWriter.add_message` directly."""

    def __init__(self) -> None:
        self.records = bytearray()
        self.message_indices: dict[int, _MessageIndex] = {}
        self.message_start_time = 0
        self.message_end_time = 0
        self.num_messages = 0

    @property
    def count(self) -> int:
        return len(self.records)

    def end(self) -> bytes:
        data = bytes(self.records)
        self.records.clear()
        return data

    def _add_record(self, record) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self.records += builder.end()

    add_channel = add_schema = _add_record

    def reset(self) -> None:
        self.message_end_time = 0
        self.message_indices = {}
        self.message_start_time = 0
        self.records.clear()
        self.num_messages = 0


class FastWriter(Writer):
    """:class:`mcap.writer.Writer`, chunked (``use_chunking`` is required), faster per message."""

    def __init__(self, output, *args, **kwargs):
        if not kwargs.get("use_chunking", True):
            raise ValueError("FastWriter writes chunked files only")
        super().__init__(output, *args, **kwargs)
        self._chunks = self._Writer__chunk_builder = _ChunkBuilder()
        self._statistics = self._Writer__statistics
        self._chunk_size = self._Writer__chunk_size
        self._finalize_chunk = self._Writer__finalize_chunk  # ours, below

    def _Writer__finalize_chunk(self) -> None:
        """The stock writer's chunk finalisation (every caller of it, ``finish`` and ``flush``
        included, resolves this name on the instance), after folding the chunk's time range into
        the file's statistics: the same minimum and maximum the stock ``add_message`` keeps per
        message, taken once a chunk."""
        chunk, stats = self._chunks, self._statistics
        if chunk.num_messages:
            if stats.message_count == chunk.num_messages:  # the file's first messages
                stats.message_start_time = chunk.message_start_time
            elif chunk.message_start_time < stats.message_start_time:
                stats.message_start_time = chunk.message_start_time
            if chunk.message_end_time > stats.message_end_time:
                stats.message_end_time = chunk.message_end_time
        Writer._Writer__finalize_chunk(self)

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        """What the stock ``add_message`` and ``ChunkBuilder.add_message`` do, in one call (the
        file's time range is kept per chunk: ``_Writer__finalize_chunk``)."""
        stats = self._statistics
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        chunk = self._chunks
        if chunk.num_messages == 0:
            chunk.message_start_time = log_time
        elif log_time < chunk.message_start_time:
            chunk.message_start_time = log_time
        if log_time > chunk.message_end_time:
            chunk.message_end_time = log_time
        chunk.num_messages += 1
        records = chunk.records
        index = chunk.message_indices.get(channel_id)
        if index is None:
            index = chunk.message_indices[channel_id] = _MessageIndex(channel_id, [])
        index.records.append((log_time, len(records)))
        records += _MESSAGE_HEAD.pack(Opcode.MESSAGE, _MESSAGE_FIELDS + len(data), channel_id,
                                      sequence, log_time, publish_time)
        records += data
        if len(records) > self._chunk_size:
            self._finalize_chunk()


__all__ = ["FastWriter"]
