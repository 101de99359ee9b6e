"""CDR (little-endian, XCDR1 as ROS 2 writes it) for the few fixed message types logged every control tick.

mcap_ros2's generic encoder walks the message definition field by field in Python: 15-40 µs a message,
most of it for the 12 joint names of a `JointState`, twice a tick. These encoders pack the same bytes from
precomputed pieces (the names are constant for a run) in a few microseconds. The tests check that they
are byte-identical to mcap_ros2's encoder and that rosbags' own type store decodes them.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from dyretkit.robot.state import ImuSample

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE; alignment counts from after these four bytes
NS = 1_000_000_000
_STAMP = struct.Struct("<iI")
_U32 = struct.Struct("<I")


class _Cdr:
    """A byte builder that tracks the CDR offset (for alignment) as it goes."""

    __slots__ = ("parts", "n")

    def __init__(self) -> None:
        self.parts: list[bytes] = [ENCAPSULATION]
        self.n = 0  # bytes after the encapsulation header

    def raw(self, b: bytes) -> None:
        self.parts.append(b)
        self.n += len(b)

    def align(self, size: int) -> None:
        pad = -self.n % size
        if pad:
            self.raw(b"\0" * pad)

    def u32(self, v: int) -> None:
        self.align(4)
        self.raw(_U32.pack(v))

    def string(self, s: str) -> None:
        data = s.encode()
        self.u32(len(data) + 1)
        self.raw(data + b"\0")

    def bytes(self) -> bytes:
        return b"".join(self.parts)


def _header_tail(frame_id: str) -> bytes:
    """The header after its stamp: the frame id string (the stamp is 8 bytes at offset 0, always aligned)."""
    c = _Cdr()
    c.raw(b"\0" * 8)
    c.string(frame_id)
    return c.bytes()[4 + 8:]


class JointStateEncoder:
    """sensor_msgs/msg/JointState with fixed names and frame id; position, velocity, effort per message."""

    def __init__(self, names: Sequence[str], frame_id: str = ""):
        c = _Cdr()
        c.raw(b"\0" * 8)
        c.string(frame_id)
        c.u32(len(names))
        for name in names:
            c.string(name)
        self._fixed = c.bytes()[4 + 8:]  # everything after the stamp up to the first float64 array
        self._n0 = c.n

    def __call__(self, t_ns: int, position: ArrayLike, velocity: ArrayLike = (), effort: ArrayLike = ()) -> bytes:
        parts = [ENCAPSULATION, _STAMP.pack(t_ns // NS, t_ns % NS), self._fixed]
        n = self._n0
        for values in (position, velocity, effort):
            a = np.ascontiguousarray(values, dtype="<f8")
            pad = -n % 4
            parts.append(b"\0" * pad + _U32.pack(a.size))
            n += pad + 4
            if a.size:
                pad = -n % 8
                parts.append(b"\0" * pad + a.tobytes())
                n += pad + 8 * a.size
        return b"".join(parts)


class StampedDoublesEncoder:
    """A header then a fixed number of float64: TwistStamped (6: linear, angular) and PoseStamped (7:
    position, orientation x y z w)."""

    def __init__(self, count: int, frame_id: str = ""):
        tail = _header_tail(frame_id)
        n = 8 + len(tail)
        self._tail = tail + b"\0" * (-n % 8)
        self._doubles = struct.Struct(f"<{count}d")

    def __call__(self, t_ns: int, *values: float) -> bytes:
        return b"".join((ENCAPSULATION, _STAMP.pack(t_ns // NS, t_ns % NS), self._tail,
                         self._doubles.pack(*values)))


class ImuEncoder:
    """sensor_msgs/msg/Imu of one `ImuSample` (w x y z orientation to ROS's x y z w) with constant
    covariances: header, then 37 float64 (orientation 4, its 9, angular velocity 3, its 9, linear
    acceleration 3, its 9). The run log and the live stream both encode /imu with it."""

    def __init__(self, frame_id: str, covariance: Sequence[Sequence[float]]):
        self._doubles = StampedDoublesEncoder(37, frame_id)
        self._cov = [tuple(float(x) for x in c) for c in covariance]
        if [len(c) for c in self._cov] != [9, 9, 9]:
            raise ValueError("an Imu's covariances are three 3x3 matrices, row-major")

    def __call__(self, t_ns: int, sample: ImuSample) -> bytes:
        w, x, y, z = sample.orientation.tolist()
        oc, gc, ac = self._cov
        return self._doubles(t_ns, x, y, z, w, *oc, *sample.angular_velocity.tolist(), *gc,
                             *sample.linear_acceleration.tolist(), *ac)


def string_msg(text: str) -> bytes:
    """std_msgs/msg/String."""
    data = text.encode()
    return b"".join((ENCAPSULATION, _U32.pack(len(data) + 1), data, b"\0"))


class CanFrameEncoder:
    """dyret_msgs/msg/CanFrame: header, uint32 arbitration_id, bool is_rx, bool is_fd, uint8[] data."""

    def __init__(self, frame_id: str = ""):
        tail = _header_tail(frame_id)
        self._tail = tail + b"\0" * (-(8 + len(tail)) % 4)

    def __call__(self, t_ns: int, arbitration_id: int, is_rx: bool, is_fd: bool, data: bytes) -> bytes:
        # id (4, aligned) + 2 bools -> offset ≡ 2 (mod 4): two pad bytes before the array length
        return b"".join((ENCAPSULATION, _STAMP.pack(t_ns // NS, t_ns % NS), self._tail,
                         struct.pack("<I??xxI", arbitration_id, is_rx, is_fd, len(data)), bytes(data)))


class TFMessageEncoder:
    """tf2_msgs/msg/TFMessage with a fixed list of (parent, child) frames; per message one stamp for all and
    (n, 7) float64: translation x y z, rotation x y z w. The frame names fix the whole layout, so a message
    is the constant pieces joined with the stamp and each transform's 56 bytes of doubles (3.7 µs for 12
    transforms here; a numpy scatter into a template took 12)."""

    def __init__(self, frames: Sequence[tuple[str, str]]):
        c = _Cdr()
        c.u32(len(frames))
        holes = []  # (offset, size) of each stamp and each block of 7 doubles, in the whole message
        for parent, child in frames:
            c.align(4)
            holes.append((4 + c.n, 8))
            c.raw(b"\0" * 8)
            c.string(parent)
            c.string(child)
            c.align(8)
            holes.append((4 + c.n, 56))
            c.raw(b"\0" * 56)
        template, last = c.bytes(), 0
        self._pieces: list[bytes] = []  # the constant bytes before each hole
        for offset, size in holes:
            self._pieces.append(template[last:offset])
            last = offset + size
        self._tail = template[last:]
        self.n = len(frames)

    def __call__(self, t_ns: int, values: np.ndarray) -> bytes:
        data = memoryview(np.ascontiguousarray(values, dtype="<f8").tobytes())
        stamp = _STAMP.pack(t_ns // NS, t_ns % NS)
        p = self._pieces
        parts: list[bytes | memoryview] = []
        for i in range(self.n):
            parts += (p[2 * i], stamp, p[2 * i + 1], data[56 * i:56 * i + 56])
        parts.append(self._tail)
        return b"".join(parts)


class OdometryEncoder:
    """nav_msgs/msg/Odometry with fixed frame ids (REP 105: `odom` -> `base_link`); per message the pose
    (x y z, quaternion x y z w), its 6x6 covariance, the twist (base_link frame: linear, angular) and its
    6x6 covariance, 85 float64 after a constant head."""

    def __init__(self, frame_id: str, child_frame_id: str):
        c = _Cdr()
        c.raw(b"\0" * 8)
        c.string(frame_id)
        c.string(child_frame_id)
        c.align(8)
        self._head = c.bytes()[4 + 8:]
        self._doubles = struct.Struct("<85d")

    def __call__(self, t_ns: int, values: Sequence[float] | np.ndarray) -> bytes:
        return b"".join((ENCAPSULATION, _STAMP.pack(t_ns // NS, t_ns % NS), self._head,
                         np.ascontiguousarray(values, dtype="<f8").tobytes()))


def odometry_values(position: ArrayLike, quaternion: ArrayLike, velocity: ArrayLike, angular_velocity: ArrayLike,
                    pose_covariance: ArrayLike, twist_covariance: ArrayLike) -> np.ndarray:
    """The 85 doubles of an Odometry in field order, from a w x y z quaternion (ROS writes x y z w)."""
    q = np.asarray(quaternion, dtype=np.float64)
    out = np.empty(85)
    out[0:3] = position
    out[3:6] = q[1:4]
    out[6] = q[0]
    out[7:43] = np.asarray(pose_covariance, dtype=np.float64).reshape(36)
    out[43:46] = velocity
    out[46:49] = angular_velocity
    out[49:85] = np.asarray(twist_covariance, dtype=np.float64).reshape(36)
    return out
