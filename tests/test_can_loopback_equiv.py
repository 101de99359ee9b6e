"""The whole stack over virtual CAN with the MuJoCo-backed emulator sends the same setpoints (after the
DBC's quantisation) as a direct SimRobot run (what the loopback backend does) and walks the same."""

from __future__ import annotations

import uuid

import numpy as np
import pytest

from dyretkit.bus.base import JointCommand
from dyretkit.bus.registry import can_bus, open_bus
from dyretkit.can.codec import Codec
from dyretkit.cliargs import truth_tap
from dyretkit.gait import builtin_layout, setpoints
from dyretkit.robot import load_meta
from dyretkit.robot.physics import SimRobot

DT = 0.01
META = load_meta()


def _script() -> np.ndarray:
    """0.5 s at rest, then 2.5 s of a Simple gait, rate-limited as the runtime's safety layer would."""
    gait = setpoints(builtin_layout("simple").params(np.array([0.5, 0.7, 0.5])), np.arange(250) * DT)
    out = [META.rest_pose.copy() for _ in range(50)]
    prev = META.rest_pose.copy()
    lim = 0.9 * META.velocity_limit * DT
    for x in gait:
        prev = prev + np.clip(x - prev, -lim, lim)
        out.append(prev.copy())
    return np.array(out)


def _direct(seq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    robot = SimRobot()
    body, joints = [], []
    for x in seq:
        robot.set_targets(x)
        robot.step(DT)
        b = robot.body_state()
        body.append(np.concatenate([b.position, b.quaternion]))
        joints.append(robot.joint_state().position)
    return np.array(body), np.array(joints)


def _over_bus(bus, seq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drive any lockstep Bus with the script; (body pose per tick, from the lab's truth tap beside the bus,
    never the bus itself: measured joints per tick)."""
    body, measured = [], []
    truth = truth_tap(bus)
    bus.arm()
    for k, x in enumerate(seq):
        bus.send(JointCommand(t_ns=(k + 1) * int(DT * 1e9), position=x, seq=k))
        js = bus.receive()
        assert js is not None and js.t_ns == (k + 1) * int(DT * 1e9)  # simulated time, one period a send
        b = truth()
        body.append(np.concatenate([b.position, b.quaternion]))
        measured.append(js.position)
    return np.array(body), np.array(measured)


@pytest.fixture(scope="module")
def runs():
    seq = _script()
    codec = Codec()
    quantised = np.array([codec.quantise_setpoints(x) for x in seq])
    with can_bus(interface="virtual", channel=f"t-{uuid.uuid4().hex}", emulate=True) as bus:
        assert bus.lockstep
        can_body, can_joints = _over_bus(bus, seq)
        health = bus.health()
        received = np.array(bus.peer.received)
        fw = dict(bus.peer.counters)
    with open_bus("loopback", control_period_s=DT) as loop:
        assert loop.lockstep
        loopback = _over_bus(loop, seq)
    return {"seq": seq, "quantised": quantised, "can_body": can_body, "can_joints": can_joints,
            "received": received, "health": health, "fw": fw, "loop": loopback, "direct": _direct(seq),
            "quant": _direct(quantised)}


def test_loopback_backend_is_the_direct_simrobot_run(runs):
    assert np.array_equal(runs["loop"][0], runs["direct"][0])


def test_emulator_received_exactly_the_quantised_setpoints(runs):
    assert runs["received"].shape == runs["seq"].shape
    assert np.array_equal(runs["received"], runs["quantised"])
    assert np.max(np.abs(runs["received"] - runs["seq"])) <= 0.0001 + 1e-12
    assert runs["fw"].get("setpoints_clamped", 0) == 0  # a safety-clamped command passes the firmware's limits
    assert runs["health"].ok, runs["health"].faults


def test_can_run_is_the_loopback_run_with_quantised_setpoints_bit_for_bit(runs):
    body_q, joints_q = runs["quant"]
    assert np.array_equal(runs["can_body"], body_q)
    # telemetry carries the joints at 0.2 mrad resolution, in canonical order after the servo-id map
    assert np.max(np.abs(runs["can_joints"] - joints_q)) <= 0.0001 + 1e-12


def test_can_run_walks_like_the_loopback_run(runs):
    loop_body, _ = runs["loop"]
    can_body = runs["can_body"]
    travel = np.linalg.norm(loop_body[-1, :2] - loop_body[0, :2])
    assert travel > 0.05  # the script does walk
    assert np.max(np.abs(can_body[:, :3] - loop_body[:, :3])) < 0.01  # within 1 cm over 3 s
    assert np.linalg.norm(can_body[-1, :2] - loop_body[-1, :2]) < 0.05 * travel
    assert np.min(can_body[:, 2]) > 0.3  # standing throughout
