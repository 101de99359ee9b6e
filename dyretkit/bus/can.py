"""The CAN backend: the runtime's `Bus` over python-can, frames encoded and checked by the DBC.

Safety on the host side (docs/can-protocol.md, "Fail-safe"): the host faults, latches and stops sending
setpoints when telemetry or firmware heartbeats stop, when the bus reports bus-off or error frames, when
frames cannot be sent for a few ticks, or when a setpoint cannot be encoded; on a fault it disarms the
firmware (best effort: the firmware's own watchdog covers a dead bus). Unknown and malformed frames are
counted and ignored. Setpoints are never queued: a stale one (older than two control periods) is dropped.

On a real bus a python-can `Notifier` thread receives and decodes. With `emulate=True` the firmware
emulator runs in this process on a second python-can bus on the same channel, backed by the MuJoCo robot,
in lockstep: `send()` makes it step one control period and answer, and the next `receive()` waits
(bounded) for that answer, reading the frames on the caller's thread (no Notifier thread: every frame is
handled in a fixed order, and no thread hand-off costs time). `body()` then returns the simulated body; on the
real robot it returns None (the robot has no ground truth).
"""

from __future__ import annotations

import contextlib
import copy
import threading
import time
from pathlib import Path

import can
import numpy as np

from dyretkit.bus.base import BodyState, Bus, BusHealth, Feedback, JointCommand, JointState
from dyretkit.can import protocol as P
from dyretkit.can.busload import DEFAULT_LIMIT, check_budget
from dyretkit.can.codec import ERROR_FRAME, Codec, EncodeRejected
from dyretkit.can.dbc import load_database
from dyretkit.can.emulator import FirmwareEmulator
from dyretkit.can.protocol import seq_newer
from dyretkit.clock import now_ns
from dyretkit.errors import UserError

LOG_SUFFIXES = (".asc", ".blf", ".log")
CAN_ERR_BUSOFF = 0x40  # SocketCAN error class in an error frame's id
TX_FAIL_TICKS = 3  # consecutive ticks whose frames could not be sent -> fault
ERROR_FRAMES_PER_S = 10  # error frames within one second -> fault
TELEM_NAMES = tuple(f"TELEM_{k}_{g}" for k in ("POS", "VEL", "EFF") for g in range(P.GROUPS))


