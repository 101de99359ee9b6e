"""Frames <-> values, through cantools and the committed DBC, with the checks a safety-critical receiver
needs: a frame is accepted only if its id is ours, its format (classic/FD, standard id, data frame) and
length are exactly the DBC's, and every decoded value lies inside the signal's [min, max]. Anything else
is counted and ignored by the caller, never half-applied.

Arrays handed in and out are in canonical joint order; frames are in hardware servo-id order. The map
between the two is the model metadata's `servo_ids` (the real robot numbers fl, fr, br, bl).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import cast

import can
import cantools
import numpy as np

from dyretkit.can import protocol as P
from dyretkit.can.dbc import load_database
from dyretkit.can.layout import Layout, LayoutError, plain_number
from dyretkit.robot.metadata import RobotMeta, load_meta

TELEM_KINDS = ("position", "velocity", "effort")
_TELEM_BASE = {"position": P.ID_TELEM_POS, "velocity": P.ID_TELEM_VEL, "effort": P.ID_TELEM_EFF}
_POSITION_KEYS = tuple(f"s{s:02d}_position" for s in range(P.NSERVOS))
_SETPOINT_NAMES = tuple(f"SETPOINT_{g}" for g in range(P.GROUPS))


class EncodeRejected(ValueError):
    """A value that the DBC cannot carry (NaN, Inf, outside the signal's range)."""


@dataclass(frozen=True)
class Decoded:
    """One received frame the DBC knows: its message name, id and decoded signal values."""

    name: str
    frame_id: int
    values: dict[str, float]


# Reasons a frame is turned away; callers count them.
UNKNOWN = "unknown_frames"
MALFORMED = "malformed_frames"
ERROR_FRAME = "error_frames"


class Codec:
    """Frames <-> numbers through the DBC (cantools), with the servo-id <-> canonical-joint map from the
    model metadata, so neither the host nor the emulator ever packs bytes by hand."""

    def __init__(self, db: cantools.database.can.Database | None = None, meta: RobotMeta | None = None):
        self.db = db if db is not None else load_database()
        self.meta = meta if meta is not None else load_meta()
        # servo id s drives canonical joint servo_to_canon[s]
        self.servo_to_canon = np.array(self.meta.servo_order(), dtype=np.intp)
        if len(self.servo_to_canon) != P.NSERVOS:
            raise ValueError(f"the protocol carries {P.NSERVOS} servos, the model has {len(self.servo_to_canon)}")
        self._by_id = {m.frame_id: m for m in self.db.messages}
        self._by_name = {m.name: m for m in self.db.messages}
        # the shifts and masks of each message (layout.py: cantools' numbers at a tenth of its cost)
        self._layouts = {m.frame_id: Layout.of(m) for m in self.db.messages}
        eps = 1e-9
        self._bounds = {
            m.frame_id: [(s.name, s.minimum - eps * max(1.0, abs(s.minimum)),
                          s.maximum + eps * max(1.0, abs(s.maximum)))
                         for s in m.signals if s.minimum is not None and s.maximum is not None]
            for m in self.db.messages
        }

    # -- order -----------------------------------------------------------------------------------
    def to_hw(self, canon: np.ndarray) -> np.ndarray:
        """Canonical order -> servo-id order."""
        return np.asarray(canon)[self.servo_to_canon]

    def to_canon(self, hw: np.ndarray) -> np.ndarray:
        """Servo-id order -> canonical order: the inverse of `to_hw`, for telemetry arriving off the bus."""
        out = np.empty_like(np.asarray(hw))
        out[self.servo_to_canon] = hw
        return out

    # -- encode ----------------------------------------------------------------------------------
    def message(self, name: str) -> cantools.database.can.Message:
        """The DBC's message by name: callers read its layout there, never from a copy of their own."""
        return self._by_name[name]

    def encode(self, name: str, values: dict[str, float]) -> can.Message:
        """One frame; a value outside its signal's range (or NaN) raises EncodeRejected."""
        m = self._by_name[name]
        layout = self._layouts[m.frame_id]
        plain = values  # copied only if a value is not a Python number already (never for the setpoints)
        for k, v in values.items():
            if type(v) is not float and type(v) is not int:
                try:  # a numpy scalar as its Python number; a string, None or an array refused here
                    v = plain_number(v, f"{name}.{k}")
                except LayoutError as exc:
                    raise EncodeRejected(str(exc)) from None
                if plain is values:
                    plain = dict(values)
                plain[k] = v
            # an int past a float's range is finite, and refused below by its signal's range
            if type(v) is not int and not math.isfinite(v):
                raise EncodeRejected(f"{name}.{k} is {v}")
        try:
            data = layout.encode(plain) if layout is not None else m.encode(plain, scaling=True, strict=True)
        except (cantools.database.EncodeError, LayoutError, OverflowError, KeyError, ValueError) as exc:
            raise EncodeRejected(f"{name}: {exc}") from None
        return can.Message(arbitration_id=m.frame_id, data=data, is_extended_id=False, is_fd=m.is_fd,
                           bitrate_switch=m.is_fd, check=True)

    def setpoint_frames(self, position: np.ndarray, seq: int, fd: bool = False) -> list[can.Message]:
        """One tick's setpoints (canonical order, rad) as the frames the firmware takes: the classic group
        frames, or the single FD frame on an FD bus, all carrying `seq` (mod 256) so the receiver applies
        only a whole set."""
        hw = self.to_hw(np.asarray(position, dtype=np.float64))
        if hw.shape != (P.NSERVOS,):
            raise EncodeRejected(f"expected {P.NSERVOS} setpoints, got shape {np.shape(position)}")
        seq &= 0xFF
        x = hw.tolist()
        if fd:
            vals = dict(zip(_POSITION_KEYS, x, strict=True))
            vals["sp_seq"] = seq
            return [self.encode("SETPOINT_FD", vals)]
        out = []
        for g in range(P.GROUPS):
            lo = g * P.PER_FRAME
            vals = dict(zip(_POSITION_KEYS[lo:lo + P.PER_FRAME], x[lo:lo + P.PER_FRAME], strict=True))
            vals["sp_seq"] = seq
            out.append(self.encode(_SETPOINT_NAMES[g], vals))
        return out

    def telemetry_frames(self, kind: str, hw_values: np.ndarray, seq: int) -> list[can.Message]:
        """The firmware side's telemetry for one quantity (`position`, `velocity` or `effort`), already in
        servo-id order: the emulator and the benchmark use it to speak as the robot does."""
        short = {"position": "POS", "velocity": "VEL", "effort": "EFF"}[kind]
        out = []
        for g in range(P.GROUPS):
            vals = {f"s{s:02d}_{kind}": float(hw_values[s])
                    for s in range(g * P.PER_FRAME, (g + 1) * P.PER_FRAME)}
            vals["tm_seq"] = seq & 0xFF
            out.append(self.encode(f"TELEM_{short}_{g}", vals))
        return out

    def imu_frames(self, orientation: np.ndarray, gyro: np.ndarray, accel: np.ndarray, seq: int,
                   status: int = 0) -> tuple[list[can.Message], int]:
        """The firmware side's IMU sample as its three frames of one `imu_seq`, each value saturated to its
        signal's range first (as the firmware must: a spike must not make the sample unsendable); the frames
        and the status byte sent, with IMU_STATUS_RANGE set where anything was saturated."""
        values: dict[str, dict[str, float]] = {"IMU_QUAT": {}, "IMU_GYRO": {}, "IMU_ACCEL": {}}
        for name, prefix, vec in (("IMU_QUAT", "q", orientation), ("IMU_GYRO", "gyro_", gyro),
                                  ("IMU_ACCEL", "accel_", accel)):
            axes = "wxyz" if name == "IMU_QUAT" else "xyz"
            for c, v in zip(axes, np.asarray(vec, dtype=np.float64), strict=True):
                lo, hi = self.signal_range(name, f"{prefix}{c}")
                if not np.isfinite(v):  # a unit that says NaN has failed: the sample goes out flagged
                    status |= P.IMU_STATUS_FAULT
                    v = 0.0
                x = min(max(float(v), lo), hi)
                if x != v:
                    status |= P.IMU_STATUS_RANGE
                values[name][f"{prefix}{c}"] = x
        values["IMU_GYRO"]["imu_status"] = status
        return [self.encode(n, {**v, "imu_seq": seq & 0xFF}) for n, v in values.items()], status

    def signal_range(self, name: str, signal: str) -> tuple[float, float]:
        """The DBC's [min, max] of one signal: the emulator saturates to it as the firmware would."""
        s = self._by_name[name].get_signal_by_name(signal)
        if s.minimum is None or s.maximum is None:  # the committed DBC gives both for every signal
            raise ValueError(f"{name}.{signal}: the DBC gives no [min, max]")
        return float(s.minimum), float(s.maximum)

    def quantise_setpoints(self, position: np.ndarray, fd: bool = False) -> np.ndarray:
        """What the firmware decodes for these setpoints (canonical order): the DBC's resolution."""
        hw = np.empty(P.NSERVOS)
        for msg in self.setpoint_frames(position, 0, fd):
            d = self.decode(msg, fd_bus=fd)
            assert d is not None
            for s in range(P.NSERVOS):
                key = f"s{s:02d}_position"
                if key in d.values:
                    hw[s] = d.values[key]
        return self.to_canon(hw)

    # -- decode ----------------------------------------------------------------------------------
    def classify(self, msg: can.Message, fd_bus: bool = True) -> tuple[Decoded | None, str]:
        """(decoded, "") for an acceptable frame, else (None, reason)."""
        if msg.is_error_frame:
            return None, ERROR_FRAME
        if msg.is_extended_id or msg.is_remote_frame:
            return None, UNKNOWN if msg.is_extended_id else MALFORMED
        m = self._by_id.get(msg.arbitration_id)
        if m is None:
            return None, UNKNOWN
        data = bytes(msg.data)
        if bool(msg.is_fd) != bool(m.is_fd) or (m.is_fd and not fd_bus) or len(data) != m.length:
            return None, MALFORMED
        layout = self._layouts[m.frame_id]
        try:
            # Not a container message and no choices: signal name -> number (cantools types every case
            # of `decode` at once: choices as NamedSignalValue, containers as a list of frames).
            values = layout.decode(data) if layout is not None else cast(
                dict[str, float], m.decode(data, decode_choices=False, scaling=True, allow_truncated=False,
                                           allow_excess=False))
        except (cantools.database.DecodeError, ValueError, KeyError, IndexError):
            return None, MALFORMED
        for name, lo, hi in self._bounds[m.frame_id]:
            v = values[name]
            if not (lo <= v <= hi):
                return None, MALFORMED
        return Decoded(m.name, m.frame_id, values), ""

    def decode(self, msg: can.Message, fd_bus: bool = True) -> Decoded | None:
        """`classify` for a caller that does not count why a frame was refused."""
        return self.classify(msg, fd_bus)[0]

    @staticmethod
    def group_values(d: Decoded, kind: str) -> tuple[int, dict[int, float]]:
        """(group, {servo id: value}) of a setpoint or telemetry group frame."""
        vals = {int(k[1:3]): v for k, v in d.values.items() if k.endswith(kind) and k[0] == "s"}
        return min(vals) // P.PER_FRAME, vals
