"""An MCAP writer whose memory does not grow with the file, for recordings flushed after every input.

mcap's ``Writer`` keeps a ``ChunkIndex`` object per chunk until ``finish()`` (about 780 bytes of Python
objects each), and every durable flush closes a chunk, so a daemon's memory grew with every applied input.
This writer keeps the chunk indexes as their serialized records in a temporary file and copies them into the
summary when the file is finished: the file is the same standard MCAP (chunks with CRCs, message indexes
after each chunk, a summary with schemas, channels, statistics, chunk and metadata indexes).

Schemas and channels are written outside the chunks, at the top of the data section, so a damaged chunk
cannot take the definition of a channel that later, intact chunks use (``recorder.scan_records``).
"""

from __future__ import annotations

import tempfile
import zlib
from collections import defaultdict
from typing import BinaryIO

import lz4.frame
from mcap._chunk_builder import ChunkBuilder
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"


class SegmentWriter:
    """The calls of ``mcap.writer.Writer`` the recorder uses (``start``, ``register_schema``,
    ``register_channel``, ``add_message``, ``add_metadata``, ``flush``, ``finish``); LZ4 chunks."""

    def __init__(self, stream: BinaryIO, *, chunk_size: int = 32 * 1024) -> None:
        self._stream = stream
        self._chunk_size = chunk_size
        self._builder = RecordBuilder()
        self._chunk = ChunkBuilder()
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._metadata: list[MetadataIndex] = []  # few: one per add_metadata call
        self._counts: dict[int, int] = defaultdict(int)
        self._messages = 0
        self._chunks = 0
        self._start_ns = 0
        self._end_ns = 0
        self._indexes = tempfile.TemporaryFile()  # noqa: SIM115 - closed in finish()
        self._index_bytes = 0

    @property
    def size(self) -> int:
        """Bytes of the file so far, with the open chunk (uncompressed): what rotation by size compares."""
        return self._stream.tell() + self._builder.count + self._chunk.count

    @property
    def channel_count(self) -> int:
        return len(self._channels)

    def start(self, profile: str = "", library: str = "") -> None:
        self._stream.write(MAGIC)
        Header(profile, library).write(self._builder)
        self._write()

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        schema.write(self._builder)  # outside the chunk: see the module docstring
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: dict[str, str] | None = None) -> int:
        if len(self._channels) >= 0xFFFF:
            raise ValueError("an MCAP file holds at most 65535 channels")
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding,
                          schema_id=schema_id, metadata=dict(metadata or {}))
        self._channels.append(channel)
        channel.write(self._builder)
        return channel.id

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        self._start_ns = log_time if self._messages == 0 else min(self._start_ns, log_time)
        self._end_ns = max(self._end_ns, log_time)
        self._messages += 1
        self._counts[channel_id] += 1
        self._chunk.add_message(Message(channel_id=channel_id, log_time=log_time, data=data,
                                        publish_time=publish_time, sequence=sequence))
        if self._chunk.count > self._chunk_size:
            self._finish_chunk()

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        self._write()
        offset = self._stream.tell()
        Metadata(name=name, metadata=dict(data)).write(self._builder)
        self._metadata.append(MetadataIndex(offset=offset, length=self._builder.count, name=name))
        self._write()

    def flush(self) -> None:
        """Close the open chunk, write everything and flush the stream (no fsync)."""
        self._finish_chunk()
        self._write()
        self._stream.flush()

    def _write(self) -> None:
        self._stream.write(self._builder.end())

    def _finish_chunk(self) -> None:
        if self._chunk.num_messages == 0:
            return
        raw = self._chunk.end()
        chunk = Chunk(compression="lz4", data=lz4.frame.compress(raw),
                      message_start_time=self._chunk.message_start_time,
                      message_end_time=self._chunk.message_end_time, uncompressed_crc=zlib.crc32(raw),
                      uncompressed_size=len(raw))
        self._write()  # schemas and channels first: they precede the messages that use them
        start = self._stream.tell()
        chunk.write(self._builder)
        length = self._builder.count
        offsets: dict[int, int] = {}
        for channel_id, index in self._chunk.message_indices.items():
            offsets[channel_id] = start + self._builder.count
            index.write(self._builder)
        record = RecordBuilder()
        ChunkIndex(chunk_length=length, chunk_start_offset=start, compression="lz4",
                   compressed_size=len(chunk.data), message_end_time=chunk.message_end_time,
                   message_index_length=self._builder.count - length, message_index_offsets=offsets,
                   message_start_time=chunk.message_start_time, uncompressed_size=len(raw)).write(record)
        index_bytes = record.end()
        self._indexes.write(index_bytes)
        self._index_bytes += len(index_bytes)
        self._chunks += 1
        self._write()
        self._chunk.reset()

    def finish(self) -> None:
        """Data end, then the summary (the chunk indexes copied from the temporary file), footer and magic."""
        self._finish_chunk()
        DataEnd(0).write(self._builder)
        self._write()
        summary_start = self._stream.tell()
        crc = 0
        offsets: list[SummaryOffset] = []

        def group(opcode: Opcode, records: list) -> None:  # noqa: ANN001 - mcap records
            nonlocal crc
            b = RecordBuilder()
            for r in records:
                r.write(b)
            data = b.end()
            if data:
                offsets.append(SummaryOffset(opcode, self._stream.tell(), len(data)))
                self._stream.write(data)
                crc = zlib.crc32(data, crc)

        group(Opcode.SCHEMA, self._schemas)
        group(Opcode.CHANNEL, self._channels)
        group(Opcode.STATISTICS, [Statistics(
            attachment_count=0, channel_count=len(self._channels), channel_message_counts=dict(self._counts),
            chunk_count=self._chunks, message_count=self._messages, message_end_time=self._end_ns,
            message_start_time=self._start_ns, metadata_count=len(self._metadata), schema_count=len(self._schemas))])
        if self._index_bytes:
            offsets.append(SummaryOffset(Opcode.CHUNK_INDEX, self._stream.tell(), self._index_bytes))
            self._indexes.seek(0)
            while block := self._indexes.read(1 << 20):
                self._stream.write(block)
                crc = zlib.crc32(block, crc)
        self._indexes.close()
        group(Opcode.METADATA_INDEX, self._metadata)
        summary_offset_start = self._stream.tell()
        b = RecordBuilder()
        for offset in offsets:
            offset.write(b)
        data = b.end()
        self._stream.write(data)
        crc = zlib.crc32(data, crc)
        b = RecordBuilder()
        Footer(summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=0).write(b)
        footer = b.end()
        crc = zlib.crc32(footer[:-4], crc)  # the CRC covers the summary and the footer up to the CRC field
        self._stream.write(footer[:-4] + crc.to_bytes(4, "little") + MAGIC)
        self._stream.flush()


__all__ = ["MAGIC", "SegmentWriter"]
