"""The IMU noise model (robot/imu_noise.py): its statistics are the cited ones, it is seeded and
repeatable, and the loopback bus reads its IMU through it at the unit's own rate."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dyretkit.bus.base import JointCommand
from dyretkit.bus.loopback import LoopbackBus
from dyretkit.robot.imu_noise import (
    DEG,
    NOISE_FREE,
    XSENS_MTI30,
    ImuNoise,
    ImuNoiseSpec,
    SimulatedImu,
    with_rate,
)
from dyretkit.robot.state import ImuSample

LEVEL = ImuSample(0, np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.array([0.0, 0.0, 9.81]))


def _angles(q: np.ndarray) -> tuple[float, float, float]:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _run(noise: ImuNoise, n: int, truth: ImuSample = LEVEL) -> list[ImuSample]:
    return [noise.apply(truth) for _ in range(n)]


def test_the_white_noise_is_the_datasheet_density_at_the_sample_rate():
    spec = XSENS_MTI30
    out = _run(ImuNoise(spec, seed=3), 20_000)
    gyro = np.array([s.angular_velocity for s in out])
    acc = np.array([s.linear_acceleration for s in out])
    # sample-to-sample differences remove the (slowly moving) bias: var(diff) = 2 sigma^2
    g_sigma = np.std(np.diff(gyro, axis=0), axis=0) / math.sqrt(2)
    a_sigma = np.std(np.diff(acc, axis=0), axis=0) / math.sqrt(2)
    expect_g = 0.03 * DEG * math.sqrt(100.0)  # 0.3 deg/s a sample at 100 Hz
    expect_a = 80e-6 * 9.80665 * math.sqrt(100.0)
    assert np.allclose(g_sigma, expect_g, rtol=0.03), (g_sigma, expect_g)
    assert np.allclose(a_sigma, expect_a, rtol=0.03), (a_sigma, expect_a)
    assert abs(float(np.mean(acc[:, 2])) - 9.81) < 0.01  # gravity still there, the bias is micro-g


def test_the_biases_start_at_the_in_run_stability_and_wander_slowly():
    starts = np.array([ImuNoise(XSENS_MTI30, seed=s).gyro_bias for s in range(400)])
    assert np.std(starts) == pytest.approx(18.0 * DEG / 3600, rel=0.1)  # 18 deg/h
    n = ImuNoise(XSENS_MTI30, seed=1)
    b0 = np.array(n.gyro_bias)
    _run(n, 6000)  # one minute
    moved = np.abs(np.array(n.gyro_bias) - b0)
    # a random walk that moves by the stability over an hour moves about 1/sqrt(60) of it in a minute
    assert np.all(moved < 4 * 18.0 * DEG / 3600 / math.sqrt(60)), moved
    assert np.any(moved > 0)


def test_roll_and_pitch_stay_within_the_declared_error_while_yaw_drifts():
    # at 10 Hz to keep the test short: the errors' processes are set in seconds, not samples, so their
    # spread over time does not depend on the output rate
    rolls, yaws_1, yaws_10 = [], [], []
    for seed in range(40):
        noise = ImuNoise(with_rate(XSENS_MTI30, 10.0), seed=seed)
        out = _run(noise, 6000)  # ten minutes
        r, p, _ = zip(*(_angles(s.orientation) for s in out[::5]), strict=True)
        rolls += list(r) + list(p)
        yaws_1.append(_angles(out[600].orientation)[2])
        yaws_10.append(_angles(out[-1].orientation)[2])
    # roll and pitch: bounded at the datasheet's 0.2 deg std (gravity holds them), however long the run
    assert np.std(rolls) == pytest.approx(XSENS_MTI30.tilt_std, rel=0.25)
    assert XSENS_MTI30.tilt_std == pytest.approx(0.2 * DEG)
    assert np.max(np.abs(rolls)) < 5 * XSENS_MTI30.tilt_std
    # yaw: the integral of the gyro's z bias (18 deg/h std), so its spread grows with time: about
    # 0.3 deg after one minute and 3 deg after ten
    s1, s10 = np.std(yaws_1), np.std(yaws_10)
    assert s10 > 5 * s1
    assert s10 == pytest.approx(3.0 * DEG, rel=0.5)


def test_the_same_seed_gives_the_same_noise_bit_for_bit_and_another_seed_other_noise():
    a = _run(ImuNoise(seed=7), 50)
    b = _run(ImuNoise(seed=7), 50)
    c = _run(ImuNoise(seed=8), 50)
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.orientation, y.orientation) and np.array_equal(x.angular_velocity,
                                                                                y.angular_velocity)
    assert not np.array_equal(a[0].angular_velocity, c[0].angular_velocity)


def test_noise_free_is_the_truth():
    truth = ImuSample(5, np.array([0.9, 0.1, 0.2, 0.3]) / np.linalg.norm([0.9, 0.1, 0.2, 0.3]),
                      np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.0, 9.7]))
    got = ImuNoise(NOISE_FREE, seed=1).apply(truth)
    assert np.allclose(got.orientation, truth.orientation, atol=1e-15)
    assert np.array_equal(got.angular_velocity, truth.angular_velocity)
    assert np.array_equal(got.linear_acceleration, truth.linear_acceleration) and got.t_ns == 5


@pytest.mark.parametrize("field, value", [("rate_hz", 0.0), ("tilt_std", -1.0), ("bias_walk_s", math.nan)])
def test_a_spec_the_model_cannot_run_is_refused(field, value):
    with pytest.raises(ValueError, match=field):
        ImuNoise(ImuNoiseSpec(**{field: value}))


@pytest.mark.parametrize("control_hz, new_every", [(100, 1), (200, 2), (400, 4)])
def test_the_simulated_unit_samples_at_its_own_rate_whatever_the_control_rate(control_hz, new_every):
    imu = SimulatedImu(XSENS_MTI30, seed=0)
    calls = [0]

    def truth() -> ImuSample:
        calls[0] += 1
        return LEVEL

    period = round(1e9 / control_hz)
    seen = [imu.read(k * period, truth) for k in range(40)]
    assert calls[0] == 40 // new_every
    fresh = [k for k in range(1, 40) if seen[k] is not seen[k - 1]]
    assert all(b - a == new_every for a, b in zip(fresh, fresh[1:], strict=False))


def test_a_slower_control_loop_gets_the_newest_sample_and_skips_the_missed_ones():
    imu = SimulatedImu(with_rate(XSENS_MTI30, 100.0), seed=0)
    got = [imu.read(k * 20_000_000, lambda: LEVEL) for k in range(10)]  # 50 Hz loop
    assert len({id(s) for s in got}) == 10  # a new one every call
    assert imu.noise.samples == 10  # one per read: the unit's missed samples are not drawn in a burst


def _loopback_imus(seed: int, ticks: int = 60) -> tuple[list[ImuSample], list]:
    bus = LoopbackBus(seed=seed)
    out, truth = [], []
    with bus:
        rest = bus.robot.joint_state().position  # type: ignore[union-attr]
        for k in range(ticks):
            fb = bus.cycle(JointCommand((k + 1) * 10_000_000, rest))
            out.append(fb.imu)
            truth.append(bus.robot.imu_sample())  # type: ignore[union-attr]
    return out, truth


def test_loopback_reports_a_noisy_imu_reproducibly_from_its_seed():
    a, truth = _loopback_imus(seed=11)
    b, _ = _loopback_imus(seed=11)
    c, _ = _loopback_imus(seed=12)
    assert all(x is not None for x in a)
    assert all(np.array_equal(x.angular_velocity, y.angular_velocity) and np.array_equal(x.orientation, y.orientation)
               for x, y in zip(a, b, strict=True))
    assert not np.array_equal(a[-1].angular_velocity, c[-1].angular_velocity)
    # the noise is there (the white noise alone is 5 mrad/s a sample), and it is no more than noise
    err = np.array([x.angular_velocity - t.angular_velocity for x, t in zip(a, truth, strict=True)])
    assert 0.002 < np.std(err) < 0.01
    assert len({x.t_ns for x in a}) == len(a)  # one new sample a tick at 100 Hz


def test_loopback_with_a_perfect_unit_reports_the_truth():
    bus = LoopbackBus(imu_noise=NOISE_FREE)
    with bus:
        fb = bus.cycle(JointCommand(10_000_000, bus.robot.joint_state().position))  # type: ignore[union-attr]
        truth = bus.robot.imu_sample()  # type: ignore[union-attr]
    assert fb.imu is not None and np.array_equal(fb.imu.angular_velocity, truth.angular_velocity)
