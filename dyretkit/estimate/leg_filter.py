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
foot-height rows) as batched numpy expressions, a fraction of the 18x18 filter's cost with its estimates
(tests/test_estimate.py checks them against the 18-state filter). Every numpy call costs a microsecond or
more here, so the expressions are few and batched rather than clear and many."""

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
_H_T = H.T.copy()
_EYE = np.eye(N)


class LegFilter:
    """The filter's state `x` (N, 3): columns x, y, z; covariances `P` (2, N, N): x-y's and z's.

    The update is the information form's (P+ = (P^-1 + H^T R^-1 H)^-1, x+ = P+ (P^-1 x + H^T R^-1 z)),
    which is the covariance form's estimate, computed without inverting P: with A = I + P H^T R^-1 H,
    P+ = A^-1 P and x+ = A^-1 (x + P H^T R^-1 z), one batched solve of A for both. With diagonal R and
    these rows H^T R^-1 H is three small products, so a tick costs one batched 6x6 solve and a few
    products (a numpy call costs a microsecond or more here: the cost is the number of calls), where the
    covariance form solves a 12x12 system per axis and builds the rows' products around it. x-y have no
    foot-height rows (the floor says nothing of where a foot is along it): `r_xy`'s last four are not read.
    tests/test_estimate.py checks it against the information form written out (two inversions)."""

    def __init__(self, p0: float = 1e-4):
        self.x = np.zeros((N, 3))
        self.P = np.stack([np.eye(N) * p0, np.eye(N) * p0])
        self._F_dt = float("nan")
        self._F = np.eye(N)
        self._F_T = self._F.T
        self._zH = np.concatenate((np.zeros((M, 3)), H), axis=1)  # [z | H], z written per update
        # [I | H^T R^-1 z | H^T R^-1 H] per covariance, its last part written per update: P times it is
        # [P | P g | P J], the right-hand side and (with I added) the matrix of the update's one solve
        self._rhs = np.zeros((2, N, 2 * N + 3))
        self._rhs[:, :, :N] = _EYE

    def predict(self, dt: float, accel, q_accel: float, q_foot) -> None:
        """Constant acceleration over the tick (`accel`, odom x y z); feet stay, with `q_foot` (per foot,
        m^2/s) process noise, large for a foot in the air or sliding."""
        x = self.x
        (p0, p1, p2), (v0, v1, v2) = x[:2].tolist()
        a0, a1, a2 = accel
        h = 0.5 * dt * dt
        x[:2] = ((p0 + dt * v0 + h * a0, p1 + dt * v1 + h * a1, p2 + dt * v2 + h * a2),
                 (v0 + dt * a0, v1 + dt * a1, v2 + dt * a2))
        if dt != self._F_dt:  # F = I + dt e0 e1^T (the tick is nearly always the same)
            self._F = np.eye(N)
            self._F[0, 1] = dt
            self._F_T = self._F.T
            self._F_dt = dt
        P = self._F @ self.P @ self._F_T
        # white acceleration noise through the base's two states (the discrete Wiener process model)
        # and the feet's own: one 6x6 for both covariances (an indexed add costs more than adding zeros)
        c = q_accel * dt * dt / 2.0
        q = [0.0] * (N * N)
        q[0], q[1], q[N], q[N + 1] = q_accel * dt ** 3 / 3.0, c, c, q_accel * dt
        for i in range(NF):
            q[(2 + i) * (N + 1)] = q_foot[i] * dt
        P += np.array(q).reshape(N, N)
        self.P = P

    def update(self, z: np.ndarray, r_xy, r_z) -> None:
        """The legs' rows `z` (M, 3) with variances per row for x-y (`r_xy`) and z (`r_z`)."""
        # R^-1 per row and covariance; x-y's foot-height rows weigh nothing (they are not x-y's rows)
        rinv = np.array([[[1.0 / r for r in r_xy[:2 * NF]] + [0.0] * NF], [[1.0 / r for r in r_z]]])
        zH = self._zH
        zH[:, :3] = z
        # [g | J] = H^T R^-1 [z | H], written into its place; then P [I | g | J] = [P | P g | P J], and
        # [A | b] with A = I + P J and b = x + P g (x-y's for columns x and y, z's for z; the other
        # columns unused): one solve of A against [P | b]. The same products as each written apart.
        rhs = self._rhs
        np.matmul(_H_T * rinv, zH, out=rhs[:, :, N:])
        Pr = self.P @ rhs
        Pr[:, :, N:N + 3] += self.x
        sol = np.linalg.solve(Pr[:, :, N + 3:] + _EYE, Pr[:, :, :N + 3])
        self.P = sol[:, :, :N]
        self.x[:, :2] = sol[0, :, N:N + 2]
        self.x[:, 2] = sol[1, :, N + 2]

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
