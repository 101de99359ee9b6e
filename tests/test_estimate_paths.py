"""The estimator's less-walked paths, on a real MuJoCo robot standing at rest (dyretkit.estimate.estimator):
a tick without joints (predict on the IMU alone), a tick without the IMU, and motion capture's refusals."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest

from dyretkit.estimate import Estimator
from dyretkit.estimate.contact import FLOOR
from dyretkit.estimate.estimator import GYRO_VAR, Q_ACCEL, Q_ACCEL_NO_IMU, TILT_STD_RAD, TILT_WALK, YAW_WALK
from dyretkit.robot.physics import SimRobot
from dyretkit.robot.state import ImuSample, PoseSample

DT = 0.01


def _held_at_rest() -> SimRobot:
    """The robot with its servos holding the pose it starts in (at rest)."""
    robot = SimRobot()
    robot.set_targets(robot.joint_state().position)
    return robot


def _step(robot: SimRobot, t_ns: int) -> int:
    """One tick of physics (DT); the tick's stamp, `t_ns` a tick later."""
    robot.step(DT)
    return t_ns + 10_000_000


@pytest.fixture
def standing():
    """(robot, estimator, t_ns) after 0.5 s of a robot standing at rest with every sensor."""
    robot = _held_at_rest()
    est = Estimator()
    t = 0
    for _ in range(50):
        t = _step(robot, t)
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
        t = _step(robot, t)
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
        t = _step(robot, t)
        e = est.update(t, DT, robot.joint_state(), None)
        assert (e.roll, e.pitch, e.yaw) == (e0.roll, e0.pitch, e0.yaw)
        np.testing.assert_allclose(e.attitude_var, att + n * DT * np.array([TILT_WALK, TILT_WALK, YAW_WALK]),
                                   rtol=1e-12)
    assert np.linalg.norm(e.velocity) < 0.01 and np.linalg.norm(e.position - e0.position) < 0.002
    # the IMU back: roll and pitch are its own again (their variance its declared one), the yaw's keeps growing
    t = _step(robot, t)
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
    t = _step(robot, t)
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
        t = _step(robot, t)
        yaw = est.yaw
        e = est.update(t, DT, robot.joint_state(), robot.imu_sample(), m)
        assert (est.mocap_used, est.mocap_refused, est.mocap_stamp) == (1, k, first), m
        assert e.yaw == pytest.approx(yaw, abs=1e-3)
    # the stamp already used, sent again (a capture system repeating its last frame): neither used nor refused
    t = _step(robot, t)
    est.update(t, DT, robot.joint_state(), robot.imu_sample(), _mocap(robot, first))
    assert (est.mocap_used, est.mocap_refused) == (1, len(bad))
    # within the unit tolerance, and newer: used
    t = _step(robot, t)
    est.update(t, DT, robot.joint_state(), robot.imu_sample(),
               _mocap(robot, t, orientation=robot.body_state().quaternion * 1.009))
    assert (est.mocap_used, est.mocap_refused, est.mocap_stamp) == (2, len(bad), t)


def test_the_gyro_bias_is_learned_on_every_axis_and_removed_from_the_body_rate_and_the_yaw_variance_grows():
    """Standing still with a gyro biased on all three axes: the bias is learned on each, each tick's body
    rate is the gyro's reading less the bias known before the tick, and each good tick the yaw's variance
    grows by the gyro's noise and the bias's uncertainty, (GYRO_VAR + 2 bias_var) dt^2."""
    from estimate_helpers import GyroBias

    laid = GyroBias((0.01, -0.02, 0.015))
    robot = _held_at_rest()
    est = Estimator()
    t = 0
    for k in range(150):
        t = _step(robot, t)
        imu = laid(robot.imu_sample())
        bias, bias_var = est.bias.tolist(), est.bias_var
        yaw_var = est.att_var[2]
        e = est.update(t, DT, robot.joint_state(), imu)
        assert e.angular_velocity.tolist() == [w - b for w, b in zip(imu.angular_velocity.tolist(), bias,
                                                                       strict=True)]
        if k:
            assert e.attitude_var[2] - yaw_var == pytest.approx((GYRO_VAR + 2 * bias_var) * DT * DT, rel=1e-9)
    np.testing.assert_allclose(est.bias, laid.bias, atol=0.003)


