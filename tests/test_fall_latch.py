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


def _ticks_to_fault(rt: Runtime, limit: int = 50) -> int | None:
    for i in range(limit):
        rt.step()
        if rt.state == State.FAULT:
            return i + 1
    return None


def test_a_second_fall_soon_after_a_rearm_latches_at_once_and_counts(lib):
    bus = LoopbackBus(control_period_s=0.01)
    rt = Runtime(lib, bus, RuntimeConfig(rate_hz=100.0, command_timeout_s=0.5))
    try:
        rt.open()
        rt.arm()
        rt.spin(2.0)
        assert rt.state == State.STANDING and bus.robot is not None
        standing = bus.robot.data.qpos.copy()
        toppled = standing.copy()
        toppled[2], toppled[3:7] = 0.2, ON_ITS_SIDE
        _set_body(bus, toppled)
        first = _ticks_to_fault(rt)
        assert first is not None and first <= 3 and rt.sm.reason == "fall" and rt.falls == 1
        rt.spin(0.5)  # lying where it fell, disarmed: rocking there is not another fall
        assert rt.falls == 1
        _set_body(bus, standing)  # stood back up by hand ...
        rt.spin(0.2)
        rt.rearm()  # ... re-armed, and toppled again well inside the debounce
        rt.spin(0.2)
        assert rt.state == State.ARMING
        _set_body(bus, toppled)
        second = _ticks_to_fault(rt)
        assert second is not None and second <= 3, f"no fault: the robot lies armed, {rt.state.value}"
        assert rt.sm.reason == "fall" and rt.falls == 2
        assert UPRIGHT_AGAIN_S > 0.2 + 0.2  # the case the debounce used to swallow
    finally:
        rt.close()
