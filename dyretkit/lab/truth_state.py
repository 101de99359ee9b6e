"""The lab's truth mode (`--state truth`): the runtime fed an estimate made from the simulator's truth.

Issue 25 asks whether the runtime acting on its own estimate does as well as the same lockstep run acting
on the truth. The robot side never reads truth (tests/test_design.py), so the truth has to be handed in
from here: the runtime's estimator keeps running (its IMU checks, events, contacts and `valid` flag are the
robot's own), and its output is replaced, field by field, by the body the simulator reports for the same
exchange (`Feedback.body`), with zero covariance. Everything downstream (closed loop, adaptation,
levelling, the fall rule, the report) then reads the truth through the very `Estimate` it reads on the
robot, so the two runs differ in the estimate and nothing else.

The seam is the runtime's public `estimator` (the one the tick calls), wrapped before the bus opens, as
`compare.scored_on_truth` wraps the bus: nothing on the robot side knows this module."""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the command line reads STATES at start-up: numpy and the estimator load when used
    from dyretkit.estimate import Estimate
    from dyretkit.robot.state import BodyState

STATES = ("estimate", "truth")  # what the runtime acts on in a lab benchmark; the robot has only the first


def truth_estimate(est: Estimate, body: BodyState) -> Estimate:
    """`est` with every quantity the simulator knows replaced by its true value, variances zero. Contacts
    (no true counterpart the runtime uses) and the IMU's validity stay the estimator's."""
    import numpy as np

    from dyretkit.estimate.estimator import roll_pitch_yaw, rotation

    q = np.asarray(body.quaternion, dtype=np.float64)
    roll, pitch, yaw = roll_pitch_yaw(q)
    r = rotation(roll, pitch, yaw)  # base_link -> world
    v_body = r.T @ np.asarray(body.linear_velocity, dtype=np.float64)
    w_body = r.T @ np.asarray(body.angular_velocity, dtype=np.float64)
    yaw_rate = (math.sin(roll) * w_body[1] + math.cos(roll) * w_body[2]) / max(math.cos(pitch), 1e-3)
    knees = est.knee_heights if body.knee_heights is None else np.asarray(body.knee_heights, dtype=np.float64)
    return dataclasses.replace(
        est, velocity=v_body, velocity_cov=np.zeros((3, 3)), angular_velocity=w_body, yaw_rate=float(yaw_rate),
        yaw_rate_var=0.0, speed_var=0.0, roll=roll, pitch=pitch, yaw=yaw, attitude_var=np.zeros(3),
        height=float(body.position[2]), height_var=0.0, position=np.asarray(body.position, dtype=np.float64).copy(),
        position_cov=np.zeros((3, 3)), knee_heights=knees.copy())


def body_tap(bus) -> list[BodyState | None]:
    """Wrap a simulated bus's `cycle` so that the truth of the latest exchange (its feedback's `body`) is
    kept in the returned one-slot list: the one way the lab reads the truth beside what the runtime gets."""
    inner = bus.cycle
    body: list[BodyState | None] = [None]

    def cycle(command):
        fb = inner(command)
        body[0] = fb.body
        return fb

    bus.cycle = cycle
    return body


def yaw_and_forward_speed(body: BodyState) -> tuple[float, float]:
    """The true heading and the world velocity along it: what `Achieved.add` takes, as the runtime's own
    measure derives them from its estimate."""
    import numpy as np

    from dyretkit.evaluate.traces import yaw_of

    yaw = float(yaw_of(np.asarray(body.quaternion)))
    v = body.linear_velocity
    return yaw, float(v[0] * np.cos(yaw) + v[1] * np.sin(yaw))


def act_on_truth(rt) -> None:
    """Make runtime `rt` (not yet opened, on a simulated bus whose feedback carries `body`) act on the
    truth of each exchange instead of its estimate. The truth of the feedback a tick reads is the one its
    estimate would have been made from, so the two modes line up tick for tick."""
    est = rt.estimator
    inner_update = est.update
    body = body_tap(rt.bus)

    def update(t_ns, dt, joints, imu, mocap=None, setpoint=None):
        e = inner_update(t_ns, dt, joints, imu, mocap, setpoint)
        b = body[0]
        return e if e is None or b is None else truth_estimate(e, b)

    est.update = update


def prepare_for(state: str):
    """The `prepare` hook (runtime.play) for what the runtime acts on: None for its estimate."""
    if state not in STATES:
        from dyretkit.errors import UserError

        raise UserError(f"--state: choose from {', '.join(STATES)}, got {state!r}")
    return act_on_truth if state == "truth" else None
