"""The MCAP side of a log: a `ros2`-profile file, chunked and zstd-compressed, flushed on a wall-clock period.

The file is written in place, not through `dyretkit.fsutil`: a run log must survive its writer being killed,
and only a file that grows on disk chunk by chunk does (an atomic rename would lose the whole run). What a
kill costs is the chunk in progress, so the chunk is closed every `flush_period_s` of wall time (not of the
caller's clock: a simulator may run far faster or slower than real time).
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer as Ros2Writer

from dyretkit.clock import now_ns
from dyretkit.errors import UserError
from dyretkit.fsutil import FILE_MODE, refuse_planted_links
from dyretkit.record.schemas import MSGDEFS

NS = 1_000_000_000

# rosbag2's channel metadata for a latched topic (reliable, transient local, keep last 1), so `ros2 bag play`
# re-publishes it to late subscribers like the original publisher did. Enum values are rmw's.
LATCHED_QOS = {"offered_qos_profiles": (
    "- history: 1\n  depth: 1\n  reliability: 1\n  durability: 1\n"
    "  deadline:\n    sec: 9223372036\n    nsec: 854775807\n"
    "  lifespan:\n    sec: 9223372036\n    nsec: 854775807\n  liveliness: 1\n"
    "  liveliness_lease_duration:\n    sec: 9223372036\n    nsec: 854775807\n"
    "  avoid_ros_namespace_conventions: false\n")}


def header(t_ns: int, frame_id: str = "") -> dict:
    """A ROS 2 `std_msgs/Header` as the dict mcap_ros2 encodes, from nanoseconds."""
    return {"stamp": {"sec": int(t_ns // NS), "nanosec": int(t_ns % NS)}, "frame_id": frame_id}


def _plain(value: Any) -> Any:
    """JSON for the numpy scalars and arrays a caller's `info` dict tends to hold."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, bytes):
        return value.hex()
    if isinstance(value, Path):
        return str(value)
    return repr(value)


def json_text(doc: Mapping[str, Any]) -> str:
    """Compact JSON of an info dict, numpy values and paths made plain and NaN kept: the text of every
    JSON-in-a-string topic, one encoder for all."""
    return json.dumps(doc, default=_plain, separators=(",", ":"), allow_nan=True)


def to_json(doc: Mapping[str, Any]) -> dict:
    """A std_msgs/msg/String message (dict form) holding `doc` as JSON."""
    return {"data": json_text(doc)}


