"""The DyRET CAN protocol as data: frame ids, layouts, scaling, rates and the firmware's states.

Everything the DBC says is written here once (`dyretkit.can.dbcgen` renders it as `firmware_iface/dyret.dbc`);
the host and the emulator read the DBC back through cantools, so the two sides cannot drift apart. The
servo-id map is not duplicated here: it comes from the model metadata (`load_meta().servo_ids`).
See docs/can-protocol.md for why each number is what it is.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

PROTOCOL_VERSION = 1
NSERVOS = 12
PER_FRAME = 4  # joints per classic 8-byte frame (4 x 14 bit + an 8-bit sequence counter)
GROUPS = NSERVOS // PER_FRAME

ARM_KEY = 0xA5  # an arm frame must carry this key: a stray byte pattern cannot arm the robot
HEARTBEAT_PERIOD_S = 0.1
STATUS_PERIOD_S = 0.1
DEFAULT_CONTROL_HZ = 100.0
DEFAULT_WATCHDOG_MS = 100
WATCHDOG_MS_RANGE = (20, 500)  # what the DBC can carry; the firmware caps it lower (emulator: 250 ms)
FIRMWARE_WATCHDOG_MAX_MS = 250
SEQ_MODULUS = 256  # setpoint and telemetry frames carry an 8-bit sequence counter


def seq_newer(seq: int, last: int | None) -> bool:
    """8-bit wrap-around order, the rule both ends apply to sequence counters: seq is newer than last if
    it is 1..127 ahead (a frame 128 or more behind is stale, not the next lap)."""
    return last is None or 0 < ((seq - last) % SEQ_MODULUS) < SEQ_MODULUS // 2


PENDING_SAMPLES = 4  # partly arrived samples a receiver keeps; an older one lost a frame and is dropped


class SequenceAssembler:
    """One sample (a setpoint set, a telemetry set) travels as several frames that carry the same 8-bit
    sequence number. A receiver may act on it only once every part of one number is in, never on a mix of
    two samples, and never on one older than what it already acted on. Both ends assemble this way (the
    host its telemetry, the firmware its setpoints), so the rule is written once, here.

    `count(name)` is told of every part turned away as stale (`stale`) and every sample dropped because
    newer ones overtook it before it completed (`incomplete`), under the names the owner logs them by."""

    def __init__(self, parts: int, count: Callable[[str], None], stale: str, incomplete: str,
                 keep: int = PENDING_SAMPLES):
        if parts < 1 or keep < 1:
            raise ValueError("a sample has at least one part, and at least one sample is kept")
        self.parts = parts
        self.keep = keep
        self._count = count
        self._stale, self._incomplete = stale, incomplete
        self.last: int | None = None  # sequence number of the newest complete sample
        self._pending: dict[int, dict[Hashable, Any]] = {}

    def reset(self) -> None:
        """Forget everything: the next sample of any number is new (after a reconnect)."""
        self.last = None
        self._pending.clear()

    def drop_pending(self) -> None:
        """Forget the partly arrived samples, not the last complete one (a receiver entering a hold)."""
        self._pending.clear()

    def add(self, seq: int, part: Hashable, value: Any) -> dict[Hashable, Any] | None:
        """File one frame's `value` as `part` of sample `seq`; the sample's parts once this completes it."""
        if not seq_newer(seq, self.last):
            self._count(self._stale)
            return None
        parts = self._pending.setdefault(seq, {})
        parts[part] = value
        if len(parts) >= self.parts:
            self.complete(seq)
            return parts
        if len(self._pending) > self.keep:
            # newest first, by how far each is ahead of (or behind) the frame that just came
            by_age = sorted(self._pending, key=lambda q: (q - seq + SEQ_MODULUS // 2) % SEQ_MODULUS,
                            reverse=True)
            for old in by_age[self.keep:]:
                del self._pending[old]
                self._count(self._incomplete)
        return None

    def whole(self, seq: int) -> bool:
        """A sample that came in one frame (CAN-FD setpoints): True, and done, if newer than the last."""
        if not seq_newer(seq, self.last):
            self._count(self._stale)
            return False
        self.complete(seq)
        return True

    def complete(self, seq: int) -> None:
        """`seq` is acted on: a partial sample not newer than it can never be used, so it goes (its number
        comes round again 256 samples on, and must not pick up this lap's parts)."""
        self.last = seq
        for q in [q for q in self._pending if not seq_newer(q, seq)]:
            del self._pending[q]
            if q != seq:
                self._count(self._incomplete)


class FwState(IntEnum):
    """The firmware's state, as its heartbeat reports it. HOLD and ESTOP latch until an explicit ARM frame."""

    DISARMED = 0
    ACTIVE = 1
    WATCHDOG_HOLD = 2
    ESTOP = 3
    FAULT = 4


class HostState(IntEnum):
    """What the host's heartbeat says it is doing, so the firmware (and a bus log) can tell a host that is
    idle from one that is sending setpoints or has faulted."""

    IDLE = 0
    RUNNING = 1
    FAULT = 2


class EstopSource(IntEnum):
    """Who stopped the robot, carried in the e-stop frame so that the log says why it stopped."""

    HOST = 0
    FIRMWARE = 1
    OPERATOR = 2


# Per-servo fault bits in TELEM_STATUS (the servo's own alarms plus what the firmware adds).
FAULT_OVERHEAT = 1 << 0
FAULT_OVERLOAD = 1 << 1
FAULT_RANGE = 1 << 2  # a reported value was saturated to the DBC range
FAULT_HOLD = 1 << 3  # the servo is holding (disarmed, watchdog, e-stop), not following setpoints


@dataclass(frozen=True)
class Sig:
    """One signal of a frame as the DBC will say it (bit position, scaling, range), written once here."""

    name: str
    start: int
    length: int
    signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    unit: str = ""
    comment: str = ""
    choices: dict[int, str] | None = None


@dataclass(frozen=True)
class Frame:
    """One frame of the protocol: id, layout, sender and rate, from which the DBC, the C codec and the
    bus-load table are generated."""

    frame_id: int
    name: str
    length: int
    sender: str  # HOST, FIRMWARE or "HOST,FIRMWARE"
    rate: str  # "control" (every control tick), "fixed" (period_ms), "event"
    period_ms: int
    signals: tuple[Sig, ...]
    fd: bool = False
    comment: str = ""

    @property
    def receivers(self) -> str:
        """The other end (the DBC lists receivers explicitly)."""
        if "," in self.sender:
            return self.sender
        return "FIRMWARE" if self.sender == "HOST" else "HOST"


# Scaling. Positions: 0.2 mrad per bit (the servo resolves 1.53 mrad), 14 bits signed covers +-1.638 rad,
# the DBC range is the joint limits so a setpoint beyond them cannot be encoded nor accepted.
POS_SCALE = 0.0002
POS_LIMIT = 1.57
POS_TELEM_LIMIT = 1.638  # measured positions may overshoot the command limits a little
POS_FD_SCALE = 0.0001  # the FD frame has room for 16 bits a joint
VEL_SCALE, VEL_LIMIT = 0.002, 16.0
EFF_SCALE, EFF_LIMIT = 0.002, 12.0
TEMP_SCALE, TEMP_OFFSET = 0.5, -20.0

ID_ESTOP = 0x001
ID_ARM = 0x010
ID_HOST_HEARTBEAT = 0x0F0
ID_FW_HEARTBEAT = 0x0F1
ID_SETPOINT = 0x100  # + group
ID_SETPOINT_FD = 0x108
ID_TELEM_POS = 0x200  # + group
ID_TELEM_VEL = 0x210
ID_TELEM_EFF = 0x220
ID_TELEM_STATUS = 0x230
ID_IMU_QUAT = 0x240  # the IMU sample, three frames of one imu_seq (docs/can-protocol.md, "IMU")
ID_IMU_GYRO = 0x241
ID_IMU_ACCEL = 0x242

# The IMU relayed by the firmware: a quaternion component per 14 bits (1.2e-4, 0.007 deg; the unit's own
# roll/pitch error is 1 deg), gyro in 0.5 mrad/s over +-16.4 rad/s (the Xsens range is 450 deg/s = 7.9 rad/s;
# its white noise is 5 mrad/s a sample), specific force in 5 mm/s^2 over +-164 m/s^2 (its 16 g range; the
# white noise is 8 mm/s^2 a sample). The unit's rate, not the control rate: 100 Hz on DyRET.
QUAT_SCALE = 0.000125
GYRO_SCALE, GYRO_LIMIT = 0.0005, 16.0
ACCEL_SCALE, ACCEL_LIMIT = 0.005, 160.0
IMU_PERIOD_MS = 10
IMU_FRAMES = ("IMU_QUAT", "IMU_GYRO", "IMU_ACCEL")
IMU_STATUS_RANGE = 1 << 0  # a reading was saturated to the DBC range
IMU_STATUS_FAULT = 1 << 1  # the unit reported an error (or stopped answering the firmware)


def _sid(s: int) -> str:
    return f"s{s:02d}"


def _group_signals(group: int, kind: str, scale: float, limit: float, unit: str, seq: str,
                   joint_names: list[str]) -> tuple[Sig, ...]:
    sigs = []
    for k in range(PER_FRAME):
        s = group * PER_FRAME + k
        sigs.append(Sig(f"{_sid(s)}_{kind}", 14 * k, 14, True, scale, 0.0, -limit, limit, unit,
                        f"servo {s} ({joint_names[s]})"))
    sigs.append(Sig(seq, 56, 8, False, 1, 0, 0, 255, "", "sequence counter, +1 per tick, wraps"))
    return tuple(sigs)


def frames(joint_names: list[str]) -> list[Frame]:
    """Every frame of the protocol. `joint_names[s]` is the joint on hardware servo id s (from metadata)."""
    if len(joint_names) != NSERVOS:
        raise ValueError(f"expected {NSERVOS} servos, got {len(joint_names)}")
    fw_states = {s.value: s.name for s in FwState}
    out = [
        Frame(ID_ESTOP, "ESTOP", 2, "HOST,FIRMWARE", "event", 0, (
            Sig("estop_source", 0, 2, False, 1, 0, 0, 2, "", "who stopped",
                {s.value: s.name for s in EstopSource}),
            Sig("estop_reason", 8, 8, False, 1, 0, 0, 255, "", "free code for the log"),
        ), comment="Highest priority. Any frame on this id stops the firmware, whatever its payload."),
        Frame(ID_ARM, "ARM", 5, "HOST", "event", 0, (
            Sig("arm_request", 0, 1, False, 1, 0, 0, 1, "", "1 arm (re-arm), 0 disarm",
                {0: "DISARM", 1: "ARM"}),
            Sig("arm_key", 8, 8, False, 1, 0, ARM_KEY, ARM_KEY, "", "must be 0xA5"),
            Sig("arm_seq", 16, 8, False, 1, 0, 0, 255, "", "counts arm requests"),
            Sig("watchdog_timeout_ms", 24, 16, False, 1, 0, *WATCHDOG_MS_RANGE, "ms",
                "setpoint watchdog the host asks for; the firmware caps it"),
        ), comment="Arm, disarm, and the only way out of a latched watchdog hold or e-stop."),
        Frame(ID_HOST_HEARTBEAT, "HOST_HEARTBEAT", 2, "HOST", "fixed", int(HEARTBEAT_PERIOD_S * 1000), (
            Sig("hb_seq", 0, 8, False, 1, 0, 0, 255, "", "+1 per heartbeat, wraps"),
            Sig("host_state", 8, 3, False, 1, 0, 0, 2, "", "", {s.value: s.name for s in HostState}),
            Sig("protocol_version", 11, 5, False, 1, 0, 0, 31, "", ""),
        )),
        Frame(ID_FW_HEARTBEAT, "FW_HEARTBEAT", 8, "FIRMWARE", "fixed", int(HEARTBEAT_PERIOD_S * 1000), (
            Sig("hb_seq", 0, 8, False, 1, 0, 0, 255, "", "+1 per heartbeat, wraps"),
            Sig("fw_state", 8, 3, False, 1, 0, 0, max(fw_states), "", "", fw_states),
            Sig("protocol_version", 11, 5, False, 1, 0, 0, 31, "", ""),
            Sig("last_setpoint_seq", 16, 8, False, 1, 0, 0, 255, "", "sp_seq of the last set applied"),
            Sig("watchdog_trips", 24, 8, False, 1, 0, 0, 255, "", "saturating count"),
            Sig("setpoints_clamped", 32, 16, False, 1, 0, 0, 65535, "", "firmware-side clamps, saturating"),
            Sig("frames_rejected", 48, 16, False, 1, 0, 0, 65535, "", "malformed/unknown frames, saturating"),
        ), comment="Also sent at once on every state change."),
    ]
    for g in range(GROUPS):
        out.append(Frame(ID_SETPOINT + g, f"SETPOINT_{g}", 8, "HOST", "control", 10,
                         _group_signals(g, "position", POS_SCALE, POS_LIMIT, "rad", "sp_seq", joint_names),
                         comment=f"Position setpoints, servos {g * 4}..{g * 4 + 3}. Applied when all "
                                 f"{GROUPS} frames of one sp_seq have arrived."))
    fd_sigs = tuple(Sig(f"{_sid(s)}_position", 16 * s, 16, True, POS_FD_SCALE, 0.0, -POS_LIMIT, POS_LIMIT,
                        "rad", f"servo {s} ({joint_names[s]})") for s in range(NSERVOS))
    out.append(Frame(ID_SETPOINT_FD, "SETPOINT_FD", 32, "HOST", "control", 10,
                     (*fd_sigs, Sig("sp_seq", 192, 8, False, 1, 0, 0, 255, "", "sequence counter")),
                     fd=True, comment="CAN-FD variant: all 12 setpoints in one frame (FD buses only)."))
    for base, kind, scale, limit, unit, rate, period in (
        (ID_TELEM_POS, "position", POS_SCALE, POS_TELEM_LIMIT, "rad", "control", 10),
        (ID_TELEM_VEL, "velocity", VEL_SCALE, VEL_LIMIT, "rad/s", "control", 10),
        (ID_TELEM_EFF, "effort", EFF_SCALE, EFF_LIMIT, "N.m", "control", 10),
    ):
        short = {"position": "POS", "velocity": "VEL", "effort": "EFF"}[kind]
        for g in range(GROUPS):
            out.append(Frame(base + g, f"TELEM_{short}_{g}", 8, "FIRMWARE", rate, period,
                             _group_signals(g, kind, scale, limit, unit, "tm_seq", joint_names)))
    for g in range(GROUPS):
        sigs = []
        for k in range(PER_FRAME):
            s = g * PER_FRAME + k
            sigs.append(Sig(f"{_sid(s)}_temperature", 16 * k, 8, False, TEMP_SCALE, TEMP_OFFSET,
                            TEMP_OFFSET, TEMP_OFFSET + 255 * TEMP_SCALE, "degC", f"servo {s} ({joint_names[s]})"))
            sigs.append(Sig(f"{_sid(s)}_faults", 16 * k + 8, 8, False, 1, 0, 0, 255, "",
                            "bit0 overheat, bit1 overload, bit2 range, bit3 hold"))
        out.append(Frame(ID_TELEM_STATUS + g, f"TELEM_STATUS_{g}", 8, "FIRMWARE", "fixed",
                         int(STATUS_PERIOD_S * 1000), tuple(sigs)))
    seq = Sig("imu_seq", 56, 8, False, 1, 0, 0, 255, "", "sequence counter, +1 per IMU sample, wraps")
    out.append(Frame(ID_IMU_QUAT, "IMU_QUAT", 8, "FIRMWARE", "fixed", IMU_PERIOD_MS, (
        *(Sig(f"q{c}", 14 * k, 14, True, QUAT_SCALE, 0.0, -1.0, 1.0, "",
              f"orientation {c} (base_link in the IMU's ENU frame, the unit's own filter)")
          for k, c in enumerate("wxyz")), seq),
        comment="IMU sample part 1 of 3: orientation quaternion. Used when all three IMU frames of one "
                "imu_seq have arrived."))
    out.append(Frame(ID_IMU_GYRO, "IMU_GYRO", 8, "FIRMWARE", "fixed", IMU_PERIOD_MS, (
        *(Sig(f"gyro_{c}", 16 * k, 16, True, GYRO_SCALE, 0.0, -GYRO_LIMIT, GYRO_LIMIT, "rad/s",
              f"angular velocity about base_link {c}") for k, c in enumerate("xyz")),
        Sig("imu_status", 48, 8, False, 1, 0, 0, 3, "", "bit0 range (saturated), bit1 unit fault"), seq),
        comment="IMU sample part 2 of 3: angular velocity (gyro), base_link frame."))
    out.append(Frame(ID_IMU_ACCEL, "IMU_ACCEL", 8, "FIRMWARE", "fixed", IMU_PERIOD_MS, (
        *(Sig(f"accel_{c}", 16 * k, 16, True, ACCEL_SCALE, 0.0, -ACCEL_LIMIT, ACCEL_LIMIT, "m/s^2",
              f"specific force along base_link {c} (+9.81 on z at rest)") for k, c in enumerate("xyz")), seq),
        comment="IMU sample part 3 of 3: linear acceleration (specific force), base_link frame."))
    return out