class CanBus(Bus):
    """The runtime's CAN backend on python-can: setpoint frames out, telemetry reassembled into joint states,
    host heartbeat and failsafe, bus load checked against the DBC before opening (docs/can-protocol.md)."""

    name = "can"

    def __init__(self, interface: str = "virtual", channel: str = "dyret0", bitrate: int = 1_000_000,
                 fd: bool = False, emulate: bool = False, control_period_s: float = 0.01,
                 telemetry_timeout_s: float = 0.1, heartbeat_timeout_s: float = 0.35,
                 log_path: str | Path | None = None, bus_load_limit: float = DEFAULT_LIMIT,
                 data_bitrate: int | None = None, watchdog_ms: int = P.DEFAULT_WATCHDOG_MS,
                 lockstep_timeout_s: float = 2.0, dbc_path: str | Path | None = None,
                 femur_mm: float = 0.0, tibia_mm: float = 0.0, robot=None, **can_options):
        if not control_period_s > 0:
            raise UserError(f"CAN: control period must be positive, got {control_period_s}")
        for label, v in (("telemetry timeout", telemetry_timeout_s), ("heartbeat timeout", heartbeat_timeout_s),
                         ("lockstep timeout", lockstep_timeout_s)):
            if not v > 0:
                raise UserError(f"CAN: {label} must be positive, got {v}")
        lo, hi = P.WATCHDOG_MS_RANGE
        if not lo <= watchdog_ms <= hi:
            raise UserError(f"CAN: watchdog {watchdog_ms} ms outside the protocol's [{lo}, {hi}] ms")
        if log_path is not None and Path(log_path).suffix.lower() not in LOG_SUFFIXES:
            raise UserError(f"{log_path}: CAN log must end in {', '.join(LOG_SUFFIXES)}")
        self.interface, self.channel = str(interface), channel
        self.bitrate, self.data_bitrate, self.fd = int(bitrate), data_bitrate, bool(fd)
        self.emulate = bool(emulate)
        self.lockstep = self.emulate
        self.period_s = float(control_period_s)
        self.period_ns = int(round(control_period_s * 1e9))
        self.telemetry_timeout_ns = int(telemetry_timeout_s * 1e9)
        self.heartbeat_timeout_ns = int(heartbeat_timeout_s * 1e9)
        self.lockstep_timeout_s = float(lockstep_timeout_s)
        self.stale_after_ns = 2 * self.period_ns
        self.log_path = Path(log_path) if log_path is not None else None
        self.bus_load_limit = float(bus_load_limit)
        self.watchdog_ms = int(watchdog_ms)
        self.dbc_path = dbc_path
        self.femur_mm, self.tibia_mm = femur_mm, tibia_mm
        self._robot = robot  # the emulator's simulated robot (a varied one for `dyret run --scenario`)
        self.can_options = can_options
        self.bus_load: float | None = None
        self.emulator: FirmwareEmulator | None = None
        self._bus: can.BusABC | None = None
        self._notifier: can.Notifier | None = None
        self._writer = None
        self._lock = threading.Lock()  # state shared with the notifier thread
        self._tx_lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._reset_state()

    def _reset_state(self) -> None:
        self.counters: dict[str, int] = {}
        self.faults: list[str] = []
        self.fw_state: P.FwState | None = None
        self.fw_counters: dict[str, int] = {}
        self._telem: dict[int, dict[str, dict]] = {}
        self._latest: JointState | None = None
        self._latest_seq: int | None = None
        self._temperature = np.full(P.NSERVOS, np.nan)
        self._fault_bits = np.zeros(P.NSERVOS, dtype=np.int64)
        self._last_fw_hb: int | None = None
        self._error_times: list[int] = []
        self._sp_seq = 0
        self._hb_seq = 0
        self._arm_seq = 0
        self._ticks = 0
        self._last_sent_t: int | None = None
        self._tx_fail_ticks = 0
        self._expect_tm = False
        self._tm_before: int | None = None
        self._safe_stop_pending = False
        self._opened = False

    # -- time -----------------------------------------------------------------------------------
    def _now(self) -> int:
        """Wall clock on a real bus; in lockstep the simulated time (ticks x control period)."""
        return self._ticks * self.period_ns if self.lockstep else now_ns()

    # -- open / close ---------------------------------------------------------------------------
    def open(self) -> None:
        if self._opened:
            return
        self._reset_state()
        db = load_database(self.dbc_path)
        self.codec = Codec(db)
        self.bus_load = check_budget(db, 1.0 / self.period_s, self.bitrate, self.fd, self.data_bitrate,
                                     self.bus_load_limit)
        self._bus = self._open_can()
        try:
            if self.log_path is not None:
                self.log_path.parent.mkdir(parents=True, exist_ok=True)
                self._writer = can.Logger(str(self.log_path))
            if self.emulate:
                from dyretkit.robot.physics import SimRobot

                # a scenario's robot (dyretkit.runtime.scenario) when given, else the nominal one
                robot = self._robot or SimRobot(femur_mm=self.femur_mm, tibia_mm=self.tibia_mm)
                self.emulator = FirmwareEmulator(self._open_can(), robot, control_period_s=self.period_s,
                                                 fd=self.fd, codec=self.codec,
                                                 clock=lambda: robot.time_ns, record=True)
        except BaseException:
            self._bus.shutdown()
            raise
        t = self._now()
        self._t_open = t
        self._last_tm_ns = t
        self._last_fw_hb_ns = t
        self._next_hb_ns = t
        if not self.lockstep:
            self._notifier = can.Notifier(self._bus, [_Listener(self)], timeout=0.05)
        self._opened = True
        if self.emulator is not None:
            self.emulator.announce()
            self._wait_telemetry(None)

    def _open_can(self) -> can.BusABC:
        opts = dict(self.can_options)
        if self.fd:
            opts["fd"] = True
            if self.data_bitrate:
                opts["data_bitrate"] = self.data_bitrate
        try:
            return can.Bus(interface=self.interface, channel=self.channel, bitrate=self.bitrate, **opts)
        except (can.CanError, ValueError, ImportError, OSError, NotImplementedError) as exc:
            msg = str(exc).strip().splitlines()[0] if str(exc).strip() else exc.__class__.__name__
            raise UserError(f"cannot open CAN interface '{self.interface}' channel '{self.channel}': {msg}") from None

    def close(self) -> None:
        if not self._opened:
            return
        self._opened = False
        if self._notifier is not None:
            self._notifier.stop(timeout=2.0)
            self._notifier = None
        if self.emulator is not None:
            self.emulator.bus.shutdown()
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None
        if self._writer is not None:
            with self._tx_lock:
                self._writer.stop()
            self._writer = None

    # -- frames out -----------------------------------------------------------------------------
    def _log(self, msg: can.Message) -> None:
        if self._writer is not None:
            with self._tx_lock:
                self._write_log(msg)

    def _write_log(self, msg: can.Message) -> None:
        """With the tx lock held. BLF and ASC number channels: python-can turns a channel name's trailing
        digits into that number (a virtual channel 't-…4299971' overflows BLF's 16-bit field), so those
        formats get the frame on the writer's own channel 1; candump .log keeps the name."""
        if self._writer is None:
            return
        if self.log_path is not None and self.log_path.suffix.lower() in (".blf", ".asc") and msg.channel is not None:
            msg = copy.copy(msg)
            msg.channel = None
        self._writer.on_message_received(msg)

    def _tx(self, msg: can.Message) -> bool:
        try:
            with self._tx_lock:
                msg.timestamp = time.time()
                self._bus.send(msg, timeout=0.005)
                self._write_log(msg)
        except can.CanError as exc:
            self._count("tx_errors")
            self._last_tx_error = str(exc)
            return False
        self._count("frames_sent")
        return True

    def _count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    def _service_emulator(self) -> None:
        if self.emulator is not None:
            self.emulator.service()

    def send(self, command: JointCommand) -> None:
        self._require_open()
        self._housekeeping()
        self._send_setpoints(command)
        self._housekeeping()
        self._service_emulator()

    def cycle(self, command: JointCommand | None) -> Feedback:
        """One tick: housekeeping once (frames waiting, timeouts, heartbeat, a pending safe stop), the
        setpoints out, in lockstep the emulator's answer awaited, then the state as it now stands."""
        self._require_open()
        self._housekeeping()
        if command is not None:
            self._send_setpoints(command)
            self._service_emulator()
        self._await_telemetry()
        with self._lock:
            return Feedback(self._latest, self.body(), self._health_locked())

    def _send_setpoints(self, command: JointCommand) -> None:
        if self.faults:
            self._count("setpoints_blocked")
            return
        if not self.lockstep and now_ns() - command.t_ns > self.stale_after_ns:
            self._count("stale_dropped")  # a stalled loop's old setpoint: never burst it out late
            return
        if self._last_sent_t is not None and command.t_ns <= self._last_sent_t:
            self._count("stale_dropped")
            return
        try:
            frames = self.codec.setpoint_frames(command.position, self._sp_seq, self.fd)
        except EncodeRejected as exc:
            self._fault(f"setpoint cannot be encoded ({exc})")
            self._housekeeping()
            return
        ok = all([self._tx(f) for f in frames])
        self._tx_fail_ticks = 0 if ok else self._tx_fail_ticks + 1
        if self._tx_fail_ticks >= TX_FAIL_TICKS:
            self._fault(f"bus error: frames not sent for {self._tx_fail_ticks} ticks "
                        f"({getattr(self, '_last_tx_error', '')})")
        self._last_sent_t = command.t_ns
        self._sp_seq = (self._sp_seq + 1) & 0xFF
        self._count("setpoint_sets_sent")
        if self.lockstep:
            self._ticks += 1
            with self._lock:
                self._tm_before = self._latest_seq
            self._expect_tm = True

    def _send_heartbeat(self) -> None:
        state = P.HostState.FAULT if self.faults else (P.HostState.RUNNING if self.counters.get(
            "setpoint_sets_sent") else P.HostState.IDLE)
        self._tx(self.codec.encode("HOST_HEARTBEAT", {"hb_seq": self._hb_seq, "host_state": int(state),
                                                       "protocol_version": P.PROTOCOL_VERSION}))
        self._hb_seq = (self._hb_seq + 1) & 0xFF

    def _send_arm(self, request: int) -> None:
        self._tx(self.codec.encode("ARM", {"arm_request": request, "arm_key": P.ARM_KEY,
                                           "arm_seq": self._arm_seq, "watchdog_timeout_ms": self.watchdog_ms}))
        self._arm_seq = (self._arm_seq + 1) & 0xFF

    def estop(self) -> None:
        self._require_open()
        self._tx(self.codec.encode("ESTOP", {"estop_source": int(P.EstopSource.HOST), "estop_reason": 0}))
        self._service_emulator()

    def arm(self) -> None:
        self._require_open()
        self._housekeeping()
        if self.faults:
            # a host fault clears only if what caused it is gone: fresh telemetry, heartbeats, a live bus
            now = self._now()
            fresh = (now - self._last_tm_ns <= self.telemetry_timeout_ns
                     and now - self._last_fw_hb_ns <= self.heartbeat_timeout_ns
                     and self._bus.state != can.BusState.ERROR and self._tx_fail_ticks == 0)
            if not fresh:
                return
            with self._lock:
                self.faults.clear()
        self._send_arm(1)
        self._service_emulator()

    def disarm(self) -> None:
        self._require_open()
        self._send_arm(0)
        self._service_emulator()

    # -- frames in ------------------------------------------------------------------------------
    def on_frame(self, msg: can.Message) -> None:
        """Notifier thread: validate, count, and fold into the latest joint state."""
        self._log(msg)
        with self._lock:
            self._count("frames_received")
            d, reason = self.codec.classify(msg, fd_bus=self.fd)
            now = self._now()
            if d is None:
                self._count(reason)
                if reason == ERROR_FRAME:
                    self._on_error_frame(msg, now)
                return
            if d.name == "FW_HEARTBEAT":
                self._on_heartbeat(d.values, now)
            elif d.name in TELEM_NAMES:
                self._on_telemetry(d.name, d.values, now)
            elif d.name.startswith("TELEM_STATUS_"):
                for key, v in d.values.items():
                    s = int(key[1:3])
                    if key.endswith("_temperature"):
                        self._temperature[s] = v
                    else:
                        self._fault_bits[s] = int(v)
            elif d.name == "ESTOP":
                self._fault_locked("e-stop on the bus")
            else:
                self._count("foreign_frames")

    def _on_error_frame(self, msg: can.Message, now: int) -> None:
        if msg.arbitration_id & CAN_ERR_BUSOFF:
            self._fault_locked("bus-off (error frame)")
            return
        self._error_times = [t for t in self._error_times if now - t < 1_000_000_000] + [now]
        if len(self._error_times) >= ERROR_FRAMES_PER_S:
            self._fault_locked(f"bus errors: {len(self._error_times)} error frames within 1 s")

    def _on_heartbeat(self, v: dict, now: int) -> None:
        seq = int(v["hb_seq"])
        if self._last_fw_hb is not None and seq != (self._last_fw_hb + 1) & 0xFF:
            self._count("heartbeat_gaps")
        self._last_fw_hb = seq
        self._last_fw_hb_ns = now
        self._count("heartbeats_received")
        if int(v["protocol_version"]) != P.PROTOCOL_VERSION:
            self._fault_locked(f"firmware speaks protocol v{int(v['protocol_version'])}, host v{P.PROTOCOL_VERSION}")
        self.fw_state = P.FwState(int(v["fw_state"]))
        self.fw_counters = {k: int(v[k]) for k in ("watchdog_trips", "setpoints_clamped", "frames_rejected",
                                                   "last_setpoint_seq")}

    def _on_telemetry(self, name: str, values: dict, now: int) -> None:
        seq = int(values["tm_seq"])
        if self._latest_seq is not None and not seq_newer(seq, self._latest_seq):
            self._count("stale_telemetry")
            return
        parts = self._telem.setdefault(seq, {})
        parts[name] = values
        if len(parts) < len(TELEM_NAMES):
            if len(self._telem) > 4:
                for old in sorted(self._telem, key=lambda q: (q - seq) & 0xFF)[:-4]:
                    del self._telem[old]
                    self._count("incomplete_telemetry")
            return
        del self._telem[seq]
        hw = {k: np.empty(P.NSERVOS) for k in ("position", "velocity", "effort")}
        for vals in parts.values():
            for key, v in vals.items():
                if key[0] == "s":
                    hw[key[4:]][int(key[1:3])] = v
        c = self.codec
        if self._latest_seq is not None and seq != (self._latest_seq + 1) & 0xFF:
            self._count("telemetry_gaps")
        self._latest = JointState(t_ns=now, position=c.to_canon(hw["position"]),
                                  velocity=c.to_canon(hw["velocity"]), effort=c.to_canon(hw["effort"]),
                                  temperature=c.to_canon(self._temperature.copy()),
                                  fault_bits=c.to_canon(self._fault_bits.copy()))
        self._latest_seq = seq
        self._last_tm_ns = now
        self._count("telemetry_sets")
        self._cond.notify_all()

    def _arrived(self, after_seq: int | None) -> bool:
        return self._latest_seq is not None and (after_seq is None or seq_newer(self._latest_seq, after_seq))

    def _pump(self, timeout: float = 0.0) -> None:
        """Lockstep only (no Notifier thread): read the frames waiting, on the caller's thread."""
        if self._notifier is not None or self._bus is None:
            return
        try:
            msg = self._bus.recv(timeout)
            while msg is not None:
                self.on_frame(msg)
                msg = self._bus.recv(0.0)
        except can.CanError as exc:
            self._fault(f"bus error: {exc}")

    def _wait_telemetry(self, after_seq: int | None) -> bool:
        """Wait (bounded) for a telemetry set newer than `after_seq`."""
        deadline = time.monotonic() + self.lockstep_timeout_s
        if self._notifier is None:
            while not self._arrived(after_seq):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._pump(min(left, 0.05))
            self._pump()
            return True
        with self._cond:
            while not self._arrived(after_seq):
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    def receive(self) -> JointState | None:
        self._require_open()
        self._await_telemetry()
        self._housekeeping()
        with self._lock:
            return self._latest

    def _await_telemetry(self) -> None:
        """Lockstep: the emulator's answer to the setpoints just sent, and the frames that came with it."""
        if self.lockstep and self._expect_tm:
            self._expect_tm = False
            if not self._wait_telemetry(self._tm_before):
                self._fault(f"telemetry timeout: no answer within {self.lockstep_timeout_s:g} s of a setpoint")

    @property
    def model(self):
        """The emulator's MuJoCo model (for a recorder's geometry); None on a real bus."""
        return self.emulator.robot.model if self.emulator is not None and self.emulator.robot else None

    def body(self) -> BodyState | None:
        if self.emulator is not None and self.emulator.robot is not None:
            return self.emulator.robot.body_state()
        return None

    # -- faults ---------------------------------------------------------------------------------
    def _fault_locked(self, reason: str) -> None:
        if reason not in self.faults:
            self.faults.append(reason)
            self._count("faults")
        self._safe_stop_pending = True

    def _fault(self, reason: str) -> None:
        with self._lock:
            self._fault_locked(reason)

    def _housekeeping(self) -> None:
        """Timeouts, bus state, the host heartbeat and a pending safe stop; on the caller's thread."""
        self._pump()
        now = self._now()
        if self._bus.state == can.BusState.ERROR:
            self._fault("bus-off")
        if not self.lockstep and now - self._last_tm_ns > self.telemetry_timeout_ns:
            if self._latest_seq is None:  # never heard: the firmware is off, or on another channel
                self._fault(f"telemetry timeout: no telemetry from the firmware within "
                            f"{self.telemetry_timeout_ns / 1e6:.0f} ms of opening {self.interface} channel "
                            f"{self.channel} (is the firmware running and on this bus?)")
            else:
                self._fault(f"telemetry timeout: none for {(now - self._last_tm_ns) / 1e6:.0f} ms "
                            f"(limit {self.telemetry_timeout_ns / 1e6:.0f} ms)")
        if now - self._last_fw_hb_ns > self.heartbeat_timeout_ns:
            self._fault(f"firmware heartbeat lost: none for {(now - self._last_fw_hb_ns) / 1e6:.0f} ms "
                        f"(limit {self.heartbeat_timeout_ns / 1e6:.0f} ms)")
        if self._safe_stop_pending:
            self._safe_stop_pending = False
            self._send_arm(0)  # best effort: disarm the firmware into its hold
            self._count("safe_stops")
        if now >= self._next_hb_ns:
            self._send_heartbeat()
            self._next_hb_ns = now + int(P.HEARTBEAT_PERIOD_S * 1e9)

    def health(self) -> BusHealth:
        self._require_open()
        self._housekeeping()
        with self._lock:
            return self._health_locked()

    def _health_locked(self) -> BusHealth:
        faults = list(self.faults)
        if self.fw_state in (P.FwState.WATCHDOG_HOLD, P.FwState.ESTOP, P.FwState.FAULT):
            faults.append(f"firmware {self.fw_state.name.lower()}")
        counters = dict(self.counters)
        counters.update({f"fw_{k}": v for k, v in self.fw_counters.items()})
        return BusHealth(ok=not faults, faults=faults, counters=counters)

    def _require_open(self) -> None:
        if not self._opened:
            raise RuntimeError("CanBus is not open (use it as a context manager or call open())")


class _Listener(can.Listener):
    def __init__(self, owner: CanBus):
        self.owner = owner

    def on_message_received(self, msg: can.Message) -> None:
        self.owner.on_frame(msg)

    def on_error(self, exc: Exception) -> None:
        self.owner._fault(f"bus error: {exc}")
        with contextlib.suppress(Exception):
            time.sleep(0.05)  # a dead bus raises on every recv: do not spin
