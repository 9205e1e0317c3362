"""MCAP recording of a daemon run: JSON messages with their pydantic JSON Schemas, on topics named by key.

Crash safety: chunks are small and a background thread flushes the writer and the file at least every
``flush_s`` seconds, so a daemon killed with SIGKILL leaves every complete chunk readable (``read_recording``
reads such a file without its footer). Thread-safe: the zenoh callbacks and the workers all write here.
"""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Collection, Iterator
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

from mcap.reader import NonSeekingReader
from mcap.writer import CompressionType, Writer
from pydantic import BaseModel

PROFILE = "splinenav"
CHUNK_BYTES = 32 * 1024
FLUSH_S = 0.5


def recording_path(directory: str | Path, prefix: str = "splinenav") -> Path:
    """``DIR/<prefix>-YYYYmmdd-HHMMSS-ffffff.mcap``: one file per run, sortable by time."""
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    return Path(directory) / f"{prefix}-{stamp}.mcap"


class Recorder:
    """Writes models to an MCAP file; ``close()`` writes the footer (summary and indexes)."""

    def __init__(self, path: str | Path, *, chunk_size: int = CHUNK_BYTES, flush_s: float = FLUSH_S) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=CompressionType.LZ4)
        self._writer.start(profile=PROFILE, library="splinenav")
        self._lock = threading.Lock()
        self._schemas: dict[str, int] = {}
        self._channels: dict[tuple[str, str], int] = {}
        self._dirty = False
        self._closed = False
        self.count = 0
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, args=(flush_s,), name="mcap-flush", daemon=True)
        self._flusher.start()

    def _channel(self, topic: str, model: type[BaseModel]) -> int:
        key = (topic, model.__name__)
        if key not in self._channels:
            if model.__name__ not in self._schemas:
                data = json.dumps(model.model_json_schema()).encode()
                self._schemas[model.__name__] = self._writer.register_schema(model.__name__, "jsonschema", data)
            self._channels[key] = self._writer.register_channel(topic, "json", self._schemas[model.__name__])
        return self._channels[key]

    def write(self, topic: str, message: BaseModel, *, sequence: int = 0, log_time_ns: int | None = None) -> None:
        """Record ``message`` on ``topic`` now (or at ``log_time_ns``); a no-op after close."""
        data = message.model_dump_json().encode()
        now = time.time_ns() if log_time_ns is None else log_time_ns
        with self._lock:
            if self._closed:
                return
            channel = self._channel(topic, type(message))
            self._writer.add_message(channel, log_time=now, data=data, publish_time=now, sequence=sequence)
            self._dirty = True
            self.count += 1

    def write_json(self, topic: str, schema_name: str, schema_data: bytes, data: bytes, *,
                   log_time_ns: int | None = None, sequence: int = 0) -> None:
        """Record JSON ``data`` under a schema that is not a pydantic model (Foxglove's views, copied records)."""
        now = time.time_ns() if log_time_ns is None else log_time_ns
        with self._lock:
            if self._closed:
                return
            if schema_name not in self._schemas:
                self._schemas[schema_name] = self._writer.register_schema(schema_name, "jsonschema", schema_data)
            key = (topic, schema_name)
            if key not in self._channels:
                self._channels[key] = self._writer.register_channel(topic, "json", self._schemas[schema_name])
            self._writer.add_message(self._channels[key], log_time=now, data=data, publish_time=now,
                                     sequence=sequence)
            self._dirty = True
            self.count += 1

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """An MCAP metadata record (``mcap info`` and Foxglove show it): what run this file is."""
        with self._lock:
            if not self._closed:
                self._writer.add_metadata(name, data)
                self._dirty = True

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
            self._writer.finish()
            self._file.close()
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


@dataclass
class Recording:
    """All readable messages of a file in file order, and whether the file ended early (no footer)."""

    messages: list[Recorded]
    truncated: bool
    error: str = ""


def iter_recording(path: str | Path, schemas: Collection[str] | None = None) -> Iterator[Recorded]:
    """Messages in file order (only those of ``schemas``, when given: the others are not decoded); stops (with
    McapError/EOFError and friends) where a truncated file ends."""
    with open(path, "rb") as f:
        for schema, channel, message in NonSeekingReader(f).iter_messages(log_time_order=False):
            name = schema.name if schema else ""
            if schemas is None or name in schemas:
                yield Recorded(channel.topic, name, message.log_time, message.sequence, json.loads(message.data))


def read_recording(path: str | Path, schemas: Collection[str] | None = None) -> Recording:
    """Every complete message of ``path`` (of ``schemas``), also of a file cut short by a crash (``truncated``)."""
    messages: list[Recorded] = []
    try:
        for rec in iter_recording(path, schemas):
            messages.append(rec)
    except Exception as exc:  # a torn record raises McapError, EOFError, struct or decode errors
        return Recording(messages, True, f"{type(exc).__name__}: {exc}")
    return Recording(messages, _has_footer(path) is False)


def _has_footer(path: str | Path) -> bool:
    """A finished MCAP ends with the magic bytes after its footer."""
    with open(path, "rb") as f:
        f.seek(0, 2)
        size = f.tell()
        if size < 8:
            return False
        f.seek(size - 8)
        return f.read(8) == b"\x89MCAP0\r\n"
