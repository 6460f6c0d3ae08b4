"""Protobuf templates and MCAP records, written in bulk: the fast path of ``run.mcap``.

A message is a *template*: its constant fields serialized once (by protobuf
itself, or by the small encoders here), with holes for the numbers that
change every step (:class:`_F64` doubles, :class:`_Var` timestamps and ids,
:class:`_Alt` alternatives). :func:`_encode` lays a template out for one
pattern of absent zero fields; the log then fills the holes of a whole
chunk of steps with a few array operations and :class:`_McapWriter` writes
the chunk with its message indexes. The bytes are those protobuf and
``mcap.writer.Writer(compression=ZSTD)`` would write (tests/test_mcap_log.py
decodes a run and writes it again with them, byte for byte).
"""

from __future__ import annotations

import struct
import zlib
from typing import IO, Any, NamedTuple

import numpy as np

# Protobuf wire format: only what the streamed messages need.


def _varint(value: int) -> bytes:
    """Base-128 varint of an integer (negative: its 64-bit two's complement)."""
    value &= (1 << 64) - 1
    out = bytearray()
    while value > 0x7F:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


def _key(field: int, wire_type: int) -> bytes:
    return _varint(field << 3 | wire_type)


def _string(field: int, value: str) -> bytes:
    """An encoded string field."""
    data = value.encode()
    return _key(field, 2) + _varint(len(data)) + data


def _varint_lengths(values: np.ndarray) -> np.ndarray:
    """Encoded length of each non-negative integer, 0 for 0 (the field is not written)."""
    smallest = np.array([1 << (7 * k) for k in range(10)], dtype=np.uint64)  # of length k + 1
    return np.searchsorted(smallest, values.astype(np.uint64), side="right")


def _varint_columns(values: np.ndarray, width: int) -> np.ndarray:
    """(rows, width) varint bytes of integers whose encoded length is ``width``."""
    shifts = np.arange(width, dtype=np.uint64) * np.uint64(7)
    out = ((values.astype(np.uint64)[:, None] >> shifts) & np.uint64(0x7F)).astype(np.uint8)
    out[:, :-1] |= 0x80
    return out


class _F64(NamedTuple):
    """A double field holding column ``col`` of the step's values.

    ``implicit``: proto3 implicit presence, not written when the value is +0.0
    (all bits zero), as protobuf does; otherwise (an ``optional`` field that
    was set) always written.
    """

    field: int
    col: int
    implicit: bool = True


class _Sub(NamedTuple):
    """An embedded message field (written also when empty: it was set)."""

    field: int
    parts: tuple[Any, ...]


class _Var(NamedTuple):
    """A length-delimited field whose content changes every step and is the same
    in every message of the step: ``"ts"`` (a Timestamp's fields) or ``"id"``
    (the path segments' entity id)."""

    field: int
    key: str


class _Alt(NamedTuple):
    """One of several constant encodings, chosen per step (the mode label)."""

    options: tuple[bytes, ...]


# A message template is a tuple of parts in field-number order (the order
# protobuf serializes them in): bytes (encoded fields that never change),
# _F64, _Sub, _Var and _Alt.


def _encode(parts: tuple[Any, ...], present: np.ndarray, var_len: dict[str, int],
            alt: int) -> tuple[bytearray, list[tuple[int, int]], list[tuple[int, str]]]:
    """Encode a template for one pattern of absent fields, with zeros in the holes.

    Returns the bytes, (offset, column) of every double and (offset, key) of
    every :class:`_Var` content.
    """
    out = bytearray()
    f64: list[tuple[int, int]] = []
    var: list[tuple[int, str]] = []
    for p in parts:
        if isinstance(p, bytes):
            out += p
        elif isinstance(p, _F64):
            if p.implicit and not present[p.col]:
                continue
            out += _key(p.field, 1)
            f64.append((len(out), p.col))
            out += bytes(8)
        elif isinstance(p, _Sub):
            body, body_f64, body_var = _encode(p.parts, present, var_len, alt)
            out += _key(p.field, 2) + _varint(len(body))
            base = len(out)
            f64 += [(base + o, c) for o, c in body_f64]
            var += [(base + o, k) for o, k in body_var]
            out += body
        elif isinstance(p, _Var):
            out += _key(p.field, 2) + _varint(var_len[p.key])
            var.append((len(out), p.key))
            out += bytes(var_len[p.key])
        else:
            out += p.options[alt]
    return out, f64, var


