"""CanBus on python-can's virtual bus: host-side faults, safe stop, ignored garbage, stale setpoints,
the traffic log read back by python-can's own readers."""

from __future__ import annotations

import time
import uuid

import can
import numpy as np
import pytest

from dyretkit.bus.base import ArmRefused, JointCommand
from dyretkit.bus.can import CanBus
from dyretkit.bus.can_options import CanOptions
from dyretkit.bus.registry import can_bus, open_bus
from dyretkit.can import protocol as P
from dyretkit.can.codec import Codec
from dyretkit.can.emulator import FirmwareEmulator
from dyretkit.clock import now_ns
from dyretkit.robot import load_meta

pytestmark = pytest.mark.realtime  # wall-clock loops: one real-time test at a time (tests/conftest.py)
REST = load_meta().rest_pose


def _channel() -> str:
    return f"t-{uuid.uuid4().hex}"


def _wait(pred, timeout=5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


class Firmware:
    """A real-time emulator (its own thread) and a monitor bus that records what the host sends."""

    def __init__(self, channel: str):
        self.emu = FirmwareEmulator(can.Bus(interface="virtual", channel=channel), None, control_period_s=0.01)
        self.monitor = can.Bus(interface="virtual", channel=channel)
        self.emu.start()

    def arm_requests(self) -> list[int]:
        codec = self.emu.codec
        out = []
        while (m := self.monitor.recv(0.0)) is not None:
            d = codec.decode(m)
            if d is not None and d.name == "ARM":
                out.append(int(d.values["arm_request"]))
        return out

    def close(self) -> None:
        self.emu.stop()
        self.emu.bus.shutdown()
        self.monitor.shutdown()


@pytest.fixture
def firmware_and_host():
    ch = _channel()
    fw = Firmware(ch)
    bus = CanBus(CanOptions(interface="virtual", channel=ch, telemetry_timeout_s=0.3,
                            heartbeat_timeout_s=0.6))
    bus.open()
    yield fw, bus
    bus.close()
    fw.close()


def test_registry_builds_a_canbus():
    bus = open_bus("can", interface="virtual", channel=_channel(), emulate=False, log_path=None,
                   control_period_s=0.01)
    assert isinstance(bus, CanBus) and not bus.lockstep


def test_host_faults_and_stops_when_telemetry_stops(firmware_and_host):
    fw, bus = firmware_and_host
    assert _wait(lambda: bus.receive() is not None)
    assert bus.health().ok
    bus.arm()
    assert _wait(lambda: fw.emu.state == P.FwState.ACTIVE)
    for _ in range(5):
        bus.send(JointCommand(t_ns=now_ns(), position=REST))
        time.sleep(0.01)
    fw.arm_requests()
    fw.emu.stop()  # the firmware goes quiet
    assert _wait(lambda: not bus.health().ok)
    faults = bus.health().faults
    assert any("telemetry timeout" in f for f in faults), faults
    sent = bus.health().counters.get("setpoint_sets_sent", 0)
    bus.send(JointCommand(t_ns=now_ns(), position=REST))
    h = bus.health()
    assert h.counters["setpoint_sets_sent"] == sent and h.counters["setpoints_blocked"] >= 1
    assert 0 in fw.arm_requests()  # the safe stop: a disarm went out
    # the fault latches: arm() does not clear it while telemetry is still missing, and says so (it returned
    # quietly, and the runtime took the arm: decision 0032)
    with pytest.raises(ArmRefused, match="faults have not cleared: .*telemetry timeout"):
        bus.arm()
    assert not bus.health().ok and 1 not in fw.arm_requests()


def test_host_faults_when_the_firmware_resets_faster_than_the_telemetry_timeout(firmware_and_host):
    """Decision 0032: a firmware that reset (brown-out, its own watchdog) within the telemetry timeout came
    back DISARMED, its servos no longer following, while the host walked on with a healthy bus."""
    fw, bus = firmware_and_host
    assert _wait(lambda: bus.receive() is not None)
    bus.arm()
    assert _wait(lambda: bus.fw_state == P.FwState.ACTIVE)
    assert bus.health().ok
    fw.emu.stop()
    fw.emu.bus.shutdown()
    fw.emu = FirmwareEmulator(can.Bus(interface="virtual", channel=bus.options.channel), None,
                              control_period_s=0.01)  # the reset firmware: disarmed, announcing itself
    fw.emu.start()
    assert _wait(lambda: not bus.health().ok)
    assert bus.health().faults == ["the firmware disarmed while the host was armed (did it reset?)"]


def test_host_faults_when_the_firmware_never_takes_the_arm():
    """Decision 0032: an ARM frame lost on the wire (or a firmware refusing it) left the firmware DISARMED,
    its servos not following, while the host armed, ramped and walked on a healthy bus. Here the firmware's
    receive filter lets every frame through but ARM."""
    ch = _channel()
    ids = [m.frame_id for m in Codec().db.messages if m.name != "ARM"]
    emu = FirmwareEmulator(can.Bus(interface="virtual", channel=ch,
                                   can_filters=[{"can_id": i, "can_mask": 0x7FF} for i in ids]),
                           None, control_period_s=0.01)
    emu.start()
    bus = CanBus(CanOptions(interface="virtual", channel=ch, telemetry_timeout_s=0.3, heartbeat_timeout_s=0.3))
    try:
        bus.open()
        assert _wait(lambda: bus.receive() is not None)
        bus.arm()
        assert _wait(lambda: not bus.health().ok)
        assert emu.state == P.FwState.DISARMED
        assert bus.health().faults == ["the firmware did not take the arm (still disarmed 0.3 s after it)"]
    finally:
        bus.close()
        emu.stop()
        emu.bus.shutdown()


def test_a_disarm_the_host_asked_for_is_no_fault(firmware_and_host):
    fw, bus = firmware_and_host
    assert _wait(lambda: bus.receive() is not None)
    bus.arm()
    assert _wait(lambda: bus.fw_state == P.FwState.ACTIVE)
    bus.disarm()
    assert _wait(lambda: bus.fw_state == P.FwState.DISARMED)
    time.sleep(0.15)  # a heartbeat or two more
    assert bus.health().ok, bus.health().faults


def test_host_faults_when_heartbeats_stop_but_telemetry_flows():
    ch = _channel()
    fw = Firmware(ch)
    fw.emu._every = 10**9  # a firmware that never sends its heartbeat
    bus = can_bus(interface="virtual", channel=ch, telemetry_timeout_s=1.0, heartbeat_timeout_s=0.2)
    try:
        bus.open()
        assert _wait(lambda: not bus.health().ok)
        assert any("heartbeat lost" in f for f in bus.health().faults)
    finally:
        bus.close()
        fw.close()


def test_unknown_and_malformed_frames_are_counted_and_ignored(firmware_and_host):
    fw, bus = firmware_and_host
    assert _wait(lambda: bus.receive() is not None)
    good = bus.receive().position.copy()
    junk = can.Bus(interface="virtual", channel=bus.options.channel)
    try:
        junk.send(can.Message(arbitration_id=0x7AB, data=b"\x01\x02", is_extended_id=False))
        junk.send(can.Message(arbitration_id=0x200, data=b"\x00" * 3, is_extended_id=False))
        junk.send(can.Message(arbitration_id=0x1ABCDEF, data=b"\x00" * 8, is_extended_id=True))
        assert _wait(lambda: bus.health().counters.get("malformed_frames", 0) >= 1
                     and bus.health().counters.get("unknown_frames", 0) >= 2)
    finally:
        junk.shutdown()
    assert bus.health().ok
    assert np.allclose(bus.receive().position, good, atol=1e-3)


def test_bus_off_error_frame_faults_and_disarms(firmware_and_host):
    fw, bus = firmware_and_host
    assert _wait(lambda: bus.receive() is not None)
    fw.arm_requests()
    other = can.Bus(interface="virtual", channel=bus.options.channel)
    try:
        other.send(can.Message(arbitration_id=0x40, is_error_frame=True, dlc=8, data=bytes(8)))
        assert _wait(lambda: any("bus-off" in f for f in bus.health().faults))
    finally:
        other.shutdown()
    assert _wait(lambda: 0 in fw.arm_requests())


def test_an_interface_reporting_bus_off_faults_and_disarms(firmware_and_host, monkeypatch):
    """SocketCAN and most drivers report bus-off through `BusABC.state`, not as a frame. The virtual
    interface cannot go bus-off, so its state property is made to say ERROR, as a driver's would."""
    fw, bus = firmware_and_host
    assert _wait(lambda: bus.receive() is not None)
    bus.arm()
    fw.arm_requests()
    assert not bus.health().faults
    monkeypatch.setattr(type(bus.transport.bus), "state", property(lambda self: can.BusState.ERROR))
    bus.send(JointCommand(t_ns=now_ns(), position=REST))
    assert any(f == "bus-off" for f in bus.health().faults)
    assert _wait(lambda: 0 in fw.arm_requests())  # the safe stop: a disarm went out


def test_a_dead_interface_faults_after_three_ticks(firmware_and_host):
    fw, bus = firmware_and_host
    assert _wait(lambda: bus.receive() is not None)
    bus.arm()  # unarmed, nothing is sent (decision 0036)
    bus.transport.bus.shutdown()  # the interface goes away under us: every send raises CanOperationError
    for _ in range(3):
        bus.send(JointCommand(t_ns=now_ns(), position=REST))
    assert any("bus error" in f for f in bus.health().faults)


def test_stale_and_out_of_order_setpoints_are_dropped_not_burst(firmware_and_host):
    fw, bus = firmware_and_host
    assert _wait(lambda: bus.receive() is not None)
    bus.arm()
    t = now_ns()
    bus.send(JointCommand(t_ns=t, position=REST))
    bus.send(JointCommand(t_ns=t - 1, position=REST))  # older than the last one sent
    bus.send(JointCommand(t_ns=now_ns() - 50_000_000, position=REST))  # a stalled loop's 50 ms old tick
    c = bus.health().counters
    assert c["setpoint_sets_sent"] == 1 and c["stale_dropped"] == 2


def test_an_unencodable_setpoint_faults(firmware_and_host):
    fw, bus = firmware_and_host
    assert _wait(lambda: bus.receive() is not None)
    bus.arm()  # unarmed, nothing is sent (decision 0036)
    x = REST.copy()
    x[0] = np.nan
    bus.send(JointCommand(t_ns=now_ns(), position=x))
    assert any("cannot be encoded" in f for f in bus.health().faults)


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_traffic_log_reads_back_with_python_can(tmp_path, suffix):
    path = tmp_path / f"run{suffix}"
    codec = Codec()
    commands = [REST + 0.001 * k for k in range(1, 6)]
    # a channel name ending in a large number: BLF/ASC writers turn trailing digits into a channel number
    with can_bus(interface="virtual", channel=_channel() + "x4299971", emulate=True, log_path=path) as bus:
        bus.arm()
        for k, x in enumerate(commands):
            bus.send(JointCommand(t_ns=(k + 1) * 10_000_000, position=x))
            bus.receive()
    frames = list(can.LogReader(str(path)))
    sets: dict[int, dict[int, float]] = {}
    names = set()
    for m in frames:
        d = codec.decode(m)
        assert d is not None, m
        names.add(d.name)
        if d.name.startswith("SETPOINT_"):
            sets.setdefault(int(d.values["sp_seq"]), {}).update(
                {int(k[1:3]): v for k, v in d.values.items() if k.endswith("_position")})
    assert {"ARM", "HOST_HEARTBEAT", "FW_HEARTBEAT", "TELEM_POS_0", "SETPOINT_2"} <= names
    got = [codec.to_canon(np.array([sets[s][i] for i in range(12)])) for s in sorted(sets)]
    assert len(got) == len(commands)
    for g, x in zip(got, commands, strict=True):
        assert np.array_equal(g, codec.quantise_setpoints(x))
    if suffix == ".log":  # candump -L lines: (timestamp) channel ID#DATA
        first = path.read_text().splitlines()[0]
        assert first.startswith("(") and "#" in first


def test_fd_bus_sends_one_frame_per_tick_at_the_finer_resolution():
    codec = Codec()
    x = REST + 0.00013
    with can_bus(interface="virtual", channel=_channel(), emulate=True, fd=True) as bus:
        bus.arm()
        for k in range(1, 11):
            bus.send(JointCommand(t_ns=k * 10_000_000, position=x))
            assert bus.receive() is not None
        sent = bus.health().counters["frames_sent"]
        got = bus.peer.received[-1]
    assert np.array_equal(got, codec.quantise_setpoints(x, fd=True))
    assert not np.array_equal(got, codec.quantise_setpoints(x))  # 0.1 mrad, not the classic 0.2 mrad
    assert sent <= 10 + 3 + 1  # 10 setpoint frames, heartbeats, one arm


def test_estop_latches_on_the_firmware_until_an_explicit_arm():
    with can_bus(interface="virtual", channel=_channel(), emulate=True) as bus:
        bus.arm()
        bus.send(JointCommand(t_ns=10_000_000, position=REST))
        bus.receive()
        assert bus.peer.state == P.FwState.ACTIVE
        bus.estop()
        assert bus.peer.state == P.FwState.ESTOP
        for k in range(2, 15):  # setpoints keep coming: the firmware stays stopped and says so
            bus.send(JointCommand(t_ns=k * 10_000_000, position=REST + 0.05))
            bus.receive()
        assert bus.peer.state == P.FwState.ESTOP
        assert "firmware estop" in bus.health().faults
        bus.arm()
        assert bus.peer.state == P.FwState.ACTIVE
        bus.send(JointCommand(t_ns=20 * 10_000_000, position=REST))
        bus.receive()
        assert bus.health().ok


def test_a_burst_of_error_frames_faults_but_one_does_not(firmware_and_host):
    fw, bus = firmware_and_host
    assert _wait(lambda: bus.receive() is not None)
    other = can.Bus(interface="virtual", channel=bus.options.channel)
    try:
        other.send(can.Message(arbitration_id=0x04, is_error_frame=True, dlc=8, data=bytes(8)))  # ctrl error
        assert _wait(lambda: bus.health().counters.get("error_frames", 0) == 1)
        assert bus.health().ok
        for _ in range(9):
            other.send(can.Message(arbitration_id=0x04, is_error_frame=True, dlc=8, data=bytes(8)))
        assert _wait(lambda: any("error frames within 1 s" in f for f in bus.health().faults))
    finally:
        other.shutdown()


class RecordingPeer(FirmwareEmulator):
    """A peer of the test's choosing: the emulator's kinematic servo model (no MuJoCo), noting each call."""

    def __init__(self, channel: str):
        super().__init__(can.Bus(interface="virtual", channel=channel), None, control_period_s=0.01)
        self.calls: list[str] = []

    def announce(self) -> None:
        self.calls.append("announce")
        super().announce()

    def service(self) -> bool:
        self.calls.append("service")
        return super().service()

    def close(self) -> None:
        self.calls.append("close")
        super().close()


def test_a_handed_in_peer_is_stepped_once_per_cycle_and_closed_with_the_bus():
    ch = _channel()
    peer = RecordingPeer(ch)
    bus = CanBus(CanOptions(interface="virtual", channel=ch), peer=peer)
    assert bus.lockstep and bus.model is None
    target = REST.copy()
    target[1] += 0.2
    with bus:
        assert peer.calls == ["announce"]
        bus.arm()
        first = bus.cycle(None)  # a read: nothing sent, the peer not stepped
        assert peer.calls == ["announce", "service"] and first.joints is not None and first.body is None
        for k in range(1, 21):
            fb = bus.cycle(JointCommand(t_ns=k * 10_000_000, position=target))
            assert fb.joints is not None and fb.joints.t_ns == k * 10_000_000 and fb.health.ok
        assert peer.calls.count("service") == 1 + 20
        # the kinematic servos slewed at the velocity limit towards the target, one period per cycle
        step = load_meta().velocity_limit[1] * 0.01
        assert fb.joints.position[1] == pytest.approx(min(REST[1] + 20 * step, target[1]), abs=1e-3)
    assert peer.calls[-1] == "close"


@pytest.mark.parametrize("stop", ["estop", "disarm"])
def test_an_arm_from_another_node_never_moves_a_stopped_robot(firmware_and_host, stop):
    """Decision 0036: the runtime holds its last setpoint while e-stopped or disarmed, and the host put that
    pose on the wire at 100 Hz. An ARM frame from another node (a second host, a replayed candump log) armed
    the firmware, which then followed it: the servos drove to the pose the e-stop had stopped them short of,
    while the host said `estop`. Now nothing is sent unarmed, and the host stops the firmware again."""
    fw, bus = firmware_and_host
    codec = fw.emu.codec
    assert _wait(lambda: bus.receive() is not None)
    bus.arm()
    assert _wait(lambda: bus.fw_state == P.FwState.ACTIVE)
    getattr(bus, stop)()
    held_state = P.FwState.ESTOP if stop == "estop" else P.FwState.DISARMED
    assert _wait(lambda: bus.fw_state == held_state)
    held = fw.emu.command().copy()
    applied = fw.emu.counters.get("setpoint_sets", 0)
    away = np.clip(REST + 0.3, fw.emu.lower, fw.emu.upper)  # the runtime's hold: a pose the legs are not at
    bus.send(JointCommand(t_ns=now_ns(), position=away))
    fw.monitor.send(codec.encode("ARM", {"arm_request": 1, "arm_key": P.ARM_KEY, "arm_seq": 9,
                                         "watchdog_timeout_ms": 250}))  # the other node
    assert _wait(lambda: fw.emu.counters.get("arms", 0) == 2)  # the firmware took it

    def stopped_again() -> bool:
        bus.send(JointCommand(t_ns=now_ns(), position=away))
        return fw.emu.state == held_state and not bus.health().ok

    assert _wait(stopped_again), (fw.emu.state, bus.health().faults)
    assert fw.emu.counters.get("setpoint_sets", 0) == applied  # nothing sent unarmed
    np.testing.assert_array_equal(fw.emu.command(), held)
    how = "e-stopped" if stop == "estop" else "disarmed"
    assert f"the firmware armed while the host was {how}" in "; ".join(bus.health().faults)
    assert bus.health().counters["setpoints_unarmed"] >= 1


def test_a_rearm_is_not_faulted_by_the_estop_heartbeat_before_the_firmware_answers(firmware_and_host):
    """Decision 0036: between the host's ARM and the firmware's ACTIVE heartbeat the host still had the
    firmware's last state, ESTOP, and called that a fault: a re-arm after an e-stop over udp_multicast
    faulted `bus unhealthy: firmware estop` in 1 of 3 tries. Here the firmware has the ARM and has not
    answered yet."""
    fw, bus = firmware_and_host
    assert _wait(lambda: bus.receive() is not None)
    bus.arm()
    assert _wait(lambda: bus.fw_state == P.FwState.ACTIVE)
    bus.estop()
    assert _wait(lambda: bus.fw_state == P.FwState.ESTOP) and "firmware estop" in bus.health().faults
    taken: list[int] = []
    arm = fw.emu._arm
    fw.emu._arm = taken.append  # the ARM arrives; the firmware's answer is still to come
    bus.arm()
    assert _wait(lambda: taken)
    assert bus.fw_state == P.FwState.ESTOP and bus.health().ok, bus.health().faults
    arm(taken[0])
    assert _wait(lambda: bus.fw_state == P.FwState.ACTIVE) and bus.health().ok
    bus.estop()  # and once it has answered, an ESTOP is one again
    assert _wait(lambda: "firmware estop" in bus.health().faults)


def test_telemetry_from_another_node_ahead_of_the_firmware_faults_naming_the_stale_frames(firmware_and_host):
    """Decision 0036: one telemetry set sent 100 sequence numbers ahead of the firmware's makes the
    firmware's own frames stale; the host faults on the time-out, and its reason says the frames came stale."""
    fw, bus = firmware_and_host
    codec = fw.emu.codec
    assert _wait(lambda: bus.receive() is not None)
    seq = (bus.telemetry.last + 100) & 0xFF
    for kind in ("position", "velocity", "effort"):
        for f in codec.telemetry_frames(kind, codec.to_hw(REST) if kind == "position" else np.zeros(12), seq):
            fw.monitor.send(f)
    assert _wait(lambda: not bus.health().ok)
    assert "frames came stale meanwhile" in "; ".join(bus.health().faults), bus.health().faults


def test_setpoints_from_another_node_are_a_fault_not_a_silent_takeover(firmware_and_host):
    """Decision 0036: a node sending setpoint sets numbered ahead of the host's drove the servos. The
    firmware applies the newest number, so the host's own sets were stale to it, and the firmware's
    watchdog was kept fed by the other node. The host walked on with a healthy bus. Its heartbeat says which
    set it applied: one newer than any the host sent is a fault, and the safe stop disarms the firmware."""
    fw, bus = firmware_and_host
    codec = fw.emu.codec
    assert _wait(lambda: bus.receive() is not None)
    bus.arm()
    assert _wait(lambda: bus.fw_state == P.FwState.ACTIVE)
    away = np.clip(REST + 0.3, fw.emu.lower, fw.emu.upper)
    seq = [bus._sp_seq + 50]

    def taken_over_or_caught() -> bool:
        bus.send(JointCommand(t_ns=now_ns(), position=REST))
        for f in codec.setpoint_frames(away, seq[0] & 0xFF, False):
            fw.monitor.send(f)
        seq[0] += 1
        return not bus.health().ok

    assert _wait(taken_over_or_caught), fw.emu.counters
    assert "another node is sending setpoints" in "; ".join(bus.health().faults), bus.health().faults
    assert _wait(lambda: fw.emu.state == P.FwState.DISARMED)  # the safe stop


def test_a_heartbeat_naming_the_set_in_flight_is_not_a_foreign_setpoint(firmware_and_host):
    """The host counted a set as sent only after its last frame had gone out and the fail-safe had taken the
    lock: a firmware heartbeat naming that very set, handled on the notifier thread in between (a loaded
    host, the GIL elsewhere for a few ms), was "newer than the host's last" and faulted a healthy walk with
    "another node is sending setpoints". Here the heartbeat arrives in that window: the transport's send of
    a set's last frame waits until the firmware applied it and the host has handled its heartbeat."""
    fw, bus = firmware_and_host
    assert _wait(lambda: bus.receive() is not None)
    bus.arm()
    assert _wait(lambda: bus.fw_state == P.FwState.ACTIVE)
    for _ in range(3):  # the firmware applies a few sets, so that its heartbeat's set number moves
        bus.send(JointCommand(t_ns=now_ns(), position=REST))
        time.sleep(0.01)
    assert _wait(lambda: fw.emu.last_sp_seq == (bus._sp_seq - 1) & 0xFF)
    last_id = bus.codec.setpoint_frames(REST, 0)[-1].arbitration_id
    real_send, window = bus.transport.send, []

    def send(msg: can.Message) -> bool:
        ok = real_send(msg)
        if msg.arbitration_id == last_id and not window:
            seq = int(bus.codec.decode(msg).values["sp_seq"])
            window.append(seq)
            assert _wait(lambda: fw.emu.last_sp_seq == seq)
            beats = bus.counters.get("heartbeats_received", 0)
            fw.emu._send_heartbeat()  # the firmware's periodic heartbeat, due just now
            assert _wait(lambda: bus.counters.get("heartbeats_received", 0) > beats)
        return ok

    bus.transport.send = send  # type: ignore[method-assign]
    bus.send(JointCommand(t_ns=now_ns(), position=REST))
    assert window
    h = bus.health()
    assert h.ok and "foreign_setpoints" not in h.counters, h.faults


def test_a_firmware_still_following_after_the_hosts_lost_disarm_is_a_fault(firmware_and_host):
    """The host disarms, its ARM frame is lost on the wire (an error frame, a bus-off recovery), and another
    node keeps the firmware's watchdog fed with setpoints. The firmware never changes state, so no held
    heartbeat came between the host's stop and the firmware's ACTIVE ones, and the host said `disarmed`
    with a healthy bus while the servos followed the other node. An ACTIVE heartbeat stamped later than
    the firmware's watchdog (and a heartbeat period) after the host's stop is a fault, and the stop is said
    again."""
    fw, bus = firmware_and_host
    codec = fw.emu.codec
    assert _wait(lambda: bus.receive() is not None)
    bus.arm()
    assert _wait(lambda: bus.fw_state == P.FwState.ACTIVE)
    for _ in range(3):
        bus.send(JointCommand(t_ns=now_ns(), position=REST))
        time.sleep(0.01)
    real_send, lost = bus.transport.send, []

    def send(msg: can.Message) -> bool:
        if msg.arbitration_id == P.ID_ARM and not lost:
            lost.append(msg)  # the disarm never reaches the firmware
            return True
        return real_send(msg)

    bus.transport.send = send  # type: ignore[method-assign]
    bus.disarm()
    assert lost
    away = np.clip(REST + 0.2, fw.emu.lower, fw.emu.upper)
    seq = [bus._sp_seq + 10]

    def fed_elsewhere() -> bool:  # the other node, at 100 Hz
        for f in codec.setpoint_frames(away, seq[0] & 0xFF, False):
            fw.monitor.send(f)
        seq[0] += 1
        return not bus.health().ok or fw.emu.state != P.FwState.ACTIVE

    assert _wait(fed_elsewhere, 2.0), (fw.emu.state, bus.health())
    assert "after the host disarmed it" in "; ".join(bus.health().faults), bus.health().faults
    assert _wait(lambda: fw.emu.state == P.FwState.DISARMED)  # said again, and this time it arrived


def test_a_udp_multicast_bus_hears_its_own_group_only():
    """python-can's udp_multicast socket is bound to the port on every address, and Linux handed it every
    group any socket on the host had joined: a runtime on one group heard an emulator on another (two
    benches at once faulted `firmware watchdog_hold`). Real sockets; a frame on one group reaches a bus on
    it and not a bus on a neighbouring group (a payload of its own: other runs on this host may share a
    group by chance)."""
    from dyretkit.bus.can_transport import open_can

    r = uuid.uuid4().bytes
    base = f"239.{r[0]}.{r[1]}.{r[2] % 200 + 1}"
    other = base.rsplit(".", 1)[0] + f".{r[2] % 200 + 2}"
    sender, same, neighbour = (open_can(CanOptions(interface="udp_multicast", channel=g))
                               for g in (base, base, other))

    def heard(bus: can.BusABC, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while (left := end - time.monotonic()) > 0:
            m = bus.recv(left)
            if m is not None and bytes(m.data) == r[8:16]:
                return True
        return False

    try:
        sender.send(can.Message(arbitration_id=0x123, data=r[8:16], is_extended_id=False))
        assert heard(same, 2.0)
        assert not heard(neighbour, 0.3)
    finally:
        for b in (sender, same, neighbour):
            b.shutdown()
