"""MCAP recording of a daemon run: JSON messages with their pydantic JSON Schemas, on topics named by key.

Crash safety: chunks are small and a background thread flushes the writer and the file at least every
``flush_s`` seconds, so a daemon killed with SIGKILL leaves every complete chunk readable (``read_recording``
reads such a file without its footer). Thread-safe: the zenoh callbacks and the workers all write here.

Bounded memory: the writer (``mcap_writer.SegmentWriter``) keeps no per-chunk state in memory, and with
``rotate_bytes`` / ``rotate_s`` a run is a sequence of segments ``<run>.mcap``, ``<run>.0001.mcap``, ... (each a
complete MCAP file; channels and schemas are registered again in each), read back as one stream
(``run_segments``). Damage: the reader checks every chunk's CRC, reports a bad chunk as corruption (where,
how many messages its index says it held) and goes on with the intact records after it (``scan_file``).
"""

from __future__ import annotations

import contextlib
import glob
import json
import logging
import mmap
import re
import struct
import threading
import time
import zlib
from collections.abc import Callable, Collection, Iterator, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from io import BytesIO
from pathlib import Path
from typing import Any

import lz4.frame
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, Header, Message, MessageIndex, Schema
from pydantic import BaseModel

from service.recording.mcap_writer import MAGIC, SegmentWriter

PROFILE = "splinenav"
log = logging.getLogger("splinenav.recorder")

CHUNK_BYTES = 32 * 1024
FLUSH_S = 0.5
MIN_KEEP = 3  # segments: the first (initial worlds), the two a restart reads, the open one may overlap them
_SEGMENT = re.compile(r"^(?P<run>.+?)(?:\.(?P<index>\d{4,}))?\.mcap$")