def test_the_gyro_bias_is_learned_with_an_imu_slower_than_the_loop():
    """Decision 0035: a tick between two samples (the last one handed again, a 50 Hz IMU under the 100 Hz
    loop) reset the count of still samples, so the bias was never learned (the report's
    `gyro_bias_rad_s` stayed [0, 0, 0] at `--imu-rate 50`)."""
    from estimate_helpers import GyroBias

    laid = GyroBias((0.01, -0.02, 0.015))
    robot = _held_at_rest()
    est = Estimator()
    t, imu = 0, None
    for k in range(300):
        t = _step(robot, t)
        if k % 2 == 0:
            imu = laid(robot.imu_sample())
        est.update(t, DT, robot.joint_state(), imu)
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
        t = _step(robot, t)
        js = robot.joint_state()
        values = getattr(js, field).copy()
        values[4] = bad
        e = est.update(t, DT, dataclasses.replace(js, **{field: values}), robot.imu_sample())
        assert e is not None and e.t_ns == t and e.contacts.tolist() == [FLOOR] * 4
        assert e.attitude_var[0] == TILT_STD_RAD ** 2 and np.all(np.isfinite(e.velocity))
    t = _step(robot, t)
    e = est.update(t, DT, robot.joint_state(), robot.imu_sample())
    assert min(e.contacts) > FLOOR


STILL_CASES = {
    "still": {},
    "a joint turning forwards": {"qd": (4, 0.06)},
    "a joint turning backwards": {"qd": (7, -0.06)},
    "a joint at exactly the limit": {"qd": (2, 0.05)},
    "a joint at exactly minus the limit": {"qd": (10, -0.05)},
    "accelerating": {"f": (2.5, 1.5, 9.81)},
    "accelerating along y": {"f": (0.0, 3.0, 9.81)},
    "turning about x": {"w": (0.15, 0.0, 0.0)},
    "turning about y": {"w": (0.0, 0.15, 0.0)},
    "turning about z": {"w": (0.0, 0.0, 0.15)},
}


@pytest.mark.parametrize("case", sorted(STILL_CASES))
def test_the_bias_is_learned_only_standing_still(case):
    """The gyro's bias is learned only while every joint is slower than STILL_JOINT_RAD_S, the specific
    force is 1 g within STILL_ACCEL and the gyro (less the bias known) reads under 0.1 rad/s: break any one
    and the bias stays unknown (zero) while its variance grows by its random walk each tick. Still, it is
    learned from the tenth tick."""
    from dyretkit.estimate.estimator import _BIAS_STEP, BIAS_VAR0

    change = STILL_CASES[case]
    robot = _held_at_rest()
    robot.step(0.5)  # settled: the feet carry the body (their loads say contact)
    js = robot.joint_state()
    qd = np.zeros(12)
    if "qd" in change:
        qd[change["qd"][0]] = change["qd"][1]
    js = dataclasses.replace(js, velocity=qd)
    laid = np.array([0.01, -0.02, 0.015]) + np.array(change.get("w", (0.0, 0.0, 0.0)))
    f = np.array(change.get("f", (0.0, 0.0, 9.81)))
    est = Estimator()
    for k in range(1, 31):
        est.update(k * 10_000_000, DT, js, ImuSample(k * 10_000_000, np.array([1.0, 0.0, 0.0, 0.0]), laid, f))
        if case == "still" and k in (9, 10):  # learned from the tenth still tick (a tenth of a second) on
            assert (est.bias.tolist() == [0.0, 0.0, 0.0]) == (k == 9)
    if case == "still":
        np.testing.assert_allclose(est.bias, laid, rtol=0.2)
    else:
        assert est.bias.tolist() == [0.0, 0.0, 0.0]
        assert est.bias_var == pytest.approx(BIAS_VAR0 + 30 * _BIAS_STEP, rel=1e-12, abs=0)


