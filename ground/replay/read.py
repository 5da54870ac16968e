"""Reading MCAP recordings for ``python -m ground replay``, whole or salvaged.

Every file is read **linearly**, chunk by chunk, so a complete file and a crashed one
(no summary, no footer, a chunk cut in half) go through the same code: what the reader
gets before the damaged end is kept, the ``McapError`` it raises there is caught and
reported (``Recording.damage``), never re-raised. Chunk CRCs are checked, so a
corrupted chunk ends the salvage instead of yielding garbage.

Messages stay raw (``bytes``) until a user decodes them: ``replay info`` never parses
JSON, ``plot``/``video``/``stream`` decode only the topics they draw or send. Channels
are read generically by topic and schema name (this package never imports ``agent``).
"""

from __future__ import annotations

import json
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from ground.errors import GroundError


MCAP_MAGIC = b"\x89MCAP0\r\n"


class ReplayError(GroundError):
    """A recording cannot be read or used; names the file and says why."""

    def __init__(self, path: str | Path, reason: str) -> None:
        self.path = str(path)
        self.reason = reason
        super().__init__(f"{path}: {reason}")


@dataclass(frozen=True)
class LoggedMessage:
    """One message as logged: log time [ns], its channel's topic and schema name, raw data."""

    log_time_ns: int
    topic: str
    schema_name: str
    data: bytes
    source: str  # the file it came from

    @property
    def log_time_s(self) -> float:
        return self.log_time_ns * 1e-9

    def json(self) -> Any:
        try:
            return json.loads(self.data)
        except (ValueError, UnicodeDecodeError) as error:
            raise ReplayError(self.source, f"message on {self.topic} at {self.log_time_s:.3f} s is not JSON: {error}") from None


@dataclass
class ChannelStats:
    id: int
    topic: str
    message_encoding: str
    schema_name: str
    schema_encoding: str
    schema_data: bytes = b""
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None

    @property
    def rate_hz(self) -> float | None:
        if self.count < 2 or self.first_ns is None or self.last_ns is None or self.last_ns <= self.first_ns:
            return None
        return (self.count - 1) / ((self.last_ns - self.first_ns) * 1e-9)


@dataclass
class ChunkStats:
    count: int = 0
    compressed_bytes: int = 0
    uncompressed_bytes: int = 0


@dataclass
class Recording:
    """What a linear read of one MCAP file recovered."""

    path: Path
    size_bytes: int
    library: str = ""
    profile: str = ""
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    channels: dict[int, ChannelStats] = field(default_factory=dict)
    messages: list[LoggedMessage] = field(default_factory=list)
    chunks: dict[str, ChunkStats] = field(default_factory=dict)  # compression ("" = none) -> stats
    attachments: int = 0
    complete: bool = False  # the footer was reached
    damage: str | None = None  # why the read stopped early (None for an intact file)
    good_bytes: int = 0  # the offset up to which the file read cleanly

    @property
    def start_ns(self) -> int | None:
        return min((m.log_time_ns for m in self.messages), default=None)

    @property
    def end_ns(self) -> int | None:
        return max((m.log_time_ns for m in self.messages), default=None)

    @property
    def chunk_count(self) -> int:
        return sum(c.count for c in self.chunks.values())

    @property
    def scenario_spec(self) -> tuple[str, str] | None:
        """``(name, source)`` from the ``scenario`` metadata record the twin writes, if any."""
        record = self.metadata.get("scenario")
        if not record:
            return None
        return record.get("name", ""), record.get("source", "")

    def topics(self) -> Counter:
        return Counter(m.topic for m in self.messages)


def _damage_errors() -> tuple[type[BaseException], ...]:
    """Everything the mcap reader raises on a cut or corrupted file."""
    from mcap.exceptions import McapError
    from mcap.stream_reader import CRCValidationError

    errors: list[type[BaseException]] = [McapError, CRCValidationError, struct.error, UnicodeDecodeError]
    try:
        import zstandard

        errors.append(zstandard.ZstdError)
    except ImportError:  # mcap then refuses zstd chunks with UnsupportedCompressionError, a McapError
        pass
    return tuple(errors)


def _describe(error: BaseException) -> str:
    from mcap.exceptions import EndOfFile

    if isinstance(error, (EndOfFile, struct.error)):
        return "file ends inside a record"
    return f"{type(error).__name__}: {error}" if str(error) else type(error).__name__


