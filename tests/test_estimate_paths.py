"""The estimator's less-walked paths, on a real MuJoCo robot standing at rest (dyretkit.estimate.estimator):
a tick without joints (predict on the IMU alone), a tick without the IMU, and motion capture's refusals."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dyretkit.estimate import Estimator
from dyretkit.estimate.contact import FLOOR
from dyretkit.estimate.estimator import GYRO_VAR, Q_ACCEL, Q_ACCEL_NO_IMU, TILT_STD_RAD, TILT_WALK, YAW_WALK
from dyretkit.robot.physics import SimRobot
from dyretkit.robot.state import ImuSample, PoseSample

DT = 0.01


@pytest.fixture
def standing():
    """(robot, estimator, t_ns) after 0.5 s of a robot standing at rest with every sensor."""
    robot = SimRobot()
    robot.set_targets(robot.joint_state().position)
    est = Estimator()
    t = 0
    for _ in range(50):
        robot.step(DT)
        t += 10_000_000
        est.update(t, DT, robot.joint_state(), robot.imu_sample())
    return robot, est, t


def test_ticks_without_joints_predict_on_the_imu_alone_and_hold_the_legs(standing):
    """No joint state (a bus that lost the servos): each tick still gives an estimate, its contacts the
    floor's, its knees the last the legs gave, its attitude the IMU's; the base, standing, stays where it
    was (the IMU's acceleration is gravity's) while its covariance grows; and with neither joints nor IMU
    the attitude's variances grow by their random walks and the base does not accelerate."""
    robot, est, t = standing
    before = est.last
    assert before is not None
    p0, cov0, knees0 = before.position.copy(), float(before.position_cov[0, 0]), before.knee_heights.copy()
    trace = float(np.trace(before.velocity_cov))
    for _ in range(30):
        robot.step(DT)
        t += 10_000_000
        e = est.update(t, DT, None, robot.imu_sample())
        assert e is not None and e.t_ns == t and e.imu_ok
        # the velocity's variance grows by the process noise alone, with the IMU the accelerometer's
        trace, grown = float(np.trace(e.velocity_cov)), float(np.trace(e.velocity_cov)) - trace
        assert grown == pytest.approx(3 * Q_ACCEL * DT, rel=1e-9)
        assert e.contacts.tolist() == [FLOOR] * 4
        assert e.attitude_var[0] == TILT_STD_RAD ** 2  # the attitude is the IMU's, as on any tick
        np.testing.assert_allclose(e.knee_heights - e.height, knees0 - before.height, atol=1e-12)
    assert float(e.position_cov[0, 0]) > 2 * cov0
    assert np.linalg.norm(e.position - p0) < 0.005 and np.linalg.norm(e.velocity) < 0.02
    att, v0 = e.attitude_var.copy(), e.velocity.copy()
    for n in range(1, 21):
        t += 10_000_000
        e = est.update(t, DT, None, None)
        np.testing.assert_allclose(e.attitude_var, att + n * DT * np.array([TILT_WALK, TILT_WALK, YAW_WALK]),
                                   rtol=1e-12)
        trace, grown = float(np.trace(e.velocity_cov)), float(np.trace(e.velocity_cov)) - trace
        assert grown == pytest.approx(3 * Q_ACCEL_NO_IMU * DT, rel=1e-9)  # a walking robot's, without it
    # no acceleration input: the velocity the filter holds is the one it had (legs say nothing either)
    np.testing.assert_allclose(e.velocity, v0, atol=1e-12)