def test_before_the_first_estimate_a_live_imu_without_a_usable_sample_is_waited_for():
    """The first estimate needs the IMU's attitude when the IMU is alive: a tick whose joints come without
    a usable IMU sample (a repeated one), the IMU seen good just before, gives no estimate; the next good
    sample starts it, at that sample's attitude."""
    robot = SimRobot()
    joints = robot.joint_state()
    est = Estimator()
    first = _pitched(10_000_000, 0.2, 0.0, 0.0)
    assert est.update(10_000_000, DT, None, first) is None  # no legs yet: nothing to estimate
    assert est.update(20_000_000, DT, joints, first) is None  # the same sample again: wait for a new one
    e = est.update(30_000_000, DT, joints, _pitched(30_000_000, 0.2, 0.0, 0.0))
    assert e is not None and e.pitch == pytest.approx(0.2, abs=1e-12)


def test_the_knees_and_the_contacts_are_this_ticks(standing):
    """The knee heights are this tick's legs (the estimated height plus each knee's height below the base
    for this tick's joints), not the last tick's; and the contacts read the setpoint sent: a leg the
    setpoint lifts is less likely down than the same loads with no setpoint say."""
    from dyretkit.estimate.estimator import rotation

    robot, est, t = standing
    rest = robot.joint_state().position.copy()
    for k in range(3):
        robot.set_targets(rest + 0.05 * (k + 1) * np.tile([0.0, 1.0, -1.0], 4))
        t = _step(robot, t)
        js = robot.joint_state()
        e = est.update(t, DT, js, robot.imu_sample(), None, rest)
        _, knees, _ = est.kin.legs(js.position)
        want = e.height + (knees @ rotation(e.roll, e.pitch, e.yaw).T)[:, 2]
        np.testing.assert_allclose(e.knee_heights, want, atol=1e-12)
    # the same tick, the same readings, to two copies of the estimator: one sent the rest pose, one a pose
    # that draws the front-left foot up
    robot.set_targets(rest)
    robot.step(0.3)
    t += 300_000_000
    js, imu = robot.joint_state(), robot.imu_sample()
    lifted = rest.copy()
    lifted[1], lifted[2] = rest[1] + 0.6, rest[2] - 1.2
    other, listed = copy.deepcopy(est), copy.deepcopy(est)
    down, up = other.update(t, DT, js, imu, None, rest), est.update(t, DT, js, imu, None, lifted)
    assert down.contacts[0] > 0.5 and up.contacts[0] < down.contacts[0] - 0.3
    np.testing.assert_allclose(up.contacts[1:], down.contacts[1:], atol=0.05)
    # a setpoint as a list of floats is the same setpoint
    assert listed.update(t, DT, js, imu, None, lifted.tolist()).contacts.tolist() == up.contacts.tolist()


def test_the_first_estimate_of_a_robot_standing_is_its_height_at_rest():
    """The very first tick (no filtering yet) puts the base at the height the feet say (their centres a
    foot radius above the floor), at rest: the truth's height within 5 mm, no velocity, no position."""
    robot = _held_at_rest()
    robot.step(0.5)
    e = Estimator().update(10_000_000, DT, robot.joint_state(), robot.imu_sample())
    truth = robot.body_state()
    assert e.height == pytest.approx(float(truth.position[2]), abs=0.005)
    assert np.linalg.norm(e.velocity) < 0.02 and np.linalg.norm(e.position[:2]) < 0.002
    # odom's z is the floor's height under the feet: the base starts at the truth's (0.7 mm off here)
    assert e.position[2] == pytest.approx(float(truth.position[2]), abs=0.0015)


@pytest.mark.parametrize("leg", range(4))
def test_a_foot_whose_velocity_no_one_agrees_with_keeps_the_least_trust_not_none(standing, leg):
    """A leg whose joints read 20 rad/s (its foot would move the base at metres a second) gets no vote at
    all (its agreement underflows to 0): its weight is floored at 1 / SUSPECT, the estimate stays finite
    and the three standing feet hold the base still."""
    robot, est, t = standing
    t = _step(robot, t)
    js = robot.joint_state()
    qd = js.velocity.copy()
    qd[3 * leg + 1], qd[3 * leg + 2] = 20.0, -20.0
    e = est.update(t, DT, dataclasses.replace(js, velocity=qd), robot.imu_sample())
    others = [v for i, v in enumerate(est.trust) if i != leg]
    assert est.trust[leg] == 0.0 and min(others) > 0.5
    assert np.all(np.isfinite(e.velocity)) and np.linalg.norm(e.velocity) < 0.05


