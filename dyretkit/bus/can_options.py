"""What a CAN backend is configured with, in one checked value (`CanBus(CanOptions(...))`).

One dataclass rather than sixteen keyword arguments: the CLI's flags fill it (`bus.registry`), the checks
run once when it is made, and the transport and the fail-safe each read the part they need.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dyretkit.can import protocol as P
from dyretkit.can.busload import DEFAULT_LIMIT
from dyretkit.errors import UserError

LOG_SUFFIXES = (".asc", ".blf", ".log")


@dataclass(frozen=True)
class CanOptions:
    """The interface and its bit timing, the control period, the host's time-outs, the frame log, the
    bus-load budget and the watchdog the host asks the firmware for. Bad values are `UserError`s here."""

    interface: str = "virtual"
    channel: str = "dyret0"
    bitrate: int = 1_000_000
    fd: bool = False
    data_bitrate: int | None = None
    control_period_s: float = 0.01
    telemetry_timeout_s: float = 0.1
    heartbeat_timeout_s: float = 0.35
    lockstep_timeout_s: float = 2.0  # in lockstep, how long the bus waits for the emulator's answer
    log_path: Path | None = None
    bus_load_limit: float = DEFAULT_LIMIT
    watchdog_ms: int = P.DEFAULT_WATCHDOG_MS
    dbc_path: Path | None = None
    extra: dict[str, Any] = field(default_factory=dict)  # passed to python-can's Bus as they are

    def __post_init__(self) -> None:
        if not self.control_period_s > 0:
            raise UserError(f"CAN: control period must be positive, got {self.control_period_s}")
        for label, v in (("telemetry timeout", self.telemetry_timeout_s),
                         ("heartbeat timeout", self.heartbeat_timeout_s),
                         ("lockstep timeout", self.lockstep_timeout_s)):
            if not v > 0:
                raise UserError(f"CAN: {label} must be positive, got {v}")
        lo, hi = P.WATCHDOG_MS_RANGE
        if not lo <= self.watchdog_ms <= hi:
            raise UserError(f"CAN: watchdog {self.watchdog_ms} ms outside the protocol's [{lo}, {hi}] ms")
        if self.log_path is not None:
            object.__setattr__(self, "log_path", Path(self.log_path))
            assert self.log_path is not None
            if self.log_path.suffix.lower() not in LOG_SUFFIXES:
                raise UserError(f"{self.log_path}: CAN log must end in {', '.join(LOG_SUFFIXES)}")
        if self.dbc_path is not None:
            object.__setattr__(self, "dbc_path", Path(self.dbc_path))
        object.__setattr__(self, "interface", str(self.interface))
        object.__setattr__(self, "bitrate", int(self.bitrate))
        object.__setattr__(self, "fd", bool(self.fd))
        object.__setattr__(self, "control_period_s", float(self.control_period_s))
        object.__setattr__(self, "watchdog_ms", int(self.watchdog_ms))

    @property
    def period_ns(self) -> int:
        return int(round(self.control_period_s * 1e9))
