"""A DBC message's signals as shifts and masks of one little-endian integer, made once from cantools' own
`Message` at start-up.

Why: the host moves fifteen frames every 10 ms tick (three setpoint frames out; nine telemetry, three IMU
and a heartbeat in), and cantools spends 9-15 µs on each (bitstruct's formats, a dict per side, a
conversion object per signal): 290 µs a tick on this machine, about 3 % of the tick before any control.
Every signal of the committed DBC is a little-endian integer with a linear conversion, which is one shift,
one mask and one multiply-add. The layout computes the same numbers as cantools, by its own rules:

- decode: raw two's complement for a signed signal, then `raw * scale + offset` (the one operation of
  cantools' linear conversions, so the same float; an identity conversion's gives the raw integer);
- encode (cantools' `strict=True`): every signal given and no other, each value within its signal's
  [min, max] widened by 1e-6 of its scale (unless its raw value is one of the signal's choices), the raw
  value by the signal's own conversion (`numeric_scaled_to_raw`, cantools' rounding), then packed.

`tests/test_can_layout.py` holds both to cantools: every raw value of every signal, random frames, and
values at and past each range's edges. A message the layout cannot express (big-endian, float,
multiplexed, a container) has no layout, and the codec keeps cantools for it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np


class LayoutError(ValueError):
    """A value this message cannot carry: what cantools' strict encode refuses."""


class Layout:
    """One message's signals, in the DBC's order, ready to decode and encode without cantools."""

    __slots__ = ("name", "length", "_decode", "_encode", "_names")

    def __init__(self, message: Any):
        self.name: str = message.name
        self.length: int = int(message.length)
        dec = []
        enc = []
        for s in message.signals:
            conv = s.conversion
            mask = (1 << s.length) - 1
            sign = 1 << (s.length - 1) if s.is_signed else 0
            # an identity conversion's scale and offset are the integers 1 and 0: the raw integer itself
            dec.append((s.name, s.start, mask, sign, conv.scale, conv.offset))
            tol = abs(conv.scale) * 1e-6
            lo = -math.inf if s.minimum is None else s.minimum - tol
            hi = math.inf if s.maximum is None else s.maximum + tol
            raw_lo, raw_hi = (-sign, sign - 1) if s.is_signed else (0, mask)
            choices = frozenset(conv.choices) if conv.choices else frozenset()
            enc.append((s.name, s.start, mask, lo, hi, raw_lo, raw_hi, choices, conv.numeric_scaled_to_raw))
        self._decode = tuple(dec)
        self._encode = tuple(enc)
        self._names = frozenset(n for n, *_ in dec)

    @staticmethod
    def of(message: Any) -> Layout | None:
        """The message's layout, or None where cantools must stay (a signal the shifts cannot express)."""
        if message.is_container or message.is_multiplexed():
            return None
        if any(s.byte_order != "little_endian" or s.conversion.is_float for s in message.signals):
            return None
        return Layout(message)

    def decode(self, data: bytes) -> dict[str, float]:
        """Signal name -> value of a frame of exactly this message's length (the caller checked it)."""
        word = int.from_bytes(data, "little")
        out: dict[str, float] = {}
        for name, start, mask, sign, scale, offset in self._decode:
            raw = (word >> start) & mask
            if raw & sign:
                raw -= sign << 1
            out[name] = raw * scale + offset
        return out

    def encode(self, values: Mapping[str, float]) -> bytes:
        """The frame's data; raises LayoutError for what cantools' strict encode refuses."""
        if len(values) != len(self._encode) or not self._names.issuperset(values):
            missing = sorted(self._names.difference(values))
            extra = sorted(set(values).difference(self._names))
            raise LayoutError(f"{self.name}: signals missing {missing}, unknown {extra}")
        word = 0
        for name, start, mask, lo, hi, raw_lo, raw_hi, choices, to_raw in self._encode:
            v = values[name]
            if type(v) is not float and type(v) is not int:
                v = plain_number(v, f"{self.name}.{name}")
            try:
                raw = to_raw(v)
            except (ValueError, OverflowError, TypeError) as exc:
                raise LayoutError(f"{self.name}.{name}: {exc}") from None
            if raw not in choices and not lo <= v <= hi:
                raise LayoutError(f"{self.name}.{name}: {v} is outside [{lo}, {hi}]")
            if not raw_lo <= raw <= raw_hi:
                raise LayoutError(f"{self.name}.{name}: raw {raw} does not fit the signal's bits")
            word |= (int(raw) & mask) << start
        return word.to_bytes(self.length, "little")


def plain_number(v: object, where: str) -> int | float:
    """A Python int or float of the same value. Why: a numpy float32 would be scaled in float32 (NEP 50)
    and land one raw step away from the same number as a float (cantools refuses numpy scalars outright);
    a string, None or an array is not a number a signal carries."""
    if isinstance(v, (bool, int, float)):
        return v
    if isinstance(v, (np.integer, np.bool_)):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    raise LayoutError(f"{where}: {type(v).__name__} {v!r:.40} is not a number")
