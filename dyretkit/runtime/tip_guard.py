"""Keep the robot off the gaits that tip it over (issue 27's "0 falls", docs/decisions/0022).

The command-space map's falls were all on fast turns at the rim of the command space, on a robot that
differs from the model (a payload, a short leg, a blocked servo). Two things were known before each fall,
on the robot's own side, and the runtime used neither:

* the library's condition table (`Primitive.conditions`) said that the gait of two of them (p0061) tips
  over from rest under two simulated conditions: a gait that falls on one floor or body is marginal on
  the next one, whatever the robot actually is;
* a marginal gait tilts the robot far past what a steady gait does (at most 0.27 rad over the nominal
  robot's map), often cycles before the tilt reaches the fall rule's 0.785 rad.

So this guard keeps a per-gait "avoid" mask that selection honours (`Selector.avoid`, adaptation's
`avoid`): the table's marginal gaits from the start, and every gait the robot was walking when the
estimate's tilt crossed `trip_tilt_rad` or a knee came below `trip_knee_m`, with (after a trip on a fast
turn) every gait turning about as fast. Selection then switches to the best gait left. It does not try to
catch a topple under way: fading to the rest pose, or a longer cross-fade, did not stop one (measured,
decision 0022); what it wins is that a gait or a turn rate that once tilted the robot that far is not
walked again. Everything here is a function of the estimate and the library: deterministic in lockstep,
the same on the robot and in simulation.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from dyretkit.estimate import Estimate
from dyretkit.library.primitive import PrimitiveLibrary
from dyretkit.robot.fall import up_z_one


def table_marginal(library: PrimitiveLibrary, fall_rate: float | None) -> np.ndarray:
    """(N,) bool: the gaits whose condition table shows a fall rate of at least `fall_rate` under any
    condition (None, or a library without a table: none)."""
    n = len(library.primitives)
    if fall_rate is None or library.condition_names() is None:
        return np.zeros(n, dtype=bool)
    worst = np.array([max(c.fall_rate for c in (p.conditions or {}).values()) for p in library.primitives],
                     dtype=np.float64)
    return worst >= fall_rate


def tilt_of(est: Estimate) -> float:
    """The body's tilt from upright (rad), as the fall rule measures it: the angle of the body's up axis
    from the world's (roll and pitch combined)."""
    up = up_z_one(est.quaternion_wxyz)  # `up_z(est.quaternion)` in floats, the same bits
    return math.acos(min(1.0, max(-1.0, up)))


class TipGuard:
    """The avoid mask and the trip test (module docstring). The mask is changed in place only: the selector
    and adaptation hold the same array (and key their memos on its contents)."""

    def __init__(self, library: PrimitiveLibrary, trip_tilt_rad: float | None, trip_knee_m: float | None,
                 table_fall_rate: float | None, turn_margin: float | None = None, turn_floor: float = 0.0):
        self.ids = [p.id for p in library.primitives]
        self.abs_turn = np.abs(np.array([p.turn_rate for p in library.primitives], dtype=np.float64))
        self.turn_margin = turn_margin
        self.turn_floor = turn_floor
        self.turn_cap: float | None = None  # rad/s: gaits labelled this fast a turn or faster are avoided
        self._index = {pid: i for i, pid in enumerate(self.ids)}
        self.trip_tilt_rad = trip_tilt_rad
        self.trip_knee_m = trip_knee_m
        self.marginal = table_marginal(library, table_fall_rate)
        self.avoid = self.marginal.copy()
        self.trips = 0
        self.tripped: list[str] = []  # the gaits walked when the guard tripped, in order

    def check(self, est: Estimate) -> str | None:
        """Why this estimate trips the guard ("tilt 0.41 rad", "knee 0.031 m"), or None."""
        if self.trip_tilt_rad is not None:
            tilt = tilt_of(est)
            if tilt > self.trip_tilt_rad:
                return f"tilt {tilt:.3f} rad"
        if self.trip_knee_m is not None:
            knee = float(np.min(est.knee_heights))
            if knee < self.trip_knee_m:
                return f"knee {knee:.3f} m"
        return None

    def avoid_gaits(self, ids: Sequence[str]) -> list[str]:
        """Avoid these gaits (the ones walked when the guard tripped) from now on, and with a
        `turn_margin` every gait labelled a turn at least as fast as the fastest of them less the margin:
        a trip on a fast turn says this robot is marginal at that turn rate, whichever gait would carry it.
        A cap that would reach below `turn_floor` is not set (a trip on a slow turn avoids its gait only: the
        robot must keep gaits to turn with). The ones newly avoided."""
        idx = [self._index[pid] for pid in ids if pid in self._index]
        self.tripped.extend(pid for pid in ids if pid in self._index and pid not in self.tripped)
        mask = np.zeros(len(self.ids), dtype=bool)
        mask[idx] = True
        if self.turn_margin is not None and idx:
            cap = float(self.abs_turn[idx].max()) - self.turn_margin
            if cap >= self.turn_floor:
                self.turn_cap = cap if self.turn_cap is None else min(cap, self.turn_cap)
        if self.turn_cap is not None:
            mask |= self.abs_turn >= self.turn_cap
        fresh = mask & ~self.avoid
        self.avoid |= fresh  # in place: the selector and adaptation hold this very array
        return [self.ids[i] for i in np.flatnonzero(fresh)]

    def stats(self) -> dict:
        """For the run report: how often it tripped and what it avoids."""
        return {"trips": self.trips, "tripped_on": list(self.tripped), "turn_cap": self.turn_cap,
                "avoided": int(self.avoid.sum()),
                "marginal_in_table": [pid for pid, m in zip(self.ids, self.marginal, strict=True) if m]}