def read_recording(path: str | Path) -> Recording:
    """Read ``path`` linearly; a damaged end is recorded in ``damage``, not raised.

    Raises ``ReplayError`` only when nothing can be recovered: the file is missing,
    unreadable, or does not start with the MCAP magic and header.
    """
    from mcap.exceptions import InvalidMagic
    from mcap.records import Attachment, Channel, Chunk, Footer, Header, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader, breakup_chunk

    path = Path(path)
    try:
        stream = open(path, "rb")
    except OSError as error:
        raise ReplayError(path, f"cannot open: {error.strerror or error}") from None
    damage_errors = _damage_errors()
    with stream:
        size = path.stat().st_size
        if stream.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise ReplayError(path, f"not an MCAP file: it does not start with the MCAP magic bytes ({size} bytes)")
        stream.seek(0)
        rec = Recording(path=path, size_bytes=size)
        schemas: dict[int, Schema] = {}
        source = str(path)

        def handle(record) -> None:
            if isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                if record.id not in rec.channels:
                    schema = schemas.get(record.schema_id)
                    rec.channels[record.id] = ChannelStats(
                        record.id, record.topic, record.message_encoding,
                        schema.name if schema else "", schema.encoding if schema else "",
                        schema.data if schema else b"")
            elif isinstance(record, Message):
                channel = rec.channels.get(record.channel_id)
                if channel is None:
                    raise ReplayError(path, f"message on unknown channel {record.channel_id} at byte {stream.tell()}")
                channel.count += 1
                t = record.log_time
                channel.first_ns = t if channel.first_ns is None else min(channel.first_ns, t)
                channel.last_ns = t if channel.last_ns is None else max(channel.last_ns, t)
                rec.messages.append(LoggedMessage(t, channel.topic, channel.schema_name, record.data, source))

        reader = StreamReader(stream, emit_chunks=True)
        records = reader.records
        try:
            for record in records:
                if isinstance(record, Header):
                    rec.library, rec.profile = record.library, record.profile
                elif isinstance(record, Chunk):
                    inner = breakup_chunk(record, validate_crc=True)  # decode fully before counting it
                    stats = rec.chunks.setdefault(record.compression, ChunkStats())
                    stats.count += 1
                    stats.compressed_bytes += len(record.data)
                    stats.uncompressed_bytes += record.uncompressed_size
                    for inner_record in inner:
                        handle(inner_record)
                elif isinstance(record, Metadata):
                    rec.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Attachment):
                    rec.attachments += 1
                elif isinstance(record, Footer):
                    rec.complete = True
                else:
                    handle(record)
                rec.good_bytes = stream.tell()
        except InvalidMagic:
            if rec.good_bytes == 0:
                raise ReplayError(path, "not an MCAP file: it does not start with the MCAP magic bytes") from None
            if not rec.complete:
                rec.damage = f"bad magic at byte {rec.good_bytes}"
        except damage_errors as error:
            why = _describe(error)
            if rec.good_bytes == 0 and not rec.library and not rec.messages:
                raise ReplayError(path, f"not a readable MCAP file ({size} bytes): {why}") from None
            rec.damage = f"{why} after byte {rec.good_bytes} of {size}"
        if not rec.complete and rec.damage is None:
            rec.damage = f"no footer after byte {rec.good_bytes} of {size}"
    return rec


def read_recordings(paths: Iterable[str | Path]) -> list[Recording]:
    recordings = [read_recording(p) for p in paths]
    if not recordings:
        raise ReplayError("(no files)", "give at least one MCAP file")
    return recordings


def merged_messages(recordings: list[Recording], topic_prefix: str = "") -> list[LoggedMessage]:
    """Every message whose topic starts with ``topic_prefix``, all files merged on log time.

    The sort is stable: messages with equal log times keep their file and write order.
    """
    out = [m for r in recordings for m in r.messages if m.topic.startswith(topic_prefix)]
    out.sort(key=lambda m: m.log_time_ns)
    return out


def salvage_note(rec: Recording) -> str | None:
    """A one-line report for a damaged file (None for an intact one)."""
    if rec.complete and rec.damage is None:
        return None
    return (f"{rec.path}: truncated or crashed file ({rec.damage}); salvaged {len(rec.messages)} messages "
            f"from {rec.chunk_count} chunks")
