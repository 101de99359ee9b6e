"""Read a ROS 1 bag (the DyRET lab's logs) into the same decoded entries as our MCAP reader, for `dyret replay`
and the sensor-log reader.

A ROS 1 bag keeps its index at the end, written when the recorder closes: a bag whose recorder was killed has
no index (its header says index_pos 0), and a cut copy has lost it. `rosbags` reads neither, and neither is
read half-way here: each is one line naming the fix (`rosbag reindex`). Messages come in record-time order
(the index's); a topic whose own header stamps go backwards (a clock that jumped) is refused, since aligning
it with the other topics would be wrong without saying so. Types are decoded with DyRET's definitions and
ROS 1 Noetic's (dyret_msgs.typestore), or with the bag's own definition where its md5sum differs or the type
is not known here; a type with neither is skipped with the reason, as the MCAP reader skips what it cannot
decode.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from contextlib import closing
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rosbags.rosbag1 import Reader, ReaderError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from dyretkit.errors import UserError
from dyretkit.record import dyret_msgs
from dyretkit.record.reader import LogEntry
from dyretkit.userdata import regular_file

if TYPE_CHECKING:
    from tqdm import tqdm

MAGIC = b"#ROSBAG V2.0\n"
REINDEX = "`rosbag reindex` it (ROS 1) and replay the reindexed copy"


def is_ros1_bag(path: Path) -> bool:
    """By content, not name: a ROS 1 bag starts with its version line. Only a regular file is opened (a
    FIFO would block the open until a writer came)."""
    try:
        if not Path(path).is_file():
            return False
        with open(path, "rb") as fh:
            return fh.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


def _index_pos(path: Path) -> int | None:
    """The bag header's index_pos field (0: the recorder never wrote the index), None if unreadable."""
    with open(path, "rb") as fh:
        head = fh.read(len(MAGIC) + 4096)[len(MAGIC):]
    if len(head) < 4:
        return None
    size = int.from_bytes(head[:4], "little")
    fields, i = head[4:4 + size], 0
    while i + 4 <= len(fields):
        n = int.from_bytes(fields[i:i + 4], "little")
        name, _, value = fields[i + 4:i + 4 + n].partition(b"=")
        if name == b"index_pos" and len(value) == 8:
            return int.from_bytes(value, "little")
        i += 4 + n
    return None


