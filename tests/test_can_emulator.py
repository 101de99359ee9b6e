"""The firmware emulator on python-can's virtual bus: watchdog, latching, re-arm, e-stop, its own limits."""

from __future__ import annotations

import time
import uuid

import can
import numpy as np
import pytest

from dyretkit.can import protocol as P
from dyretkit.can.codec import Codec
from dyretkit.can.emulator import FirmwareEmulator
from dyretkit.can.protocol import seq_newer
from dyretkit.robot import load_meta

MS = 1_000_000
META = load_meta()
REST = META.rest_pose


class Rig:
    """A host-side virtual bus, an emulator on the same channel, and a clock the test advances."""

    def __init__(self, period_s: float = 0.01):
        ch = f"t-{uuid.uuid4().hex}"
        self.host = can.Bus(interface="virtual", channel=ch)
        self.fw_bus = can.Bus(interface="virtual", channel=ch)
        self.t = 0
        self.codec = Codec()
        self.emu = FirmwareEmulator(self.fw_bus, None, control_period_s=period_s, codec=self.codec,
                                    clock=lambda: self.t, record=True)
        self.seq = 0

    def send(self, msgs) -> None:
        for m in msgs if isinstance(msgs, list) else [msgs]:
            self.host.send(m)
        self.emu.poll(0.0)

    def arm(self, request: int = 1, watchdog_ms: int = 100) -> None:
        self.send(self.codec.encode("ARM", {"arm_request": request, "arm_key": P.ARM_KEY, "arm_seq": 0,
                                            "watchdog_timeout_ms": watchdog_ms}))

    def setpoints(self, x) -> None:
        self.seq = (self.seq + 1) & 0xFF
        self.send(self.codec.setpoint_frames(x, self.seq))

    def host_frames(self) -> list:
        out = []
        while (m := self.host.recv(0.0)) is not None:
            out.append(m)
        return out

    def close(self) -> None:
        self.host.shutdown()
        self.fw_bus.shutdown()


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def _states(rig) -> list[P.FwState]:
    out = []
    for m in rig.host_frames():
        d = rig.codec.decode(m)
        if d is not None and d.name == "FW_HEARTBEAT":
            out.append(P.FwState(int(d.values["fw_state"])))
    return out


def test_watchdog_trips_within_its_timeout_and_stays_latched(rig):
    rig.arm(watchdog_ms=100)
    assert rig.emu.state == P.FwState.ACTIVE
    assert rig.emu.watchdog_ns == 100 * MS
    target = REST.copy()
    for k in range(1, 51):
        rig.t = k * 10 * MS
        target = REST + 0.01 * np.sin(k / 5)
        rig.setpoints(target)
        rig.emu.tick()
        assert rig.emu.state == P.FwState.ACTIVE
    last = rig.t
    rig.host_frames()
    tripped_at = None
    for k in range(51, 80):
        rig.t = k * 10 * MS
        rig.emu.tick()
        if rig.t - last < 100 * MS:
            assert rig.emu.state == P.FwState.ACTIVE, rig.t - last
        elif tripped_at is None:
            tripped_at = rig.t
        if tripped_at is not None:
            assert rig.emu.state == P.FwState.WATCHDOG_HOLD
    assert tripped_at is not None and tripped_at - last <= 100 * MS + rig.emu.period_ns
    assert rig.emu.trips == [(last, tripped_at)]
    assert P.FwState.WATCHDOG_HOLD in _states(rig)  # the host is told at once
    hold = rig.emu.command().copy()
    assert np.allclose(hold, rig.emu._pos)  # holds where it was when it tripped
    # setpoints coming back do not re-arm it: it stays latched and holds
    for k in range(80, 100):
        rig.t = k * 10 * MS
        rig.setpoints(REST + 0.05)
        rig.emu.tick()
        assert rig.emu.state == P.FwState.WATCHDOG_HOLD
        assert np.array_equal(rig.emu.command(), hold)
    assert rig.emu.counters["setpoints_ignored"] == 20
    # telemetry says so: every servo reports the hold bit
    rig.t += 10 * MS
    rig.host_frames()
    rig.emu._tick = 0
    rig.emu.tick()
    status = [rig.codec.decode(m) for m in rig.host_frames()]
    faults = [v for d in status if d and d.name.startswith("TELEM_STATUS") for k, v in d.values.items()
              if k.endswith("_faults")]
    assert len(faults) == 12 and all(int(f) & P.FAULT_HOLD for f in faults)
    # only an explicit ARM frame re-arms
    rig.arm()
    assert rig.emu.state == P.FwState.ACTIVE


