"""What a remote sender may put on `/cmd_vel`, and the checks between its bytes and the runtime.

A sender is untrusted: a Foxglove panel typed into by hand, a ROS 2 stack on another machine, a fuzzer.
Every message is decoded strictly (exact CDR lengths, finite numbers, known shapes) and bounded in size
before anything is parsed, and a command beyond what any sender could sensibly mean for this robot is
rejected rather than saturated: 50 m/s is a unit error (mm/s, deg/s), not a wish to walk fast. A command
within the bounds but beyond the library's reach is the runtime's to saturate (docs/runtime.md).
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass

# A TwistStamped with a 200-character frame id is under 300 bytes; 4 KiB leaves room for any sane header
# and bounds what one message costs to parse.
MAX_MESSAGE_BYTES = 4096
# Beyond these the sender has its units wrong (the default library's box is 0.3 m/s and 1 rad/s; Foxglove's
# Teleop panel sends 1.0 by default, which passes and saturates).
MAX_SPEED = 1.0  # m/s
MAX_TURN_RATE = 2.0  # rad/s

TWIST = "geometry_msgs/msg/Twist"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
# ROS 1 style names, as Foxglove's panels use them for some data sources
TWIST_NAMES = {TWIST, "geometry_msgs/Twist"}
STAMPED_NAMES = {TWIST_STAMPED, "geometry_msgs/TwistStamped"}

_CDR_BE, _CDR_LE = b"\x00\x00", b"\x00\x01"  # representation identifiers (plain CDR, big / little endian)
TWIST_CDR_BYTES = 4 + 48


class BadMessage(ValueError):
    """A message that is ignored; `kind` names the reason for the counters and the event log."""

    def __init__(self, kind: str, detail: str):
        super().__init__(f"{kind}: {detail}")
        self.kind = kind
        self.detail = detail


@dataclass(frozen=True)
class Velocity:
    """A decoded, range-checked velocity command: what every remote message format comes down to before the
    gate acts on it."""

    speed: float  # linear.x, m/s
    turn_rate: float  # angular.z, rad/s (left positive)


def check_size(data: bytes, limit: int = MAX_MESSAGE_BYTES) -> None:
    """Refuse a message longer than `limit` bytes before decoding it: a flood of large frames must not cost
    the decoder's time."""
    if len(data) > limit:
        raise BadMessage("oversized", f"{len(data)} bytes (limit {limit})")


def _velocity(values: Sequence[float], limits: tuple[float, float]) -> Velocity:
    """linear.x and angular.z of a Twist's six numbers; the other four are ignored (a legged robot on
    the ground cannot strafe in this toolkit's descriptor space, or fly)."""
    if not all(isinstance(v, float) and math.isfinite(v) for v in values):
        raise BadMessage("non_finite", f"twist has a non-finite number: {list(values)}")
    speed, turn = values[0], values[5]
    max_speed, max_turn = limits
    if abs(speed) > max_speed or abs(turn) > max_turn:
        raise BadMessage("out_of_range", f"speed {speed:g} m/s, turn rate {turn:g} rad/s beyond "
                                         f"|{max_speed:g}| m/s, |{max_turn:g}| rad/s")
    return Velocity(speed, turn)


# -- CDR (what ROS 2 and zenoh-bridge-ros2dds carry) --------------------------------------------------------
def decode_cdr(data: bytes, stamped: bool | None = None,
               limits: tuple[float, float] = (MAX_SPEED, MAX_TURN_RATE)) -> Velocity:
    """A CDR Twist (52 bytes) or TwistStamped. `stamped=None` decides by length: a Twist is always exactly
    52 bytes and a TwistStamped never is (its header alone adds at least 16)."""
    check_size(data)
    if len(data) < 4 or data[:2] not in (_CDR_BE, _CDR_LE):
        raise BadMessage("malformed", "not CDR (no plain-CDR encapsulation header)")
    end = "<" if data[:2] == _CDR_LE else ">"
    body = data[4:]
    if stamped is None:
        stamped = len(data) != TWIST_CDR_BYTES
    off = 0
    if stamped:
        if len(body) < 12:
            raise BadMessage("malformed", f"TwistStamped of {len(data)} bytes is too short")
        (n,) = struct.unpack_from(end + "I", body, 8)  # frame_id length, NUL included
        off = 12 + n
        if n < 1 or off > len(body) or body[off - 1] != 0:
            raise BadMessage("malformed", "TwistStamped header's frame_id is not a terminated string")
        off += -off % 8
    if len(body) != off + 48:
        raise BadMessage("malformed", f"{'TwistStamped' if stamped else 'Twist'} of {len(data)} bytes "
                                      f"(expected {4 + off + 48})")
    return _velocity(struct.unpack_from(end + "6d", body, off), limits)


