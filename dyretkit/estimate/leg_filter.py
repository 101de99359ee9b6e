"""The linear Kalman filter of the MIT Cheetah 3 and legged_control (Bledt et al. 2018; Di Carlo et al.
2018; legged_control's `LinearKalmanFilter`), written per axis.

The state is the base position and velocity and the four foot positions in the odom frame, 18 numbers; the
IMU's acceleration (rotated to odom, gravity removed) is the process input; the leg kinematics measure
each foot's position relative to the base and, for a foot on the ground, the base velocity; a foot on the
ground stays where it is and sits on the floor. A swinging or sliding foot's process and measurement noise
are inflated by its trust, so the filter lets it move and ignores what it says about the base.

With diagonal noise (the same for x, y and z, as in legged_control) nothing couples the three axes: the
18-state filter is exactly three 6-state filters (base p, base v, four feet), and x and y, which see the
same noise, share one covariance. So a tick runs two 6x6 covariances (x-y, and z, which alone has the
foot-height rows: on x-y those rows carry a variance of 1e12, i.e. nothing) as one batched numpy
expression, a fraction of the 18x18 filter's cost with its estimates (tests/test_estimate.py checks them
against the 18-state filter). Every numpy call costs a microsecond or more here, so the expressions are
few and batched rather than clear and many."""

from __future__ import annotations

import numpy as np

NF = 4  # feet
N = 2 + NF  # per axis: base position, base velocity, foot positions
M = 3 * NF  # rows: 4 relative foot positions (p - f_i), 4 base velocities, 4 foot heights (f_i)
NONE = 1e12  # the variance of a row an axis does not have (x-y's foot heights)


def measurement_matrix() -> np.ndarray:
    """(M, N): rows p - f_i, then v (once per foot), then f_i."""
    H = np.zeros((M, N))
    for i in range(NF):
        H[i, 0], H[i, 2 + i] = 1.0, -1.0
        H[NF + i, 1] = 1.0
        H[2 * NF + i, 2 + i] = 1.0
    return H


H = measurement_matrix()
_FEET = np.arange(2, N)
_POSITION = np.eye(N)[:1]  # an absolute base position (motion capture)


class LegFilter:
    """The filter's state `x` (N, 3): columns x, y, z; covariances `P` (2, N, N): x-y's and z's."""

    def __init__(self, p0: float = 1e-4):
        self.x = np.zeros((N, 3))
        self.P = np.stack([np.eye(N) * p0, np.eye(N) * p0])

    def predict(self, dt: float, accel: np.ndarray, q_accel: float, q_foot: np.ndarray) -> None:
        """Constant acceleration over the tick (`accel`, odom x y z); feet stay, with `q_foot` (per foot,
        m^2/s) process noise, large for a foot in the air or sliding."""
        x, P = self.x, self.P
        x[0] += dt * x[1] + (0.5 * dt * dt) * accel
        x[1] += dt * accel
        # F P F^T with F = I + dt e0 e1^T: two row/column operations instead of two 6x6 products
        P[:, 0, :] += dt * P[:, 1, :]
        P[:, :, 0] += dt * P[:, :, 1]
        # white acceleration noise through the base's two states (the discrete Wiener process model)
        P[:, :2, :2] += q_accel * np.array([[dt ** 3 / 3.0, dt * dt / 2.0], [dt * dt / 2.0, dt]])
        P[:, _FEET, _FEET] += q_foot * dt

    def update(self, z: np.ndarray, r_xy: np.ndarray, r_z: np.ndarray) -> None:
        """The legs' rows `z` (M, 3) with variances per row for x-y (`r_xy`) and z (`r_z`)."""
        P = self.P
        PHt = P @ H.T  # (2, N, M)
        S = H @ PHt
        S[:, np.arange(M), np.arange(M)] += np.stack([r_xy, r_z])
        K = np.linalg.solve(S, PHt.transpose(0, 2, 1)).transpose(0, 2, 1)  # S symmetric: K = P H^T S^-1
        innov = z - H @ self.x
        self.x[:, :2] += K[0] @ innov[:, :2]
        self.x[:, 2:] += K[1] @ innov[:, 2:]
        self.P = P - K @ PHt.transpose(0, 2, 1)

    def position(self, z: np.ndarray, r: float) -> None:
        """An absolute base position (odom x y z, variance `r` on each): motion capture."""
        P = self.P
        PHt = P[:, :, :1]  # (2, N, 1)
        S = P[:, :1, :1] + r
        K = PHt / S
        innov = z - self.x[0]
        self.x[:, :2] += K[0] @ innov[None, :2]
        self.x[:, 2:] += K[1] @ innov[None, 2:]
        self.P = P - K @ PHt.transpose(0, 2, 1)