#: MCAP opcodes (mcap.opcode.Opcode) of the records written in bulk.
_OP_MESSAGE, _OP_MESSAGE_INDEX = 0x05, 0x07
#: Message record header: opcode, record length, channel, then the
#: per-step sequence, log time and publish time (20 bytes from offset 11).
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_STEP_HEAD = np.dtype([("sequence", "<u4"), ("log_time", "<u8"), ("publish_time", "<u8")])
#: Message index record header: opcode, record length, channel, entries' length.
_MESSAGE_INDEX_HEAD = struct.Struct("<BQHI")
#: At most this many step layouts are kept per sink (one per pattern of
#: absent fields, field lengths and mode; the paper run has about 20).
_MAX_LAYOUTS = 256


def _positions(spans: list[tuple[int, int]]) -> np.ndarray:
    """Byte positions of the (start, length) spans, in order."""
    if not spans:
        return np.zeros(0, dtype=np.intp)
    start, length = np.array(spans, dtype=np.intp).T
    before = np.cumsum(length) - length  # positions of earlier spans
    return np.repeat(start - before, length) + np.arange(int(length.sum()), dtype=np.intp)


class _StepLayout(NamedTuple):
    """The message records of one step for one key (see :meth:`McapSink._write`).

    Attributes
    ----------
    template : (size,) uint8, the records with zeros in the holes.
    f64_pos : byte positions of the doubles, 8 per double.
    f64_col : (doubles,) their value columns (:data:`_BLOCKS`).
    head_pos : byte positions of (sequence, log time, publish time), 20 per record.
    ts_pos : byte positions of the timestamp contents, one after the other.
    id_pos : byte positions of the path segments' entity id.
    record_offset : (messages,) offset of each record in the step.
    """

    template: np.ndarray
    f64_pos: np.ndarray
    f64_col: np.ndarray
    head_pos: np.ndarray
    ts_pos: np.ndarray
    id_pos: np.ndarray
    record_offset: np.ndarray