def test_watchdog_timeout_is_capped_by_the_firmware(rig):
    rig.arm(watchdog_ms=500)
    assert rig.emu.watchdog_ns == P.FIRMWARE_WATCHDOG_MAX_MS * MS


def test_estop_with_any_payload_latches(rig):
    rig.arm()
    rig.send(can.Message(arbitration_id=P.ID_ESTOP, data=b"\xff\xff\xff", is_extended_id=False))
    assert rig.emu.state == P.FwState.ESTOP
    rig.setpoints(REST)
    rig.emu.tick()
    assert rig.emu.state == P.FwState.ESTOP
    rig.arm()
    assert rig.emu.state == P.FwState.ACTIVE


def test_disarmed_firmware_ignores_setpoints(rig):
    rig.setpoints(REST + 0.1)
    rig.emu.tick()
    assert rig.emu.state == P.FwState.DISARMED
    assert np.allclose(rig.emu.command(), REST)


def test_firmware_applies_its_own_rate_limit(rig):
    rig.arm()
    jump = REST.copy()
    jump[1] += 0.5  # 0.5 rad in one 10 ms tick = 50 rad/s, far beyond the 4.7 rad/s servo
    rig.t = 10 * MS
    rig.setpoints(jump)
    step = META.velocity_limit[1] * 0.01
    assert rig.emu.target[1] == pytest.approx(REST[1] + step)
    assert np.allclose(np.delete(rig.emu.target, 1), np.delete(REST, 1))
    assert rig.emu.counters["setpoints_clamped"] == 1
    assert rig.emu.received[-1][1] == pytest.approx(jump[1], abs=1e-4)  # it saw the request, and refused it


def test_a_set_is_applied_only_when_complete_and_stale_sets_are_dropped(rig):
    rig.arm()
    frames = rig.codec.setpoint_frames(REST + 0.001, 5)
    rig.send(frames[:2])
    assert rig.emu.counters.get("setpoint_sets", 0) == 0
    rig.send(frames[2])
    assert rig.emu.counters["setpoint_sets"] == 1 and rig.emu.last_sp_seq == 5
    rig.send(rig.codec.setpoint_frames(REST, 4))  # older than 5: stale
    rig.send(rig.codec.setpoint_frames(REST, 5))  # a repeat: stale
    assert rig.emu.counters["stale_setpoints"] == 6
    assert rig.emu.counters["setpoint_sets"] == 1
    assert seq_newer(2, 250) and not seq_newer(250, 2) and not seq_newer(7, 7)


def test_malformed_and_unknown_frames_are_counted_not_acted_on(rig):
    rig.arm()
    before = rig.emu.target.copy()
    bad = [
        can.Message(arbitration_id=0x100, data=b"\x00" * 7, is_extended_id=False),  # short
        can.Message(arbitration_id=0x100, data=b"\xff\x1f" + b"\x00" * 6, is_extended_id=False),  # 1.638 rad
        can.Message(arbitration_id=0x7FF, data=b"\x01", is_extended_id=False),  # unknown
        can.Message(arbitration_id=0x010, data=b"\x01\x00\x00\x64\x00", is_extended_id=False),  # arm, bad key
    ]
    rig.arm(request=0)
    rig.send(bad)
    assert rig.emu.state == P.FwState.DISARMED
    assert np.array_equal(rig.emu.target, before)
    assert rig.emu.counters["frames_rejected"] == 4
    assert rig.emu.counters["unknown_frames"] == 1 and rig.emu.counters["malformed_frames"] == 3


