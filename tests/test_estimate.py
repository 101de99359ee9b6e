"""The state estimator (dyretkit.estimate, issue 25): the filter's algebra, what it does with bad IMU data,
and the runtime on it: on the real loopback physics, the IMU through the buses' sensor model."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from estimate_helpers import GyroBias, biased_bus, tapped

from dyretkit.bus.loopback import LoopbackBus
from dyretkit.estimate import Estimator
from dyretkit.estimate.imu_check import ACCEL_MAX, GYRO_MAX, LOST_S, REASONS, STALE_S, ImuCheck
from dyretkit.estimate.leg_filter import NONE, H, LegFilter, N
from dyretkit.library.loader import default_library_dir, load_library
from dyretkit.robot.imu_noise import XSENS_MTI30, ImuNoise, with_rate
from dyretkit.robot.physics import SimRobot
from dyretkit.robot.state import ImuSample, JointState, PoseSample
from dyretkit.robot.urdf import quat_to_rpy
from dyretkit.runtime import Runtime, RuntimeConfig, State


@pytest.fixture(scope="module")
def shipped():
    return load_library(default_library_dir())


# -- the filter ------------------------------------------------------------------------------------------

def test_the_per_axis_filter_is_the_18_state_filter():
    """With the same diagonal noise on every axis the Cheetah filter's three axes do not couple: the batched
    per-axis filter (x and y sharing one covariance) gives the 18-state filter's estimate and covariance."""
    rng = np.random.default_rng(4)
    kf = LegFilter()
    full_x = np.zeros(3 * N)
    full_P = np.kron(kf.P[0], np.eye(3))  # state order (state, axis)
    dt = 0.01
    for _ in range(30):
        a = rng.normal(size=3)
        qf = rng.uniform(1e-5, 1.0, 4)
        kf.predict(dt, a, 0.5, qf)
        F = np.eye(N)
        F[0, 1] = dt
        b = np.zeros(N)
        b[0], b[1] = 0.5 * dt * dt, dt
        Q = np.zeros((N, N))
        Q[:2, :2] = 0.5 * np.array([[dt ** 3 / 3, dt ** 2 / 2], [dt ** 2 / 2, dt]])
        Q[2:, 2:] = np.diag(qf * dt)
        F3, Q3 = np.kron(F, np.eye(3)), np.kron(Q, np.eye(3))
        full_x = F3 @ full_x + np.kron(b[:, None], np.eye(3)) @ a
        full_P = F3 @ full_P @ F3.T + Q3
        zm = rng.normal(size=(12, 3))
        r = rng.uniform(1e-5, 1e-2, 12)
        kf.update(zm, np.concatenate([r[:8], np.full(4, NONE)]), r)
        # the full filter: x and y see the first 8 rows (no foot heights), z all 12
        rows, zs, rs = [], [], []
        for k in range(3):
            for i, h in enumerate(H[:12 if k == 2 else 8]):
                row = np.zeros(3 * N)
                row[k::3] = h
                rows.append(row)
                zs.append(zm[i, k])
                rs.append(r[i])
        H3, z3, R3 = np.array(rows), np.array(zs), np.diag(rs)
        S = H3 @ full_P @ H3.T + R3
        K = full_P @ H3.T @ np.linalg.inv(S)
        full_x = full_x + K @ (z3 - H3 @ full_x)
        full_P = (np.eye(3 * N) - K @ H3) @ full_P
    np.testing.assert_allclose(np.reshape(kf.x, -1), full_x, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(kf.P[0], full_P[0::3, 0::3], rtol=1e-5, atol=1e-10)
    np.testing.assert_allclose(kf.P[1], full_P[2::3, 2::3], rtol=1e-5, atol=1e-10)


def _scaled_gap(a, b) -> float:
    """The largest difference of two arrays relative to the larger one's largest magnitude."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def test_the_filter_is_todays_information_form():
    """The one-solve filter (P+ = A^-1 P, A = I + P H^T R^-1 H) gives the two-inversion information form's
    estimate and covariance (tests/estimate_reference.py, the filter before the cost pass) to rounding, at
    the estimator's own noise levels: trusted and swinging feet, every tick different."""
    from estimate_reference import ReferenceLegFilter

    from dyretkit.estimate.estimator import R_FOOT_HEIGHT, R_FOOT_POS, R_FOOT_VEL, SUSPECT

    rng = np.random.default_rng(5)
    new, ref = LegFilter(), ReferenceLegFilter()
    for _ in range(300):
        accel = rng.normal(size=3).tolist()
        trust = np.maximum(rng.uniform(0.0, 1.0, 4), 1.0 / SUSPECT)
        q_foot = (1e-4 / trust).tolist()
        z = rng.normal(size=(12, 3)) * 0.1
        r = [R_FOOT_POS] * 4 + (R_FOOT_VEL / trust).tolist()
        r_z = r + (R_FOOT_HEIGHT / trust).tolist()
        for kf in (new, ref):
            kf.predict(0.01, accel, 0.5, q_foot)
            kf.update(z, r + [NONE] * 4, r_z)
    assert _scaled_gap(new.x, ref.x) < 1e-12 and _scaled_gap(new.x[1], ref.x[1]) < 1e-12
    assert _scaled_gap(new.P, ref.P) < 1e-12


def test_a_lockstep_walk_estimates_what_todays_filter_did():
    """The estimator's outputs over a walk (the shipped gaits on the lockstep loopback, noisy IMU) with the
    fast filter and with the filter before the cost pass, on the same inputs: equal to within 1e-11 of each
    output's largest magnitude (measured 1.7e-12 on velocity_cov, 1e-12 on velocity, 2e-15 on height and
    knees; rounding only: today's code with F P F^T reassociated moves by 7e-12)."""
    from estimate_reference import ReferenceLegFilter

    lib = load_library(default_library_dir())
    calls = []
    rt = Runtime(lib, LoopbackBus(seed=3), RuntimeConfig())
    update = rt.estimator.update

    def record(t_ns, dt, joints, imu, mocap=None, setpoint=None):
        calls.append((t_ns, dt, joints, imu, mocap, None if setpoint is None else np.array(setpoint)))
        return update(t_ns, dt, joints, imu, mocap, setpoint)

    rt.estimator.update = record  # type: ignore[method-assign]
    with rt:
        def before(t):
            rt.command(*((0.06, 0.0) if t < 1.8 else (0.05, 0.3)))
        rt.spin(3.0, before=before)
    fast, slow = Estimator(), Estimator()
    slow.kf = ReferenceLegFilter()  # type: ignore[assignment]
    fields = ("velocity", "velocity_cov", "angular_velocity", "yaw_rate", "roll", "pitch", "yaw", "attitude_var",
              "height", "height_var", "position", "position_cov", "contacts", "knee_heights")
    got = {f: [] for f in fields}
    want = {f: [] for f in fields}
    walked = 0
    for c in calls:
        a, b = fast.update(*c), slow.update(*c)
        assert (a is None) == (b is None)
        if a is None:
            continue
        walked += a.velocity[0] > 0.02
        assert a.imu_ok == b.imu_ok and a.valid == b.valid
        for f in fields:
            got[f].append(getattr(a, f))
            want[f].append(getattr(b, f))
    assert len(got["height"]) > 250 and walked > 50
    gaps = {f: _scaled_gap(got[f], want[f]) for f in fields}
    assert max(gaps.values()) < 1e-11, gaps


# -- bad IMU data ----------------------------------------------------------------------------------------

def _imu(t_ns, q=(1.0, 0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0), a=(0.0, 0.0, 9.81)):
    return ImuSample(t_ns, np.asarray(q, float), np.asarray(w, float), np.asarray(a, float))


@pytest.mark.parametrize("bad, reason", [
    (_imu(20, q=(np.nan, 0.0, 0.0, 1.0)), "not_finite"),
    (_imu(20, w=(0.0, np.inf, 0.0)), "not_finite"),
    (_imu(20, q=(1.0, 0.2, 0.0, 0.0)), "not_unit"),
    (_imu(20, a=(0.0, 9.81)), "not_finite"),  # a vector of the wrong length is not a sample either
    (_imu(20, w=(0.0, 0.0, 0.0, 0.0)), "not_finite"),
    (_imu(5), "backwards"),
    (_imu(10), "repeated"),
    (None, "missing"),
    (_imu(20, w=(0.0, 0.0, 1e300)), "out_of_range"),  # finite, but no IMU measures it
    (_imu(20, w=(-GYRO_MAX * 1.0001, 0.0, 0.0)), "out_of_range"),
    (_imu(20, w=(0.0, GYRO_MAX * 1.0001, 0.0)), "out_of_range"),
    (_imu(20, a=(ACCEL_MAX * 1.0001, 0.0, 9.81)), "out_of_range"),
    (_imu(20, a=(0.0, -ACCEL_MAX * 1.0001, 9.81)), "out_of_range"),
    (_imu(20, a=(0.0, 0.0, -1e300)), "out_of_range"),
])
def test_each_kind_of_bad_imu_sample_is_refused_and_counted(bad, reason):
    events = []
    chk = ImuCheck(lambda k, i: events.append((k, i)))
    assert chk.accept(0, _imu(10)) is not None
    assert chk.accept(10_000_000, bad) is None
    assert chk.counts[reason] == 1
    if reason not in ("repeated", "missing"):
        assert events == [("imu_invalid", {"reason": reason, "count": 1})]
    # a run of the same bad data is one event, counted each time; then stale and lost, each once
    t = 10_000_000
    while t < (LOST_S + 0.05) * 1e9:
        t += 10_000_000
        chk.accept(t, bad)
    kinds = [k for k, _ in events]
    assert kinds.count("imu_invalid") == (0 if reason in ("repeated", "missing") else 1)
    assert kinds.count("imu_stale") == 1 and kinds.count("imu_lost") == 1
    assert chk.lost(t) and chk.counts[reason] > 20


@pytest.mark.parametrize("q", [(0.0, 0.0, 1.0, 0.0), (0.0, 0.0, 0.0, 1.0), (0.5, -0.5, 0.5, -0.5),
                               (0.0, 1.0 + 0.009, 0.0, 0.0)])
def test_every_unit_quaternion_is_accepted_whichever_axis_it_turns_about(q):
    """Each component counts alike in the norm (a half turn about y or z is as unit as one about x), within
    UNIT_TOLERANCE."""
    chk = ImuCheck()
    assert chk.accept(0, _imu(10, q=q)) is not None and not chk.counts


def test_stale_and_lost_are_counted_once_per_gap_with_the_age_and_reason_they_were_declared_at():
    """Stale is *older than* STALE_S and lost *older than* LOST_S (at exactly the limit, not yet); each is
    counted and logged once per gap, with the age (rounded to 0.1 ms) and the reason of the sample that
    found it; a good sample ends the gap, and the next gap counts again."""
    events: list = []
    chk = ImuCheck(lambda k, i: events.append((k, i)))
    stale_ns, lost_ns = round(STALE_S * 1e9), round(LOST_S * 1e9)
    for gap, (start, bad, reason) in enumerate(((0, None, "missing"), (10**9, _imu(10**9 + 1, w=(np.nan, 0, 0)),
                                                                            "not_finite"))):
        assert chk.accept(start, _imu(start + 1)) is not None
        events.clear()
        assert chk.accept(start + stale_ns, bad) is None and not [k for k, _ in events if k != "imu_invalid"]
        chk.accept(start + stale_ns + 123_456, bad)  # 0.050123456 s old
        assert [e for e in events if e[0] == "imu_stale"] == [("imu_stale", {"age_s": 0.0501, "reason": reason})]
        assert chk.counts["stale"] == gap + 1
        assert not chk.lost(start + lost_ns) and chk.lost(start + lost_ns + 1)
        assert chk.accept(start + lost_ns, bad) is None and chk.counts["lost"] == gap
        chk.accept(start + lost_ns + 987_654, bad)  # 0.250987654 s old
        assert [e for e in events if e[0] == "imu_lost"] == [("imu_lost", {"age_s": 0.251, "reason": reason})]
        chk.accept(start + lost_ns + 10**7, bad)
        assert chk.counts["stale"] == gap + 1 and chk.counts["lost"] == gap + 1  # once per gap
    assert set(chk.counts) <= set(REASONS)


def test_the_estimate_grows_uncertain_without_the_imu_and_says_it_is_not_valid():
    """The estimator never keeps a silently wrong estimate: without good IMU data its covariance grows,
    `imu_ok` goes false after STALE_S and `valid` after LOST_S; good data brings it back."""
    robot = SimRobot()
    robot.set_targets(robot.joint_state().position)
    est = Estimator()
    t, dt = 0, 0.01
    for _ in range(100):
        robot.step(dt)
        t += 10_000_000
        e = est.update(t, dt, robot.joint_state(), robot.imu_sample())
    assert e is not None and e.valid and e.imu_ok
    var0, tilt0, h0 = float(e.velocity_cov[0, 0]), float(e.attitude_var[0]), e.height
    nan = dataclasses.replace(robot.imu_sample(), orientation=np.array([np.nan, 0, 0, 1.0]))
    seen = []
    for _ in range(40):
        robot.step(dt)
        t += 10_000_000
        e = est.update(t, dt, robot.joint_state(), nan)
        seen.append((e.imu_ok, e.valid, float(e.velocity_cov[0, 0])))
    assert seen[0][0] and not seen[int(STALE_S / dt) + 1][0]  # fresh for STALE_S, then not
    assert seen[int(LOST_S / dt) - 1][1] and not seen[-1][1]  # valid until LOST_S
    assert seen[-1][2] > var0 and e.attitude_var[0] > 2 * tilt0  # the covariances grew
    assert e.counts["not_finite"] == 40 and abs(e.height - h0) < 0.02  # the legs still hold the height
    for _ in range(3):
        robot.step(dt)
        t += 10_000_000
        e = est.update(t, dt, robot.joint_state(), robot.imu_sample())
    assert e.valid and e.imu_ok


def test_the_estimate_is_deterministic():
    def run():
        robot = SimRobot()
        est = Estimator()
        noise = ImuNoise(XSENS_MTI30, seed=7).apply
        out = []
        for k in range(150):
            robot.set_targets(robot.joint_state().position + 0.05 * np.sin(0.1 * k))
            robot.step(0.01)
            e = est.update(k * 10_000_000, 0.01, robot.joint_state(), noise(robot.imu_sample()))
            out.append(np.concatenate([e.velocity, e.position, [e.yaw, e.height], e.contacts]))
        return np.array(out)

    assert np.array_equal(run(), run())


# -- the runtime on the estimate -------------------------------------------------------------------------

def _walk(lib, bus, seconds, command=(0.06, 0.0), cfg=None, collect=None, **kw):
    rt = Runtime(lib, bus, cfg or RuntimeConfig(), **kw)
    with rt:
        def before(t):
            rt.command(*command)
            if collect is not None:
                collect(rt)
        rt.spin(seconds, before=before)
        return rt, rt.report()


def test_walking_on_a_noisy_biased_imu_the_estimate_follows_the_truth(shipped):
    """A shipped gait on the loopback, the IMU through its sensor model plus a 0.02 rad/s gyro bias on yaw: the
    bias is learned in the one second the robot stands while arming (about two thirds of it here: the
    ramp to rest moves the body too), so the yaw drifts less than half as fast as on the raw gyro; the
    height is within a centimetre, and the gait-cycle-averaged speed within the accuracy
    docs/estimation.md reports."""
    bus = biased_bus(LoopbackBus(seed=1), GyroBias((0.003, -0.004, 0.02)))
    rows = []

    def collect(rt):
        e, b = rt.estimate, bus.robot.body_state()
        if e is not None and rt.state == State.WALKING:
            yaw = quat_to_rpy(b.quaternion)[2]
            v = b.linear_velocity
            rows.append((e.forward_speed, v[0] * np.cos(yaw) + v[1] * np.sin(yaw), e.yaw, yaw, e.height,
                         b.position[2]))
    rt, rep = _walk(shipped, bus, 12.0, command=(0.06, 0.0), collect=collect)
    assert rep["falls"] == 0
    bias = rt.estimator.bias
    assert abs(bias[2] - 0.02) < 0.008 and abs(bias[0] - 0.003) < 0.008, bias
    a = np.array(rows)
    walked_s = len(a) / 100.0
    yaw_drift = np.angle(np.exp(1j * ((a[-1, 2] - a[0, 2]) - (a[-1, 3] - a[0, 3]))))
    assert abs(yaw_drift) < 0.45 * 0.02 * walked_s  # the raw gyro would drift 0.02 rad/s
    assert np.max(np.abs(a[:, 4] - a[:, 5])) < 0.01
    cycle = 100
    n = len(a) // cycle * cycle
    est, true = a[:n, 0].reshape(-1, cycle).mean(1), a[:n, 1].reshape(-1, cycle).mean(1)
    assert np.median(np.abs(est - true)) < 0.03


@pytest.mark.parametrize("imu_hz", [50.0, 100.0])
def test_an_imu_slower_than_the_loop_still_turns_the_yaw_as_far_as_the_robot(shipped, imu_hz):
    """Decision 0035: a tick between two IMU samples (the last one handed again) held the yaw, so at
    `--imu-rate 50` under a 100 Hz loop the estimate turned half as far as the robot (0.79 rad for 1.57 in
    8 s). Between samples the yaw goes on at the last sample's rate; at 100 Hz nothing changes."""
    bus = LoopbackBus(imu_noise=with_rate(XSENS_MTI30, imu_hz))
    rows = []

    def collect(rt):
        if rt.estimate is not None and rt.state == State.WALKING:
            rows.append((rt.estimate.yaw, quat_to_rpy(bus.robot.body_state().quaternion)[2]))
    _walk(shipped, bus, 4.0, command=(0.1, 0.3), collect=collect)
    est, true = np.unwrap(np.array(rows), axis=0)[[0, -1]].T
    turned, truly = est[1] - est[0], true[1] - true[0]
    assert truly > 0.4 and abs(turned - truly) < 0.05 * truly, (turned, truly)


def test_a_lost_imu_while_walking_ramps_to_rest_and_faults_with_its_reason(shipped):
    bus = tapped(LoopbackBus(), lambda n, fb: fb if n < 400 else dataclasses.replace(fb, imu=None))
    notices = []
    rt, rep = _walk(shipped, bus, 8.0, on_notice=notices.append)
    assert rep["final_state"] == "fault"
    assert "IMU lost" in rep["final_reason"] and "fall rule" in rep["final_reason"]
    assert rep["events"].get("imu_lost") == 1 and rep["events"].get("software_fault") == 1
    assert rep["estimate"]["imu_refused"]["missing"] > 0


def test_no_imu_at_all_runs_open_loop_and_says_so(shipped):
    bus = tapped(LoopbackBus(), lambda _n, fb: dataclasses.replace(fb, imu=None))
    notices = []
    cfg = RuntimeConfig(closed_loop=True)
    rt, rep = _walk(shipped, bus, 6.0, cfg=cfg, on_notice=notices.append)
    assert any("no IMU on this bus" in n for n in notices)
    assert rep["events"].get("no_imu") == 1 and "software_fault" not in rep["events"]
    assert rep["final_state"] != "fault" and rt.pi.samples == 0  # open loop: nothing measured


def test_motion_capture_pins_the_odom_drift(shipped):
    """With mocap (here the simulator's pose seen from a capture frame turned 0.8 rad and offset from the
    world, as a lab's fixed frame is) a gyro bias the standing phase could not learn (it starts after
    standing) does not turn into drift; the position stays the robot's (odom starts at the world's origin
    and heading here: within 1 cm of the truth), and the yaw's variance stays below the capture's own."""
    from dyretkit.estimate.estimator import R_MOCAP_YAW

    turn, offset = 0.8, np.array([1.5, -0.7, 0.2])
    c, n = math.cos(-turn), math.sin(-turn)
    frame_q = np.array([math.cos(-turn / 2), 0.0, 0.0, math.sin(-turn / 2)])

    def captured(s):
        """The truth's pose in the capture frame: p' = Rz(-turn) p + offset, q' = qz(-turn) q."""
        p, (w, x, y, z), (fw, _, _, fz) = s.position, s.quaternion, frame_q
        return PoseSample(s.t_ns, np.array([c * p[0] - n * p[1], n * p[0] + c * p[1], p[2]]) + offset,
                          np.array([fw * w - fz * z, fw * x - fz * y, fw * y + fz * x, fw * z + fz * w]))

    def run(with_mocap):
        def edit(k, fb):
            imu = fb.imu
            if imu is not None and k > 300:  # a bias that appears mid-walk
                imu = dataclasses.replace(imu, angular_velocity=imu.angular_velocity + np.array([0, 0, 0.05]))
            # test side: truth stands in for the capture system
            return dataclasses.replace(fb, imu=imu, mocap=captured(bus.robot.body_state()) if with_mocap else None)
        bus = tapped(LoopbackBus(), edit)
        rt, _ = _walk(shipped, bus, 10.0)
        s = bus.robot.body_state()
        if with_mocap:
            assert np.linalg.norm(rt.estimate.position[:2] - s.position[:2]) < 0.01, (rt.estimate.position, s)
            assert np.all(np.isfinite(rt.estimate.velocity)) and np.all(np.diag(rt.estimate.position_cov) < 1e-4)
            assert rt.estimate.attitude_var[2] < R_MOCAP_YAW
        truth = quat_to_rpy(s.quaternion)[2]
        return abs(float(np.angle(np.exp(1j * (rt.estimate.yaw - truth))))), rt.estimator.mocap_used

    drift, used = run(False)
    pinned, used_m = run(True)
    assert used == 0 and used_m > 500
    # the yaw update's gain is small (the capture's 0.5 degrees against a gyro the filter trusts), so a
    # bias it was not told of leaves a steady lag of about 0.02 rad; without mocap the yaw runs away
    assert drift > 0.15 and pinned < 0.04


def test_the_gyro_bias_is_learned_on_a_robot_standing_on_a_diagonal(shipped):
    """A robot with a short leg stands on one diagonal pair (the other two feet read 0.23): the standing
    still that learns the gyro's bias must not need four loaded feet (it did, and learned nothing there)."""
    from dyretkit.lab.scenario import load_scenario, loopback_bus

    bus = biased_bus(loopback_bus(load_scenario("short-leg"), seed=3), GyroBias((0.0, 0.0, 0.01)))
    rt = Runtime(shipped, bus, RuntimeConfig())
    with rt:
        rt.spin(1.5)  # arming: the ramp to rest, then standing
    assert abs(rt.estimator.bias[2] - 0.01) < 0.005, rt.estimator.bias


# -- the legs' closed-form kinematics: tests/test_leg_kinematics.py ----------------------------------


def test_a_stance_foot_within_the_servo_velocity_noise_keeps_its_trust_and_a_sliding_one_loses_it():
    """The slip gate is wider than the kinematic velocity's own noise (R_FOOT_VEL, 0.03 m/s std from the
    servos' velocity readings): a standing foot that reads 0.035 m/s off the others is noise and keeps
    most of its weight (at a 0.03 m/s gate it kept a quarter, and on the Xsens model's IMU low friction's
    speed p90 was 0.0102-0.012 m/s on seeds 1-2); a foot sliding at 0.2 m/s is still outvoted."""
    from dyretkit.estimate.estimator import R_FOOT_VEL

    est = Estimator()
    est.contacts = [0.98, 0.98, 0.98, 0.98]
    noisy = est._trust([(0.10, 0.0, 0.0), (0.10, 0.0, 0.0), (0.10 + 0.035, 0.0, 0.0), (0.10, 0.01, 0.0)],
                       [0.10, 0.0])
    assert min(noisy) > 0.5, noisy
    assert 1.5 * R_FOOT_VEL ** 0.5 > 0.035  # the offset is within the noise
    sliding = est._trust([(0.10, 0.0, 0.0), (0.10, 0.0, 0.0), (0.30, 0.0, 0.0), (0.10, 0.01, 0.0)], [0.10, 0.0])
    assert sliding[2] < 0.01 and min(sliding[0], sliding[1], sliding[3]) > 0.9, sliding


def test_the_odometry_covariances_are_their_blocks():
    """The log's nav_msgs/Odometry covariances (built from one list a tick): the 3x3 block of position or
    velocity, then the attitude's or the yaw rate's variance on the last three diagonal entries, zero
    elsewhere, the values' own bits (NaN, infinite, signed zeros, subnormals included)."""
    from estimate_helpers import estimate_of

    rng = np.random.default_rng(11)
    special = [np.nan, np.inf, -np.inf, -0.0, 5e-324, 1e300]
    for k in range(200):
        pos, vel, att = rng.normal(size=(3, 3)), rng.normal(size=(3, 3)), rng.uniform(0, 1, 3)
        yaw_var = float(rng.uniform(0, 1)) if k % 4 else special[k % len(special)]
        if k % 3 == 0:
            pos[k % 3, (k // 3) % 3] = special[k % len(special)]
            att[k % 3] = special[(k + 1) % len(special)]
        e = dataclasses.replace(estimate_of([1.0, 0.0, 0.0, 0.0], 0.3), position_cov=pos, velocity_cov=vel,
                                attitude_var=att, yaw_rate_var=yaw_var)
        for got, block, diag in ((e.pose_covariance(), pos, att), (e.twist_covariance(), vel, [yaw_var] * 3)):
            want = np.zeros((6, 6))
            want[:3, :3] = block
            want[[3, 4, 5], [3, 4, 5]] = diag
            assert got.shape == (6, 6) and got.dtype == np.float64
            assert got.tobytes() == want.tobytes()


def test_the_written_out_vote_is_the_pairwise_vote():
    """The trust vote written out (`estimator.vote`) is the pairwise loop it replaced, bit for bit: the
    agreement matrix, the weighted scores, the first best reference, on random feet with ties, NaN and
    infinite velocities included."""

    from dyretkit.estimate.estimator import PREDICTION_WEIGHT, SLIP_M_S, vote

    def loop(contacts, vel, predicted):  # Estimator._trust before it was written out
        w = [*contacts, PREDICTION_WEIGHT]
        cand = [(v[0], v[1]) for v in vel] + [(predicted[0], predicted[1])]
        scale = -1.0 / SLIP_M_S ** 2
        agree = [[1.0] * 5 for _ in range(5)]
        for a in range(4):
            for b in range(a + 1, 5):
                dx, dy = cand[a][0] - cand[b][0], cand[a][1] - cand[b][1]
                agree[a][b] = agree[b][a] = math.exp((dx * dx + dy * dy) * scale)
        score = [g[0] * w[0] + g[1] * w[1] + g[2] * w[2] + g[3] * w[3] + g[4] * w[4] for g in agree]
        ref = agree[score.index(max(score))]
        return [w[i] * ref[i] for i in range(4)]

    rng = np.random.default_rng(12)
    special = [math.nan, math.inf, -math.inf, 0.0, -0.0]
    for k in range(3000):
        contacts = rng.uniform(0.02, 0.98, 4).tolist()
        vel = [tuple(v) for v in (rng.normal(size=(4, 3)) * (0.02 if k % 2 else 0.2)).tolist()]
        predicted = (rng.normal(size=2) * 0.05).tolist()
        if k % 5 == 0:
            vel[k % 4] = vel[(k + 1) % 4]  # two feet agreeing exactly
        if k % 11 == 0:
            vel[k % 4] = (special[k % 5], vel[k % 4][1], 0.0)
        got, want = vote(contacts, vel, predicted), loop(contacts, vel, predicted)
        assert np.array(got).tobytes() == np.array(want).tobytes(), (contacts, vel, predicted)


def test_an_estimates_arrays_are_read_only_and_separate():
    """The estimator's arrays share one buffer (one numpy call a tick): a write into one raises rather than
    changing another field; each has its own shape."""
    from dyretkit.estimate.kinematics import LegKinematics

    kin = LegKinematics()
    rest = kin.meta.rest_pose
    est = Estimator()
    js = JointState(0, rest.copy(), np.zeros(12), np.zeros(12))
    imu = ImuSample(0, np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.array([0.0, 0.0, 9.81]))
    e = est.update(0, 0.01, js, imu, None, rest)
    assert e is not None
    shapes = {"velocity": (3,), "velocity_cov": (3, 3), "angular_velocity": (3,), "attitude_var": (3,),
              "position": (3,), "position_cov": (3, 3), "contacts": (4,), "contacts_var": (4,),
              "knee_heights": (4,)}
    before = {f: np.array(getattr(e, f)) for f in shapes}
    for f, shape in shapes.items():
        a = getattr(e, f)
        assert a.shape == shape and a.dtype == np.float64
        with pytest.raises(ValueError):
            a[(0,) * a.ndim] = 123.0
    assert all(np.array_equal(getattr(e, f), before[f]) for f in shapes)


# -- the cost passes' fast paths against their definitions ----------------------------------------------

def test_an_estimates_log_fields_are_its_own_ticks_when_read_later():
    """The estimator's `Estimate` builds its arrays (covariances, position, contacts, velocity and knees:
    the tick reads the last two as floats) when first read: read ticks later, they are still the values of
    their own tick, equal to their definitions from the filter's state at that tick (R^T v, R^T diag(P) R,
    the diagonals, c (1 - c)) and to its floats; a replace carries them."""
    from dyretkit.estimate.estimator import quat_from_rpy, rotation
    from dyretkit.estimate.kinematics import LegKinematics

    rest = LegKinematics().meta.rest_pose
    rng = np.random.default_rng(13)
    est = Estimator()
    kept = []
    for k in range(40):
        q = rest + rng.normal(size=12) * 0.02
        js = JointState(k * 10_000_000, q, rng.normal(size=12) * 0.1, rng.normal(size=12))
        quat = np.array([1.0, 0.02 * np.sin(k), 0.01, 0.0])
        imu = ImuSample(k * 10_000_000, quat / np.linalg.norm(quat), rng.normal(size=3) * 0.1,
                        np.array([0.1, 0.0, 9.81]) + rng.normal(size=3) * 0.2)
        e = est.update(k * 10_000_000, 0.01, js, imu, None, q)
        assert e is not None
        R = rotation(e.roll, e.pitch, e.yaw)
        pxy, pz = est.kf.P[0].copy(), est.kf.P[1].copy()
        c = np.array(est.contacts)
        want = {"velocity_cov": R.T @ np.diag([pxy[1, 1], pxy[1, 1], pz[1, 1]]) @ R,
                "position": np.array(est.kf.x[0]), "position_cov": np.diag([pxy[0, 0], pxy[0, 0], pz[0, 0]]),
                "contacts": c, "contacts_var": c * (1.0 - c), "attitude_var": np.array(est.att_var),
                "angular_velocity": np.array(est.omega), "velocity": R.T @ np.array(est.kf.x[1]),
                "knee_heights": np.array(e.knee_floats())}
        assert len(e.knee_floats()) == 4 and len(e.velocity_floats()) == 3
        want_q = quat_from_rpy(e.roll, e.pitch, e.yaw)
        assert e.quaternion.tobytes() == want_q.tobytes() and list(e.quaternion_wxyz) == want_q.tolist()
        kept.append((e, want))
    for e, want in kept:  # read after the estimator has moved on
        for f, w in want.items():
            got = getattr(e, f)
            if f in ("velocity_cov", "velocity"):
                np.testing.assert_allclose(got, w, rtol=0, atol=2e-16 * float(np.max(np.abs(w))) * 4)
            else:
                assert got.tobytes() == w.tobytes(), f
        assert e.velocity.tolist() == e.velocity_floats() and e.knee_heights.tolist() == e.knee_floats()
        copy = dataclasses.replace(e)
        assert all(getattr(copy, f).tobytes() == getattr(e, f).tobytes() for f in want)
        assert copy.velocity_floats() == e.velocity_floats() and copy.forward_speed == e.forward_speed
    fresh = est.last
    assert fresh is not None and fresh.position.tobytes() == np.array(est.kf.x[0]).tobytes()


def test_an_estimates_forward_speed_is_its_definitions_from_the_ticks_rotation():
    """The estimator's `Estimate` computes its forward speed from the rotation its tick computed (the tick
    reads it every tick), bit for bit the definition's (`Estimate.forward_speed`: the rotation of its roll,
    pitch and yaw made again), with and without the IMU, with motion capture moving the yaw, and after an
    angle is set."""
    from dyretkit.estimate.estimator import Estimate
    from dyretkit.estimate.kinematics import LegKinematics

    rest = LegKinematics().meta.rest_pose
    rng = np.random.default_rng(16)
    est = Estimator()
    for k in range(60):
        q = rest + rng.normal(size=12) * 0.02
        js = JointState(k * 10_000_000, q, rng.normal(size=12) * 0.1, rng.normal(size=12))
        quat = np.array([1.0, 0.02 * np.sin(k), 0.01, 0.3 + 0.01 * k])
        imu = None if k % 5 == 3 else ImuSample(k * 10_000_000, quat / np.linalg.norm(quat),
                                                rng.normal(size=3) * 0.1, np.array([0.1, 0.0, 9.81]))
        turned = np.array([0.9, 0.0, 0.0, 0.3]) / np.hypot(0.9, 0.3)
        mocap = PoseSample(k * 10_000_000, rng.normal(size=3) * 0.01, turned) if k % 7 == 6 else None
        e = est.update(k * 10_000_000, 0.01, js, imu, mocap, q)
        assert e is not None
        want = Estimate.forward_speed.fget(e)  # type: ignore[attr-defined]
        assert np.float64(e.forward_speed).tobytes() == np.float64(want).tobytes()
        e.pitch = e.pitch + 0.3  # a changed angle: its own rotation (the yaw turns both heading and velocity)
        assert np.float64(e.forward_speed).tobytes() == np.float64(Estimate.forward_speed.fget(e)).tobytes()
        assert e.forward_speed != want


def test_the_fused_contact_probabilities_are_the_three_steps():
    """`contact.probabilities` (written out for four feet) is `fuse(load_logit, phase_logit)` bit for bit:
    random loads and commanded heights, with and without a setpoint, NaN, infinite, signed-zero and clipped
    values and ties for the lowest foot included."""
    from estimate_reference import fuse, load_logit, phase_logit

    from dyretkit.estimate.contact import probabilities

    rng = np.random.default_rng(14)
    special = [np.nan, np.inf, -np.inf, 0.0, -0.0, 1e300, 3.0]
    for k in range(2000):
        loads = (rng.normal(size=4) * (2.0 if k % 2 else 20.0) + 3.0).tolist()
        feet = (rng.normal(size=4) * 0.01 - 0.2).tolist()
        if k % 7 == 0:
            loads[k % 4] = special[k % len(special)]
        if k % 11 == 0:
            feet[(k + 1) % 4] = special[(k // 11) % len(special)]
        if k % 13 == 0:  # ties for the lowest foot
            feet[(k + 2) % 4] = feet[(k + 3) % 4]
        for phase in (feet, None):
            want = fuse(load_logit(loads), None if phase is None else phase_logit(phase))
            got = probabilities(loads, phase)
            assert np.array(got).tobytes() == np.array(want).tobytes(), (loads, phase)


def test_the_filters_solve_is_numpys_and_a_singular_one_still_raises():
    """The filter calls numpy's LAPACK solve without `np.linalg.solve`'s wrapper: the same solutions bit for
    bit; a singular system (an exactly zero row of A = I + P J) still raises numpy's LinAlgError (after the
    unchecked solve's RuntimeWarning), and a
    NaN covariance gives what np.linalg.solve gives (NaN, no error)."""
    from dyretkit.estimate import leg_filter

    rng = np.random.default_rng(15)
    for _ in range(200):
        a = rng.normal(size=(2, N, N)) + 4 * np.eye(N)
        b = rng.normal(size=(2, N, N + 2))
        assert leg_filter._gesv(a, b).tobytes() == np.linalg.solve(a, b).tobytes()
        out = np.empty_like(b)  # the fallback on a numpy without the private solve: the same, into `out`
        assert leg_filter.public_solve(a, b, out=out) is out and out.tobytes() == np.linalg.solve(a, b).tobytes()
    rows = [(0.0, 0.0, 0.0)] * 4
    w_xy, w_z = [1.0] * 8, [1.0] * 12
    kf = LegFilter()
    kf.P = np.zeros((2, N, N))
    kf.P[:, 1, 1] = -0.25  # P J's row 1 is -e1 (J[1, 1] = 4): A's row 1 is zero
    # LAPACK's own warning (the unchecked solve's NaN), then numpy's error from the checked one
    with pytest.warns(RuntimeWarning, match="invalid value"), pytest.raises(np.linalg.LinAlgError):
        kf.correct(rows, rows, [0.0] * 4, w_xy, w_z)
    kf = LegFilter()
    kf.P = kf.P.copy()
    kf.P[0, 0, 0] = np.nan
    kf.correct(rows, [(0.1, 0.1, 0.1)] * 4, [0.0] * 4, w_xy, w_z)
    assert np.isnan(kf.x[0][0]) and np.isfinite(kf.x[0][2])


def test_a_run_without_a_log_builds_no_odometry_and_a_logged_one_does(monkeypatch):
    """With no recorder the tick builds nothing only a log takes (`/odom`'s covariances, the estimate's arrays);
    a recorder gets its odometry, joint states and bus health every tick as before."""
    from dyretkit.estimate import estimator
    from dyretkit.record.null import NullRecorder

    built = []
    real = estimator.Estimate.pose_covariance
    monkeypatch.setattr(estimator.Estimate, "pose_covariance", lambda self: built.append(1) or real(self))

    class Log(NullRecorder):
        def __init__(self):
            self.calls: dict[str, int] = {}

        def _seen(self, name):
            self.calls[name] = self.calls.get(name, 0) + 1

        def odom(self, t_ns, *args):
            assert args[0].shape == (3,) and args[4].shape == (6, 6)
            self._seen("odom")

        def joint_state(self, t_ns, state):
            self._seen("joint_state")

        def bus_health(self, t_ns, health):
            self._seen("bus_health")

    lib = load_library(default_library_dir())
    for recorder in (None, Log()):
        built.clear()
        rt = Runtime(lib, LoopbackBus(seed=1), RuntimeConfig(), recorder=recorder)
        with rt:
            rt.command(0.05, 0.0)
            rt.spin(0.3)
        assert rt.estimate is not None
        if recorder is None:
            assert built == [] and "_cold" in rt.estimate.__dict__  # nothing read its arrays
        else:
            ticks = len(built)
            assert ticks >= 30 and recorder.calls["odom"] == ticks and recorder.calls["joint_state"] >= ticks
            assert recorder.calls["bus_health"] >= 30


def test_the_filters_single_product_is_the_batched_product_bit_for_bit():
    """After a predict the filter multiplies both covariances by their [I | g | J] in one 2-D `np.dot` (BLAS's
    dgemm, as the batched `np.matmul` is per matrix, at less dispatch cost: x-y's [P | I] above z's, times
    their right-hand sides side by side, of which the diagonal blocks are kept); any other P (set, or motion
    capture's) takes the batched product. Each kept block is its covariance's own product bit for bit, both
    paths give the same x and P bit for bit, tick after tick, and the variances read back from the solve are
    P's diagonals."""
    rng = np.random.default_rng(21)
    fast, batched = LegFilter(), LegFilter()
    for _ in range(200):
        accel = rng.normal(size=3).tolist()
        q_foot = rng.uniform(1e-5, 1.0, 4).tolist()
        rows, vel = rng.normal(size=(4, 3)) * 0.1, rng.normal(size=(4, 3)) * 0.1
        w_xy, w_z = rng.uniform(1.0, 1e5, 8).tolist(), rng.uniform(1.0, 1e5, 12).tolist()
        heights = rng.uniform(0.0, 0.02, 4).tolist()
        for kf in (fast, batched):
            kf.predict(0.01, accel, 0.5, q_foot)
        batched.P = batched.P.copy()  # the same values, not the predicted buffer: the batched product
        for kf in (fast, batched):
            kf.correct(rows.tolist(), vel.tolist(), heights, w_xy, w_z)
        for k in range(2):  # the kept blocks: each covariance's [P | I] times its own right-hand side
            assert np.dot(fast._PI[k], fast._rhs2[k]).tobytes() == fast._Pr[k].tobytes()
        assert np.array(fast.x).tobytes() == np.array(batched.x).tobytes()
        assert fast.P.tobytes() == batched.P.tobytes()
        pxy, pz = fast.variances()
        assert list(pxy) == fast.P[0].diagonal().tolist() and list(pz) == fast.P[1].diagonal().tolist()


def test_the_packed_right_hand_side_is_i_g_and_j_of_hs_definition():
    """The filter writes both covariances' [I | g | J] whole into their buffer, side by side, in one pack
    (`leg_filter._RHS`: the written entries as float64, the constant zeros as padding, the [0 | 0 | I] rows
    below untouched): each is I, g = H^T W (z - H x) and J = H^T W H of H's rows (p - f_i, v, f_i) and the
    rows' weights W, computed here with numpy (x-y without the foot-height rows; z's g one column)."""
    from dyretkit.estimate import leg_filter

    rng = np.random.default_rng(8)
    for _ in range(50):
        kf = LegFilter()
        kf.x = rng.normal(size=(N, 3)).tolist()
        rel, vel = rng.normal(size=(4, 3)), rng.normal(size=(4, 3))
        heights = rng.normal(size=4)
        w_xy, w_z = rng.uniform(0.5, 2.0, 8), rng.uniform(0.5, 2.0, 12)
        cols = 2 * N + 2
        buf = np.full((2 * N, 2 * cols), np.nan)  # both covariances' [[I | g | J], [0 | 0 | I]] side by side
        leg_filter._write_information(buf, [tuple(r) for r in rel.tolist()], [tuple(r) for r in vel.tolist()],
                                      heights.tolist(), kf.x, w_xy.tolist(), w_z.tolist())
        assert np.isnan(buf[N:]).all()
        x = np.array(kf.x)
        for k, (rows, w) in enumerate(((8, w_xy), (12, w_z))):
            Hk, W = H[:rows], np.diag(w)
            axes = (0, 1) if k == 0 else (2,)
            z = np.concatenate([rel, vel, np.column_stack([heights] * 3)])[:rows]
            g = np.column_stack([Hk.T @ W @ (z[:, a] - Hk @ x[:, a]) for a in axes])
            want = np.zeros((N, 2 * N + 2))
            want[:, :N] = np.eye(N)
            want[:, N:N + len(axes)] = g
            want[:, N + 2:] = Hk.T @ W @ Hk
            np.testing.assert_allclose(buf[:N, k * cols:(k + 1) * cols], want, rtol=1e-12, atol=1e-12)


def test_rates_and_forces_up_to_what_the_imu_measures_are_accepted():
    """The range's edges are measurements (a CAN-relayed sample saturates exactly there)."""
    chk = ImuCheck()
    for k, (w, a) in enumerate(((GYRO_MAX, ACCEL_MAX), (-GYRO_MAX, -ACCEL_MAX))):
        assert chk.accept(k, _imu(10 + k, w=(w, w, w), a=(a, a, a))) is not None
    assert not chk.counts


def test_a_huge_finite_imu_reading_is_refused_and_the_estimate_stays_sane():
    """A finite 1e300 gyro and accelerometer (a broken driver on zenoh): refused as out of range, the
    estimator predicts through it, and the fall rule does not see a fall that never happened."""
    robot = SimRobot()
    robot.set_targets(robot.joint_state().position)
    est = Estimator()
    t = 0
    for k in range(150):
        robot.step(0.01)
        t += 10_000_000
        imu = robot.imu_sample()
        if 100 <= k < 103:
            imu = dataclasses.replace(imu, angular_velocity=np.array([1e300, 0.0, 0.0]),
                                      linear_acceleration=np.array([0.0, 1e300, 9.81]))
        e = est.update(t, 0.01, robot.joint_state(), imu)
    assert e is not None and e.valid and e.imu_ok
    assert abs(e.height - robot.body_state().position[2]) < 0.05
    assert abs(e.roll) < 0.05 and abs(e.pitch) < 0.05 and np.all(np.abs(e.velocity) < 0.05)