class McapLog:
    """One MCAP file with a fixed topic table; `write` takes a message as a dict of the ROS 2 fields."""

    def __init__(self, path: Path, topics: Mapping[str, str], *, metadata: Mapping[str, str],
                 metadata_name: str, flush_period_s: float = 1.0, chunk_size: int = 4 << 20,
                 latched: tuple[str, ...] = ()):
        if flush_period_s <= 0:
            raise UserError(f"flush period must be positive, got {flush_period_s} s")
        self.path = Path(path)
        refuse_planted_links(self.path)  # `--log-dir /tmp`: another user's /tmp/run.mcap link is not followed
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            # a new file, never an existing one: every caller picked a name that was free (a run log is never
            # overwritten), and O_EXCL follows no link and opens no planted file or FIFO, so a link planted
            # in a shared directory after the check above is refused here rather than written through
            fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, FILE_MODE)
            self._fh = os.fdopen(fd, "wb")  # closed in close(); the file outlives a block
        except FileExistsError:  # (a dangling link too: O_EXCL does not create through one)
            raise UserError(f"{self.path}: cannot write the log: the name is taken (a log is never written over "
                            "an existing file or through a link)") from None
        except OSError as exc:
            raise UserError(f"{self.path}: cannot write the log ({exc.strerror})") from None
        # chunk_size is only the upper bound; the flush period is what normally ends a chunk.
        self._writer = Ros2Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._raw = self._writer._writer  # mcap.writer.Writer: the only way to close a chunk (design.md)
        schema_of: dict[str, Any] = {}
        self._schema: dict[str, Any] = {}
        for topic, datatype in topics.items():
            if datatype not in schema_of:
                schema_of[datatype] = self._writer.register_msgdef(datatype, MSGDEFS[datatype])
            self._schema[topic] = schema_of[datatype]
        self._writer.add_metadata(metadata_name, {str(k): str(v) for k, v in metadata.items()})
        self._period_ns = int(flush_period_s * NS)
        self._next_flush = now_ns() + self._period_ns
        self._last_t: int | None = None
        self._channels: dict[str, int] = {}
        self.counts: dict[str, int] = dict.fromkeys(topics, 0)
        self.flushes = 0
        self.last_flushed_t_ns: int | None = None  # caller time of the newest message that is safe on disk
        self.flushed_counts: dict[str, int] = dict.fromkeys(topics, 0)  # messages per topic safe on disk
        self.latched = frozenset(latched)
        self.on_first: Callable[[int], None] | None = None  # called with the first message's time, before it
        self.closed = False

    def _first(self, t_ns: int) -> None:
        hook, self.on_first = self.on_first, None
        if hook is not None:
            hook(t_ns)

    def metadata(self, name: str, values: dict[str, str]) -> None:
        """A metadata record written now (the run's own is written at open): readers find it by name."""
        if not self.closed:
            self._writer.add_metadata(name, {str(k): str(v) for k, v in values.items()})

    def attach(self, name: str, media_type: str, data: bytes, t_ns: int) -> None:
        """Store a file in the log (the compiled model), so a log alone is enough to replay it."""
        self._writer.add_attachment(create_time=t_ns, log_time=t_ns, name=name, media_type=media_type, data=data)

    def write_cdr(self, topic: str, data: bytes, t_ns: int) -> None:
        """A message already encoded (dyretkit.record.cdr). A topic is written either this way or with
        `write`, never both (each path keeps its own channel)."""
        if self.closed:
            return
        if self._last_t is None:
            self._first(t_ns)
        channel = self._channels.get(topic)
        if channel is None:
            channel = self._channels[topic] = self._raw.register_channel(
                topic=topic, message_encoding="cdr", schema_id=self._schema[topic].id,
                metadata=LATCHED_QOS if topic in self.latched else {})
        self._raw.add_message(channel_id=channel, log_time=t_ns, data=data, publish_time=t_ns,
                              sequence=self.counts[topic])
        self.counts[topic] += 1
        self._last_t = t_ns

    def write(self, topic: str, message: dict, t_ns: int) -> None:
        """A message as a dict of its ROS 2 fields, encoded by mcap_ros2 (for the rare, irregular ones)."""
        if self.closed:
            return
        if self._last_t is None:
            self._first(t_ns)
        self._writer.write_message(topic, self._schema[topic], message, log_time=t_ns, publish_time=t_ns,
                                   sequence=self.counts[topic])
        self.counts[topic] += 1
        self._last_t = t_ns

    def due(self) -> bool:
        """Whether a flush period has passed: the recorder flushes on a clock, not per message, so a chunk
        holds about a second."""
        return now_ns() >= self._next_flush

    def flush(self) -> None:
        """Close the chunk in progress and hand it to the OS (a SIGKILL loses nothing written before)."""
        if self.closed:
            return
        self._raw.flush()
        self.flushes += 1
        self.last_flushed_t_ns = self._last_t
        self.flushed_counts = dict(self.counts)
        self._next_flush = now_ns() + self._period_ns

    def abandon(self) -> None:
        """Stop after a failed write (a full disk): close the file without a footer. Its summary would
        point at offsets the failed chunk never reached; without one, readers stream the file up to the
        last whole chunk, as after a kill."""
        if self.closed:
            return
        self.closed = True
        with contextlib.suppress(OSError):
            self._fh.close()  # a full disk refuses the buffered rest again: the file ends where it ends

    def close(self) -> None:
        """Write the summary and footer (idempotent); a log never closed is still read by the stream reader up
        to its last flushed chunk."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
            self.last_flushed_t_ns = self._last_t
            st = os.fstat(self._fh.fileno())
            if st.st_nlink == 0 and not _still_named(self.path, st):  # removed under the run: nothing kept
                raise FileNotFoundError(errno.ENOENT, "removed while it was written", str(self.path))
        finally:
            self._fh.close()


def _still_named(path: Path, st: os.stat_result) -> bool:
    """Whether `path` still names the open file `st` describes. Why: a link count of 0 is how a removed
    file shows, but some FUSE filesystems leave st_nlink unset and report 0 for every live file; a run
    there would have ended "log gone" (exit 1) beside a complete log."""
    try:
        now = os.stat(path)
    except OSError:
        return False
    return (now.st_dev, now.st_ino) == (st.st_dev, st.st_ino)