@pytest.mark.realtime
def test_real_time_emulator_trips_never_early_and_latches():
    ch = f"t-{uuid.uuid4().hex}"
    host = can.Bus(interface="virtual", channel=ch)
    emu = FirmwareEmulator(can.Bus(interface="virtual", channel=ch), None, control_period_s=0.01)
    codec = emu.codec
    emu.start()
    try:
        host.send(codec.encode("ARM", {"arm_request": 1, "arm_key": P.ARM_KEY, "arm_seq": 0,
                                       "watchdog_timeout_ms": 50}))
        for k in range(1, 20):
            for f in codec.setpoint_frames(REST, k):
                host.send(f)
            time.sleep(0.01)
        deadline = time.monotonic() + 5.0
        while emu.state != P.FwState.WATCHDOG_HOLD and time.monotonic() < deadline:
            time.sleep(0.01)
        assert emu.state == P.FwState.WATCHDOG_HOLD
        last, trip = emu.trips[0]
        assert trip - last >= 50 * MS
        for k in range(20, 30):
            for f in codec.setpoint_frames(REST, k):
                host.send(f)
            time.sleep(0.01)
        assert emu.state == P.FwState.WATCHDOG_HOLD
    finally:
        emu.stop()
        emu.bus.shutdown()
        host.shutdown()


def _stalled_emulator(stamps_s: list[float]):
    """A real-time emulator (its own thread, `run`) armed and then not scheduled: its first tick after the
    arm blocks, as a process a loaded host deschedules, while setpoint sets arrive at `stamps_s` (seconds
    after the ARM's arrival, each frame stamped with it: the virtual bus keeps a sender's stamps as the
    kernel's receive stamps are kept for udp_multicast). Released once the last has arrived; the emulator and
    the arrival of the last set, on its clock (ns)."""
    import threading

    ch = f"t-{uuid.uuid4().hex}"
    host = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    emu = FirmwareEmulator(can.Bus(interface="virtual", channel=ch), None, control_period_s=0.01)
    blocked, release = threading.Event(), threading.Event()
    real_tick = emu.tick

    def tick() -> None:
        real_tick()
        if emu.state == P.FwState.ACTIVE and not blocked.is_set():
            blocked.set()
            release.wait(30)

    emu.tick = tick  # type: ignore[method-assign]
    emu.start()
    try:
        t_arm = time.time()
        arm = emu.codec.encode("ARM", {"arm_request": 1, "arm_key": P.ARM_KEY, "arm_seq": 0, "watchdog_timeout_ms": 100})
        arm.timestamp = t_arm
        host.send(arm)
        assert blocked.wait(30), "the emulator never took the arm"
        while time.time() < t_arm + stamps_s[-1]:  # the sets are sent once they have all "arrived"
            time.sleep(0.01)
        for k, s in enumerate(stamps_s, start=1):
            for f in emu.codec.setpoint_frames(REST, k):
                f.timestamp = t_arm + s
                host.send(f)
        last_ns = emu._clock() - int((time.time() - (t_arm + stamps_s[-1])) * 1e9)
        release.set()
        deadline = time.monotonic() + 30
        while emu.counters.get("setpoint_sets", 0) < len(stamps_s) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert emu.counters.get("setpoint_sets", 0) == len(stamps_s)
        return emu, last_ns
    finally:
        release.set()
        emu.stop()
        emu.bus.shutdown()
        host.shutdown()


def test_an_emulator_not_scheduled_judges_the_setpoints_by_their_arrival():
    """Decision 0035: the watchdog was judged when the emulator's thread got round to the frames. Stalled
    90 ms by a loaded host (its process descheduled), it ticked before reading the setpoints that had come
    meanwhile and latched `watchdog_hold`, though the host had sent every one on time: `dyret bench runtime
    --can` ended in a fault the robot's firmware, receiving in hardware, would never have had. A set every
    10 ms through a 300 ms stall (three watchdog timeouts): no trip before the last set."""
    emu, last_ns = _stalled_emulator([0.01 * k for k in range(1, 31)])
    assert [trip for trip in emu.trips if trip[0] < last_ns - MS] == [], (emu.trips, last_ns)


def test_a_host_gap_that_arrived_while_the_emulator_was_not_scheduled_still_trips():
    """The other side: sets whose arrivals leave a 160 ms gap (the host late) trip the watchdog at the
    arrival of the first set after the gap, as a firmware ticking through it would have, however late the
    emulator read them."""
    emu, _ = _stalled_emulator([0.01 * k for k in range(1, 11)] + [0.01 * k for k in range(26, 31)])
    assert emu.state == P.FwState.WATCHDOG_HOLD and len(emu.trips) == 1
    last, trip = emu.trips[0]
    assert 155 * MS <= trip - last <= 165 * MS, (trip - last) / MS
    assert emu.counters["setpoints_ignored"] == 5  # the first set after the gap found it tripped, as the rest
