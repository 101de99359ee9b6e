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
_POSITION = np.eye(N)[:1]  # an absolute base position (motion capture)
# The four velocity rows measure the same state with diagonal noise: their inverse-variance mean, with
# the variance 1 / sum(1 / r), is the same evidence in one row (a sufficient statistic), so an update
# solves 9 rows, not 12: positions, the mean velocity, the foot heights.
# x-y have no foot-height rows (the floor says nothing of where a foot is along it): their rows are zero
# in x-y's copy of the 9 rows, with a unit variance, so they are exactly no measurement (a huge variance
# instead, 1e12, leaves S too ill-conditioned to solve well over many ticks).
_ROWS9 = [0, 1, 2, 3, 4, 8, 9, 10, 11]
H9 = np.stack([H[_ROWS9], H[_ROWS9]])
H9[0, NF + 1:] = 0.0
H9T = H9.transpose(0, 2, 1).copy()
# P's flat (N * N) indices of the process noise: the base's position/velocity block, the feet's diagonal
_Q_FLAT = np.array([0, 1, N, N + 1] + [(2 + i) * (N + 1) for i in range(NF)])


class LegFilter:
    """The filter's state `x` (N, 3): columns x, y, z; covariances `P` (2, N, N): x-y's and z's. Updated
    in place (no per-tick allocation of the state)."""

    def __init__(self, p0: float = 1e-4):
        self.x = np.zeros((N, 3))
        self.P = np.stack([np.eye(N) * p0, np.eye(N) * p0])
        self._z9 = np.zeros((9, 3))
        self._r9 = np.zeros((2, 9))

    def predict(self, dt: float, accel, q_accel: float, q_foot) -> None:
        """Constant acceleration over the tick (`accel`, odom x y z); feet stay, with `q_foot` (per foot,
        m^2/s) process noise, large for a foot in the air or sliding."""
        x, P = self.x, self.P
        a = np.asarray(accel, dtype=np.float64)
        x[0] += dt * x[1] + (0.5 * dt * dt) * a
        x[1] += dt * a
        # F P F^T with F = I + dt e0 e1^T: two row/column operations instead of two 6x6 products
        P[:, 0, :] += dt * P[:, 1, :]
        P[:, :, 0] += dt * P[:, :, 1]
        # white acceleration noise through the base's two states (the discrete Wiener process model)
        # and the feet's own, in one indexed add
        c = q_accel * dt * dt / 2.0
        P.reshape(2, N * N)[:, _Q_FLAT] += [q_accel * dt ** 3 / 3.0, c, c, q_accel * dt,
                                            *(float(v) * dt for v in q_foot)]

    def update(self, z: np.ndarray, r_xy, r_z) -> None:
        """The legs' rows `z` (M, 3) with variances per row for x-y (`r_xy`) and z (`r_z`)."""
        P, z9, r9 = self.P, self._z9, self._r9
        wxy = [1.0 / float(v) for v in r_xy[NF:2 * NF]]
        wz = [1.0 / float(v) for v in r_z[NF:2 * NF]]
        sxy, sz = sum(wxy), sum(wz)
        zv = z[NF:2 * NF]
        z9[:NF] = z[:NF]
        z9[NF, 0] = sum(w * float(v) for w, v in zip(wxy, zv[:, 0], strict=True)) / sxy
        z9[NF, 1] = sum(w * float(v) for w, v in zip(wxy, zv[:, 1], strict=True)) / sxy
        z9[NF, 2] = sum(w * float(v) for w, v in zip(wz, zv[:, 2], strict=True)) / sz
        z9[NF + 1:] = z[2 * NF:]
        r9[0, :NF], r9[1, :NF] = r_xy[:NF], r_z[:NF]
        r9[0, NF], r9[1, NF] = 1.0 / sxy, 1.0 / sz
        r9[0, NF + 1:], r9[1, NF + 1:] = 1.0, r_z[2 * NF:]  # x-y: no foot-height rows (r_xy's are ignored)
        PHt = P @ H9T  # (2, N, 9)
        S = H9 @ PHt
        S.reshape(2, 81)[:, ::10] += r9
        Kt = np.linalg.solve(S, PHt.transpose(0, 2, 1))  # (2, 9, N): S symmetric, K = P H^T S^-1 = Kt^T
        self.x[:, :2] += Kt[0].T @ (z9[:, :2] - H9[0] @ self.x[:, :2])
        self.x[:, 2] += Kt[1].T @ (z9[:, 2] - H9[1] @ self.x[:, 2])
        # K (H P) with H P taken as PHt^T: the form whose rounding keeps P symmetric (P H^T S^-1 H P as
        # (PHt Kt) lets an asymmetry double every tick until the filter diverges)
        P -= Kt.transpose(0, 2, 1) @ PHt.transpose(0, 2, 1)

    def position(self, z: np.ndarray, r: float) -> None:
        """An absolute base position (odom x y z, variance `r` on each): motion capture."""
        P = self.P
        PHt = P[:, :, :1].copy()  # (2, N, 1)
        S = P[:, :1, :1] + r
        K = PHt / S
        innov = z - self.x[0]
        self.x[:, :2] += K[0] @ innov[None, :2]
        self.x[:, 2:] += K[1] @ innov[None, 2:]
        P -= K @ PHt.transpose(0, 2, 1)