def test_motion_capture_refuses_an_absurd_pose_and_a_jump_until_it_persists(standing):
    """Decision 0032: a finite 1e300 pose sent the estimate's velocity to 1e300 m/s, and a 5 m step of the
    capture (a marker swap) made a walking robot's height negative: a fall, a disarm mid-stride. Beyond
    10 km it is no pose; a jump beyond the gate is refused until it has lasted a second, then the capture is
    aligned afresh and odom does not jump."""
    robot, est, t = standing

    def tick(**change):
        nonlocal t
        robot.step(DT)
        t += 10_000_000
        return est.update(t, DT, robot.joint_state(), robot.imu_sample(), _mocap(robot, t, **change))

    tick()
    before = tick()
    assert (est.mocap_used, est.mocap_refused) == (2, 0)
    here = robot.body_state().position
    tick(position=here + 1e300)
    e = tick(position=np.array([2e4, 0.0, 0.0]))
    assert (est.mocap_used, est.mocap_refused) == (2, 2)
    np.testing.assert_allclose(e.position, before.position, atol=0.01)
    for k in range(100):  # 5 m down for 0.99 s: a glitch, refused
        e = tick(position=robot.body_state().position - 5.0)
        assert e.height > 0.3, k
    assert (est.mocap_used, est.mocap_refused, est.mocap_realigned) == (2, 102, 0)
    e = tick(position=robot.body_state().position - 5.0)  # a second: the capture's frame moved
    assert (est.mocap_used, est.mocap_realigned) == (3, 1) and e.height > 0.3
    np.testing.assert_allclose(e.position, before.position, atol=0.01)
    e = tick(position=robot.body_state().position - 5.0 + 0.001)  # aligned afresh: used, no jump
    assert est.mocap_used == 4
    np.testing.assert_allclose(e.position, before.position, atol=0.01)


def test_a_capture_drifting_in_height_within_the_gate_moves_neither_the_height_nor_the_fall_rule(standing):
    """Review of decision 0032: the jump gate refuses a step, but a capture drifting down 0.2 m/s (2 mm a
    pose, each within the gate) dragged the fused height with it, and the fall rule faulted a standing robot
    as fallen after 3.3 s (drifting up, it hid a collapse from the height and knee tests). The capture gives
    the floor's plane and the yaw; the height above the floor is the legs'."""
    from dyretkit.runtime.measure import Achieved

    robot, est, t = standing
    fall = Achieved(10)
    used = est.mocap_used
    for k in range(400):
        robot.step(DT)
        t += 10_000_000
        drift = robot.body_state().position - np.array([0.0, 0.0, 0.002 * (k + 1)])
        e = est.update(t, DT, robot.joint_state(), robot.imu_sample(), _mocap(robot, t, position=drift))
        assert not fall.fallen(e), (k, e.height)
        assert abs(e.height - robot.body_state().position[2]) < 0.03, (k, e.height)
    assert est.mocap_used > used  # still used, for x, y and yaw


def _turned_by(q: np.ndarray, angle: float) -> np.ndarray:
    """The w x y z quaternion `q` turned by `angle` about the world's z (Hamilton product qz * q)."""
    c, s = np.cos(angle / 2), np.sin(angle / 2)
    w, x, y, z = q
    return np.array([c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w])


def _capture_run(standing, heading_change, ticks):
    """Tick a standing robot with a capture whose heading is the truth's turned by `heading_change(k)`;
    the estimates' yaws, the estimator, the events it told and whether the fall rule ever fired."""
    from dyretkit.runtime.measure import Achieved

    robot, est, t = standing
    heard: list[tuple[str, dict]] = []
    est.on_event = lambda kind, info: heard.append((kind, info))
    fall, yaws, fell = Achieved(10), [], False
    for k in range(ticks):
        robot.step(DT)
        t += 10_000_000
        s = robot.body_state()
        e = est.update(t, DT, robot.joint_state(), robot.imu_sample(),
                       PoseSample(t, s.position.copy(), _turned_by(s.quaternion, heading_change(k))))
        yaws.append(e.yaw)
        fell = fell or fall.fallen(e)
    return np.unwrap(yaws), est, [h for h in heard if h[0].startswith("mocap")], fell