@dataclass
class Ros1Reader:
    """A ROS 1 bag as `LogReader` reads an MCAP: decoded entries in time order, what was skipped and why.
    Opening checks the bag (one-line errors); `entries` can be iterated more than once."""

    path: Path
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)  # a ROS 1 bag has none of ours
    attachments: dict[str, bytes] = field(default_factory=dict)
    truncated: bool = False  # an unreadable tail is an error here, never a shorter replay
    skipped: dict[str, list] = field(default_factory=dict)
    topics: dict[str, str] = field(default_factory=dict)  # topic -> message type (ROS 2 style name)

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        regular_file(self.path, "log")
        if not is_ros1_bag(self.path):
            raise UserError(f"{self.path}: not a ROS 1 bag (no '#ROSBAG V2.0' line)")
        with closing(self._open()) as bag:
            self.topics = {c.topic: c.msgtype for c in bag.connections}
            self.message_count = bag.message_count

    def description(self) -> dict[str, str]:
        """The bag's facts for a recording's metadata table (a ROS 1 bag carries no metadata of ours)."""
        return {"log": f"ROS 1 bag {self.path.name}", "messages": str(self.message_count),
                "conventions": "DyRET's (docs/replay-ros1.md)" if self.is_dyret else "REP 103 as written",
                **{f"topic {k}": v for k, v in sorted(self.topics.items())}}

    @property
    def is_dyret(self) -> bool:
        """A bag with a dyret_common message: its IMU and motion capture are in DyRET's frames."""
        return any(t in dyret_msgs.DYRET_TYPES for t in self.topics.values())

    def _open(self) -> Reader:
        size = self.path.stat().st_size
        index_pos = _index_pos(self.path)
        if index_pos == 0:
            raise UserError(f"{self.path}: the bag has no index (its recorder was stopped before closing it); "
                            f"{REINDEX}")
        if index_pos is None or index_pos > size:
            raise UserError(f"{self.path}: truncated: the index at the end of the bag is missing "
                            f"({size} bytes, the header says the index starts at byte {index_pos}); {REINDEX}")
        bag = Reader(self.path)
        try:
            bag.open()
        except (ReaderError, AssertionError, ValueError, KeyError, OSError) as exc:
            first = (str(exc).strip().splitlines() or [exc.__class__.__name__])[0]
            raise UserError(f"{self.path}: truncated or damaged: its index does not read ({first}); "
                            f"{REINDEX}") from None
        return bag

    def _decoders(self, bag: Reader) -> dict[int, Callable[[bytes], Any] | str]:
        """Connection id -> a decoder, or why its messages cannot be decoded."""
        store = dyret_msgs.typestore()
        out: dict[int, Callable[[bytes], Any] | str] = {}
        for c in bag.connections:
            ours = c.msgtype in store.types and store.generate_msgdef(c.msgtype)[1] == c.digest
            use = store
            if not ours:
                text = c.msgdef.data if c.msgdef is not None else ""
                if not text.strip():
                    out[c.id] = f"unknown type {c.msgtype}: not known here and no definition in the bag"
                    continue
                try:  # the bag's own definition (another version of a known type, or a type new to us)
                    use = get_typestore(Stores.EMPTY)
                    use.register(get_types_from_msg(text, c.msgtype))
                except Exception as exc:  # noqa: BLE001 - a foreign definition: its topic is skipped, not fatal
                    out[c.id] = f"unknown type {c.msgtype}: the bag's definition does not parse ({exc})"
                    continue
            out[c.id] = partial(use.deserialize_ros1, typename=c.msgtype)
        return out

    def entries(self, progress: tqdm | None = None,
                topics: set[str] | None = None) -> Generator[LogEntry, None, None]:
        """Decoded messages in record-time order (`topics`: only these). Raises UserError on a damaged chunk or
        a topic whose header stamps go backwards."""
        self.skipped = {}
        last_stamp: dict[str, tuple[int, int]] = {}
        done = 0
        with closing(self._open()) as bag:
            decoders = self._decoders(bag)
            conns = [c for c in bag.connections if topics is None or c.topic in topics]
            if not conns:
                return
            stream = bag.messages(connections=conns)
            n = 0
            while True:
                try:
                    item = next(stream, None)
                except (ReaderError, AssertionError, ValueError, KeyError, OSError, EOFError) as exc:
                    first = (str(exc).strip().splitlines() or [exc.__class__.__name__])[0]
                    raise UserError(f"{self.path}: damaged: a chunk does not read after {n} messages ({first}); "
                                    "its data is corrupt, copy the bag from the robot again") from None
                if item is None:
                    break
                conn, t, data = item
                n += 1
                if progress is not None and n % 256 == 0:
                    pos = int(n / max(self.message_count, 1) * self.path.stat().st_size)
                    progress.update(pos - done)
                    done = pos
                dec = decoders[conn.id]
                if isinstance(dec, str):
                    self._skip(conn.topic, dec)
                    continue
                try:
                    msg = dec(data)
                except Exception:  # noqa: BLE001 - a foreign writer's bad bytes must not end the replay
                    self._skip(conn.topic, f"{conn.msgtype}: bytes that do not decode")
                    continue
                self._check_stamp(conn.topic, msg, n, last_stamp)
                yield LogEntry(conn.topic, conn.msgtype, t, msg)

    def _check_stamp(self, topic: str, msg: Any, n: int, last: dict[str, tuple[int, int]]) -> None:
        stamp = header_stamp_ns(msg)
        if not stamp:  # unstamped (DyRET's hardware_manager leaves State's header empty): record time is used
            return
        before = last.get(topic)
        if before is not None and stamp < before[0]:
            raise UserError(f"{self.path}: {topic}: header stamps go backwards at message {n} "
                            f"({stamp} ns after {before[0]} ns, {(before[0] - stamp) / 1e6:.3f} ms earlier): a "
                            "clock jumped; cut the bag there (rosbag filter) before replaying it")
        last[topic] = (stamp, n)

    def _skip(self, topic: str, why: str) -> None:
        entry = self.skipped.setdefault(topic, [why, 0])
        entry[1] += 1


def header_stamp_ns(msg: Any) -> int:
    """A message's header stamp in ns (0 when it has no header or an empty stamp)."""
    header = getattr(msg, "header", None)
    stamp = getattr(header, "stamp", None)
    if stamp is None:
        return 0
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
