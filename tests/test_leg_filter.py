"""The legs' Kalman filter (dyretkit.estimate.leg_filter) where tests/test_estimate.py's oracles do not reach:
motion capture's absolute position update, and a filter used before its first predict."""

from __future__ import annotations

import numpy as np

from dyretkit.estimate.leg_filter import LegFilter, N


def _spd(rng, n: int) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return a @ a.T + 0.1 * np.eye(n)


def test_a_motion_capture_position_is_the_kalman_update_of_the_base_position():
    """`position(z, r)` is the textbook update with H = e0 for x and y on x-y's covariance, on a state whose
    every entry and a covariance whose every entry differ: the base position moves by K (z - p) and every
    other state with it, P by - K H P. z's state and covariance stay as they were, whatever the capture's
    z: the height above the floor is the legs' (decision 0032)."""
    rng = np.random.default_rng(21)
    for _ in range(20):
        kf = LegFilter()
        P = np.stack([_spd(rng, N), _spd(rng, N)])
        x = rng.normal(size=(N, 3))
        kf.x = x.tolist()
        kf.P = P.copy()
        z, r = rng.normal(size=3), float(rng.uniform(1e-3, 1.0))
        kf.position(z, r)
        want_x, want_P = x.copy(), P.copy()
        for axis in (0, 1):  # z's state and covariance stay: the height is not the capture's
            K = P[0][:, 0] / (P[0][0, 0] + r)
            want_x[:, axis] += K * (z[axis] - x[0, axis])
        want_P[0] -= np.outer(P[0][:, 0] / (P[0][0, 0] + r), P[0][0])
        np.testing.assert_allclose(np.array(kf.x), want_x, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(kf.P, want_P, rtol=1e-12, atol=1e-12)
        vxy, vz = kf.variances()
        assert np.allclose(vxy, want_P[0].diagonal(), rtol=1e-12)
        assert np.allclose(vz, want_P[1].diagonal(), rtol=1e-12)


def test_a_new_filters_variances_are_its_initial_covariances():
    """Before any predict or update the variances are the starting covariance's diagonal (p0 on each)."""
    vxy, vz = LegFilter(p0=3e-4).variances()
    assert list(vxy) == [3e-4] * N and list(vz) == [3e-4] * N


def test_updates_without_a_predict_between_are_the_information_forms():
    """A fresh filter's first update, and a second one straight after it (no predict: the covariance is the
    last solve's, not a predicted one), give the two-inversion information form's estimate and covariance
    (tests/estimate_reference.py)."""
    from estimate_reference import ReferenceLegFilter

    rng = np.random.default_rng(22)
    new, ref = LegFilter(), ReferenceLegFilter()
    for _ in range(2):
        rel, vel = rng.normal(size=(4, 3)) * 0.1, rng.normal(size=(4, 3)) * 0.1
        heights = rng.normal(size=4) * 0.01
        w_xy, w_z = rng.uniform(1.0, 1e4, 8), rng.uniform(1.0, 1e4, 12)
        for kf in (new, ref):
            kf.correct(rel, vel, heights, w_xy, w_z)
        np.testing.assert_allclose(np.array(new.x), np.array(ref.x), rtol=1e-10, atol=1e-13)
        np.testing.assert_allclose(new.P, ref.P, rtol=1e-10, atol=1e-16)
