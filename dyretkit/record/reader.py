"""Read any of our MCAP logs front to back with the stream reader, which needs no footer or index.

A log whose writer was killed ends in the middle of a record: the seeking reader refuses such a file, the
stream reader yields every complete chunk and then fails on the torn tail. Here that failure ends the
iteration and sets `truncated`, so a killed run replays up to its last flush.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING

from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Footer, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap_ros2.decoder import DecoderFactory

from dyretkit.errors import UserError
from dyretkit.userdata import regular_file

if TYPE_CHECKING:
    from tqdm import tqdm

try:  # a flipped bit in a zstd chunk fails decompression before the CRC is checked
    from zstandard import ZstdError
    _CODEC_ERRORS: tuple[type[Exception], ...] = (ZstdError,)
except ImportError:
    _CODEC_ERRORS = ()
class _InvalidOpcode(McapError):
    pass


class _ValidOpcodes(StreamReader):
    """The stream reader, ending at opcode 0x00, which the MCAP spec reserves as never valid. The library
    skips any record it does not know, and a zero-filled tail (what a file system can leave after a
    crash, or `truncate -s`) reads as empty unknown records, nine bytes at a time: 50 GB took hours.
    It is a torn tail like any other (`_TORN`). Opcodes 0x80-0xff are user records and still skipped."""

    def _read_record(self, opcode: int, length: int) -> McapRecord | None:  # the library's own (private) hook
        if opcode == 0:
            raise _InvalidOpcode("opcode 0x00 is not a record")
        return super()._read_record(opcode, length)


# what a torn tail of a killed writer (or a cut copy) raises while records are read
_TORN: tuple[type[Exception], ...] = (McapError, EOFError, struct.error, ValueError, RuntimeError,
                                      *_CODEC_ERRORS)


@dataclass
class LogEntry:
    """One message of a log, decoded (ROS 2 CDR) into attribute access."""

    topic: str
    datatype: str
    log_time: int
    msg: SimpleNamespace


@dataclass
class LogReader:
    """Reads a log with the streaming reader, so a file killed mid-write (no footer) still yields every
    complete chunk; `truncated` and `complete` say how it ended."""

    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, bytes] = field(default_factory=dict)
    truncated: bool = False
    complete: bool = False  # the footer was reached
    bytes_read: int = 0
    # topic -> (why, count) for messages that are not decoded: not ROS 2 CDR, or bytes the schema rejects
    skipped: dict[str, list] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        regular_file(self.path, "log")

    def entries(self, progress: tqdm | None = None) -> Iterator[LogEntry]:
        """Decoded messages in file order (the order they were written). Metadata records and attachments
        land in `self.metadata` / `self.attachments` as they are met (ours come before any message)."""
        factory = DecoderFactory()
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        decoders: dict[int, tuple[Callable[[bytes], SimpleNamespace], str]] = {}  # channel -> (decoder, schema)
        with open(self.path, "rb") as fh:
            head = fh.read(8)
            if head[:5] != b"\x89MCAP":
                raise UserError(f"{self.path}: not an MCAP file, nor a ROS 1 bag (it starts with neither magic)")
            fh.seek(0)
            reader = _ValidOpcodes(fh, skip_magic=False, validate_crcs=True)  # a flipped chunk ends the read
            records = reader.records
            last = 0
            while True:
                try:
                    record = next(records)
                except StopIteration:
                    break
                except _TORN:
                    self.truncated = True  # torn tail of a killed writer (or a cut copy)
                    break
                if progress is not None:
                    pos = fh.tell()
                    progress.update(pos - last)
                    last = pos
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Message):
                    ch = channels.get(record.channel_id)
                    if ch is None:
                        continue
                    known = decoders.get(ch.id)
                    if known is None:
                        schema = schemas.get(ch.schema_id)
                        dec = factory.decoder_for(ch.message_encoding, schema) if schema is not None else None
                        if schema is None or dec is None:  # not ROS 2 (json, protobuf, no schema): skipped
                            self._skip(ch.topic, f"{ch.message_encoding or 'unknown'} encoding, not ROS 2 CDR")
                            continue
                        known = decoders[ch.id] = (dec, schema.name)
                    dec, schema_name = known
                    try:
                        msg = dec(record.data)
                    except Exception:  # noqa: BLE001 - a foreign writer's bad bytes must not end the replay
                        self._skip(ch.topic, f"{schema_name}: bytes that do not decode")
                        continue
                    yield LogEntry(ch.topic, schema_name, record.log_time, msg)
                elif isinstance(record, Metadata):
                    self.metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Attachment):
                    self.attachments[record.name] = bytes(record.data)
                elif isinstance(record, Footer):
                    self.complete = True
            self.bytes_read = fh.tell()
            self.truncated = not self.complete  # cut at a record boundary or inside one: the same to us

    def _skip(self, topic: str, why: str) -> None:
        entry = self.skipped.setdefault(topic, [why, 0])
        entry[1] += 1
