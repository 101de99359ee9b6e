"""The linear Kalman filter of the MIT Cheetah 3 and legged_control (Bledt et al. 2018; Di Carlo et al.
2018; legged_control's `LinearKalmanFilter`), written per axis.

The state is the base position and velocity and the four foot positions in the odom frame, 18 numbers; the
IMU's acceleration (rotated to odom, gravity removed) is the process input; the leg kinematics measure
each foot's position relative to the base and, for a foot on the ground, the base velocity; a foot on the
ground stays where it is and sits on the floor. A swinging foot's process noise and measurement noise are
inflated by its contact trust, so the filter lets it move and ignores what it says about the base.

With diagonal noise (the same for x, y and z, as in legged_control) nothing couples the three axes: the
18-state filter is exactly three 6-state filters (base p, base v, four feet), and x and y, which see the
same noise, share one covariance. So one tick costs a 6x6 filter for x and y together and one for z (which
alone has the foot-height measurement), about a tenth of the 18x18 one with the same estimates
(tests/test_estimate.py checks them against the 18-state filter)."""

from __future__ import annotations

import numpy as np

NF = 4  # feet
N = 2 + NF  # per axis: base position, base velocity, foot positions


class AxisFilter:
    """One or more axes that share a covariance: state (N, k) for k axes (k=2 for x and y, 1 for z)."""

    def __init__(self, axes: int, p0: float = 1e-4, v0: float = 1e-4, f0: float = 1e-4):
        self.x = np.zeros((N, axes))
        self.P = np.diag([p0, v0] + [f0] * NF)
        self._F = np.eye(N)
        self._b = np.zeros(N)

    def predict(self, dt: float, accel: np.ndarray, q_accel: float, q_foot: np.ndarray) -> None:
        """Constant acceleration over the tick (its input `accel` per axis); feet stay, with `q_foot`
        (per foot, m^2/s) process noise that is large for a foot in the air."""
        F, b = self._F, self._b
        F[0, 1] = dt
        b[0], b[1] = 0.5 * dt * dt, dt
        x = self.x
        x[0] += dt * x[1] + b[0] * accel
        x[1] += b[1] * accel
        P = F @ self.P @ F.T
        # white acceleration noise through the base's two states (the discrete Wiener process model)
        P[0, 0] += q_accel * dt ** 3 / 3.0
        P[0, 1] += q_accel * dt ** 2 / 2.0
        P[1, 0] += q_accel * dt ** 2 / 2.0
        P[1, 1] += q_accel * dt
        P[2:, 2:] += np.diag(q_foot * dt)
        self.P = P

    def update(self, H: np.ndarray, z: np.ndarray, r: np.ndarray) -> None:
        """Measurements z (m, k) = H x + noise of variance r (m,) per row, the same on every axis."""
        P = self.P
        PHt = P @ H.T
        S = H @ PHt
        S[np.diag_indices_from(S)] += r
        K = np.linalg.solve(S, PHt.T).T  # S is symmetric
        self.x += K @ (z - H @ self.x)
        IKH = np.eye(N) - K @ H
        # Joseph form: stays symmetric and positive with the large trust-scaled variances of a swing foot
        self.P = IKH @ P @ IKH.T + (K * r) @ K.T


def leg_rows(z_axis: bool) -> np.ndarray:
    """The measurement matrix of one axis: 4 relative foot positions (p - f_i), 4 base velocities, and on z
    4 foot heights (f_i)."""
    rows = []
    for i in range(NF):
        h = np.zeros(N)
        h[0], h[2 + i] = 1.0, -1.0
        rows.append(h)
    for _ in range(NF):
        h = np.zeros(N)
        h[1] = 1.0
        rows.append(h)
    if z_axis:
        for i in range(NF):
            h = np.zeros(N)
            h[2 + i] = 1.0
            rows.append(h)
    return np.array(rows)


POSITION_ROW = np.eye(N)[:1]  # an absolute base position (motion capture)
