"""The CAN backend: the runtime's `Bus` over python-can, frames encoded and checked by the DBC.

Three parts, each testable alone: the transport (`can_transport.CanTransport`: one python-can bus and the
traffic log), the host's fail-safe policy (`failsafe.HostFailsafe`: time-outs, bus errors and TX failures
to fault reasons, on an injected clock) and the telemetry assembly (`can.protocol.SequenceAssembler`, which
the firmware emulator uses for its setpoints too). `CanBus` wires them to the codec: setpoint frames out,
telemetry folded into joint states, the host heartbeat, and a safe stop (disarm the firmware, best effort:
its own watchdog covers a dead bus) on every fault (docs/can-protocol.md, "Fail-safe"). Unknown and
malformed frames are counted and ignored. Setpoints are never queued: a stale one (older than two control
periods) is dropped.

On a real bus a python-can `Notifier` thread receives and decodes. With a lockstep peer (the firmware
emulator, handed in by `bus.registry` for `--emulate`; this module does not know the emulator) the peer
runs in this process on a second python-can bus on the same channel: each `cycle` with a command makes it
step one control period and answer, and the bus waits (bounded) for that answer, reading the frames on the
caller's thread (no Notifier thread: every frame is handled in a fixed order, and no thread hand-off costs
time). The IMU comes over the wire like the joints (IMU_* frames, assembled by their `imu_seq`); the bus
never reads the peer's robot (`body()` is None here as on the real robot: the simulator's truth reaches
the log through the CLI's truth tap, `dyretkit.bus.sensing`, never through this bus).
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Protocol

import can
import numpy as np

from dyretkit.bus.base import ArmRefused, Bus, BusHealth, Feedback, ImuSample, JointCommand, JointState
from dyretkit.bus.can_options import LOG_SUFFIXES, CanOptions
from dyretkit.bus.can_transport import CanTransport
from dyretkit.bus.failsafe import FailsafeLimits, HostFailsafe
from dyretkit.can import protocol as P
from dyretkit.can.busload import check_budget
from dyretkit.can.codec import ERROR_FRAME, Codec, EncodeRejected
from dyretkit.can.dbc import load_database
from dyretkit.clock import now_ns

if TYPE_CHECKING:
    import mujoco

    from dyretkit.robot.physics import SimRobot

__all__ = ["LOG_SUFFIXES", "CanBus", "CanOptions", "LockstepPeer"]

CAN_ERR_BUSOFF = 0x40  # SocketCAN error class in an error frame's id
TELEM_NAMES = tuple(f"TELEM_{k}_{g}" for k in ("POS", "VEL", "EFF") for g in range(P.GROUPS))
FOLLOW_MARGIN_S = 0.05  # a setpoint set in flight as the host stopped, and the heartbeat's way to the host
RECEIVE_STAMP_MAX_S = 5.0  # an older (or future) receive stamp is none: an interface that stamps nothing


def _received_at(msg: can.Message) -> float:
    """When a frame reached this host (wall clock, s): its receive stamp (the kernel's for socketcan and
    udp_multicast, the send's on python-can's virtual bus), so that a notifier thread late to its queue does
    not date a frame at its handling; now, for an interface whose stamp is no time of arrival."""
    now = time.time()
    stamp = float(msg.timestamp)
    return stamp if 0.0 <= now - stamp <= RECEIVE_STAMP_MAX_S else now



class LockstepPeer(Protocol):
    """The robot side running in this process and stepped by the bus, on its own python-can bus on the
    same channel (`dyretkit.can.emulator.FirmwareEmulator`). Handing it in, rather than the bus building
    it, keeps the host's backend free of the emulator and of MuJoCo; the bus owns it once handed in and
    closes it with itself."""

    robot: SimRobot | None  # the simulated robot behind it: its model for a recorder; the bus reads no state

    def announce(self) -> None:
        """Say what a booting firmware says (telemetry and a heartbeat), before the first setpoint."""

    def service(self) -> bool:
        """Handle the frames the host sent; if they completed a setpoint set, run one control period."""
        ...

    def close(self) -> None:
        """Release its bus."""


class CanBus(Bus):
    """The runtime's CAN backend on python-can: setpoint frames out, telemetry reassembled into joint states,
    host heartbeat and fail-safe, bus load checked against the DBC before opening (docs/can-protocol.md)."""

    name = "can"

    def __init__(self, options: CanOptions | None = None, *, peer: LockstepPeer | None = None,
                 codec: Codec | None = None):
        self.options = options if options is not None else CanOptions()
        self.peer = peer
        self.lockstep = peer is not None
        self.period_ns = self.options.period_ns
        self.stale_after_ns = 2 * self.period_ns
        self.bus_load: float | None = None
        self._codec = codec
        self.transport = CanTransport(self.options)
        self._lock = threading.Lock()  # state shared with the notifier thread
        self._cond = threading.Condition(self._lock)
        self._reset_state()

    @property
    def codec(self) -> Codec:
        """The codec is built from the DBC at `open()`, not in the constructor, so that constructing a bus
        touches no file; before that this raises instead of handing out a codec for a database nobody
        checked."""
        if self._codec is None:
            raise RuntimeError("CanBus is not open: it loads its codec from the DBC on open()")
        return self._codec

    def _reset_state(self) -> None:
        self.counters: dict[str, int] = {}
        self.failsafe = HostFailsafe(self._limits(), 0)
        self.fw_state: P.FwState | None = None
        # the firmware reported ACTIVE since the host's last arm: a DISARMED after that, the host still
        # armed, is the firmware leaving on its own (a reset quicker than the telemetry timeout)
        self._fw_active_since_arm = False
        self._host_armed = False
        self._host_estopped = False  # the host's last word to the firmware was an e-stop (held until an arm)
        # the firmware said it holds (any state but ACTIVE) since the host last stopped it: an ACTIVE after
        # that, the host not armed, is an ARM frame the host never sent (another node, a replayed log)
        self._fw_held_since_stop = False
        # when (wall clock, s) the host last stopped the firmware, or opened: an ACTIVE heartbeat received
        # later than the firmware's watchdog after it is a firmware someone else feeds (`_follow_grace_s`)
        self._stopped_wall = time.time()
        self._armed_at: int | None = None  # when the host last armed; cleared once the firmware said ACTIVE
        self.fw_counters: dict[str, int] = {}
        self.telemetry = P.SequenceAssembler(len(TELEM_NAMES), self._count_telemetry, "stale_telemetry",
                                             "incomplete_telemetry")
        self._latest: JointState | None = None
        self.imu_parts = P.SequenceAssembler(len(P.IMU_FRAMES), self._count, "stale_imu", "incomplete_imu")
        self._imu: ImuSample | None = None
        self._temperature = np.full(P.NSERVOS, np.nan)
        self._fault_bits = np.zeros(P.NSERVOS, dtype=np.int64)
        self._last_fw_hb: int | None = None
        self._sp_seq = 0
        self._sp_sent_armed = False  # a setpoint set went out since the host's last arm
        self._hb_seq = 0
        self._arm_seq = 0
        self._ticks = 0
        self._last_sent_t: int | None = None
        self._expect_tm = False
        self._tm_before: int | None = None
        self._opened = False

    def _limits(self) -> FailsafeLimits:
        o = self.options
        return FailsafeLimits(int(o.telemetry_timeout_s * 1e9), int(o.heartbeat_timeout_s * 1e9),
                              watch_telemetry=not self.lockstep,
                              where=f"{o.interface} channel {o.channel}")

    @property
    def faults(self) -> list[str]:
        """The host's latched fault reasons (the fail-safe's)."""
        return self.failsafe.faults

    # -- time -----------------------------------------------------------------------------------
    def _now(self) -> int:
        """Wall clock on a real bus; in lockstep the simulated time (ticks x control period)."""
        return self._ticks * self.period_ns if self.lockstep else now_ns()

    # -- open / close ---------------------------------------------------------------------------
    def open(self) -> None:
        if self._opened:
            return
        self._reset_state()
        o = self.options
        try:
            if self._codec is None:
                self._codec = Codec(load_database(o.dbc_path))
            self.bus_load = check_budget(self._codec.db, 1.0 / o.control_period_s, o.bitrate, o.fd,
                                         o.data_bitrate, o.bus_load_limit)
            self.transport.open()
        except BaseException:
            if self.peer is not None:  # the bus owns its peer: a failed open releases it too
                self.peer.close()
            raise
        self.failsafe = HostFailsafe(self._limits(), self._now())
        self._stopped_wall = time.time()
        if not self.lockstep:
            self.transport.listen(self.on_frame, lambda exc: self._fault(f"bus error: {exc}"))
        self._opened = True
        if self.peer is not None:
            self.peer.announce()
            self._wait_telemetry(None)

    def close(self) -> None:
        if not self._opened:
            return
        self._opened = False
        self.transport.close()
        if self.peer is not None:
            self.peer.close()

    # -- frames out -----------------------------------------------------------------------------
    def _tx(self, msg: can.Message) -> bool:
        if not self.transport.send(msg):
            self._count("tx_errors")
            return False
        self._count("frames_sent")
        return True

    def _count(self, key: str, n: int = 1) -> None:
        self.counters[key] = self.counters.get(key, 0) + n

    def _count_telemetry(self, key: str) -> None:
        self._count(key)
        if key == "stale_telemetry":  # a time-out's reason says so (the firmware is overtaken, not silent)
            self.failsafe.stale_telemetry()

    def _service_peer(self) -> None:
        if self.peer is not None:
            self.peer.service()

    def cycle(self, command: JointCommand | None) -> Feedback:
        """One tick: housekeeping once (frames waiting, timeouts, heartbeat, a pending safe stop), the
        setpoints out, in lockstep the peer's answer awaited, then the state as it now stands."""
        self._require_open()
        self._housekeeping()
        if command is not None:
            self._send_setpoints(command)
            self._service_peer()
        self._await_telemetry()
        with self._lock:
            return Feedback(self._latest, None, self._health_locked(), self._imu)

    def send(self, command: JointCommand) -> None:
        self._require_open()
        self._housekeeping()
        self._send_setpoints(command)
        self._housekeeping()
        self._service_peer()

    def _send_setpoints(self, command: JointCommand) -> None:
        if self.faults:
            self._count("setpoints_blocked")
            return
        if not self._host_armed and not self.lockstep:
            # the runtime holds its last setpoint while disarmed or e-stopped; on the wire that pose would be
            # followed by a firmware someone else armed (decision 0036). In lockstep the peer's physics steps
            # on each set, and no other node shares the bus
            self._count("setpoints_unarmed")
            return
        if not self.lockstep and now_ns() - command.t_ns > self.stale_after_ns:
            self._count("stale_dropped")  # a stalled loop's old setpoint: never burst it out late
            return
        if self._last_sent_t is not None and command.t_ns <= self._last_sent_t:
            self._count("stale_dropped")
            return
        try:
            frames = self.codec.setpoint_frames(command.position, self._sp_seq, self.options.fd)
        except EncodeRejected as exc:
            self._fault(f"setpoint cannot be encoded ({exc})")
            self._housekeeping()  # the safe stop goes out now
            return
        with self._lock:  # sent from its first frame on: the firmware's heartbeat may name it before `_tx` returns
            self._sp_seq = (self._sp_seq + 1) & 0xFF
            self._sp_sent_armed = self._host_armed
        ok = all([self._tx(f) for f in frames])
        with self._lock:
            self.failsafe.transmitted(ok, self.transport.last_error)
        self._last_sent_t = command.t_ns
        self._count("setpoint_sets_sent")
        if self.lockstep:
            self._ticks += 1
            with self._lock:
                self._tm_before = self.telemetry.last
            self._expect_tm = True

    def _send_heartbeat(self) -> None:
        state = P.HostState.FAULT if self.faults else (P.HostState.RUNNING if self.counters.get(
            "setpoint_sets_sent") else P.HostState.IDLE)
        self._tx(self.codec.encode("HOST_HEARTBEAT", {"hb_seq": self._hb_seq, "host_state": int(state),
                                                       "protocol_version": P.PROTOCOL_VERSION}))
        self._hb_seq = (self._hb_seq + 1) & 0xFF

    def _send_arm(self, request: int) -> None:
        self._tx(self.codec.encode("ARM", {"arm_request": request, "arm_key": P.ARM_KEY,
                                           "arm_seq": self._arm_seq,
                                           "watchdog_timeout_ms": self.options.watchdog_ms}))
        self._arm_seq = (self._arm_seq + 1) & 0xFF

    def estop(self) -> None:
        self._require_open()
        with self._lock:
            self._stopped(estop=True)
        self._send_estop()
        self._service_peer()

    def _send_estop(self) -> None:
        self._tx(self.codec.encode("ESTOP", {"estop_source": int(P.EstopSource.HOST), "estop_reason": 0}))

    def _stopped(self, estop: bool) -> None:
        """The host told the firmware to hold (with the lock held): from now on it must not follow."""
        self._host_armed = False
        self._host_estopped = self._host_estopped or estop
        self._fw_held_since_stop = False
        self._stopped_wall = time.time()

    def arm(self) -> None:
        self._require_open()
        self._housekeeping()
        with self._lock:
            # a host fault clears only if what caused it is gone: fresh telemetry, heartbeats, a live bus
            if not self.failsafe.clear_if_recovered(self._now(), self.transport.bus_off):
                raise ArmRefused(f"the CAN host's faults have not cleared: {'; '.join(self.faults)}")
        with self._lock:
            self._host_armed, self._fw_active_since_arm, self._armed_at = True, False, self._now()
            self._host_estopped, self._sp_sent_armed = False, False
        self._send_arm(1)
        self._service_peer()

    def disarm(self) -> None:
        self._require_open()
        with self._lock:
            self._stopped(estop=False)
        self._send_arm(0)
        self._service_peer()

    # -- frames in ------------------------------------------------------------------------------
    def on_frame(self, msg: can.Message) -> None:
        """Notifier thread (or the caller's, in lockstep): validate, count, and fold into the state."""
        self.transport.log(msg)
        with self._lock:
            self._count("frames_received")
            d, reason = self.codec.classify(msg, fd_bus=self.options.fd)
            now = self._now()
            if d is None:
                self._count(reason)
                if reason == ERROR_FRAME:
                    self.failsafe.error_frame(now, bool(msg.arbitration_id & CAN_ERR_BUSOFF))
                return
            if d.name == "FW_HEARTBEAT":
                self._on_heartbeat(d.values, now, _received_at(msg))
            elif d.name in TELEM_NAMES:
                self._on_telemetry(d.name, d.values, now)
            elif d.name in P.IMU_FRAMES:
                self._on_imu(d.name, d.values, now)
            elif d.name.startswith("TELEM_STATUS_"):
                for key, v in d.values.items():
                    s = int(key[1:3])
                    if key.endswith("_temperature"):
                        self._temperature[s] = v
                    else:
                        self._fault_bits[s] = int(v)
            elif d.name == "ESTOP":
                self._host_estopped = True  # another node's e-stop (or this host's, echoed): kept one
                self.failsafe.fault("e-stop on the bus")
            else:
                self._count("foreign_frames")

    def _follow_grace_s(self) -> float:
        """How long after the host's stop (or its open) the firmware may still say ACTIVE: a stop frame it
        never got still ends in its watchdog's hold, since the host sends no setpoints unarmed; the heartbeat
        sent just before the hold (10 Hz), and a set that was in flight, come on top. The longest watchdog
        any arm can set, not this host's: a firmware a crashed host armed with another is still holding."""
        return P.FIRMWARE_WATCHDOG_MAX_MS / 1e3 + P.HEARTBEAT_PERIOD_S + FOLLOW_MARGIN_S

    def _on_heartbeat(self, v: dict[str, float], now: int, received: float) -> None:
        seq = int(v["hb_seq"])
        if self._last_fw_hb is not None and seq != (self._last_fw_hb + 1) & 0xFF:
            self._count("heartbeat_gaps")
        self._last_fw_hb = seq
        self._count("heartbeats_received")
        self.failsafe.heartbeat(now, int(v["protocol_version"]))
        self.fw_state = P.FwState(int(v["fw_state"]))
        if not self._host_armed:
            how = "e-stopped" if self._host_estopped else "disarmed"
            late = received - self._stopped_wall
            if self.fw_state != P.FwState.ACTIVE:
                self._fw_held_since_stop = True
            elif self._fw_held_since_stop or (not self.lockstep and late > self._follow_grace_s()):
                # held since the host stopped it, and now following: an ARM the host never sent. Or never held
                # and still following past its watchdog: the host's stop lost on the wire, and another node
                # feeding the watchdog. The host's stop is said again at once (the e-stop latches on the bus
                # too), and it is a fault
                if self._fw_held_since_stop:
                    self._count("fw_armed_elsewhere")
                    self.failsafe.fault(f"the firmware armed while the host was {how} (an ARM frame from another "
                                        "node on the bus?); stopped it again", "fw_armed_elsewhere")
                else:
                    self._count("fw_follows_stopped")
                    self.failsafe.fault(f"the firmware still followed setpoints {1e3 * late:.0f} ms after the host "
                                        f"{how} it (the stop lost on the bus, and another node feeding its "
                                        "watchdog?); stopped it again", "fw_follows_stopped")
                self._fw_held_since_stop, self._stopped_wall = False, received
                if self._host_estopped:
                    self._send_estop()
                else:
                    self._send_arm(0)
        elif self.fw_state == P.FwState.ACTIVE:
            self._fw_active_since_arm, self._armed_at = True, None
            applied, sent = int(v["last_setpoint_seq"]), (self._sp_seq - 1) & 0xFF
            # only a set applied since the last heartbeat: a reset firmware says 0 until it applies one
            moved = applied != self.fw_counters.get("last_setpoint_seq", applied)
            if (self._sp_sent_armed and moved and not self.lockstep and applied != sent
                    and P.seq_newer(applied, sent)):
                # the firmware applied a set newer than any the host sent: another node sends setpoints, and the
                # host's own are stale to the firmware from then on (a silent takeover; decision 0036). ACTIVE
                # means it applied one within its watchdog, so it lags the host by a few sets, never 128
                self._count("foreign_setpoints")
                self.failsafe.fault(f"the firmware applied setpoint set {applied}, newer than the host's last "
                                    f"({sent}): another node is sending setpoints", "foreign_setpoints")
        elif self._fw_active_since_arm and self.fw_state == P.FwState.DISARMED:
            # a firmware that reset (a brown-out, its watchdog) comes back disarmed: the servos no longer
            # follow, and the host walked on with a healthy bus (only a reset slower than the telemetry
            # timeout was caught)
            self.failsafe.fault("the firmware disarmed while the host was armed (did it reset?)", "fw_disarmed")
        self.fw_counters = {k: int(v[k]) for k in ("watchdog_trips", "setpoints_clamped", "frames_rejected",
                                                   "last_setpoint_seq")}

    def _on_telemetry(self, name: str, values: dict[str, float], now: int) -> None:
        seq = int(values["tm_seq"])
        before = self.telemetry.last
        parts = self.telemetry.add(seq, name, values)
        if parts is None:
            return
        hw = {k: np.empty(P.NSERVOS) for k in ("position", "velocity", "effort")}
        for vals in parts.values():
            for key, v in vals.items():
                if key[0] == "s":
                    hw[key[4:]][int(key[1:3])] = v
        c = self.codec
        if before is not None and seq != (before + 1) & 0xFF:
            self._count("telemetry_gaps")
        self._latest = JointState(t_ns=now, position=c.to_canon(hw["position"]),
                                  velocity=c.to_canon(hw["velocity"]), effort=c.to_canon(hw["effort"]),
                                  temperature=c.to_canon(self._temperature.copy()),
                                  fault_bits=c.to_canon(self._fault_bits.copy()))
        self.failsafe.telemetry(now)
        self._count("telemetry_sets")
        self._cond.notify_all()

    def _on_imu(self, name: str, values: dict[str, float], now: int) -> None:
        """Fold one IMU frame in; a whole sample becomes the newest `Feedback.imu`, stamped with the host's
        time of its arrival as joint telemetry is. A sample the unit flagged as faulty, or whose quaternion
        is far from unit length (quantisation leaves it within 1e-3), is counted and not used."""
        parts = self.imu_parts.add(int(values["imu_seq"]), name, values)
        if parts is None:
            return
        q = np.array([parts["IMU_QUAT"][f"q{c}"] for c in "wxyz"])
        gyro = np.array([parts["IMU_GYRO"][f"gyro_{c}"] for c in "xyz"])
        accel = np.array([parts["IMU_ACCEL"][f"accel_{c}"] for c in "xyz"])
        status = int(parts["IMU_GYRO"]["imu_status"])
        n = float(np.linalg.norm(q))
        if status & P.IMU_STATUS_FAULT or abs(n - 1.0) > 0.01:
            self._count("imu_rejected")
            return
        if status & P.IMU_STATUS_RANGE:
            self._count("imu_saturated")
        self._imu = ImuSample(t_ns=now, orientation=q / n, angular_velocity=gyro, linear_acceleration=accel)
        self._count("imu_samples")

    def _arrived(self, after_seq: int | None) -> bool:
        last = self.telemetry.last
        return last is not None and (after_seq is None or P.seq_newer(last, after_seq))

    def _pump(self, timeout: float = 0.0) -> None:
        """Lockstep only (no Notifier thread): read the frames waiting, on the caller's thread."""
        if self.transport.threaded:
            return
        try:
            msg = self.transport.recv(timeout)
            while msg is not None:
                self.on_frame(msg)
                msg = self.transport.recv(0.0)
        except can.CanError as exc:
            self._fault(f"bus error: {exc}")

    def _wait_telemetry(self, after_seq: int | None) -> bool:
        """Wait (bounded) for a telemetry set newer than `after_seq`."""
        deadline = time.monotonic() + self.options.lockstep_timeout_s
        if not self.transport.threaded:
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

    def _await_telemetry(self) -> None:
        """Lockstep: the peer's answer to the setpoints just sent, and the frames that came with it."""
        if self.lockstep and self._expect_tm:
            self._expect_tm = False
            if not self._wait_telemetry(self._tm_before):
                self._fault(f"telemetry timeout: no answer within {self.options.lockstep_timeout_s:g} s "
                            f"of a setpoint")

    def receive(self) -> JointState | None:
        self._require_open()
        self._await_telemetry()
        self._housekeeping()
        with self._lock:
            return self._latest

    @property
    def model(self) -> mujoco.MjModel | None:
        """The peer's MuJoCo model (for a recorder's geometry); None on a real bus."""
        robot = self.peer.robot if self.peer is not None else None
        return robot.model if robot is not None else None

    @property
    def imu(self) -> ImuSample | None:
        """The newest whole IMU sample off the wire (None before the first, and on firmware without one)."""
        with self._lock:
            return self._imu

    # -- faults ---------------------------------------------------------------------------------
    def _fault(self, reason: str) -> None:
        with self._lock:
            self.failsafe.fault(reason)

    def _housekeeping(self) -> None:
        """Frames waiting, the fail-safe's time-outs and bus state, a pending safe stop and the host
        heartbeat; on the caller's thread, once per `cycle`."""
        self._pump()
        now = self._now()
        with self._lock:
            self.failsafe.check(now, self.transport.bus_off)
            # an arm the firmware never took (the frame lost, the firmware refusing): it said ACTIVE within a
            # heartbeat timeout (it beats on every change of state), or the host walked a disarmed robot
            if self._host_armed and self._armed_at is not None and (
                    now - self._armed_at > self.options.heartbeat_timeout_s * 1e9):
                self._armed_at = None
                self.failsafe.fault(f"the firmware did not take the arm (still {self._fw_state_name()} "
                                    f"{self.options.heartbeat_timeout_s:g} s after it)", "fw_not_armed")
            stop = self.failsafe.take_safe_stop()
        if stop:
            with self._lock:
                self._stopped(estop=False)  # the firmware's disarm that follows is the host's own
                estopped = self._host_estopped
            if estopped:  # an e-stop stays one on the firmware too (a disarm would replace its latch)
                self._send_estop()
            else:
                self._send_arm(0)  # best effort: disarm the firmware into its hold
            self._count("safe_stops")
        if self.failsafe.heartbeat_due(now):
            self._send_heartbeat()

    def health(self) -> BusHealth:
        self._require_open()
        self._housekeeping()
        with self._lock:
            return self._health_locked()

    def _health_locked(self) -> BusHealth:
        faults = list(self.faults)
        # between the host's arm and the firmware's first ACTIVE, a held state is the one the arm ends (a
        # re-arm after an e-stop faulted on the firmware's last ESTOP heartbeat, 1 ms before its ACTIVE one:
        # decision 0036); a firmware that never says ACTIVE faults by `_armed_at`'s timeout instead
        taking_arm = self._host_armed and not self._fw_active_since_arm
        if not taking_arm and self.fw_state in (P.FwState.WATCHDOG_HOLD, P.FwState.ESTOP, P.FwState.FAULT):
            faults.append(f"firmware {self.fw_state.name.lower()}")
        counters = dict(self.counters)
        if self.failsafe.fault_count:
            counters["faults"] = self.failsafe.fault_count
        counters.update({f"fw_{k}": v for k, v in self.fw_counters.items()})
        return BusHealth(ok=not faults, faults=faults, counters=counters)

    def _fw_state_name(self) -> str:
        return "silent" if self.fw_state is None else self.fw_state.name.lower()

    def _require_open(self) -> None:
        if not self._opened:
            raise RuntimeError("CanBus is not open (use it as a context manager or call open())")