def recording_path(directory: str | Path, prefix: str = "splinenav") -> Path:
    """``DIR/<prefix>-YYYYmmdd-HHMMSS-ffffff.mcap``: one file per run, sortable by time."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    return Path(directory) / f"{prefix}-{stamp}.mcap"


def segment_path(first: Path, index: int) -> Path:
    """The ``index``-th segment of the run whose first file is ``first`` (0: ``first`` itself)."""
    return first if index == 0 else first.with_name(f"{first.name[:-len('.mcap')]}.{index:04d}.mcap")


def run_of(path: Path) -> tuple[str, int]:
    """(run name, segment index) of a recording file name."""
    m = _SEGMENT.match(path.name)
    return (m["run"], int(m["index"] or 0)) if m else (path.stem, 0)


def run_segments(first: Path) -> list[Path]:
    """The files of the run that starts with ``first``, in order. Segments pruned by ``keep_segments`` leave a
    gap after the first one (``Recording.gaps`` says where)."""
    run = run_of(first)[0]
    later = [p for p in first.parent.glob(f"{glob.escape(run)}.*.mcap") if run_of(p)[0] == run and run_of(p)[1] > 0]
    return [first, *sorted(later, key=lambda p: run_of(p)[1])]


def runs(directory: Path) -> list[list[Path]]:
    """Every run in ``directory``, newest first (names sort by time), each its segments in order."""
    firsts = sorted((p for p in directory.glob("*.mcap") if run_of(p)[1] == 0), reverse=True)
    return [run_segments(p) for p in firsts]


class Recorder:
    """Writes models to an MCAP file (rotated into segments by size or age); ``close()`` writes the footer."""

    def __init__(self, path: str | Path, *, chunk_size: int = CHUNK_BYTES, flush_s: float = FLUSH_S,
                 rotate_bytes: int | None = None, rotate_s: float | None = None, keep_segments: int | None = None,
                 restorable: Callable[[], set[str]] | None = None,
                 on_rotate: Callable[[Path], None] | None = None) -> None:
        """``keep_segments``: at a rotation, delete the oldest segments but the first (it holds the initial
        worlds) beyond that many, and only those a restart no longer needs: older than the segment before the
        newest finished one holding every topic of ``restorable()`` (the maps' checkpoints). ``on_rotate`` is
        told each new segment (outside the recorder's lock: the daemon asks its maps for a checkpoint)."""
        if keep_segments is not None and keep_segments < MIN_KEEP:
            raise ValueError(f"keep_segments must be at least {MIN_KEEP} (the first, a restart's two, the open one)")
        self.path = Path(path)  # the run's first segment: its name is the run's
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.paths: list[Path] = []  # the run's segments on disk, in order
        self.deleted: list[Path] = []
        self._keep = keep_segments
        self._restorable = restorable
        self._on_rotate = on_rotate
        self._index = 0
        self._topics: dict[Path, set[str]] = {}
        self._chunk_size = chunk_size
        self._rotate_bytes = rotate_bytes
        self._rotate_s = rotate_s
        self._metadata: list[tuple[str, dict[str, str]]] = []  # written again at the start of every segment
        self._lock = threading.Lock()
        self._dirty = False
        self._closed = False
        self.count = 0
        self._open_segment()
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, args=(flush_s,), name="mcap-flush", daemon=True)
        self._flusher.start()

    def _open_segment(self) -> None:
        path = segment_path(self.path, self._index)
        self._index += 1
        self._file = open(path, "wb")  # noqa: SIM115 - closed in _close_segment()
        self._writer = SegmentWriter(self._file, chunk_size=self._chunk_size)
        self._writer.start(profile=PROFILE, library="splinenav")
        for name, data in self._metadata:
            self._writer.add_metadata(name, data)
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._opened = time.monotonic()
        self.paths.append(path)
        self._topics[path] = set()

    def _close_segment(self) -> None:
        self._writer.finish()
        self._file.close()

    def _maybe_rotate(self) -> Path | None:
        """Rotate when due; the new segment's path (the caller tells ``on_rotate`` once the lock is released)."""
        full = self._rotate_bytes is not None and self._writer.size >= self._rotate_bytes
        old = self._rotate_s is not None and time.monotonic() - self._opened >= self._rotate_s
        if not (full or old):
            return None
        self._close_segment()
        self._open_segment()
        self._prune()
        return self.paths[-1]

    def _prune(self) -> None:
        if self._keep is None or len(self.paths) <= self._keep:
            return
        need = self._restorable() if self._restorable is not None else set()
        finished = self.paths[:-1]
        newest = next((k for k in range(len(finished) - 1, 0, -1) if need <= self._topics[finished[k]]), None)
        if newest is None:
            return  # no finished segment a restart can start from yet: keep everything
        for path in self.paths[1:max(1, min(len(self.paths) - self._keep + 1, newest - 1))]:
            with contextlib.suppress(FileNotFoundError):
                path.unlink()
            self.deleted.append(path)
            del self._topics[path]
            log.info("recording: deleted %s (keeping %d segments)", path.name, self._keep)
        self.paths = [self.paths[0], *(p for p in self.paths[1:] if p in self._topics)]

    def _rotated(self, path: Path | None) -> None:
        if path is not None and self._on_rotate is not None:
            self._on_rotate(path)

    def _channel(self, topic: str, schema_name: str, schema_data: Callable[[], bytes]) -> int:
        """The channel of ``topic`` in this segment, registered (with its schema) on first use."""
        key = (topic, schema_name)
        if key not in self._channels:
            if schema_name not in self._schemas:
                self._schemas[schema_name] = self._writer.register_schema(schema_name, "jsonschema", schema_data())
            self._channels[key] = self._writer.register_channel(topic, "json", self._schemas[schema_name])
            self._topics[self.paths[-1]].add(topic)
        return self._channels[key]

    def write(self, topic: str, message: BaseModel, *, sequence: int = 0, log_time_ns: int | None = None) -> None:
        """Record ``message`` on ``topic`` now (or at ``log_time_ns``); a no-op after close."""
        data = message.model_dump_json().encode()
        now = time.time_ns() if log_time_ns is None else log_time_ns
        with self._lock:
            if self._closed:
                return
            model = type(message)
            channel = self._channel(topic, model.__name__, lambda: json.dumps(model.model_json_schema()).encode())
            self._writer.add_message(channel, log_time=now, data=data, publish_time=now, sequence=sequence)
            self._dirty = True
            self.count += 1
            rotated = self._maybe_rotate()
        self._rotated(rotated)

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP metadata record, in this segment and at the start of every later one."""
        with self._lock:
            if self._closed:
                return
            self._metadata.append((name, dict(data)))
            self._writer.add_metadata(name, data)

    def write_json(self, topic: str, schema_name: str, schema_data: bytes, data: bytes, *,
                   log_time_ns: int | None = None, sequence: int = 0) -> None:
        """Record JSON ``data`` under a schema that is not a pydantic model (Foxglove's views, copied records)."""
        now = time.time_ns() if log_time_ns is None else log_time_ns
        with self._lock:
            if self._closed:
                return
            channel = self._channel(topic, schema_name, lambda: schema_data)
            self._writer.add_message(channel, log_time=now, data=data, publish_time=now, sequence=sequence)
            self._dirty = True
            self.count += 1
            rotated = self._maybe_rotate()
        self._rotated(rotated)

    def flush(self) -> None:
        with self._lock:
            if self._dirty and not self._closed:
                self._writer.flush()
                self._dirty = False

    def _flush_loop(self, every: float) -> None:
        while not self._stop.wait(every):
            self.flush()

    def close(self) -> None:
        """Finish the file (footer, indexes) and close it; safe to call twice."""
        self._stop.set()
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._close_segment()
        if threading.current_thread() is not self._flusher:
            self._flusher.join(timeout=2)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class Recorded:
    """One message read back: topic, schema name, times and the decoded JSON."""

    topic: str
    schema: str
    log_time_ns: int
    sequence: int
    data: dict[str, Any]




class NotARecording(ValueError):
    """Not an MCAP file (no magic), or not one a splinenav daemon wrote."""


@dataclass(frozen=True)
class Damage:
    """Bytes of a recording that could not be read: where, why, and what was lost with them."""

    file: Path
    offset: int
    length: int
    what: str
    chunks: int = 0  # chunks lost (0: the bytes were not a readable chunk frame)
    messages: int | None = None  # messages lost, from the message indexes after the lost chunk (None: unknown)

    def __str__(self) -> str:
        lost = "" if self.messages is None else f", {self.messages} message(s) lost"
        return f"{self.file.name} bytes {self.offset}-{self.offset + self.length}: {self.what}{lost}"


@dataclass
class Recording:
    """All readable messages of a run's files in file order; whether it ended early (no footer: a crash) and
    which bytes were damaged (corruption: the readable records after the damage are in ``messages``)."""

    messages: list[Recorded]
    truncated: bool
    error: str = ""
    damage: list[Damage] = field(default_factory=list)
    files: list[Path] = field(default_factory=list)
    profile: str = ""
    gaps: list[tuple[int, str]] = field(default_factory=list)  # (index in messages, which segments are missing)

    @property
    def corrupt(self) -> bool:
        return bool(self.damage)

    def damage_summary(self) -> str:
        """One line: how many damaged places, chunks and messages (for logs: not the words of a crash)."""
        chunks = sum(d.chunks for d in self.damage)
        known = [d.messages for d in self.damage if d.messages is not None]
        lost = f"{sum(known)}{'+' if len(known) < len(self.damage) else ''}" if known else "an unknown number of"
        where = "; ".join(str(d) for d in self.damage[:5]) + ("; ..." if len(self.damage) > 5 else "")
        return (f"CORRUPT recording: {len(self.damage)} damaged place(s), {chunks} chunk(s) unreadable, "
                f"{lost} message(s) lost ({where})")


_KNOWN = {int(op) for op in Opcode}
_U64 = struct.Struct("<Q")


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "lz4":
        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        data = bytes(chunk.data)
    elif chunk.compression == "zstd":
        import zstandard

        data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
    else:
        raise ValueError(f"unknown compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f"chunk holds {len(data)} bytes, its header says {chunk.uncompressed_size}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    return data


def _records(data: bytes) -> Iterator[tuple[int, bytes]]:
    """(opcode, body) of the records in a chunk's data; ValueError when they do not tile it exactly."""
    pos = 0
    while pos < len(data):
        if pos + 9 > len(data):
            raise ValueError("a record is cut inside its chunk")
        op, (length,) = data[pos], _U64.unpack_from(data, pos + 1)
        if pos + 9 + length > len(data):
            raise ValueError("a record runs past the end of its chunk")
        yield op, data[pos + 9: pos + 9 + length]
        pos += 9 + length


class _Scan:
    """One file read record by record: chunks CRC-checked, damage passed over to the next valid record."""

    def __init__(self, path: Path, schemas: Collection[str] | None, out: Recording,
                 until: Callable[[Recorded], bool] | None = None) -> None:
        self.path, self.schemas, self.out, self.until = path, schemas, out, until
        self.done = False  # ``until`` matched a message: stop after its record
        self.channels: dict[int, tuple[str, int]] = {}
        self.schema_names: dict[int, str] = {}
        self.orphans = 0  # messages whose channel definition was lost
        self.chunk_no = 0

    def _stream(self, body: bytes) -> ReadDataStream:
        return ReadDataStream(BytesIO(body))

    def _define(self, op: int, body: bytes) -> None:
        if op == Opcode.SCHEMA:
            schema = Schema.read(self._stream(body))
            self.schema_names[schema.id] = schema.name
        else:
            channel = Channel.read(self._stream(body))
            self.channels[channel.id] = (channel.topic, channel.schema_id)

    def _message(self, body: bytes, into: list[Recorded]) -> None:
        message = Message.read(self._stream(body), len(body))
        known = self.channels.get(message.channel_id)
        if known is None:
            self.orphans += 1
            return
        topic, schema_id = known
        name = self.schema_names.get(schema_id, "")
        if self.schemas is None or name in self.schemas:
            rec = Recorded(topic, name, message.log_time, message.sequence, json.loads(message.data))
            into.append(rec)
            self.done |= self.until is not None and self.until(rec)

    def _chunk(self, body: bytes) -> list[Recorded]:
        """The chunk's messages, all or none (ValueError and friends on damage)."""
        data = _decompress(Chunk.read(self._stream(body)))
        inner: list[tuple[int, bytes]] = list(_records(data))
        out: list[Recorded] = []
        for op, rec in inner:
            if op in (Opcode.SCHEMA, Opcode.CHANNEL):
                self._define(op, rec)
            elif op == Opcode.MESSAGE:
                self._message(rec, out)
        return out

    def _valid_at(self, data: Any, p: int) -> bool:
        """A record that can be trusted starts at ``p``: a chunk whose CRC holds, or a schema or channel
        that parses to its exact length and is followed by a record header."""
        n = len(data)
        if p + 9 > n:
            return False
        op, (length,) = data[p], _U64.unpack_from(data, p + 1)
        end = p + 9 + length
        if end > n:
            return False
        body = bytes(data[p + 9:end])
        try:
            if op == Opcode.CHUNK:
                chunk = Chunk.read(self._stream(body))
                _decompress(chunk)  # raises unless its size and CRC hold
                return bool(chunk.uncompressed_crc)
            stream = self._stream(body)
            (Schema if op == Opcode.SCHEMA else Channel).read(stream)
            return stream.count == length and (end == n or (data[end] in _KNOWN and end + 9 <= n))
        except Exception:  # noqa: BLE001 - any parse failure means: not a record start
            return False

    def _resync(self, data: Any, start: int, chunks_only: bool = False) -> int | None:
        """The first position after ``start`` where a trusted record starts (MCAP has no record marks: scan for
        one); ``chunks_only``: a chunk whose CRC holds (a schema or channel could be mimicked by cut bytes)."""
        kinds = (Opcode.CHUNK,) if chunks_only else (Opcode.CHUNK, Opcode.SCHEMA, Opcode.CHANNEL)
        marks = [bytes([int(op)]) for op in kinds]
        nxt = [data.find(m, start) for m in marks]
        while True:
            live = [p for p in nxt if p >= 0]
            if not live:
                return None
            p = min(live)
            if self._valid_at(data, p):
                return p
            nxt = [data.find(m, p + 1) if q == p else q for m, q in zip(marks, nxt, strict=True)]

    def _damage(self, offset: int, length: int, what: str, chunks: int = 0) -> None:
        self.out.damage.append(Damage(self.path, offset, length, what, chunks))

    def run(self, data: Any) -> bool:
        """Read ``data``; True when the file ended with its footer."""
        n, pos = len(data), len(MAGIC)
        lost_chunk: int | None = None  # index in out.damage of a chunk whose message indexes follow
        while True:
            if pos + 9 > n:
                return False  # cut: a crash (or the end of a file still being written)
            op, (length,) = data[pos], _U64.unpack_from(data, pos + 1)
            end = pos + 9 + length
            if op not in _KNOWN or end > n:
                nxt = self._resync(data, pos + 1, chunks_only=op in _KNOWN)  # a known record cut: a crash's cut
                if nxt is None:
                    if op in _KNOWN:
                        return False  # the last record runs past the end: cut by a crash
                    self._damage(pos, n - pos, "unreadable bytes up to the end of the file")
                    return False
                self._damage(pos, nxt - pos, f"unreadable bytes (record opcode {op:#04x}, length {length})")
                pos, lost_chunk = nxt, None
                continue
            body = bytes(data[pos + 9:end])
            try:
                if op == Opcode.CHUNK:
                    self.chunk_no += 1
                    self.out.messages.extend(self._chunk(body))
                elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                    self._define(op, body)
                elif op == Opcode.MESSAGE:
                    self._message(body, self.out.messages)
                elif op == Opcode.HEADER:
                    self.out.profile = self.out.profile or Header.read(self._stream(body)).profile
                elif op == Opcode.MESSAGE_INDEX and lost_chunk is not None:
                    d = self.out.damage[lost_chunk]
                    count = len(MessageIndex.read(self._stream(body)).records)
                    self.out.damage[lost_chunk] = Damage(d.file, d.offset, d.length, d.what, d.chunks,
                                                         (d.messages or 0) + count)
            except Exception as exc:  # noqa: BLE001 - damage: any parse, decompression or CRC failure
                framed = end == n or (data[end] in _KNOWN and end + 9 <= n)
                if op == Opcode.CHUNK and framed:
                    self._damage(pos, end - pos, f"chunk {self.chunk_no} unreadable ({type(exc).__name__}: {exc})",
                                 chunks=1)
                    lost_chunk, pos = len(self.out.damage) - 1, end
                    continue
                nxt = self._resync(data, pos + 1)
                stop = n if nxt is None else nxt
                self._damage(pos, stop - pos, f"unreadable record (opcode {op:#04x}: {type(exc).__name__}: {exc})")
                if nxt is None:
                    return False
                pos, lost_chunk = nxt, None
                continue
            if op != Opcode.MESSAGE_INDEX:
                lost_chunk = None
            if self.done:
                return True
            if op in (Opcode.DATA_END, Opcode.FOOTER):
                return bytes(data[n - len(MAGIC):]) == MAGIC
            pos = end

    def finish(self) -> None:
        if self.orphans:
            self.out.damage.append(Damage(self.path, 0, 0, "messages on channels whose definition was lost", 0,
                                          self.orphans))


def _scan_file(path: Path, schemas: Collection[str] | None, out: Recording,
               until: Callable[[Recorded], bool] | None = None) -> tuple[bool, bool]:
    """Append ``path``'s messages (and damage) to ``out``; (it has its footer, ``until`` matched)."""
    with open(path, "rb") as f:
        size = f.seek(0, 2)
        if size < len(MAGIC):
            f.seek(0)
            if MAGIC.startswith(f.read()):
                return False, False  # created and cut before its first flush
            raise NotARecording(f"{path}: not an MCAP file ({size} bytes)")
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            if data[:len(MAGIC)] != MAGIC:
                raise NotARecording(f"{path}: not an MCAP file (it does not start with the MCAP magic bytes)")
            scan = _Scan(path, schemas, out, until)
            complete = scan.run(data)
            scan.finish()
            return complete, scan.done


def read_recording(path: str | Path | Sequence[Path], schemas: Collection[str] | None = None, *,
                   until: Callable[[Recorded], bool] | None = None) -> Recording:
    """Every readable message of a recording (of ``schemas`` only, when given: the others are not decoded),
    also of a file cut short by a crash (``truncated``) or damaged (``damage``). A first segment brings the
    run's later segments (``run_segments``). With ``until``, reading stops after the first message it accepts.
    NotARecording when a file is not MCAP."""
    if isinstance(path, str | Path):
        files = run_segments(Path(path)) if run_of(Path(path))[1] == 0 else [Path(path)]
    else:
        files = [Path(p) for p in path]
    out = Recording([], False, files=files)
    previous = None
    for file in files:
        run, index = run_of(file)
        if previous is not None and previous[0] == run and index > previous[1] + 1:
            out.gaps.append((len(out.messages), f"segments {previous[1] + 1}-{index - 1} of {run} were deleted"))
        previous = (run, index)
        complete, stopped = _scan_file(file, schemas, out, until)
        if stopped:
            break
        if not complete:
            out.truncated = True
            out.error = out.error or f"{file.name}: no footer"
    return out


def segment_topics(path: Path) -> set[str] | None:
    """The channel topics of a finished segment, from its summary alone (None: no readable summary)."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:  # noqa: BLE001 - a cut or damaged file: it has to be read through
        return None
    return None if summary is None else {c.topic for c in summary.channels.values()}


def is_splinenav(recording: Recording) -> bool:
    """Written by a splinenav daemon: its profile, or (an older or rewritten file) a map's initial world."""
    return recording.profile == PROFILE or any(m.schema == "MapSnapshot" for m in recording.messages)
