"""FastWriter writes the bytes mcap-python's stock Writer writes, for any sequence of calls."""
import io
import random

import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from ulpes_record.mcap_fast import FastWriter


def _script(seed: int, n_messages: int) -> list[tuple]:
    """A random call sequence: schemas and channels registered as it goes, messages of random
    size (empty to > one chunk) and time (out of order too), metadata and attachments between."""
    rng = random.Random(seed)
    calls = [("schema", "pkg/msg/A", b"int32 a"), ("channel", "/a", 1)]
    channels, schemas = 1, 1
    for i in range(n_messages):
        r = rng.random()
        if r < 0.02:
            schemas += 1
            calls.append(("schema", f"pkg/msg/T{schemas}", rng.randbytes(rng.randrange(0, 64))))
        elif r < 0.05:
            channels += 1
            calls.append(("channel", f"/t{channels}", rng.randint(1, schemas)))
        elif r < 0.06:
            calls.append(("metadata", f"m{i}", {"k": str(i), "v": "x" * rng.randrange(5)}))
        elif r < 0.07:
            calls.append(("attachment", i, i + 1, f"a{i}", "text/plain", rng.randbytes(20)))
        size = rng.choice((0, 1, 12, 37, 200, rng.randrange(0, 3000)))
        log_time = max(0, i * 1_000_000 + rng.randint(-3_000_000, 3_000_000))
        calls.append(("message", rng.randint(1, channels), log_time, rng.randbytes(size),
                      log_time + rng.randint(0, 10), rng.randrange(1 << 32)))
    return calls


def _write(cls, calls, **kwargs) -> bytes:
    out = io.BytesIO()
    writer = cls(out, **kwargs)
    writer.start(profile="ros2", library="test")
    for call in calls:
        kind, args = call[0], call[1:]
        if kind == "schema":
            writer.register_schema(args[0], "ros2msg", args[1])
        elif kind == "channel":
            writer.register_channel(args[0], "cdr", args[1], {"offered_qos_profiles": ""})
        elif kind == "metadata":
            writer.add_metadata(*args)
        elif kind == "attachment":
            writer.add_attachment(*args)
        else:
            channel_id, log_time, data, publish_time, sequence = args
            writer.add_message(channel_id, log_time, data, publish_time, sequence=sequence)
    writer.finish()
    return out.getvalue()


@pytest.mark.parametrize("compression", list(CompressionType))
@pytest.mark.parametrize("chunk_size", [1, 4096, 1 << 20])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_writer_writes_the_stock_writers_bytes(compression, chunk_size, seed):
    calls = _script(seed, 600)
    stock = _write(Writer, calls, compression=compression, chunk_size=chunk_size)
    fast = _write(FastWriter, calls, compression=compression, chunk_size=chunk_size)
    assert fast == stock


def test_fast_writer_file_reads_back_every_message_through_the_summary():
    calls = _script(7, 300)
    data = _write(FastWriter, calls, compression=CompressionType.ZSTD, chunk_size=2048)
    reader = make_reader(io.BytesIO(data))
    got = sorted((m.channel_id, m.log_time, m.sequence, m.data)
                 for _, _, m in reader.iter_messages(log_time_order=False))
    want = sorted((c[1], c[2], c[5], c[3]) for c in calls if c[0] == "message")
    assert got == want
    stats = reader.get_summary().statistics
    assert stats.message_count == len(want) and stats.chunk_count > 1


def test_fast_writer_refuses_unchunked_output():
    with pytest.raises(ValueError, match="chunked"):
        FastWriter(io.BytesIO(), use_chunking=False)
