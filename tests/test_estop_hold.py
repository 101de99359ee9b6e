"""Decision 0025: an e-stop freezes the servos where the robot is, on the loopback as on the firmware (and
its emulator), and a repeated e-stop keeps that hold. The hostile benchmark's robot fell, latched in
e-stop, when the loopback held the last target instead: a swinging leg's target runs up to 0.6 rad ahead
of the leg, and the servos drove it there after the e-stop. Lockstep, real MuJoCo, a real virtual CAN bus."""

from __future__ import annotations

import uuid

import numpy as np
import pytest

from dyretkit.bus.loopback import LoopbackBus
from dyretkit.bus.registry import can_bus
from dyretkit.can import protocol as P
from dyretkit.library.loader import load_library, primitives_dir
from dyretkit.robot import load_meta
from dyretkit.robot.fall import fallen
from dyretkit.robot.physics import SimRobot
from dyretkit.runtime import Runtime, RuntimeConfig, State

META = load_meta()
STEP = META.velocity_limit * 0.01  # the safety layer's rate limit per tick at 100 Hz
# p0057 of 3.0.0, walked at 0.15 m/s in lockstep and e-stopped at phase 0.71 to 0.78 of its cycle, toppled
# with the old hold (8 ticks of 100: a tick-by-tick sweep); there its targets lead the legs by > 0.5 rad
PHASE = 0.74
LEAD_RAD = 0.5


@pytest.fixture(scope="module")
def lib():
    """The library of the benchmark where the robot fell (3.0.0, whose p0057 a 0.15 m/s walk picks)."""
    return load_library(primitives_dir() / "dyret-default" / "3.0.0")


def _estop_mid_stride(rt: Runtime) -> tuple[np.ndarray, np.ndarray]:
    """Walk at 0.15 m/s and e-stop at phase PHASE of the first whole gait cycle: (the last target sent, the
    joints as the e-stop found them)."""
    rt.open()
    rt.arm()
    rt.spin(2.0)
    for _ in range(1000):
        rt.command(0.15, 0.0)
        rt.step()
        if rt.state == State.WALKING and rt.gen is not None and rt.gen.phase >= PHASE:
            break
    else:
        raise AssertionError("the robot never walked")
    assert rt.current_primitive == "p0057"
    js = rt.bus.receive()  # the joints as the servos stand now, after the last setpoint's period
    assert js is not None and rt.last_setpoint is not None
    target, measured = rt.last_setpoint.copy(), np.array(js.position)
    rt.estop()
    return target, measured


def _upright(robot: SimRobot, seconds: float, rt: Runtime) -> bool:
    """Tick `seconds` latched while the truth says whether the robot stayed up throughout."""
    up = True
    for _ in range(int(seconds * 100)):
        rt.command(0.15, 0.0)  # an operator still pushing the stick: latched, it moves nothing
        rt.step()
        b = robot.body_state()
        up = up and not fallen(b.quaternion, float(b.position[2]), b.knee_heights)
    return up


def test_an_estop_mid_stride_freezes_the_loopback_servos_where_the_robot_is_and_it_stays_up(lib):
    bus = LoopbackBus(control_period_s=0.01)
    rt = Runtime(lib, bus, RuntimeConfig(rate_hz=100.0, command_timeout_s=0.5))
    try:
        target, measured = _estop_mid_stride(rt)
        held = bus.robot.data.ctrl.copy()
        assert _upright(bus.robot, 1.5, rt), "the robot toppled, latched in e-stop"
        assert rt.falls == 0 and rt.state == State.ESTOP
        np.testing.assert_allclose(held, measured, atol=1e-12)  # not the target, 0.5 rad ahead
        assert np.max(np.abs(target - held)) > LEAD_RAD
        rt.estop()  # sent on again while latched: the hold stays where it began
        np.testing.assert_array_equal(bus.robot.data.ctrl, held)
        # the re-arm ramps from where the robot stands, rate-limited from there: not from the last target
        # sent before the e-stop, which would pull the legs back towards it (0.5 rad) at the first tick
        now = bus.receive()
        assert now is not None
        rt.rearm()
        sent = []
        for _ in range(int((rt.cfg.ramp_s + 0.2) * 100)):
            rt.step()
            sent.append(bus.robot.data.ctrl.copy())
        assert np.all(np.abs(sent[0] - now.position) <= STEP), np.abs(sent[0] - now.position).max()
        assert np.all(np.abs(np.diff(sent, axis=0)) <= STEP + 1e-9)
        assert rt.state == State.STANDING and rt.falls == 0
    finally:
        rt.close()


def test_the_emulated_firmware_holds_the_same_pose_and_a_stream_of_estops_does_not_move_it(lib):
    """Over CAN the host passes every e-stop on (a 2 kHz flood included). The emulator used to take its hold
    afresh at each one, at the pose the robot had sagged to since, so the servos followed the robot down
    (measured: 0.44 m to 0.14 m and a fall within 3 s of one e-stop a tick from mid-stride)."""
    bus = can_bus(emulate=True, channel="hold" + uuid.uuid4().hex[:8])
    rt = Runtime(lib, bus, RuntimeConfig(rate_hz=100.0, command_timeout_s=0.5))
    try:
        target, measured = _estop_mid_stride(rt)
        emu = bus.peer
        assert emu.state == P.FwState.ESTOP
        # the firmware's measured pose is the host's one telemetry frame later, to the DBC's resolution
        np.testing.assert_allclose(emu.hold, measured, atol=0.02)
        assert np.max(np.abs(target - emu.hold)) > LEAD_RAD - 0.02
        held = emu.hold.copy()
        z0 = float(emu.robot.body_state().position[2])
        up = True
        for _ in range(150):
            rt.estop()
            up = up and _upright(emu.robot, 0.01, rt)
        np.testing.assert_array_equal(emu.hold, held)
        assert emu.counters["estops"] == 151 and up and rt.falls == 0
        assert float(emu.robot.body_state().position[2]) > z0 - 0.02
    finally:
        rt.close()
