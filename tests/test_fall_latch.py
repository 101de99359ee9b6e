"""A fall latches a fault at once while armed, every time: the one-second debounce that stops a robot lying
where it fell from counting each rock across the fall rule (runtime.UPRIGHT_AGAIN_S) must not hide a
genuine fall of a robot stood back up, re-armed and toppled again within that second. It did: the robot
lay on its side, armed, and the runtime ramped on to "standing". Lockstep, real MuJoCo; the toppling hand is
the simulated world's (the free joint set on its side), the runtime sees it only through its IMU."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from dyretkit.bus.loopback import LoopbackBus
from dyretkit.library.loader import load_library, primitives_dir
from dyretkit.runtime import Runtime, RuntimeConfig, State
from dyretkit.runtime.runtime import UPRIGHT_AGAIN_S

ON_ITS_SIDE = [np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0]  # a quarter turn about x (w x y z)


@pytest.fixture(scope="module")
def lib():
    return load_library(primitives_dir() / "dyret-default" / "3.0.0")


def _set_body(bus: LoopbackBus, qpos: np.ndarray) -> None:
    robot = bus.robot
    assert robot is not None
    robot.data.qpos[:] = qpos
    robot.data.qvel[:] = 0.0
    mujoco.mj_forward(robot.model, robot.data)


def _topple(bus: LoopbackBus, standing: np.ndarray | None = None) -> np.ndarray:
    """Lay the body on its side, 0.2 m up, from `standing` (default: as it stands now); the pose it stood
    in, to stand it back up."""
    assert bus.robot is not None
    standing = bus.robot.data.qpos.copy() if standing is None else standing
    toppled = standing.copy()
    toppled[2], toppled[3:7] = 0.2, ON_ITS_SIDE
    _set_body(bus, toppled)
    return standing


def _runtime(lib) -> tuple[Runtime, LoopbackBus]:
    """A 100 Hz runtime on a lockstep loopback (not opened)."""
    bus = LoopbackBus(control_period_s=0.01)
    return Runtime(lib, bus, RuntimeConfig(rate_hz=100.0, command_timeout_s=0.5)), bus


def _stand(rt: Runtime, bus: LoopbackBus) -> None:
    """Open, arm and stand 2 s: the robot upright and standing, as a fall finds it."""
    rt.open()
    rt.arm()
    rt.spin(2.0)
    assert rt.state == State.STANDING and bus.robot is not None


def _ticks_to_fault(rt: Runtime, limit: int = 50) -> int | None:
    for i in range(limit):
        rt.step()
        if rt.state == State.FAULT:
            return i + 1
    return None


def test_a_second_fall_soon_after_a_rearm_latches_at_once_and_counts(lib):
    rt, bus = _runtime(lib)
    try:
        _stand(rt, bus)
        standing = _topple(bus)
        first = _ticks_to_fault(rt)
        assert first is not None and first <= 3 and rt.sm.reason == "fall" and rt.falls == 1
        rt.spin(0.5)  # lying where it fell, disarmed: rocking there is not another fall
        assert rt.falls == 1
        _set_body(bus, standing)  # stood back up by hand ...
        rt.spin(0.2)
        rt.rearm()  # ... re-armed, and toppled again well inside the debounce
        rt.spin(0.2)
        assert rt.state == State.ARMING
        _topple(bus, standing)
        second = _ticks_to_fault(rt)
        assert second is not None and second <= 3, f"no fault: the robot lies armed, {rt.state.value}"
        assert rt.sm.reason == "fall" and rt.falls == 2
        assert UPRIGHT_AGAIN_S > 0.2 + 0.2  # the case the debounce used to swallow
    finally:
        rt.close()


def _reason_says_lying(reason: str) -> None:
    assert reason.startswith("fall: the robot is lying fallen (roll "), reason
    assert "cannot be armed" in reason, reason


def test_arming_a_robot_that_fell_while_disarmed_faults_at_once_without_a_new_fall(lib):
    """A robot that fell while disarmed (pushed over on its stand, or toppling as a fault disarmed it) has
    the fall rule's verdict already set, so arming it gave no rising edge: the runtime ramped a robot lying
    on its side to rest, stood it "standing" and would walk it. Arming it now faults at once, before any
    setpoint moves it, with a reason saying why; it is the same fall, so it is not counted again."""
    rt, bus = _runtime(lib)
    try:
        rt.open()
        rt.spin(0.3)  # disarmed, upright: the estimator follows the body
        assert rt.state == State.DISARMED and bus.robot is not None
        _topple(bus)
        rt.spin(0.3)  # it falls while disarmed: counted, nothing to fault
        assert rt.state == State.DISARMED and rt.falls == 1
        pose = bus.robot.data.qpos[7:].copy()
        rt.arm()
        ticks = _ticks_to_fault(rt)
        assert ticks == 1, f"armed on its side: {rt.state.value} after 50 ticks"
        _reason_says_lying(rt.sm.reason)
        assert rt.falls == 1  # the same fall, not a second one
        assert rt.events.get("armed_fallen") == 1
        ignored = bus.counters["ignored_sends"]
        rt.spin(1.5)  # nothing moves it: held, disarmed, latched
        assert rt.state == State.FAULT and rt.falls == 1
        assert bus.counters["ignored_sends"] - ignored == 150  # the bus was told to disarm: no setpoint followed
        assert np.abs(bus.robot.data.qpos[7:] - pose).max() < 0.2  # lying where it lay, not ramped to rest
    finally:
        rt.close()


def test_a_rearm_of_a_robot_left_lying_after_its_fall_faults_again_at_once(lib):
    """The fall faulted and disarmed it; a re-arm (the remote's /dyret/rearm, an operator's rearm()) with
    the robot still on its side faults again at once with the lying reason, and stood up it arms."""
    rt, bus = _runtime(lib)
    try:
        _stand(rt, bus)
        standing = _topple(bus)
        assert _ticks_to_fault(rt) is not None and rt.sm.reason == "fall" and rt.falls == 1
        rt.spin(UPRIGHT_AGAIN_S + 0.5)  # lying there well past the debounce
        rt.rearm()
        assert _ticks_to_fault(rt) == 1, f"re-armed on its side: {rt.state.value}"
        _reason_says_lying(rt.sm.reason)
        assert rt.falls == 1
        _set_body(bus, standing)  # stood up by hand: it arms and ramps to rest
        rt.spin(0.2)
        rt.rearm()
        rt.spin(2.0)
        assert rt.state == State.STANDING and rt.falls == 1
    finally:
        rt.close()


def test_the_remote_rearm_of_a_robot_lying_fallen_faults_at_once_and_says_why(lib):
    """`dyret serve`'s /dyret/rearm reaches the runtime through the command gate (remote/gate.py): the gate
    takes the re-arm (the latch is a fault, not a fresh e-stop), and the runtime faults again on its first
    tick with the robot still on its side, where it used to ramp it to rest and stand it "standing"."""
    from dyretkit.remote.gate import CommandGate

    rt, bus = _runtime(lib)
    notices: list[str] = []
    gate = CommandGate(None, deadman_s=0.5, on_notice=notices.append)
    try:
        rt.open()
        rt.arm()
        gate.attach(rt)
        rt.spin(2.0)
        assert bus.robot is not None
        _topple(bus)
        assert _ticks_to_fault(rt) is not None and rt.sm.reason == "fall"
        rt.spin(0.5)
        assert gate.rearm("operator") and notices[-1] == "re-arm from operator"
        assert _ticks_to_fault(rt) == 1, rt.state.value
        _reason_says_lying(rt.sm.reason)
        assert rt.falls == 1
    finally:
        gate.close()
        rt.close()