def test_ticks_without_the_imu_hold_the_attitude_and_grow_its_variances(standing):
    """Joints but no IMU sample: roll, pitch and yaw are held, their variances grow by exactly their random
    walks, and the filter predicts with no acceleration (the legs alone hold the standing base still)."""
    robot, est, t = standing
    e0 = est.last
    att = e0.attitude_var.copy()
    for n in range(1, 31):
        robot.step(DT)
        t += 10_000_000
        e = est.update(t, DT, robot.joint_state(), None)
        assert (e.roll, e.pitch, e.yaw) == (e0.roll, e0.pitch, e0.yaw)
        np.testing.assert_allclose(e.attitude_var, att + n * DT * np.array([TILT_WALK, TILT_WALK, YAW_WALK]),
                                   rtol=1e-12)
    assert np.linalg.norm(e.velocity) < 0.01 and np.linalg.norm(e.position - e0.position) < 0.002
    # the IMU back: roll and pitch are its own again (their variance its declared one), the yaw's keeps growing
    robot.step(DT)
    t += 10_000_000
    back = est.update(t, DT, robot.joint_state(), robot.imu_sample())
    assert back.attitude_var[0] == back.attitude_var[1] == TILT_STD_RAD ** 2
    assert back.attitude_var[2] > e.attitude_var[2]


def _mocap(robot, t_ns, **change):
    s = robot.body_state()
    return dataclasses.replace(PoseSample(t_ns, s.position.copy(), s.quaternion.copy()), **change)


def test_motion_capture_refuses_a_sample_that_is_old_misshapen_not_finite_or_not_a_rotation(standing):
    """Each bad capture sample is refused and counted once (a repeated stamp is the same sample, not a new
    refusal) and changes nothing; a good one after them is used."""
    robot, est, t = standing
    robot.step(DT)
    t += 10_000_000
    est.update(t, DT, robot.joint_state(), robot.imu_sample(), _mocap(robot, t))
    assert (est.mocap_used, est.mocap_refused) == (1, 0)
    first = t
    bad = [
        _mocap(robot, first - 1),  # older than the last used
        _mocap(robot, first + 1, position=np.zeros(2)),
        _mocap(robot, first + 2, orientation=np.array([1.0, 0.0, 0.0])),
        _mocap(robot, first + 3, position=np.array([0.0, np.nan, 0.0])),
        _mocap(robot, first + 4, orientation=np.array([np.inf, 0.0, 0.0, 0.0])),
        _mocap(robot, first + 5, orientation=np.array([1.02, 0.0, 0.0, 0.0])),  # 2 % off unit norm
        _mocap(robot, first + 6, orientation=np.array([0.98, 0.0, 0.0, 0.0])),
    ]
    for k, m in enumerate(bad, start=1):
        robot.step(DT)
        t += 10_000_000
        yaw = est.yaw
        e = est.update(t, DT, robot.joint_state(), robot.imu_sample(), m)
        assert (est.mocap_used, est.mocap_refused, est.mocap_stamp) == (1, k, first), m
        assert e.yaw == pytest.approx(yaw, abs=1e-3)
    # the stamp already used, sent again (a capture system repeating its last frame): neither used nor refused
    robot.step(DT)
    t += 10_000_000
    est.update(t, DT, robot.joint_state(), robot.imu_sample(), _mocap(robot, first))
    assert (est.mocap_used, est.mocap_refused) == (1, len(bad))
    # within the unit tolerance, and newer: used
    robot.step(DT)
    t += 10_000_000
    est.update(t, DT, robot.joint_state(), robot.imu_sample(),
               _mocap(robot, t, orientation=robot.body_state().quaternion * 1.009))
    assert (est.mocap_used, est.mocap_refused, est.mocap_stamp) == (2, len(bad), t)


def test_the_gyro_bias_is_learned_on_every_axis_and_removed_from_the_body_rate_and_the_yaw_variance_grows():
    """Standing still with a gyro biased on all three axes: the bias is learned on each, each tick's body
    rate is the gyro's reading less the bias known before the tick, and each good tick the yaw's variance
    grows by the gyro's noise and the bias's uncertainty, (GYRO_VAR + 2 bias_var) dt^2."""
    from estimate_helpers import GyroBias

    laid = GyroBias((0.01, -0.02, 0.015))
    robot = SimRobot()
    robot.set_targets(robot.joint_state().position)
    est = Estimator()
    t = 0
    for k in range(150):
        robot.step(DT)
        t += 10_000_000
        imu = laid(robot.imu_sample())
        bias, bias_var = est.bias.tolist(), est.bias_var
        yaw_var = est.att_var[2]
        e = est.update(t, DT, robot.joint_state(), imu)
        assert e.angular_velocity.tolist() == [w - b for w, b in zip(imu.angular_velocity.tolist(), bias,
                                                                       strict=True)]
        if k:
            assert e.attitude_var[2] - yaw_var == pytest.approx((GYRO_VAR + 2 * bias_var) * DT * DT, rel=1e-9)
    np.testing.assert_allclose(est.bias, laid.bias, atol=0.003)


