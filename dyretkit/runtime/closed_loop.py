"""Closed-loop selection: correct the selection target from measured vs commanded behaviour.

A library descriptor is what a primitive did over 10 s from rest; mid-run, after a switch, the same
primitive does a little differently. A PI in normalised descriptor space moves the target that the
selector looks up, so that the *measured* behaviour approaches the command.

The PI is sampled once per gait cycle: the measurement is the mean over one whole period (the gait's
own oscillation cancels), taken only when that period holds one primitive with no cross-fade in it. A
per-tick PI on a moving average would integrate the same stale, lagged number a hundred times and
wind up through every switch. The integral is bounded (anti-windup) and reset on a new command.

A library is a finite set of gaits, so the loop can hunt: the corrected target picks a neighbour that
turns out worse than the gait it left (every switch also costs a transient). The loop remembers each
primitive's measured error under the current command; when the primitive it moved to measures worse
than the best one seen, it returns to that one and stops (`pinned`). Errors inside `deadband` are
not corrected at all.
"""

from __future__ import annotations

import numpy as np


class DescriptorPI:
    """The per-gait-cycle PI on the selection target described in this module's docstring."""

    def __init__(self, kp: float, ki: float, limit: float, deadband: float = 0.0):
        self.kp = kp  # per unit error
        self.ki = ki  # integral gain per sample (per gait cycle)
        self.limit = limit
        self.deadband = deadband
        self.measured: dict[int, float] = {}  # primitive index -> |error| under this command
        self.pinned: int | None = None
        self.integral = np.zeros(2)
        self.error = np.zeros(2)
        self.samples = 0
        self.fresh = True  # no sample since the last switch
        # under adaptation with `AdaptConfig.anchor`: the closed loop's own PI (its gain, its pin), fed the
        # same samples, so adaptation knows the gait the closed loop would hold; reset with this one
        self.shadow: DescriptorPI | None = None

    def reset(self) -> None:
        """Forget what was learnt under the previous command: its errors do not carry over to a new one."""
        if self.shadow is not None:
            self.shadow.reset()
        self.integral[:] = 0.0
        self.error[:] = 0.0
        self.samples = 0
        self.fresh = True
        self.measured.clear()
        self.pinned = None

    def update(self, command_z: np.ndarray, achieved_z: np.ndarray, current: int, pin: bool = True) -> None:
        """One sample: a whole steady gait cycle's mean behaviour of primitive `current` vs the command.
        `pin=False` (under adaptation, which keeps its own per-gait memory): integrate only."""
        self.samples += 1
        if self.pinned is not None:
            return
        error = np.asarray(command_z) - np.asarray(achieved_z)
        size = float(np.hypot(*error))
        self.measured[current] = size
        best = min(self.measured, key=self.measured.__getitem__)
        if pin and best != current:
            self.pinned = best
            return
        if size <= self.deadband:
            return
        self.error = error
        self.integral = np.clip(self.integral + self.ki * self.error, -self.limit, self.limit)

    def target(self, command_z: np.ndarray) -> np.ndarray:
        """The command that selection is given: offset by the error seen, so the achieved motion meets
        the user's command rather than the primitive's evaluated descriptor."""
        return np.asarray(command_z) + self.kp * self.error + self.integral
