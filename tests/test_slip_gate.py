"""The leg odometry's per-leg innovation gate (`estimator.SlipGate`, decision 0034): what it does to a stance
foot that slides, on the real model's kinematics and a standing MuJoCo robot's sensors."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from dyretkit.estimate.estimator import _LOW_TRUST, R_FOOT_VEL, Estimator, SlipGate, gated
from dyretkit.robot.physics import SimRobot

SLIDE = 0.15  # m/s: what p0066's feet slide at in stance (docs/random-robots.md)


def _sliding_walk(gate: SlipGate | None, ticks: int = 30) -> list[float]:
    """A standing robot whose diagonal pair (legs 0 and 3) alone reads loaded and whose joint velocities
    say both feet slide backwards at SLIDE (the base would move forwards at SLIDE if they stood): the
    estimate's forward speed per tick from the slide's first tick. The truth stands still, and the IMU
    says so."""
    robot = SimRobot()
    robot.set_targets(robot.joint_state().position)
    robot.step(0.5)
    est = Estimator(slip_gate=gate)
    t = 0
    out = []
    for k in range(100 + ticks):
        robot.step(0.01)
        t += 10_000_000
        js = robot.joint_state()
        if k >= 100:
            q, qd, eff = js.position.tolist(), js.velocity.copy(), js.effort.copy()
            poses = est.kin.leg_poses(q)
            for leg in (0, 3):  # joint rates that move the foot backwards in the body frame
                j = np.array(poses[leg][2]).reshape(3, 3)
                qd[3 * leg:3 * leg + 3] += np.linalg.solve(j, [-SLIDE, 0.0, 0.0])
            eff[3:9] = 0.0  # legs 1 and 2 read unloaded
            js = dataclasses.replace(js, velocity=qd, effort=eff)
        e = est.update(t, 0.01, js, robot.imu_sample())
        assert e is not None
        if k >= 100:
            out.append(e.forward_speed)
    return out


def test_a_pair_of_loaded_feet_sliding_together_pulls_the_gated_estimate_less_and_never_locks_it_out():
    """Two loaded feet sliding alike outvote the IMU's prediction in the vote (they agree with each other):
    without the gate the estimate reads their slide from the first tick; with it the slide is beyond the
    innovation's bound and the prediction holds that tick. A slide that persists is all the legs say, and
    the gate lets the estimate follow it within a few ticks (the prediction's variance grows): it delays,
    it does not lock the legs out (decision 0034: why that leaves p0066's bias)."""
    off, on = _sliding_walk(None), _sliding_walk(SlipGate())
    assert off[0] > 0.9 * SLIDE, off[:3]
    assert on[0] < 0.6 * SLIDE, on[:3]
    assert sum(on[:3]) < sum(off[:3]) - 0.5 * SLIDE
    assert sum(on) < sum(off)  # the bias over the slide: less with the gate
    assert abs(on[-1] - off[-1]) < 0.01 and on[-1] > 0.9 * SLIDE


def test_the_written_out_gate_is_its_definition():
    """`gated` per foot: the trust times sigma^2 / m^2 where the Mahalanobis distance m of the foot's base
    velocity from the prediction (variance p_vel + R_FOOT_VEL / trust) is beyond sigma, else unchanged; a
    foot at the least trust is left as it is."""
    rng = np.random.default_rng(5)
    for _ in range(300):
        trust = [float(x) for x in rng.choice([_LOW_TRUST, 0.3, 0.98], 4) * rng.uniform(0.5, 1.0, 4)]
        trust[int(rng.integers(4))] = _LOW_TRUST
        vel = [tuple(float(x) for x in rng.normal(0.1, 0.15, 3)) for _ in range(4)]
        pred = [float(x) for x in rng.normal(0.1, 0.05, 3)]
        p_vel, sigma = float(rng.uniform(1e-5, 5e-3)), float(rng.uniform(1.5, 4.0))
        want = []
        for t, v in zip(trust, vel, strict=True):
            if t <= _LOW_TRUST:
                want.append(t)
                continue
            m = math.hypot(v[0] - pred[0], v[1] - pred[1]) / math.sqrt(p_vel + R_FOOT_VEL / t)
            want.append(t * sigma ** 2 / m ** 2 if m > sigma else t)
        got = gated(trust, vel, pred, p_vel, sigma)
        assert np.allclose(got, want, rtol=1e-12, atol=0.0), (got, want)
        assert all(g <= t for g, t in zip(got, trust, strict=True))