def _pitched(t_ns: int, pitch: float, yaw: float, rate: float) -> ImuSample:
    """An IMU pitched by `pitch` and heading `yaw`, turning about the world's z at `rate` (rad/s)."""
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    q = np.array([cy * cp, -sy * sp, cy * sp, sy * cp])  # qz(yaw) qy(pitch)
    # the world's z in the body: Ry(pitch)^T z; gravity's specific force along it
    up = np.array([-np.sin(pitch), 0.0, np.cos(pitch)])
    return ImuSample(t_ns, q, rate * up, 9.81 * up)


@pytest.mark.parametrize("pitch", [0.5, -0.9])
def test_a_pitched_body_turning_about_the_vertical_has_that_yaw_rate(pitch):
    """The gyro of a body pitched by p turning at r about the world's vertical reads r (-sin p, 0, cos p):
    the estimate's yaw rate is r, not its body-z component, and its yaw advances r dt a tick; its
    accelerometer reads gravity along the same axis, which in odom is no acceleration at all."""
    robot = SimRobot()
    joints = robot.joint_state()
    est = Estimator()
    rate = 0.3
    e = est.update(10_000_000, DT, joints, _pitched(10_000_000, pitch, 0.0, rate))
    for k in range(2, 12):
        t = k * 10_000_000
        yaw0 = e.yaw
        e = est.update(t, DT, joints, _pitched(t, pitch, rate * (k - 1) * DT, rate))
        assert e.yaw_rate == pytest.approx(rate, rel=1e-9)
        assert e.yaw - yaw0 == pytest.approx(rate * DT, rel=1e-9)
        # the specific force is gravity's alone: in odom, gravity removed, no acceleration on any axis
        np.testing.assert_allclose(est.accel, [0.0, 0.0, 0.0], atol=1e-12)


def test_at_ninety_degrees_of_pitch_the_yaw_rate_is_bounded():
    """At the Euler angles' singularity (pitch exactly 90 degrees) the yaw rate divides by 1e-3, not by a
    cosine of 6e-17: large, finite, and the gyro's z over 1e-3 (its sign the roll's: at the singularity the
    quaternion reads as rolled by pi)."""
    robot = SimRobot()
    s = _pitched(10_000_000, np.pi / 2, 0.0, 0.0)
    s = ImuSample(s.t_ns, np.array([np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0]), np.array([0.0, 0.0, 0.002]),
                  s.linear_acceleration)
    e = Estimator().update(s.t_ns, DT, robot.joint_state(), s)
    assert e.pitch == np.pi / 2 and abs(e.yaw_rate) == 0.002 / 1e-3


@pytest.mark.parametrize("field", ["position", "velocity", "effort"])
def test_a_joint_state_with_a_nan_is_a_tick_without_joints(standing, field):
    """A joint reading with one NaN (or inf) is not used: the tick is one without joints (the floor's
    contacts, the legs' last knees), the attitude still the IMU's; the next good reading is used again."""
    robot, est, t = standing
    for bad in (np.nan, np.inf):
        robot.step(DT)
        t += 10_000_000
        js = robot.joint_state()
        values = getattr(js, field).copy()
        values[4] = bad
        e = est.update(t, DT, dataclasses.replace(js, **{field: values}), robot.imu_sample())
        assert e is not None and e.t_ns == t and e.contacts.tolist() == [FLOOR] * 4
        assert e.attitude_var[0] == TILT_STD_RAD ** 2 and np.all(np.isfinite(e.velocity))
    robot.step(DT)
    t += 10_000_000
    e = est.update(t, DT, robot.joint_state(), robot.imu_sample())
    assert min(e.contacts) > FLOOR