def test_a_capture_whose_heading_flips_turns_no_estimate_and_is_realigned_once_it_persists(standing):
    """Decision 0035: a flipped marker set (the capture's heading + pi from one pose on, its position
    right) passed the position gate and turned the estimate's yaw toward pi at the filter's gain: a turn the
    robot never made. It is refused as a yaw jump (counted, one event) until it has lasted a second, then
    the capture is aligned afresh, as for a position jump; the yaw never moves."""
    yaws, est, heard, fell = _capture_run(standing, lambda k: np.pi if k >= 20 else 0.0, 220)
    assert np.max(np.abs(yaws - yaws[0])) < 0.01 and not fell, np.max(np.abs(yaws - yaws[0]))
    assert (est.mocap_yaw_refused, est.mocap_realigned) == (100, 1)
    assert [(k, i["reason"]) for k, i in heard] == [("mocap_refused", "yaw_jump"), ("mocap_realigned", "yaw_jump")]
    assert est.stats()["mocap_yaw_refused"] == 100 and est.mocap_used == 20 + 100


def test_a_capture_whose_heading_drifts_away_from_the_gyro_is_refused_while_it_drifts(standing):
    """A heading drifting 0.3 rad/s (3 mrad a pose, far inside the jump gate) was followed by the estimate:
    a robot standing still turned 0.9 rad in 3 s. The gyro judges: the capture leaving the gyro's integral
    by more than its noise and 0.05 rad/s is refused (`yaw_drift`), never realigned while it drifts; once it
    holds still for a second it is aligned afresh and used again. The fused yaw moves by at most what the
    drift did before the refusal began."""
    yaws, est, heard, fell = _capture_run(standing, lambda k: 0.003 * min(k, 300), 450)
    assert np.max(np.abs(yaws - yaws[0])) < 0.03 and not fell, np.max(np.abs(yaws - yaws[0]))
    assert [(k, i["reason"]) for k, i in heard] == [("mocap_refused", "yaw_drift"), ("mocap_realigned", "yaw_drift")]
    assert est.mocap_realigned == 1 and est.mocap_yaw_refused > 250  # refused for the drift and the second after
    used = est.mocap_used
    assert used > 40  # before the drift was seen, and after the realignment


def test_a_capture_drifting_faster_than_the_gate_allows_is_refused_even_when_slow(standing):
    """The yaw gate's anchor moved to the newest heading every second, agreeing or not, so a drift was judged
    a second at a time against 0.05 rad of noise plus 0.05 rad/s: a capture drifting 0.08 rad/s (4.6 deg/s,
    past the 3 deg/s the gate stands for) never reached it, and the estimate turned with it (0.285 rad in
    4 s, standing still). The anchor moves only while the capture agrees with the gyro, and a refusal ends in
    a realignment only once the capture has held within the noise for its second; such a drift is refused
    once it has outgrown the noise (1.7 s here) and from then on."""
    yaws, est, heard, fell = _capture_run(standing, lambda k: 0.0008 * k, 400)
    assert est.mocap_yaw_refused > 100 and [i["reason"] for _, i in heard][:1] == ["yaw_drift"], heard
    assert np.max(np.abs(yaws - yaws[0])) < 0.12 and not fell, np.max(np.abs(yaws - yaws[0]))


def test_a_truthful_capture_of_a_steady_turn_with_a_biased_gyro_is_used(standing):
    """The other side of the gate: the gyro reads 0.03 rad/s more than the body turns (a bias not yet
    learned, inside the 0.05 rad/s the gate allows), the capture is the truth; every pose is used."""
    robot, est, t = standing
    used = est.mocap_used
    pos = robot.body_state().position.copy()
    for k in range(400):
        robot.step(DT)
        t += 10_000_000
        yaw = 0.8 * k * DT
        moving = robot.joint_state()
        moving = dataclasses.replace(moving, velocity=moving.velocity + 0.2)  # walking: no bias is learned
        est.update(t, DT, moving, _pitched(t, 0.0, yaw, 0.8 + 0.03),
                   PoseSample(t, pos.copy(), np.array([np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)])))
    assert est.mocap_used - used == 400 and est.mocap_yaw_refused == 0
