"""The one gate every setpoint passes before it reaches a bus.

In order: a non-finite value is rejected (that joint holds its previous setpoint), the joint limits of
the model metadata are clamped, and the change from the previous setpoint is limited to what the servo
can do in one tick (no-load speed x tick period x margin). Every clamp is counted per kind and handed to
the event sink once per tick in which it happened.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from dyretkit.robot.metadata import RobotMeta, load_meta

CLAMP_KINDS = ("nonfinite", "joint_limit", "rate_limit")
_FLOAT = {float}  # what a list of plain floats holds (`filter` takes such a list as it is)


class SafetyLayer:
    """The one gate every setpoint passes: non-finite values rejected, joint limits clamped, per-tick rate
    limited from the servos' speeds; every clamp counted so the report shows what it did."""

    def __init__(self, period_s: float, meta: RobotMeta | None = None, rate_margin: float = 1.0,
                 limit_margin_rad: float = 0.0, on_event: Callable[[str, dict], None] | None = None):
        meta = meta or load_meta()
        self.meta = meta
        self.lower = meta.lower + limit_margin_rad
        self.upper = meta.upper - limit_margin_rad
        if np.any(self.lower >= self.upper):
            raise ValueError("limit margin leaves no range")
        self.max_step = meta.velocity_limit * period_s * rate_margin
        self.counts = dict.fromkeys(CLAMP_KINDS, 0)  # joints clamped, summed over ticks
        self.ticks_clamped = dict.fromkeys(CLAMP_KINDS, 0)
        self.on_event = on_event
        self._previous_array: np.ndarray | None = None
        # the limits and the previous setpoint as floats: the tick's clamps are twelve comparisons each, in
        # plain floats (a numpy call costs more than its arithmetic here, the more so inside the loop)
        self._limits = [(lo, hi, m, -m) for lo, hi, m in zip(self.lower.tolist(), self.upper.tolist(),
                                                              self.max_step.tolist(), strict=True)]
        self._previous: list[float] | None = None

    @property
    def previous(self) -> np.ndarray | None:
        """The setpoint the next one is rate-limited against (None: nothing to limit against), as an array
        made when it is asked for: the tick keeps it as floats."""
        if self._previous_array is None and self._previous is not None:
            self._previous_array = a = np.array(self._previous)
            a.flags.writeable = False  # the reference is the layer's: a caller's change would not reach it
        return self._previous_array

    @previous.setter
    def previous(self, value: np.ndarray | None) -> None:
        """A new reference. A non-finite joint in it (a bad encoder's reading) is not a reference: it would
        make every step from it NaN, and every setpoint after it, so that joint keeps the reference it had
        (the rest pose if none), counted as a non-finite clamp as `filter` counts one."""
        if value is None:
            self._previous, self._previous_array = None, None
            return
        ref = np.array(value, dtype=np.float64).reshape(-1)
        if len(ref) != len(self._limits):  # refused here, not at the next tick's clamps (the loop's fault)
            raise ValueError(f"a rate-limit reference of {len(ref)} joints, not {len(self._limits)}")
        self._hold_nonfinite(ref)
        self._previous = ref.tolist()
        self._previous_array = None

    def reset_reference(self, pose: np.ndarray | None) -> None:
        """Rate-limit the next setpoint against `pose` (the measured pose when nothing was sent yet)."""
        self.previous = None if pose is None else np.clip(np.asarray(pose, dtype=np.float64),
                                                          self.lower, self.upper)

    def _hold_nonfinite(self, q: np.ndarray) -> bool:
        """Each non-finite joint of `q` (changed in place) keeps the reference it had, the rest pose if there
        is none, inside the joint limits: a NaN carried on would make every later step from it NaN. One rule
        for a setpoint and for a new reference, so both count it alike. True if a joint was replaced."""
        bad = ~np.isfinite(q)
        if not bad.any():
            return False
        self._count("nonfinite", bad)
        held = np.array(self._previous) if self._previous is not None else self.meta.rest_pose
        q[bad] = np.clip(held, self.lower, self.upper)[bad]
        return True

    def _count(self, kind: str, mask: np.ndarray) -> None:
        self._clamped(kind, np.flatnonzero(mask).tolist())

    def _clamped(self, kind: str, joints: list[int]) -> None:
        """`joints` (indices, ascending) were clamped this tick by `kind`."""
        if joints:
            self.counts[kind] += len(joints)
            self.ticks_clamped[kind] += 1
            if self.on_event is not None:
                self.on_event("clamp", {"kind": kind, "joints": [self.meta.joints[i] for i in joints]})

    def filter(self, setpoint: np.ndarray | list[float]) -> np.ndarray:
        """The setpoint that may leave the runtime this tick: an array, or a list of plain floats (the gait
        generator's `output_floats`, taken as it is; anything else in a list goes through numpy as an array)."""
        if type(setpoint) is list and len(setpoint) == len(self._limits) and set(map(type, setpoint)) == _FLOAT:
            ql = setpoint
            finite = math.isfinite(sum(ql))
            q = None if finite else np.array(ql, dtype=np.float64)
        else:
            q = np.array(setpoint, dtype=np.float64, copy=True).reshape(-1)
            ql = q.tolist()
            finite = math.isfinite(sum(ql))
        if not finite:  # a NaN or inf somewhere (or finite values summing past the range)
            assert q is not None
            if self._hold_nonfinite(q):
                ql = q.tolist()
        # np.clip's definition, np.minimum(np.maximum(q, lower), upper), on finite floats: np.maximum(a, b) is
        # a if a > b else b, np.minimum(a, b) a if a < b else b (signed zeros included; no NaN gets here); then
        # the step from the last setpoint, np.minimum(np.maximum(step, -max_step), max_step) the same way
        out: list[float] = []
        append = out.append
        limited: list[int] = []  # the joints clamped, by index: the one being clamped is len(out)
        last = self._previous
        if last is None:
            for v, (lo, hi, _step, _neg) in zip(ql, self._limits, strict=True):
                c = v if v > lo else lo
                c = c if c < hi else hi
                if c != v:
                    limited.append(len(out))
                append(c)
            self._clamped("joint_limit", limited)
        else:
            rated: list[int] = []
            for v, p, (lo, hi, m, neg) in zip(ql, last, self._limits, strict=True):
                c = v if v > lo else lo
                c = c if c < hi else hi
                if c != v:
                    limited.append(len(out))
                step = c - p
                d = step if step > neg else neg
                d = d if d < m else m
                if d != step:
                    rated.append(len(out))
                append(p + d)
            self._clamped("joint_limit", limited)
            self._clamped("rate_limit", rated)
        self._previous = out
        self._previous_array = None  # made from `out` if it is asked for
        return np.array(out)
