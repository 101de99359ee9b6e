"""The command in force and its dead-man timeout (docs/runtime.md, "Commands and the dead-man timeout").

A command stays in force for `timeout_s` after it was given; a controller that stops re-issuing it (a
crashed process, a lost link) gets the robot ramped to rest. The timeout counts from when the runtime
can act on the command: a command given while the robot arms waits for the arming ramp.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class DeadMan:
    """The command's value (speed m/s, turn rate rad/s), its label, when it was last given (the loop's
    clock, ns; None: none since the arm) and whether its timeout has fired (once per command)."""

    timeout_s: float
    value: tuple[float, float] = (0.0, 0.0)
    label: str = ""
    t_ns: int | None = None
    timed_out: bool = False

    def give(self, value: tuple[float, float], label: str, t_ns: int) -> None:
        self.value, self.label, self.t_ns, self.timed_out = value, label, t_ns, False

    def forget(self) -> None:
        """At an arm: a command from before (given while disarmed, e-stopped or faulted) does not walk."""
        self.t_ns = None
        self.timed_out = False

    @property
    def in_force(self) -> bool:
        """A command was given since the arm and its timeout has not fired."""
        return self.t_ns is not None and not self.timed_out

    def refresh(self, t_ns: int) -> None:
        """Re-issue the command in force (`spin` without a controller holds it for its whole length)."""
        if not self.timed_out:
            self.t_ns = t_ns

    def start(self, t_ns: int) -> None:
        """The arming ramp ended: a command that waited for it counts from now."""
        if self.in_force:
            assert self.t_ns is not None
            self.t_ns = max(self.t_ns, t_ns)

    def fresh(self, t_ns: int) -> bool:
        return self.t_ns is not None and (t_ns - self.t_ns) <= self.timeout_s * 1e9

    def expire(self, t_ns: int) -> float | None:
        """The command's age (s) when its timeout fires at `t_ns`, once; else None."""
        if self.t_ns is None or self.timed_out or self.fresh(t_ns):
            return None
        self.timed_out = True
        return (t_ns - self.t_ns) / 1e9
