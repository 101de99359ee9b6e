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

import math
import struct
from collections.abc import Sequence

import numpy as np
from numpy.lib.stride_tricks import as_strided


def public_solve(a: np.ndarray, b: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """`np.linalg.solve` written into `out`: the filter's solve on a numpy without the private one."""
    x = np.linalg.solve(a, b)
    if out is None:
        return x
    out[...] = x
    return out


try:  # the LAPACK solve np.linalg.solve calls, without its wrapper (its checks and error-state context cost
    # more than the 6x6 solves themselves: 9 against 4 us here); the same results bit for bit
    from numpy.linalg import _umath_linalg

    _gesv = _umath_linalg.solve  # float64 in, float64 out (its "dd->d" loop)
except (ImportError, AttributeError):  # pragma: no cover - a numpy without it (public_solve is tested)
    _gesv = public_solve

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


class LegFilter:
    """The filter's state `x` (N lists of x, y, z: base position, base velocity, four feet, odom frame, plain
    floats: the estimator reads it every tick); covariances `P` (2, N, N): x-y's and z's.

    The update is the information form's (P+ = (P^-1 + H^T R^-1 H)^-1), computed without inverting P: with
    A = I + P J, J = H^T R^-1 H, P+ = A^-1 P and x+ = x + A^-1 P g, g = H^T R^-1 (z - H x) (the same
    estimate as A^-1 (x + P H^T R^-1 z), written as a correction of x). J and g are written out in plain
    floats (H's rows are p - f_i, v and f_i: J has 14 non-zeros per covariance), so a tick costs the product
    [P | I] [[I | g | J], [0 | 0 | I]] = [P | P g | P J + I] of each covariance (both in one call) and one
    batched solve (a numpy call costs a microsecond or more here: the cost is the number of calls; floats go
    in and out of numpy's memory with `struct`, not lists), where the covariance form solves a 12x12 system per axis. x-y have no
    foot-height rows (the floor says nothing of where a foot is along it): `r_xy`'s last four are not read.
    tests/test_estimate.py checks it against the information form written out (two inversions)."""

    def __init__(self, p0: float = 1e-4):
        self.x: list[list[float]] = [[0.0, 0.0, 0.0] for _ in range(N)]
        # the packed buffer, per covariance: the last solve's [P+ | x's correction] row-major (N rows of N + 2),
        # then the process noise's five intensities (q_accel and the feet's) and a constant one: the next
        # predict is one product of it (`_noise_map`)
        self._packed = np.zeros((2, _ROW))
        self._packed[:, _ROW - 1] = 1.0
        self._sol = self._packed[:, :_PACKED].reshape(2, N, N + 2)  # a view: the solve writes here
        self._sol[:, :, :N] = np.eye(N) * p0
        self._P: np.ndarray | None = None  # P when it is not the packed one (predicted, set, motion capture)
        # what a tick reads of the packed buffer after a solve, as floats (`_READ`'s order): the diagonals and
        # the corrections
        self._packed_floats: tuple[float, ...] | None = None
        self._F_dt = float("nan")
        self._map = np.zeros((_ROW, 2 * N * N))
        # both covariances' [[I | g | J], [0 | 0 | I]] side by side (x-y's _COLS columns, then z's): the top
        # rows written whole per update (`_RHS`), the bottom fixed; `_rhs2` is the view per covariance
        self._rhs_wide = np.zeros((2 * N, 2 * _COLS))
        self._rhs2 = as_strided(self._rhs_wide, (2, 2 * N, _COLS), (8 * _COLS, 8 * 2 * _COLS, 8))
        self._rhs2[...] = np.concatenate((_rhs_template(), np.broadcast_to(_EYE_J, (2, N, _COLS))), axis=1)
        self._rhs = self._rhs2[:, :N]  # [I | g | J]
        # the products' buffers and their views, made once: a tick allocates and slices nothing
        self._PI_flat = np.zeros((2, 2 * N * N))  # the predict's product: per covariance [P | I], row-major
        self._PI = self._PI_flat.reshape(2, N, 2 * N)
        self._PI_rows = self._PI_flat.reshape(2 * N, 2 * N)  # x-y's [P | I] above z's
        self._Pm = self._PI[:, :, :N]  # the predicted covariances
        # the product of those two: [P_a | I] [[I | g | J]_b, [0 | 0 | I]] for both covariances a and b, of which
        # a = b are the two wanted, [P | P g | P J + I] per covariance (`_Pr`, a view of the diagonal blocks)
        self._Pr_wide = np.zeros((2 * N, 2 * _COLS))
        self._Pr = as_strided(self._Pr_wide, (2, N, _COLS), (8 * (N * 2 * _COLS + _COLS), 8 * 2 * _COLS, 8))
        self._A, self._B = self._Pr[:, :, N + 2:], self._Pr[:, :, :N + 2]

    @property
    def P(self) -> np.ndarray:
        """The covariances (2, N, N): x-y's and z's. After a predict or an update a view of one of the filter's
        buffers, valid until the next of either: copy it to keep it."""
        return self._sol[:, :, :N] if self._P is None else self._P

    @P.setter
    def P(self, value: np.ndarray) -> None:
        self._P = value
        self._packed_floats = None

    def variances(self) -> tuple[Sequence[float], Sequence[float]]:
        """The diagonals of x-y's and z's covariances, as floats (from the last solve's floats when P is its:
        slices of them)."""
        f = self._packed_floats
        if self._P is None and f is not None:
            return f[0:3 * N:3], f[3 * N::2]
        d = self.P.diagonal(0, 1, 2).tolist()
        return d[0], d[1]

    def predict(self, dt: float, accel, q_accel: float, q_foot) -> None:
        """Constant acceleration over the tick (`accel`, odom x y z); feet stay, with `q_foot` (per foot,
        m^2/s) process noise, large for a foot in the air or sliding."""
        x = self.x
        (p0, p1, p2), (v0, v1, v2) = x[0], x[1]
        a0, a1, a2 = accel
        h = 0.5 * dt * dt
        x[0] = [p0 + dt * v0 + h * a0, p1 + dt * v1 + h * a1, p2 + dt * v2 + h * a2]
        x[1] = [v0 + dt * a0, v1 + dt * a1, v2 + dt * a2]
        if dt != self._F_dt:  # the tick is nearly always the same
            self._map = _noise_map(dt)
            self._F_dt = dt
        if self._P is not None:  # a covariance not in the packed buffer: put it there
            self._sol[:, :, :N] = self._P
            self._sol[:, :, N:] = 0.0
        f0, f1, f2, f3 = q_foot
        packed = self._packed  # the noise's intensities into both rows' last five (written in place)
        _NOISE.pack_into(packed, _NOISE_AT[0], q_accel, f0, f1, f2, f3)
        _NOISE.pack_into(packed, _NOISE_AT[1], q_accel, f0, f1, f2, f3)
        # F P F^T + Q of the row-major flattened P in one product: (F kron F) vec(P) plus the noise's
        # intensities times their patterns (the discrete Wiener process model for the base, dt q per foot);
        # np.dot of 2-D arrays is the same dgemm as np.matmul's, with less of numpy's dispatch around it
        np.dot(packed, self._map, out=self._PI_flat)
        self._P, self._packed_floats = self._Pm, None

    def update(self, z, r_xy, r_z) -> None:
        """The legs' rows `z` (M rows of x y z: p - f_i, then v per foot, then f_i) with variances per row for
        x-y (`r_xy`, its last four not read) and z (`r_z`)."""
        self.correct(z[:NF], z[NF:2 * NF], [row[2] for row in z[2 * NF:]], [1.0 / r for r in r_xy[:2 * NF]],
                     [1.0 / r for r in r_z])

    def correct(self, rel, vel, heights, w_xy, w_z) -> None:
        """`update` given each row's weight (its inverse variance): the feet's positions relative to the base
        `rel` (4 of x y z), the base velocity each foot says `vel` (4 of x y z), the feet's heights (4), and
        the weights of these rows for x-y (`w_xy`: 4 positions, 4 velocities) and z (`w_z`: 4 positions, 4
        velocities, 4 heights)."""
        x = self.x
        # [I | g | J] of both covariances written as float64 into their buffer's memory in one call (zeros as
        # padding)
        _write_information(self._rhs_wide, rel, vel, heights, x, w_xy, w_z)
        # P [I | g | J] = [P | P g | P J] (+ I on the last part: A = I + P J); one solve of A against [P | P g]
        # into the packed buffer: [P+ | A^-1 P g], of which the diagonals and the corrections are read back
        if self._P is self._Pm:
            # the predicted P: [P | I] [[I | g | J], [0 | 0 | I]] per covariance, both in one 2-D product (one
            # dgemm: each wanted entry the sum of the same 2 N products in the same order as the covariance's
            # own product, so the same bits, `test_the_filters_single_product_is_the_batched_product_bit_for_bit`;
            # the two unwanted blocks cost less than a second call). The identity's products come after P's, so
            # A = P J + I is the sum an add after the product would give
            np.dot(self._PI_rows, self._rhs_wide, out=self._Pr_wide)
        else:
            Pr = np.matmul(self._sol[:, :, :N] if self._P is None else self._P, self._rhs, out=self._Pr)
            Pr += _EYE_J
        A, B = self._A, self._B
        _gesv(A, B, out=self._sol)
        self._P = None
        f = self._packed_floats = _READ.unpack_from(self._packed)
        # the corrections: per row of x-y's, columns N (x) and N + 1 (y); per row of z's, column N (`_READ`)
        (_, a0, b0, _, a1, b1, _, a2, b2, _, a3, b3, _, a4, b4, _, a5, b5,
         _, c0, _, c1, _, c2, _, c3, _, c4, _, c5) = f
        if not math.isfinite(a0 + a1 + a2 + a3 + a4 + a5 + b0 + b1 + b2 + b3 + b4 + b5
                             + c0 + c1 + c2 + c3 + c4 + c5):
            self._sol[...] = np.linalg.solve(A, B)  # what numpy's checked solve says of it (a singular A raises)
            f = self._packed_floats = _READ.unpack_from(self._packed)
            (_, a0, b0, _, a1, b1, _, a2, b2, _, a3, b3, _, a4, b4, _, a5, b5,
             _, c0, _, c1, _, c2, _, c3, _, c4, _, c5) = f
        (p0, p1, p2), (v0, v1, v2), (f00, f01, f02), (f10, f11, f12), (f20, f21, f22), (f30, f31, f32) = x
        x[:] = [[p0 + a0, p1 + b0, p2 + c0], [v0 + a1, v1 + b1, v2 + c1], [f00 + a2, f01 + b2, f02 + c2],
                [f10 + a3, f11 + b3, f12 + c3], [f20 + a4, f21 + b4, f22 + c4], [f30 + a5, f31 + b5, f32 + c5]]

    def position(self, xy: np.ndarray, r: float) -> None:
        """An absolute base position in the floor's plane (odom x y, variance `r` on each): motion capture.
        Not its height: the height above the floor is the legs' and the flat floor's (decision 0032), and a
        capture's z fused here moved the fall rule's height with it (a capture drifting down 0.2 m/s, each
        pose within the jump gate, faulted a standing robot as fallen in 3.3 s; drifting up, it hid a
        collapse from the height and knee tests)."""
        P = self.P
        PHt = P[0, :, :1]  # (N, 1): the x-y filter's
        K = PHt / (P[0, 0, 0] + r)
        innov = np.asarray(xy, dtype=np.float64)[:2] - np.array(self.x[0][:2])
        dxy = (K @ innov[None, :]).tolist()
        self.x = [[xi[0] + a[0], xi[1] + a[1], xi[2]] for xi, a in zip(self.x, dxy, strict=True)]
        P = P.copy()
        P[0] -= K @ PHt.T
        self.P = P


_COLS = 2 * N + 2  # [I | g (two columns: x and y for x-y, z and a zero for z) | J]
_PACKED = N * (N + 2)  # a solve's [P+ | correction], row-major
_ROW = _PACKED + 6  # the packed buffer's row: [P+ | correction], the five noise intensities, a one
_NOISE = struct.Struct("=5d")  # the five intensities, written into the buffer's memory (float64, native order)
_NOISE_AT = (8 * _PACKED, 8 * (_ROW + _PACKED))  # their byte offsets in each row


def _read_format() -> struct.Struct:
    """Of the packed buffer, what a tick reads (the rest skipped as padding): per row i of x-y's, P[i, i] and
    the two corrections; then per row of z's, P[i, i] and its correction."""
    at = [k * _ROW + i * (N + 2) + c for k in range(2) for i in range(N) for c in ((i, N, N + 1) if k == 0 else (i, N))]
    fmt, pos = "=", 0
    for a in at:
        fmt += f"{8 * (a - pos)}xd" if a > pos else "d"
        pos = a + 1
    return struct.Struct(fmt)


_READ = _read_format()


def _noise_map(dt: float) -> np.ndarray:
    """(_ROW, 2 N N): the packed buffer [P | correction | q_accel, q_foot | 1] to [F P F^T + Q | I] (per row
    of N + N, row-major), F = I + dt e0 e1^T: (F kron F)^T on P's entries (vec(F P F^T) = (F kron F) vec(P),
    row-major), zero on the correction's, each noise intensity's pattern (q_accel [[dt^3/3, dt^2/2], [dt^2/2,
    dt]] on the base, q_foot_i dt on foot i), and the constant one to I's ones."""
    F = np.eye(N)
    F[0, 1] = dt
    FF_T = np.kron(F, F).T
    m = np.zeros((_ROW, N, 2 * N))  # by output row and column: P's columns, then I's
    for i in range(N):
        m[i * (N + 2): i * (N + 2) + N, :, :N] = FF_T[i * N: i * N + N].reshape(N, N, N)
    for r, c in ((0, 0), (0, 1), (1, 0), (1, 1)):
        m[_PACKED, r, c] = dt ** 3 / 3.0 if r == c == 0 else (dt if r == c == 1 else dt * dt / 2.0)
    for i in range(NF):
        m[_PACKED + 1 + i, 2 + i, 2 + i] = dt
    for r in range(N):
        m[_ROW - 1, r, N + r] = 1.0
    return m.reshape(_ROW, 2 * N * N)


_G = N  # g's first column
_J = N + 2  # J's first column


def _rhs_template() -> np.ndarray:
    rhs = np.zeros((2, N, _COLS))
    rhs[:, :, :N] = np.eye(N)
    return rhs


def _written(k: int) -> list[int]:
    """Where covariance k's [I | g | J] (N rows of _COLS, row-major) is not a constant zero, in order: per row
    r, I's one, then g's (two columns for x-y, k = 0; one for z), then J's non-zeros: row 0 J[0, 0] and
    J[0, 2+i], row 1 J[1, 1], row 2+i J[2+i, 0] and J[2+i, 2+i]. `_write_information` packs its values in this
    order."""
    idx = []
    for r in range(N):
        j = [0, *(2 + i for i in range(NF))] if r == 0 else ([1] if r == 1 else [0, r])
        idx += [r * _COLS + c for c in (r, *((_G, _G + 1) if k == 0 else (_G,)), *(_J + c for c in j))]
    return idx


def _rhs_format() -> struct.Struct:
    """Both covariances' [I | g | J], side by side (the top N rows of `LegFilter._rhs_wide`: x-y's _COLS
    columns, then z's), packed whole in one call: per row, x-y's `_written` entries then z's, as float64, the
    constant zeros as padding (zero bytes); the rows of [0 | 0 | I] below are not touched."""
    at = [r * 2 * _COLS + k * _COLS + i % _COLS for r in range(N) for k in (0, 1) for i in _written(k)
          if i // _COLS == r]
    fmt, pos = "=", 0
    for a in at:
        fmt += f"{8 * (a - pos)}xd" if a > pos else "d"
        pos = a + 1
    return struct.Struct(fmt + f"{8 * (N * 2 * _COLS - pos)}x")


_RHS = _rhs_format()
# [0 | 0 | I]: below [I | g | J] in the product that gives A = P J + I, and added after the product of a P
# the predict did not make (the other columns get + 0.0)
_EYE_J = np.broadcast_to(np.concatenate((np.zeros((N, _J)), np.eye(N)), axis=1), (2, N, _COLS)).copy()


def _write_information(rhs2: np.ndarray, rel, vel, heights, x: list[list[float]], w_xy, w_z) -> None:
    """[I | g | J] for both covariances written into `rhs2` (`LegFilter._rhs_wide`, by one pack: `_RHS`; per
    row x-y's entries then z's, each in `_written`'s order: I's ones, g = H^T R^-1 (z - H x), J = H^T R^-1 H's
    non-zeros, passed as they are computed rather than through a list), written out for H's rows (p - f_i, v,
    f_i) and diagonal R (`LegFilter.correct`'s weights):
    x-y's g in two columns, z's in one; x-y have no foot-height rows. Per foot i, with a, b the x-y weights of
    its position and velocity rows, az, bz, c z's (and its height row's): e = a (z_p - (p - f_i)) (x, y; az
    for z), then x-y's g[2+i] = -e, J[2+i, 0] = J[0, 2+i] = -a, J[2+i, 2+i] = a, and z's g[2+i] = -e_z + c
    (h_i - f_iz), J's -az and az + c; g[0] sums the e, g[1] b (z_v - v), J[0, 0] the a, J[1, 1] the b. Written
    out foot by foot, the sums from 0.0 in foot order (a loop's `+=`), rather than looped: a loop's list
    building and unpacking cost more than the arithmetic."""
    (px, py, pz), (vx, vy, vz), (f0x, f0y, f0z), (f1x, f1y, f1z), (f2x, f2y, f2z), (f3x, f3y, f3z) = x
    (r0x, r0y, r0z), (r1x, r1y, r1z), (r2x, r2y, r2z), (r3x, r3y, r3z) = rel
    (u0x, u0y, u0z), (u1x, u1y, u1z), (u2x, u2y, u2z), (u3x, u3y, u3z) = vel
    h0, h1, h2, h3 = heights
    a0, a1, a2, a3, b0, b1, b2, b3 = w_xy
    az0, az1, az2, az3, bz0, bz1, bz2, bz3, c0, c1, c2, c3 = w_z
    ex0, ey0, ez0 = a0 * (r0x - (px - f0x)), a0 * (r0y - (py - f0y)), az0 * (r0z - (pz - f0z))
    ex1, ey1, ez1 = a1 * (r1x - (px - f1x)), a1 * (r1y - (py - f1y)), az1 * (r1z - (pz - f1z))
    ex2, ey2, ez2 = a2 * (r2x - (px - f2x)), a2 * (r2y - (py - f2y)), az2 * (r2z - (pz - f2z))
    ex3, ey3, ez3 = a3 * (r3x - (px - f3x)), a3 * (r3y - (py - f3y)), az3 * (r3z - (pz - f3z))
    _RHS.pack_into(
        rhs2, 0,
        # per row x-y's entries, then z's: the base's position row, its velocity row, then the feet's
        1.0, 0.0 + ex0 + ex1 + ex2 + ex3, 0.0 + ey0 + ey1 + ey2 + ey3, 0.0 + a0 + a1 + a2 + a3, -a0, -a1, -a2, -a3,
        1.0, 0.0 + ez0 + ez1 + ez2 + ez3, 0.0 + az0 + az1 + az2 + az3, -az0, -az1, -az2, -az3,
        1.0, 0.0 + b0 * (u0x - vx) + b1 * (u1x - vx) + b2 * (u2x - vx) + b3 * (u3x - vx),
        0.0 + b0 * (u0y - vy) + b1 * (u1y - vy) + b2 * (u2y - vy) + b3 * (u3y - vy), 0.0 + b0 + b1 + b2 + b3,
        1.0, 0.0 + bz0 * (u0z - vz) + bz1 * (u1z - vz) + bz2 * (u2z - vz) + bz3 * (u3z - vz),
        0.0 + bz0 + bz1 + bz2 + bz3,
        1.0, -ex0, -ey0, -a0, a0, 1.0, -ez0 + c0 * (h0 - f0z), -az0, az0 + c0,
        1.0, -ex1, -ey1, -a1, a1, 1.0, -ez1 + c1 * (h1 - f1z), -az1, az1 + c1,
        1.0, -ex2, -ey2, -a2, a2, 1.0, -ez2 + c2 * (h2 - f2z), -az2, az2 + c2,
        1.0, -ex3, -ey3, -a3, a3, 1.0, -ez3 + c3 * (h3 - f3z), -az3, az3 + c3)
