"""The codec's shifts and masks (dyretkit/can/layout.py) against cantools on the committed DBC: the same
values, of the same type, for every raw value of every signal and for random frames; the same bytes, or a
refusal where cantools refuses, for values inside, at and beyond each signal's range."""

from __future__ import annotations

import math
import random
import re
from fractions import Fraction

import can
import cantools
import numpy as np
import pytest

from dyretkit.can.codec import Codec, EncodeRejected
from dyretkit.can.dbc import load_database
from dyretkit.can.layout import Layout, LayoutError

DB = load_database()
MESSAGES = list(DB.messages)


def _cantools_decode(m, data: bytes) -> dict:
    return m.decode(data, decode_choices=False, scaling=True, allow_truncated=False, allow_excess=False)


def _cantools_encode(m, values: dict) -> bytes | None:
    try:
        return bytes(m.encode(values, scaling=True, strict=True))
    except (cantools.database.EncodeError, OverflowError, KeyError, ValueError):
        return None


def _layout_encode(layout: Layout, values: dict) -> bytes | None:
    try:
        return layout.encode(values)
    except LayoutError:
        return None


def _same(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(type(a[k]) is type(b[k]) and a[k] == b[k] for k in a)


def test_every_message_of_the_dbc_has_a_layout():
    # the codec's speed rests on it; a message cantools must keep is a DBC change to look at
    assert all(Layout.of(m) is not None for m in MESSAGES)


@pytest.mark.parametrize("m", MESSAGES, ids=lambda m: m.name)
def test_every_raw_value_of_every_signal_decodes_as_cantools_decodes_it(m):
    # every raw value of each message's first signal and of its last (the sequence byte's, or the status);
    # the edges and 1000 draws of the others (a message's signals of one kind differ only in where they start)
    layout = Layout.of(m)
    rng = random.Random(m.frame_id)
    for i, s in enumerate(m.signals):
        n = 1 << s.length
        raws = range(n) if i in (0, len(m.signals) - 1) else sorted(
            {0, 1, n // 2 - 1, n // 2, n // 2 + 1, n - 2, n - 1} | {rng.randrange(n) for _ in range(1000)})
        for raw in raws:
            word = rng.getrandbits(8 * m.length) & ~(((1 << s.length) - 1) << s.start) | raw << s.start
            data = word.to_bytes(m.length, "little")
            assert _same(layout.decode(data), _cantools_decode(m, data)), (s.name, raw)


@pytest.mark.parametrize("m", MESSAGES, ids=lambda m: m.name)
def test_random_frames_decode_as_cantools_decodes_them(m):
    layout, rng = Layout.of(m), random.Random(7 + m.frame_id)
    for _ in range(2000):
        data = rng.randbytes(m.length)
        assert _same(layout.decode(data), _cantools_decode(m, data))


def _candidates(s, rng: random.Random) -> list[float]:
    lo, hi, q = float(s.minimum), float(s.maximum), abs(s.conversion.scale)
    tol = q * 1e-6
    edges = [lo, hi, lo - tol, hi + tol, lo - 2 * tol, hi + 2 * tol, lo - q, hi + q, 0.0, -0.0,
             lo + q / 2, hi - q / 2, math.nan, math.inf, -math.inf, 1e300, -1e300]
    edges += [rng.uniform(lo - (hi - lo), hi + (hi - lo)) for _ in range(40)]
    edges += [rng.uniform(lo, hi) for _ in range(40)]
    edges += [round(rng.uniform(lo, hi) / q) * q + d * q for d in (0.5, -0.5) for _ in range(10)]
    if not s.conversion.scale % 1 and not s.conversion.offset % 1:
        edges += [int(lo), int(hi), int(hi) + 1, int(lo) - 1, rng.randint(int(lo), int(hi))]
    return edges


@pytest.mark.parametrize("m", MESSAGES, ids=lambda m: m.name)
def test_encoding_gives_cantools_bytes_and_refuses_what_cantools_refuses(m):
    layout, rng = Layout.of(m), random.Random(11 + m.frame_id)
    mid = {s.name: (float(s.minimum) + float(s.maximum)) / 2 if s.conversion.scale % 1 else int(s.minimum)
           for s in m.signals}
    refused = 0
    for s in m.signals:
        for v in _candidates(s, rng):
            values = {**mid, s.name: v}
            want = _cantools_encode(m, values)
            refused += want is None
            assert _layout_encode(layout, values) == want, (s.name, v)
    assert refused > 0  # the edges were reached: some values past every range are refused
    for _ in range(300):  # whole frames of random values
        values = {s.name: rng.uniform(float(s.minimum), float(s.maximum)) for s in m.signals}
        assert _layout_encode(layout, values) == _cantools_encode(m, values)


def test_a_frame_missing_a_signal_or_naming_another_is_refused():
    m = DB.get_message_by_name("SETPOINT_0")
    layout = Layout.of(m)
    full = {s.name: 0 for s in m.signals}
    for bad in ({k: v for k, v in full.items() if k != "sp_seq"}, {**full, "s99_position": 0.0}):
        with pytest.raises(LayoutError):
            layout.encode(bad)
        assert _cantools_encode(m, bad) is None
    codec = Codec()
    with pytest.raises(EncodeRejected):
        codec.encode("SETPOINT_0", {**full, "s99_position": 0.0})


def test_a_refusal_names_the_message_the_signal_and_why():
    layout = Layout.of(DB.get_message_by_name("SETPOINT_0"))
    full = {s.name: 0 for s in DB.get_message_by_name("SETPOINT_0").signals}
    cases = [({k: v for k, v in full.items() if k != "sp_seq"}, "missing ['sp_seq']"),
             ({**full, "s99_position": 0.0}, "unknown ['s99_position']"),
             ({**full, "s01_position": 2.0}, "SETPOINT_0.s01_position: 2.0 is outside"),
             ({**full, "s01_position": math.nan}, "SETPOINT_0.s01_position")]
    for values, says in cases:
        with pytest.raises(LayoutError, match=re.escape(says)):
            layout.encode(values)


_OTHER_DBC = '''VERSION ""
BS_:
BU_: A
BO_ 16 BIG: 2 A
 SG_ b : 7|8@0+ (1,0) [0|255] "" A
BO_ 17 FLOATING: 4 A
 SG_ f : 0|32@1- (1,0) [-1000|1000] "" A
BO_ 18 MUXED: 2 A
 SG_ sel M : 0|8@1+ (1,0) [0|255] "" A
 SG_ m0 m0 : 8|8@1+ (1,0) [0|255] "" A
BO_ 19 PLAIN: 2 A
 SG_ p : 0|16@1- (0.5,1) [-100|100] "" A
SIG_VALTYPE_ 17 f : 1;
'''


def test_a_message_the_shifts_cannot_express_keeps_cantools():
    db = cantools.database.load_string(_OTHER_DBC, database_format="dbc")
    layouts = {m.name: Layout.of(m) for m in db.messages}
    assert [n for n, lay in layouts.items() if lay is None] == ["BIG", "FLOATING", "MUXED"]
    codec = Codec(db=db)
    for m in db.messages:
        values = {s.name: 0 if s.is_multiplexer else 3 for s in m.signals}
        data = m.encode(values, scaling=True, strict=True)
        frame = can.Message(arbitration_id=m.frame_id, data=data, is_extended_id=False)
        assert _same(codec.decode(frame).values, _cantools_decode(m, bytes(data))), m.name
        assert bytes(codec.encode(m.name, values).data) == bytes(data), m.name


def test_a_signal_without_a_range_is_refused_only_where_its_bits_end():
    db = cantools.database.load_string('''VERSION ""
BS_:
BU_: A
BO_ 20 OPEN: 3 A
 SG_ o : 0|8@1- (1,0) [0|0] "" A
 SG_ u : 8|8@1+ (1,0) [0|0] "" A
 SG_ e : 16|8@1- (1,0) [-128|127] "" A
''', database_format="dbc")
    m = db.get_message_by_name("OPEN")
    assert m.get_signal_by_name("o").minimum is None and m.get_signal_by_name("u").maximum is None
    layout = Layout.of(m)
    base = {"o": 0, "u": 0, "e": 0}
    for name in ("o", "u", "e"):
        for v in range(-300, 301):
            values = {**base, name: v}
            assert _layout_encode(layout, values) == _cantools_encode(m, values), (name, v)


def test_a_numpy_scalar_encodes_as_cantools_encodes_its_python_number():
    # cantools refuses numpy scalars (AttributeError); a float32 scaled in float32 (NEP 50) landed one raw
    # step off the same number as a float: -0.9831 as float32 gave raw -4916 where cantools gives -4915
    codec = Codec()
    for name, signal, v in (("SETPOINT_0", "s00_position", np.float32(-0.9831)),
                            ("SETPOINT_FD", "s00_position", np.float32(1.52625)),
                            ("IMU_ACCEL", "accel_x", np.float32(-115.1475)),
                            ("SETPOINT_0", "sp_seq", np.int64(200)), ("SETPOINT_0", "sp_seq", np.uint8(7)),
                            ("SETPOINT_0", "s01_position", np.True_)):
        m = DB.get_message_by_name(name)
        values = {s.name: 0 for s in m.signals}
        plain = {**values, signal: v.item()}
        want = _cantools_encode(m, plain)
        assert want is not None and bytes(codec.encode(name, {**values, signal: v}).data) == want, (name, v)


@pytest.mark.parametrize("v", [10**400, -10**400, None, "1", np.array([0.5]), Fraction(1, 3), 1 + 0j],
                         ids=["10**400", "-10**400", "None", "str", "array", "Fraction", "complex"])
def test_a_value_no_signal_carries_is_refused_as_such(v):
    # an int past a float's range (math.isfinite overflowed) or a non-number escaped as a bare
    # OverflowError/TypeError where the callers catch EncodeRejected
    m = DB.get_message_by_name("SETPOINT_0")
    values = {s.name: 0 for s in m.signals}
    for signal in ("s00_position", "sp_seq"):
        with pytest.raises(EncodeRejected, match=f"SETPOINT_0.*{signal}"):
            Codec().encode("SETPOINT_0", {**values, signal: v})