class _McapWriter:
    """The bytes ``mcap.writer.Writer(compression=ZSTD)`` writes when its chunks
    are closed by ``flush()`` only, with every message of a chunk handed over
    at once as encoded message records.

    Records are written with :mod:`mcap.records`; schemas and channels go into
    the first chunk (as the chunk builder does) and are repeated in the
    summary, with statistics, chunk, attachment and metadata indexes, summary
    offsets and the footer's summary CRC.
    """

    def __init__(self, stream: IO[bytes], profile: str, library: str) -> None:
        import zstandard
        from mcap.records import Header
        from mcap.writer import MCAP0_MAGIC

        self._stream = stream
        # What zstandard.compress(data) uses, made once (the same frames).
        self._compressor = zstandard.ZstdCompressor(level=3)
        self._magic = MCAP0_MAGIC
        stream.write(MCAP0_MAGIC)
        stream.write(self._encoded(Header(profile, library)))
        self._prefix = bytearray()  # schema and channel records: the next chunk's start
        self._schemas: list[Any] = []
        self._channels: list[Any] = []
        self._chunk_indexes: list[Any] = []
        self._metadata_indexes: list[Any] = []
        self._counts: dict[int, int] = {}
        self._message_count = 0
        self._start_time = 0
        self._end_time = 0

    @staticmethod
    def _encoded(record: Any) -> bytes:
        from mcap.data_stream import RecordBuilder

        builder = RecordBuilder()
        record.write(builder)
        return builder.end()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        from mcap.records import Schema

        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._prefix += self._encoded(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        from mcap.records import Channel

        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=message_encoding, metadata={},
                          schema_id=schema_id)
        self._channels.append(channel)
        self._prefix += self._encoded(channel)
        return channel.id

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        from mcap.records import Metadata, MetadataIndex

        offset = self._stream.tell()
        record = self._encoded(Metadata(name=name, metadata=data))
        self._stream.write(record)
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(record), name=name))

    @property
    def chunk_prefix(self) -> bytes:
        """What the next chunk's data must start with (schemas and channels, once)."""
        return bytes(self._prefix)

    def write_chunk(self, data: Any, channels: list[int], log_time: np.ndarray,
                    offsets: np.ndarray) -> None:
        """Write one chunk, its message indexes, and flush the stream.

        Parameters
        ----------
        data : bytes-like, the chunk's uncompressed records, :attr:`chunk_prefix` first.
        channels : the channel of each message of a step, in record order
            (every channel once per step).
        log_time : (steps,) log time of the messages of each step [ns].
        offsets : (steps, len(channels)) offset of each message record in ``data``.
        """
        from mcap.records import Chunk, ChunkIndex

        start, end = int(log_time.min()), max(int(log_time.max()), 0)
        compressed = self._compressor.compress(data)
        chunk_start = self._stream.tell()
        record = self._encoded(Chunk(
            compression="zstd", data=compressed, message_start_time=start,
            message_end_time=end, uncompressed_crc=zlib.crc32(data),
            uncompressed_size=len(data)))
        self._stream.write(record)
        # One message index per channel, in the order of the channels' first
        # message in the chunk: (log time, offset) of each of its messages.
        index_start = chunk_start + len(record)
        entries = np.empty((len(log_time), 2), dtype="<u8")
        entries[:, 0] = log_time
        parts: list[bytes] = []
        index_offsets: dict[int, int] = {}
        length = 0
        for j, channel in enumerate(channels):
            entries[:, 1] = offsets[:, j]
            body = entries.tobytes()
            index_offsets[channel] = index_start + length
            parts += [_MESSAGE_INDEX_HEAD.pack(_OP_MESSAGE_INDEX, 6 + len(body), channel,
                                               len(body)), body]
            length += 15 + len(body)
        self._stream.write(b"".join(parts))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_start,
            chunk_length=len(record), message_index_offsets=index_offsets,
            message_index_length=length, compression="zstd", compressed_size=len(compressed),
            uncompressed_size=len(data)))
        self._start_time = start if self._message_count == 0 else min(start, self._start_time)
        self._end_time = max(end, self._end_time)
        for channel in channels:
            self._counts[channel] = self._counts.get(channel, 0) + len(log_time)
        self._message_count += len(log_time) * len(channels)
        self._prefix.clear()
        self._stream.flush()

    def finish(self) -> None:
        """Write the data end, the summary and the footer."""
        from mcap.data_stream import RecordBuilder
        from mcap.opcode import Opcode
        from mcap.records import DataEnd, Footer, Statistics, SummaryOffset

        stream = self._stream
        stream.write(self._encoded(DataEnd(0)))
        summary_start = stream.tell()
        summary = RecordBuilder()
        offsets = []
        statistics = Statistics(
            attachment_count=0, channel_count=len(self._channels),
            channel_message_counts=self._counts, chunk_count=len(self._chunk_indexes),
            message_count=self._message_count, message_end_time=self._end_time,
            message_start_time=self._start_time, metadata_count=len(self._metadata_indexes),
            schema_count=len(self._schemas))
        for opcode, records in ((Opcode.SCHEMA, self._schemas),
                                (Opcode.CHANNEL, self._channels),
                                (Opcode.STATISTICS, [statistics]),
                                (Opcode.CHUNK_INDEX, self._chunk_indexes),
                                (Opcode.ATTACHMENT_INDEX, []),
                                (Opcode.METADATA_INDEX, self._metadata_indexes)):
            group_start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(SummaryOffset(group_opcode=opcode,
                                         group_start=summary_start + group_start,
                                         group_length=summary.count - group_start))
        summary_offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 8 + 8 + 4,
                                     summary_start if data else 0, summary_offset_start),
                         zlib.crc32(data))
        stream.write(data)
        stream.write(self._encoded(Footer(summary_start=summary_start if data else 0,
                                          summary_offset_start=summary_offset_start,
                                          summary_crc=crc)))
        stream.write(self._magic)


def _depends(parts: tuple[Any, ...]) -> tuple[np.ndarray, tuple[str, ...], bool]:
    """What a template's encoding depends on besides the values in its holes.

    Returns the columns of its implicit-presence doubles, the keys of its
    :class:`_Var` fields and whether it has an :class:`_Alt`.
    """
    cols: list[int] = []
    keys: set[str] = set()
    alt = False

    def walk(ps: tuple[Any, ...]) -> None:
        nonlocal alt
        for p in ps:
            if isinstance(p, _F64) and p.implicit:
                cols.append(p.col)
            elif isinstance(p, _Sub):
                walk(p.parts)
            elif isinstance(p, _Var):
                keys.add(p.key)
            elif isinstance(p, _Alt):
                alt = True

    walk(parts)
    return np.array(sorted(set(cols)), dtype=np.intp), tuple(sorted(keys)), alt
