"""Runtime settings. Every number the issue leaves open is here with its reason (docs/runtime.md)."""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields

from dyretkit.errors import UserError
from dyretkit.userdata import finite_float, shown


@dataclass(frozen=True)
class RuntimeConfig:
    """Every tunable of the runtime in one frozen value, checked by `validate()` and written into the run's
    report, so a run can be repeated with the same settings."""

    # 100 Hz: the real robot's gait commands run at 30-100 Hz, 100 samples per 1 s gait cycle keep the
    # piecewise-linear spline's corners sharp, and it costs ~8 % of a 1 Mbit/s CAN bus (docs/runtime.md)
    rate_hz: float = 100.0
    blend_s: float = 1.5  # switch: old and new setpoints are cross-faded over this window (docs/runtime.md)
    ramp_s: float = 1.0  # arming, starting and stopping ramps (measured pose <-> gait <-> rest)
    command_timeout_s: float = 0.5  # no fresh command for this long -> ramp to rest
    telemetry_timeout_s: float = 0.1  # no joint state for this long while armed -> fault
    # selection, in the library's normalised descriptor space (each axis of the archive box -> [0, 1])
    tie_tolerance: float = 0.01  # candidates this much farther than the nearest compete on fitness
    hysteresis: float = 0.025  # half a 20x20 grid cell: a neighbour must be this much nearer to win
    reach_radius: float = 0.1  # nearest primitive farther than this (two cells): the command saturates
    neighbours: int = 8
    # safety
    rate_margin: float = 1.0  # max step per tick = margin * no-load speed * tick period
    limit_margin_rad: float = 0.0  # joint limits shrunk by this on each side
    # closed loop: PI on (commanded - achieved) in normalised descriptor space
    closed_loop: bool = False
    kp: float = 0.0  # a P term on a once-per-cycle sample only adds hunting (docs/runtime.md)
    ki: float = 0.3  # per gait cycle (the PI is sampled once per cycle)
    integral_limit: float = 0.1  # two grid cells: the loop corrects a bias, it does not go exploring
    pi_deadband: float = 0.05  # one cell: a one-cycle sample is noisier than that (docs/runtime.md)
    pi_settle_cycles: float = 2.0  # after a switch, the first PI sample waits this many gait cycles
    # adaptation (adaptation.py): a GP over the library learns each primitive's behaviour on this robot and
    # selection picks by it; sampled like the closed loop, excludes it (docs/runtime.md "Adaptation")
    adapt: bool = False
    adapt_trim: bool = False  # under adaptation, the closed loop's PI also trims the target (docs/runtime.md)
    # report: achieved values are averaged from this long after each segment's start; None = the switch's
    # cross-fade plus one gait cycle (1.5 s by default)
    settle_s: float | None = None
    # stop: a command with both components this close to zero is a stop (ramp to the rest pose)
    stop_epsilon: float = 1e-3

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def period_ns(self) -> int:
        return int(round(1e9 / self.rate_hz))

    def to_dict(self) -> dict:
        return asdict(self)

    def validate(self, where: str = "runtime") -> RuntimeConfig:
        positive = ("rate_hz", "blend_s", "ramp_s", "command_timeout_s", "telemetry_timeout_s",
                    "reach_radius", "rate_margin")
        for name in positive:
            v = getattr(self, name)
            x = finite_float(v)
            if x is None or x <= 0:
                raise UserError(f"{where}.{name}: must be a positive finite number, got {str(v)[:40]}")
        for name in ("tie_tolerance", "hysteresis", "limit_margin_rad", "kp", "ki", "integral_limit",
                     "pi_settle_cycles", "pi_deadband", "stop_epsilon"):
            v = getattr(self, name)
            x = finite_float(v)
            if x is None or x < 0:
                raise UserError(f"{where}.{name}: must be a finite number >= 0, got {str(v)[:40]}")
        settle = finite_float(self.settle_s)
        ok = settle is not None and settle >= 0
        if self.settle_s is not None and not ok:
            raise UserError(f"{where}.settle_s: must be a finite number >= 0 or None, got {self.settle_s!r}")
        if self.adapt and self.closed_loop:
            raise UserError(f"{where}: adapt and closed_loop exclude each other (choose one)")
        for name, hi in UPPER.items():
            v = getattr(self, name)
            if v is not None and v > hi:
                raise UserError(f"{where}.{name}: must be at most {hi:g}, got {shown(v)}")
        if isinstance(self.neighbours, bool) or not isinstance(self.neighbours, int) or not 1 <= self.neighbours <= 1000:
            raise UserError(f"{where}.neighbours: must be an integer in [1, 1000], got {shown(self.neighbours)}")
        return self

    @classmethod
    def field_names(cls) -> list[str]:
        return [f.name for f in fields(cls)]


# What a control loop can hold: a tick shorter than 0.1 ms cannot be kept (docs/runtime.md), and windows
# or timeouts beyond an hour would hold a robot in a fade or without a dead-man for that long.
UPPER = {"rate_hz": 10_000.0, "blend_s": 3600.0, "ramp_s": 3600.0, "command_timeout_s": 3600.0,
         "telemetry_timeout_s": 3600.0, "settle_s": 3600.0}