# -- JSON (what Foxglove's Teleop and Publish panels send) ----------------------------------------------
def _vector(doc: object, name: str) -> list[float]:
    v = doc.get(name, {}) if isinstance(doc, dict) else None
    if not isinstance(v, dict):
        raise BadMessage("malformed", f"'{name}' is not an object")
    out = []
    for axis in "xyz":
        x = v.get(axis, 0.0)
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise BadMessage("malformed", f"'{name}.{axis}' is not a number")
        try:
            out.append(float(x))
        except OverflowError:  # an integer beyond the double range
            raise BadMessage("non_finite", f"'{name}.{axis}' is beyond the double range") from None
    return out


def decode_json(data: bytes, limits: tuple[float, float] = (MAX_SPEED, MAX_TURN_RATE)) -> Velocity:
    """A JSON Twist {"linear": {...}, "angular": {...}} or TwistStamped {"header": ..., "twist": {...}}
    (decided by the presence of "twist"). Missing axes are 0, as Foxglove's panels omit them."""
    check_size(data)
    try:
        doc = json.loads(data)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise BadMessage("malformed", f"not JSON ({str(exc)[:60]})") from None
    if isinstance(doc, dict) and "twist" in doc:
        doc = doc["twist"]
    if not isinstance(doc, dict):
        raise BadMessage("malformed", "a Twist must be a JSON object")
    return _velocity([*_vector(doc, "linear"), *_vector(doc, "angular")], limits)


def decode(data: bytes, encoding: str, schema_name: str = "",
           limits: tuple[float, float] = (MAX_SPEED, MAX_TURN_RATE)) -> Velocity:
    """By the channel's advertised encoding ("json" or "cdr") and schema name."""
    if encoding == "json":
        return decode_json(data, limits)
    if encoding in ("cdr", "ros2"):
        stamped = True if schema_name in STAMPED_NAMES else False if schema_name in TWIST_NAMES else None
        return decode_cdr(data, stamped, limits)
    raise BadMessage("unsupported", f"encoding '{encoding[:40]}' (use json or cdr)")


# -- sensors in (sensor_msgs/Imu from DyRET's Xsens driver, geometry_msgs/PoseStamped from motion capture) ----
IMU_DOUBLES = 37  # orientation (4), its covariance (9), angular velocity (3), (9), linear acceleration (3), (9)
POSE_DOUBLES = 7  # position (3), orientation x y z w (4)


def decode_stamped_doubles(data: bytes, count: int, what: str) -> tuple[int, str, tuple[float, ...]]:
    """A CDR message that is a std_msgs/Header then exactly `count` float64 (sensor_msgs/Imu,
    geometry_msgs/PoseStamped): (header stamp in ns, frame_id, the numbers). Lengths are exact: a message
    one byte off is not the type it claims to be."""
    check_size(data)
    if len(data) < 4 or data[:2] not in (_CDR_BE, _CDR_LE):
        raise BadMessage("malformed", "not CDR (no plain-CDR encapsulation header)")
    end = "<" if data[:2] == _CDR_LE else ">"
    body = data[4:]
    if len(body) < 12:
        raise BadMessage("malformed", f"{what} of {len(data)} bytes is too short")
    sec, nsec, n = struct.unpack_from(end + "iII", body, 0)
    off = 12 + n
    if n < 1 or off > len(body) or body[off - 1] != 0:
        raise BadMessage("malformed", f"{what} header's frame_id is not a terminated string")
    if nsec >= 1_000_000_000:
        raise BadMessage("malformed", f"{what} stamp has {nsec} ns in a second")
    try:
        frame = body[12:off - 1].decode()
    except UnicodeDecodeError:
        raise BadMessage("malformed", f"{what} frame_id is not UTF-8") from None
    off += -off % 8
    if len(body) != off + 8 * count:
        raise BadMessage("malformed", f"{what} of {len(data)} bytes (expected {4 + off + 8 * count})")
    return sec * 1_000_000_000 + nsec, frame, struct.unpack_from(f"{end}{count}d", body, off)
