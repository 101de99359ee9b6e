"""What the estimator accepts from the IMU, and what it does with the rest.

A sample is used only when it is new (its own stamp moved forward), finite, within what the IMU measures
and carries a unit quaternion.
Everything else is counted by its reason and reported as an event when a run of bad samples starts (not
at every tick of it, which would flood the log at 100 Hz); the estimator then predicts without the IMU, so
its covariance grows. How long the estimator has gone without a good sample (`age_s`) is what the runtime
acts on (docs/estimation.md, "Bad and missing IMU data")."""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable

import numpy as np

from dyretkit.can.protocol import ACCEL_LIMIT, GYRO_LIMIT
from dyretkit.robot.state import ImuSample

UNIT_TOLERANCE = 0.01  # |q| within 1 % of 1: an IMU's filter output is normalised; beyond that it is garbage
STALE_S = 0.05  # five IMU periods at 100 Hz without a new good sample: stale (an event; covariance grows)
LOST_S = 0.25  # no good sample this long: the IMU is lost (the runtime drops to open loop / ramps to rest)

# A rate or a specific force beyond these is no measurement: the CAN frames carry no more (the firmware
# saturates and flags there, can/protocol.py), and an Xsens MTi-30 measures 450 deg/s (7.9 rad/s) and 16 g.
# A finite 1e300 from another source (zenoh) made the estimate diverge and the fall rule fault at once, a
# fall that never happened; refused, it is one bad sample and the filter predicts through it.
GYRO_MAX = GYRO_LIMIT  # rad/s per axis
ACCEL_MAX = ACCEL_LIMIT  # m/s^2 per axis

# the reasons a sample is not used, as the counts and events name them
REASONS = ("missing", "repeated", "backwards", "not_finite", "out_of_range", "not_unit", "stale", "lost")


class ImuCheck:
    """Keeps the last good stamp, counts what was refused and why, and says how old the good data is."""

    def __init__(self, on_event: Callable[[str, dict], None] | None = None):
        self.on_event = on_event
        self.counts: Counter[str] = Counter()
        self.last_stamp: int | None = None  # the IMU's stamp of the last good sample
        self.last_good_ns: int | None = None  # the tick time it was accepted at
        self.ever = False  # a good sample was seen in this run
        self._bad_run: str | None = None  # the reason of the bad run in progress (one event per run)
        self._stale = False
        self._lost = False
        # the last good sample's orientation, angular velocity and acceleration as plain floats (the
        # estimator reads these rather than converting the sample again)
        self.values: tuple[list[float], list[float], list[float]] = ([1.0, 0.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3)
        self._checked: tuple[list[float], list[float], list[float]] | None = None

    def accept(self, t_ns: int, imu: ImuSample | None) -> ImuSample | None:
        """The sample if it is good and new, else None (counted, and an event at the start of a bad run)."""
        reason = self._reason(imu)
        if reason is None:  # (`_reason` set `_checked`)
            assert imu is not None
            self.last_stamp, self.last_good_ns, self.ever = imu.t_ns, t_ns, True
            self._bad_run, self._stale, self._lost = None, False, False
            self.values = self._checked  # type: ignore[assignment]
            return imu
        self.counts[reason] += 1
        if reason not in ("repeated", "missing") and reason != self._bad_run:
            self._bad_run = reason
            self._event("imu_invalid", {"reason": reason, "count": self.counts[reason]})
        age = self.age_s(t_ns)
        if age is not None and age > STALE_S and not self._stale:
            self._stale = True
            self.counts["stale"] += 1
            self._event("imu_stale", {"age_s": round(age, 4), "reason": reason})
        if age is not None and age > LOST_S and not self._lost:
            self._lost = True
            self.counts["lost"] += 1
            self._event("imu_lost", {"age_s": round(age, 4), "reason": reason})
        return None

    def age_s(self, t_ns: int) -> float | None:
        """Seconds since the last good sample was accepted (tick time), None before the first."""
        return None if self.last_good_ns is None else (t_ns - self.last_good_ns) * 1e-9

    def lost(self, t_ns: int) -> bool:
        """Good data is older than LOST_S (or there never was any)."""
        age = self.age_s(t_ns)
        return age is None or age > LOST_S

    def _reason(self, imu: ImuSample | None) -> str | None:
        if imu is None:
            return "missing"
        q, w, a = float_list(imu.orientation), float_list(imu.angular_velocity), float_list(imu.linear_acceleration)
        if len(q) != 4 or len(w) != 3 or len(a) != 3:
            return "not_finite"
        # plain floats: numpy's per-call overhead is most of the cost
        if not math.isfinite(sum(q) + sum(w) + sum(a)):  # a NaN or inf anywhere
            return "not_finite"
        w0, w1, w2 = w
        a0, a1, a2 = a
        if not (-GYRO_MAX <= w0 <= GYRO_MAX and -GYRO_MAX <= w1 <= GYRO_MAX and -GYRO_MAX <= w2 <= GYRO_MAX
                and -ACCEL_MAX <= a0 <= ACCEL_MAX and -ACCEL_MAX <= a1 <= ACCEL_MAX and -ACCEL_MAX <= a2 <= ACCEL_MAX):
            return "out_of_range"
        q0, q1, q2, q3 = q
        if abs(math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3) - 1.0) > UNIT_TOLERANCE:
            return "not_unit"
        if self.last_stamp is not None:
            if imu.t_ns == self.last_stamp:
                return "repeated"
            if imu.t_ns < self.last_stamp:
                return "backwards"
        self._checked = (q, w, a)
        return None

    def _event(self, kind: str, info: dict) -> None:
        if self.on_event is not None:
            self.on_event(kind, info)


_F64 = np.dtype(np.float64)  # one object: `is` is its test (a byte-swapped float64 is converted)


def float_list(v) -> list:
    """A sample's vector as a list of floats (a 1-D float64 array, the buses' own, converted in one call);
    anything not one-dimensional gives a list of its rows, which the length checks refuse."""
    a = v if type(v) is np.ndarray and v.dtype is _F64 else np.asarray(v, dtype=np.float64)
    return a.tolist() if a.ndim == 1 else [a.tolist()]
