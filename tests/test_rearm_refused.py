"""A re-arm the bus refuses keeps the latch and its reason (decision 0032). The runtime cleared the latch
first and armed the bus after: a bus that then refused (the CAN host's faults not cleared, its arm raising)
left the robot `disarmed`, or `arming` and then faulted with the bus's reason, the e-stop's or the fall's
gone, and the remote's gate said "re-arm from ...". Real python-can virtual bus, the firmware emulator on
its own thread (real time), the real gate."""

from __future__ import annotations

import uuid

import can
import pytest
from remote_inproc import Tape, shipped, until

from dyretkit.bus.base import ArmRefused
from dyretkit.bus.can import CanBus
from dyretkit.bus.can_options import CanOptions
from dyretkit.bus.loopback import LoopbackBus
from dyretkit.can.emulator import FirmwareEmulator
from dyretkit.remote.gate import CommandGate
from dyretkit.runtime import Runtime, RuntimeConfig, State
from dyretkit.runtime.runtime import play
from dyretkit.runtime.script import constant_script

pytestmark = pytest.mark.realtime  # a wall-clock CAN bus: one real-time test at a time (tests/conftest.py)


def _stepping(rt: Runtime, predicate) -> bool:
    def tick_then_ask() -> bool:
        rt.step()
        return bool(predicate())

    return until(tick_then_ask, 10.0)


@pytest.fixture
def can_robot():
    """An armed runtime on a real-time virtual CAN bus, its firmware emulator on a thread, a gate before it."""
    channel = f"rearm-{uuid.uuid4().hex}"
    emu = FirmwareEmulator(can.Bus(interface="virtual", channel=channel), None, control_period_s=0.01)
    emu.start()
    bus = CanBus(CanOptions(interface="virtual", channel=channel, telemetry_timeout_s=0.2,
                            heartbeat_timeout_s=0.6))
    tape = Tape()
    rt = Runtime(shipped(), bus, RuntimeConfig(), recorder=tape)
    notices: list[str] = []
    gate = CommandGate(rt, 0.5, on_notice=notices.append)
    try:
        rt.open()
        rt.arm()
        assert _stepping(rt, lambda: rt.measured is not None and rt.last_setpoint is not None), rt.sm.reason
        yield rt, emu, bus, gate, tape, notices
    finally:
        rt.close()
        emu.close()


def test_a_rearm_the_can_bus_refuses_keeps_the_estop_and_its_reason_and_says_why(can_robot):
    rt, emu, bus, gate, tape, notices = can_robot
    gate.estop("operator")
    assert rt.state == State.ESTOP and rt.sm.reason == "estop"
    emu.stop()  # the firmware falls silent: the host's telemetry watchdog faults the bus
    assert _stepping(rt, lambda: bus.faults), "the host never noticed the silent firmware"
    with pytest.raises(ArmRefused, match=r"faults have not cleared: .*telemetry.*; still estop: estop"):
        rt.rearm()
    assert rt.state == State.ESTOP and rt.sm.reason == "estop"
    refused = [info for kind, info in tape.events if kind == "rearm_refused"]
    assert len(refused) == 1 and refused[0]["reason"] == "estop" and "telemetry" in refused[0]["error"]
    for _ in range(5):
        rt.step()
    assert rt.state == State.ESTOP and rt.sm.reason == "estop" and rt.report()["final_reason"] == "estop"
    # the remote's re-arm, from a Foxglove client: refused the same way, said on the terminal and on
    # /events, not counted as a re-arm made
    pytest.importorskip("foxglove")
    from dyretkit.remote.foxglove_link import FoxgloveLink
    from dyretkit.remote.wsclient import FoxgloveClient

    gate._last_estop = None  # the settle wait is the gate's own rule (tests/test_remote_gate.py)
    link = FoxgloveLink(gate, "127.0.0.1", 0)
    client = FoxgloveClient(f"ws://127.0.0.1:{link.port}")
    try:
        assert client.wait_for(lambda: client.server_info is not None, 5)
        client.publish(client.advertise("/dyret/rearm", "json", "std_msgs/msg/Empty"), b"{}")
        assert until(lambda: gate.counters()["rejected"] == {"rearm_failed": 1}), gate.counters()
    finally:
        client.close()
        link.close()
    assert rt.state == State.ESTOP and rt.sm.reason == "estop" and gate.counters()["rearms"] == 0
    source = [info for kind, info in tape.events if kind == "remote_rejected"][-1]["source"]
    assert source.startswith("foxglove:")
    assert notices[-1].startswith(f"re-arm from {source} failed: ArmRefused: re-arm refused (the CAN host's "
                                  "faults have not cleared: ")
    # the firmware back: the same re-arm is taken
    emu.start()
    assert until(lambda: _try_rearm(rt), 10.0), rt.sm.reason
    assert rt.state == State.ARMING


def _try_rearm(rt: Runtime) -> bool:
    rt.step()
    try:
        rt.rearm()
    except ArmRefused:
        return False
    return True


class _RefusingOnce(LoopbackBus):
    """A backend whose firmware refuses the arm key once (a third party's bus raising from arm)."""

    refuse = False

    def arm(self):
        if self.refuse:
            self.refuse = False
            raise RuntimeError("firmware refused the arm key")
        super().arm()


def test_a_refused_rearm_after_a_fault_keeps_the_faults_reason():
    bus = _RefusingOnce()
    rt = Runtime(shipped(), bus, RuntimeConfig())
    with rt:
        rt.spin(0.2)
        rt._fault("fall: the robot fell")  # the latch a re-arm clears
        bus.refuse = True
        with pytest.raises(ArmRefused, match="refused the arm key.*still fault: fall: the robot fell"):
            rt.rearm()
        assert rt.state == State.FAULT and rt.sm.reason == "fall: the robot fell"
        rt.rearm()  # the next one is taken
        assert rt.state == State.ARMING


def test_a_run_whose_bus_refuses_its_first_arm_ends_in_a_fault_with_the_reason():
    bus = _RefusingOnce()
    bus.refuse = True
    report = play(shipped(), bus, constant_script(0.1, 0.0, 1.0), RuntimeConfig())
    assert report["final_state"] == "fault"
    assert report["final_reason"] == "the bus refused to arm: RuntimeError: firmware refused the arm key"
