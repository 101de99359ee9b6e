"""What `/cmd_vel` accepts: Twist and TwistStamped in JSON (Foxglove) and CDR (ROS 2), encoded here by
independent writers (rosbags' ROS 2 type store, pycdr2); everything else is a BadMessage, never a crash."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from rosbags.typesys import Stores, get_typestore

from dyretkit.remote.messages import (
    MAX_MESSAGE_BYTES,
    BadMessage,
    Velocity,
    decode,
    decode_cdr,
    decode_json,
)

TS = get_typestore(Stores.ROS2_HUMBLE)
Twist, Vector3 = TS.types["geometry_msgs/msg/Twist"], TS.types["geometry_msgs/msg/Vector3"]
TwistStamped, Header = TS.types["geometry_msgs/msg/TwistStamped"], TS.types["std_msgs/msg/Header"]
Time = TS.types["builtin_interfaces/msg/Time"]


def twist_cdr(speed: float, turn: float, lin_y: float = 0.0) -> bytes:
    return bytes(TS.serialize_cdr(Twist(Vector3(speed, lin_y, 0.0), Vector3(0.0, 0.0, turn)),
                                  "geometry_msgs/msg/Twist"))


def stamped_cdr(speed: float, turn: float, frame: str) -> bytes:
    msg = TwistStamped(Header(Time(12, 34), frame), Twist(Vector3(speed, 0.0, 0.0), Vector3(0.0, 0.0, turn)))
    return bytes(TS.serialize_cdr(msg, "geometry_msgs/msg/TwistStamped"))


try:  # pycdr2 resolves field types by module-level name
    from dataclasses import dataclass

    import pycdr2
    from pycdr2.types import float64

    @dataclass
    class V3(pycdr2.IdlStruct, typename="geometry_msgs/msg/Vector3"):
        x: float64
        y: float64
        z: float64

    @dataclass
    class Tw(pycdr2.IdlStruct, typename="geometry_msgs/msg/Twist"):
        linear: V3
        angular: V3
except ImportError:  # pragma: no cover - dev dependency
    pycdr2 = None


def test_cdr_twist_from_rosbags_and_pycdr2():
    assert decode_cdr(twist_cdr(0.2, -0.3, lin_y=0.5)) == Velocity(0.2, -0.3)  # linear.y ignored
    if pycdr2 is None:
        pytest.skip("pycdr2 not installed")
    data = Tw(V3(0.1, 0, 0), V3(0, 0, 0.4)).serialize()
    assert data == twist_cdr(0.1, 0.4)
    assert decode(data, "cdr", "geometry_msgs/msg/Twist") == Velocity(0.1, 0.4)


@pytest.mark.parametrize("frame", ["", "b", "base", "base_link", "odom_frame_x", "x" * 200])
def test_cdr_twist_stamped_every_alignment(frame):
    data = stamped_cdr(-0.1, 0.25, frame)
    assert decode_cdr(data) == Velocity(-0.1, 0.25)  # by length
    assert decode(data, "cdr", "geometry_msgs/msg/TwistStamped") == Velocity(-0.1, 0.25)


def test_cdr_big_endian():
    data = b"\x00\x00\x00\x00" + struct.pack(">6d", 0.05, 0, 0, 0, 0, -0.2)
    assert decode_cdr(data) == Velocity(0.05, -0.2)


def test_json_twist_as_foxglove_sends_it():
    msg = {"linear": {"x": 0.15, "y": 0, "z": 0}, "angular": {"x": 0, "y": 0, "z": -0.5}}
    assert decode_json(json.dumps(msg).encode()) == Velocity(0.15, -0.5)
    assert decode_json(b'{"linear": {"x": 1}}') == Velocity(1.0, 0.0)  # missing axes are zero
    stamped = {"header": {"stamp": {"sec": 1, "nanosec": 2}, "frame_id": "base"}, "twist": msg}
    assert decode(json.dumps(stamped).encode(), "json", "geometry_msgs/msg/TwistStamped") == Velocity(0.15, -0.5)


@pytest.mark.parametrize("data, kind", [
    (b"{not json", "malformed"),
    (b"[1, 2, 3]", "malformed"),
    (b'{"linear": 3}', "malformed"),
    (b'{"linear": {"x": "fast"}}', "malformed"),
    (b'{"linear": {"x": true}}', "malformed"),
    (b'{"linear": {"x": NaN}}', "non_finite"),
    (b'{"angular": {"z": Infinity}}', "non_finite"),
    (b'{"linear": {"x": 1e400}}', "non_finite"),
    (b'{"linear": {"x": ' + b"9" * 400 + b"}}", "non_finite"),
    (b'{"linear": {"x": 50.0}}', "out_of_range"),  # mm/s sent as m/s
    (b'{"angular": {"z": 57.3}}', "out_of_range"),  # degrees sent as radians
    (b"\xff\xfe garbage", "malformed"),
    (b"[" * 100_000, "oversized"),
    (b"[" * 4000, "malformed"),  # deep nesting within the size limit
])
def test_json_rejects(data, kind):
    with pytest.raises(BadMessage) as exc:
        decode_json(data)
    assert exc.value.kind == kind


@pytest.mark.parametrize("data, kind", [
    (b"", "malformed"),
    (b"\x00\x01", "malformed"),
    (b"\x07\x07\x00\x00" + bytes(48), "malformed"),  # not a CDR encapsulation
    (twist_cdr(0.1, 0.0)[:-1], "malformed"),
    (twist_cdr(0.1, 0.0) + b"\0", "malformed"),  # 53 bytes: neither a Twist nor a TwistStamped
    (stamped_cdr(0.1, 0.0, "base")[:-8], "malformed"),
    (b"\x00\x01\x00\x00" + bytes(8) + struct.pack("<I", 1 << 30) + bytes(60), "malformed"),  # string past end
    (twist_cdr(float("nan"), 0.0), "non_finite"),
    (twist_cdr(0.0, float("-inf")), "non_finite"),
    (twist_cdr(3.0, 0.0), "out_of_range"),
    (b"\x00\x01\x00\x00" + bytes(MAX_MESSAGE_BYTES), "oversized"),
])
def test_cdr_rejects(data, kind):
    with pytest.raises(BadMessage) as exc:
        decode_cdr(data)
    assert exc.value.kind == kind


def test_unknown_encoding():
    with pytest.raises(BadMessage) as exc:
        decode(b"\x08\x01", "protobuf", "foxglove.Twist")
    assert exc.value.kind == "unsupported"


def test_random_bytes_only_ever_raise_bad_message():
    """A fuzz of what a broken sender might put on the wire: nothing but BadMessage or a bounded velocity."""
    rng = np.random.default_rng(0)
    for i in range(3000):
        n = int(rng.integers(0, 200))
        data = rng.bytes(n)
        if i % 3 == 0:
            data = b"\x00\x01\x00\x00" + data  # past the header check
        for fn in (lambda d: decode_cdr(d), lambda d: decode_json(d), lambda d: decode(d, "cdr", "")):
            try:
                v = fn(data)
            except BadMessage:
                continue
            assert abs(v.speed) <= 1.0 and abs(v.turn_rate) <= 2.0


# -- the edges (mutation testing, docs/testing.md) ------------------------------------------------------
def _detail(fn, *args, **kw) -> tuple[str, str]:
    with pytest.raises(BadMessage) as exc:
        fn(*args, **kw)
    return exc.value.kind, exc.value.detail


def test_bad_message_says_its_kind_and_detail():
    assert str(BadMessage("malformed", "why")) == "malformed: why"


def test_size_limit_is_inclusive():
    from dyretkit.remote.messages import check_size

    check_size(bytes(MAX_MESSAGE_BYTES))
    assert _detail(check_size, bytes(MAX_MESSAGE_BYTES + 1)) == ("oversized", f"{MAX_MESSAGE_BYTES + 1} bytes "
                                                                               f"(limit {MAX_MESSAGE_BYTES})")


def test_limits_are_inclusive_and_passed_through():
    assert decode_json(b'{"linear": {"x": 1.0}, "angular": {"z": -2.0}}') == Velocity(1.0, -2.0)
    assert decode_cdr(twist_cdr(-1.0, 2.0)) == Velocity(-1.0, 2.0)
    tight = (0.1, 0.2)
    for enc, data in (("json", b'{"linear": {"x": 0.15}}'), ("cdr", twist_cdr(0.15, 0.0)),
                      ("ros2", twist_cdr(0.0, 0.25))):
        assert _detail(decode, data, enc, "", tight)[0] == "out_of_range"
    assert decode(twist_cdr(0.1, 0.2), "ros2", "", tight) == Velocity(0.1, 0.2)


def test_cdr_short_messages_say_why():
    assert _detail(decode_cdr, b"\x00\x01\x00\x00") == ("malformed", "TwistStamped of 4 bytes is too short")
    assert _detail(decode_cdr, b"\x00\x01\x00")[1] == "not CDR (no plain-CDR encapsulation header)"
    body12 = b"\x00\x01\x00\x00" + bytes(8) + struct.pack("<I", 0)
    assert _detail(decode_cdr, body12) == ("malformed", "TwistStamped header's frame_id is not a terminated string")
    # a frame id that ends exactly where the body ends: no room for the twist
    end = b"\x00\x01\x00\x00" + bytes(8) + struct.pack("<I", 4) + b"abc\0"
    assert _detail(decode_cdr, end) == ("malformed", "TwistStamped of 20 bytes (expected 68)")


def test_cdr_frame_id_must_be_terminated_where_its_length_says():
    good = stamped_cdr(0.1, 0.0, "abcd")
    n_at = 4 + 8  # the string's length, after the encapsulation and the stamp
    assert struct.unpack_from("<I", good, n_at)[0] == 5
    bad = bytearray(good)
    bad[n_at + 4 + 4] = ord("e")  # the NUL replaced: the string runs on into the padding
    assert _detail(decode_cdr, bytes(bad)) == ("malformed", "TwistStamped header's frame_id is not a terminated string")


@pytest.mark.parametrize("frame", ["abc", "abcdefghijk", "a" * 19])  # 12 + len + NUL on an 8-byte boundary
def test_cdr_twist_stamped_aligned_frame_ids(frame):
    assert decode_cdr(stamped_cdr(0.1, -0.2, frame)) == Velocity(0.1, -0.2)


def test_the_schema_name_decides_stamped_or_not():
    stamped, plain = stamped_cdr(0.1, 0.0, "base_link"), twist_cdr(0.1, 0.0)
    assert decode(stamped, "cdr", "geometry_msgs/msg/TwistStamped") == Velocity(0.1, 0.0)
    assert decode(plain, "cdr", "geometry_msgs/Twist") == Velocity(0.1, 0.0)
    assert _detail(decode, stamped, "cdr", "geometry_msgs/msg/Twist")[0] == "malformed"  # said Twist: not one
    assert _detail(decode, plain, "cdr", "geometry_msgs/TwistStamped")[0] == "malformed"
    assert decode(stamped, "cdr", "some/Other") == Velocity(0.1, 0.0)  # unknown name: by length
