"""The host's fail-safe policy for the CAN bus (docs/can-protocol.md, "Fail-safe"), apart from any bus.

The host faults, latches and stops sending setpoints when telemetry or the firmware's heartbeat stop,
when the bus reports bus-off or a burst of error frames, when setpoint frames cannot be sent for a few
ticks in a row, or when the firmware speaks another protocol version; each fault asks once for a safe
stop (the bus disarms the firmware). Every method takes the time as an argument (`now_ns`), so the whole
policy is tested on a scripted clock, without threads, sleeps or a bus; `CanBus` feeds it what the
frames say and acts on what it decides.
"""

from __future__ import annotations

from dataclasses import dataclass

from dyretkit.can import protocol as P

TX_FAIL_TICKS = 3  # consecutive ticks whose frames could not be sent -> fault
ERROR_FRAMES_PER_S = 10  # error frames within one second -> fault
_S = 1_000_000_000


@dataclass(frozen=True)
class FailsafeLimits:
    """How long the host waits before silence is a fault. `watch_telemetry` is off in lockstep, where
    the bus waits for each answer instead (and faults if it does not come)."""

    telemetry_timeout_ns: int
    heartbeat_timeout_ns: int
    watch_telemetry: bool = True
    where: str = "the bus"  # names the interface and channel in a timeout's reason


class HostFailsafe:
    """Latched fault reasons from what the bus observed and when; the bus reads `faults` (setpoints are
    blocked while there are any), `take_safe_stop()` (disarm the firmware now) and `heartbeat_due()`."""

    def __init__(self, limits: FailsafeLimits, now_ns: int):
        self.limits = limits
        self.faults: list[str] = []
        self._latched: set[str] = set()
        self.fault_count = 0  # distinct reasons latched since opening (the bus logs it as "faults")
        self._safe_stop = False
        self._opened_ns = now_ns
        self._last_telemetry_ns: int | None = None
        self._last_heartbeat_ns = now_ns  # the firmware gets the heartbeat timeout from opening to speak
        self._next_own_heartbeat_ns = now_ns
        self._error_times: list[int] = []
        self._tx_fail_ticks = 0
        self._stale_frames = 0  # telemetry frames turned away as stale since the last complete set

    # -- what the bus observed ------------------------------------------------------------------
    def fault(self, reason: str, kind: str | None = None) -> None:
        """Latch `reason` and ask for one safe stop. A condition that persists is checked again every
        tick with a fresh figure in its reason ("none for 130 ms"): `kind` names it, and a kind already
        latched is not latched again, so the list stays one line per cause however long it lasts."""
        key = kind if kind is not None else reason
        if key in self._latched:
            return
        self._latched.add(key)
        self.faults.append(reason)
        self.fault_count += 1
        self._safe_stop = True

    def telemetry(self, now_ns: int) -> None:
        """A complete telemetry set arrived."""
        self._last_telemetry_ns = now_ns
        self._stale_frames = 0

    def stale_telemetry(self) -> None:
        """A telemetry frame came behind the newest set (its sequence number is not newer): a time-out with
        such frames arriving says so, since the firmware is then not silent but overtaken (a node sending
        telemetry ahead of it; decision 0036)."""
        self._stale_frames += 1

    def heartbeat(self, now_ns: int, protocol_version: int) -> None:
        """The firmware's heartbeat arrived, saying which protocol it speaks."""
        self._last_heartbeat_ns = now_ns
        if protocol_version != P.PROTOCOL_VERSION:
            self.fault(f"firmware speaks protocol v{protocol_version}, host v{P.PROTOCOL_VERSION}")

    def error_frame(self, now_ns: int, bus_off: bool) -> None:
        """An error frame: bus-off faults at once, other errors when ERROR_FRAMES_PER_S come within 1 s."""
        if bus_off:
            self.fault("bus-off (error frame)")
            return
        self._error_times = [t for t in self._error_times if now_ns - t < _S] + [now_ns]
        if len(self._error_times) >= ERROR_FRAMES_PER_S:
            self.fault(f"bus errors: {len(self._error_times)} error frames within 1 s", "error frames")

    def transmitted(self, ok: bool, error: str = "") -> None:
        """One tick's setpoint frames went out (`ok`), or some could not be sent (`error` says why)."""
        self._tx_fail_ticks = 0 if ok else self._tx_fail_ticks + 1
        if self._tx_fail_ticks >= TX_FAIL_TICKS:
            self.fault(f"bus error: frames not sent for {self._tx_fail_ticks} ticks ({error})", "tx")

    # -- what the bus asks ----------------------------------------------------------------------
    def check(self, now_ns: int, bus_off: bool) -> None:
        """The time-outs, and the controller's own bus state; once a tick (the bus's housekeeping)."""
        lim = self.limits
        if bus_off:
            self.fault("bus-off")
        last_tm = self._opened_ns if self._last_telemetry_ns is None else self._last_telemetry_ns
        if lim.watch_telemetry and now_ns - last_tm > lim.telemetry_timeout_ns:
            limit_ms = lim.telemetry_timeout_ns / 1e6
            if self._last_telemetry_ns is None:  # never heard: the firmware is off, or on another channel
                self.fault(f"telemetry timeout: no telemetry from the firmware within {limit_ms:.0f} ms of "
                           f"opening {lim.where} (is the firmware running and on this bus?)", "telemetry")
            else:
                stale = (f"; {self._stale_frames} frames came stale meanwhile (behind the newest set's sequence "
                         "number: another node sending telemetry?)") if self._stale_frames else ""
                self.fault(f"telemetry timeout: none for {(now_ns - last_tm) / 1e6:.0f} ms "
                           f"(limit {limit_ms:.0f} ms){stale}", "telemetry")
        silent = now_ns - self._last_heartbeat_ns
        if silent > lim.heartbeat_timeout_ns:
            self.fault(f"firmware heartbeat lost: none for {silent / 1e6:.0f} ms "
                       f"(limit {lim.heartbeat_timeout_ns / 1e6:.0f} ms)", "heartbeat")

    def take_safe_stop(self) -> bool:
        """True once after a fault: the bus disarms the firmware (best effort) and counts a safe stop."""
        due, self._safe_stop = self._safe_stop, False
        return due

    def heartbeat_due(self, now_ns: int) -> bool:
        """True when the host's own heartbeat is due (and schedules the next one)."""
        if now_ns < self._next_own_heartbeat_ns:
            return False
        self._next_own_heartbeat_ns = now_ns + int(P.HEARTBEAT_PERIOD_S * _S)
        return True

    def clear_if_recovered(self, now_ns: int, bus_off: bool) -> bool:
        """An explicit re-arm clears the faults only if what caused them is gone: fresh telemetry and
        heartbeats, a live bus, frames going out. True if there is no fault (left)."""
        if not self.faults:
            return True
        lim = self.limits
        last_tm = self._opened_ns if self._last_telemetry_ns is None else self._last_telemetry_ns
        fresh = (now_ns - last_tm <= lim.telemetry_timeout_ns
                 and now_ns - self._last_heartbeat_ns <= lim.heartbeat_timeout_ns
                 and not bus_off and self._tx_fail_ticks == 0)
        if fresh:
            self.faults.clear()
            self._latched.clear()
        return fresh
