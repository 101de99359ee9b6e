"""The codec's shifts and masks (dyretkit/can/layout.py) against cantools on the committed DBC: the same
values, of the same type, for every raw value of every signal and for random frames; the same bytes, or a
refusal where cantools refuses, for values inside, at and beyond each signal's range."""

from __future__ import annotations

import math
import random

import cantools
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
    # every raw value of each message's first signal and of every signal up to 14 bits; the edges and 2000
    # draws of the others (a message's 16-bit signals differ only in where they start)
    layout = Layout.of(m)
    rng = random.Random(m.frame_id)
    for i, s in enumerate(m.signals):
        n = 1 << s.length
        raws = range(n) if i == 0 or s.length <= 14 else sorted(
            {0, 1, n // 2 - 1, n // 2, n // 2 + 1, n - 2, n - 1} | {rng.randrange(n) for _ in range(2000)})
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
