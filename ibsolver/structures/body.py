"""Rigid cell body coupled to the fluid by penalty springs (docs/model.md §3; paper eqs. 1-3).

Two copies of the n_B surface markers: X^B (moves with the fluid) and Y^B = C + R Z (rigid,
sum_i Z_i = 0). The spring force F^B_i = alpha (X^B_i - Y^B_i) acts on Y^B_i, and -F^B_i acts on
the fluid at X^B_i. Given X^B and the rest of the load on the body (force f^B, torque n^B about C)
the balance

    0 = f^B + sum_i F^B_i,        0 = n^B + sum_i (R Z_i) x F^B_i

is solved for (C, R) every force evaluation (:func:`solve_rigid`).

Arrays: Z, XB, Y (n_B, 3) [um]; C (3,) [um]; R (3, 3) rotation (body -> lab, columns act on
vectors); forces [g um s^-2]; torques [g um^2 s^-2]; alpha [g s^-2].
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ibsolver.rotations import rodrigues1
from ibsolver.structures import contact, motor

Array = NDArray[np.float64]

__all__ = ["rigid_positions", "spring_forces", "balance_residual", "solve_rigid", "RigidSolveInfo",
           "AnchorLoad", "body_load"]


def rigid_positions(C: Array, R: Array, Z: Array) -> Array:
    """Y^B = C + R Z_i, shape (n_B, 3) [um]."""
    return C + Z @ R.T


def spring_forces(XB: Array, C: Array, R: Array, Z: Array, alpha: float) -> Array:
    """F^B (n_B, 3) = alpha (X^B - Y^B): the force on the rigid copy; the fluid gets -F^B."""
    return alpha * (XB - rigid_positions(C, R, Z))


def _levi(R: Array, S: Array) -> Array:
    """sum_i (R Z_i) x X_i = eps_abc (R S)_bc with S = Z^T X (3, 3)."""
    P = R @ S
    return np.array([P[1, 2] - P[2, 1], P[2, 0] - P[0, 2], P[0, 1] - P[1, 0]])


def balance_residual(C: Array, R: Array, sumX: Array, S: Array, n_b: int, alpha: float,
                     f_ext: Array, n_ext: Array) -> Array:
    """Residual (6,) of the body balance: [f^B + sum F^B ; n^B + sum (R Z) x F^B].

    Uses sum_i Z_i = 0, so sum F^B = alpha (sum X - n_B C) and
    sum (R Z_i) x F^B_i = alpha sum (R Z_i) x X_i (the C and R Z parts drop out exactly).
    """
    r = np.empty(6)
    r[:3] = f_ext + alpha * (sumX - n_b * C)
    r[3:] = n_ext + alpha * _levi(R, S)
    return r


@dataclass(frozen=True)
class RigidSolveInfo:
    iterations: int
    residual: float


@njit(cache=True)
def _gauss_inverse(A):
    """Inverse of a small dense matrix by Gauss-Jordan with partial pivoting (no LAPACK call:
    on a busy machine a threaded BLAS makes a 6x6 inverse cost milliseconds)."""
    n = A.shape[0]
    M = np.hstack((A.copy(), np.eye(n)))
    for c in range(n):
        p = c + np.argmax(np.abs(M[c:, c]))
        if M[p, c] == 0.0:
            raise ValueError("singular matrix")
        if p != c:
            tmp = M[c].copy()
            M[c] = M[p]
            M[p] = tmp
        M[c] /= M[c, c]
        for r in range(n):
            if r != c:
                M[r] -= M[r, c] * M[c]
    return M[:, n:].copy()


@njit(cache=True)
def _spring_residual(XB, Z, alpha, C, R, f_ext, n_ext):
    """Residual (6,) [f^B + sum F^B ; n^B + sum (R Z) x F^B], summed from the deviations
    X^B - Y^B (so its round-off is that of the spring forces), and sum |X^B - Y^B|."""
    sf0 = sf1 = sf2 = st0 = st1 = st2 = 0.0
    sdev = 0.0
    for i in range(Z.shape[0]):
        y0 = R[0, 0] * Z[i, 0] + R[0, 1] * Z[i, 1] + R[0, 2] * Z[i, 2]
        y1 = R[1, 0] * Z[i, 0] + R[1, 1] * Z[i, 1] + R[1, 2] * Z[i, 2]
        y2 = R[2, 0] * Z[i, 0] + R[2, 1] * Z[i, 1] + R[2, 2] * Z[i, 2]
        d0 = XB[i, 0] - C[0] - y0
        d1 = XB[i, 1] - C[1] - y1
        d2 = XB[i, 2] - C[2] - y2
        sf0 += d0
        sf1 += d1
        sf2 += d2
        st0 += y1 * d2 - y2 * d1
        st1 += y2 * d0 - y0 * d2
        st2 += y0 * d1 - y1 * d0
        sdev += abs(d0) + abs(d1) + abs(d2)
    r = np.empty(6)
    r[0] = f_ext[0] + alpha * sf0
    r[1] = f_ext[1] + alpha * sf1
    r[2] = f_ext[2] + alpha * sf2
    r[3] = n_ext[0] + alpha * st0
    r[4] = n_ext[1] + alpha * st1
    r[5] = n_ext[2] + alpha * st2
    return r, sdev


@njit(cache=True)
def _spring_jacobian(XB, Z, alpha, R):
    """d(residual)/d(C, theta) (6, 6) of the spring terms alone: -alpha n_B I for C and
    alpha (R S - tr(R S) I) for theta, S = Z^T X^B."""
    n_b = Z.shape[0]
    S = np.zeros((3, 3))
    for i in range(n_b):
        for a in range(3):
            for b in range(3):
                S[a, b] += Z[i, a] * XB[i, b]
    P = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            P[i, j] = R[i, 0] * S[0, j] + R[i, 1] * S[1, j] + R[i, 2] * S[2, j]
    tr = P[0, 0] + P[1, 1] + P[2, 2]
    J = np.zeros((6, 6))
    for k in range(3):
        J[k, k] = -alpha * n_b
    for i in range(3):
        for j in range(3):
            J[3 + i, 3 + j] = alpha * (P[i, j] - (tr if i == j else 0.0))
    return J


@dataclass(frozen=True)
class AnchorLoad:
    """The load of attached rods on the body, at body-fixed anchors k (the flagellar bases):
    position springs beta (X0_k − (C + R ZA_k)), orientation springs gamma (R EA_k) × D3_k and
    the motors' counter-torques, through the same functions the rods' side uses
    (:func:`ibsolver.structures.contact.attachment`, :func:`ibsolver.structures.motor.motor_torque_on_rod`).

    ZA, EA (k, 3): anchor points and unit directions in the body frame; X0, D3 (k, 3): the rods'
    first points and tangents (lab); tau (k,): motor torques; beta, gamma: the spring constants.
    """

    ZA: Array
    EA: Array
    X0: Array
    D3: Array
    tau: Array
    beta: float
    gamma: float

    def arrays(self) -> tuple:
        f = np.ascontiguousarray
        return (f(self.ZA, dtype=np.float64), f(self.EA, dtype=np.float64),
                f(self.X0, dtype=np.float64), f(self.D3, dtype=np.float64),
                f(self.tau, dtype=np.float64), float(self.beta), float(self.gamma))


_NO_ANCHORS = (np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)),
               np.zeros(0), 0.0, 0.0)


@njit(cache=True)
def _mv(R, v):
    """R @ v for a 3x3 matrix and a 3-vector (numba's @ calls BLAS: slow for tiny sizes)."""
    return np.array([R[0, 0] * v[0] + R[0, 1] * v[1] + R[0, 2] * v[2],
                     R[1, 0] * v[0] + R[1, 1] * v[1] + R[1, 2] * v[2],
                     R[2, 0] * v[0] + R[2, 1] * v[1] + R[2, 2] * v[2]])


@njit(cache=True)
def _mm(A, B):
    out = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]
    return out


@njit(cache=True)
def _load(C, R, f_ext, n_ext, ZA, EA, X0, D3, tau, beta, gamma):
    """(f^B, n^B about C): the constant part plus every anchor's reaction (minus what the
    attachment and the motor apply to the rod)."""
    f = f_ext.copy()
    n = n_ext.copy()
    for k in range(ZA.shape[0]):
        arm = _mv(R, ZA[k])
        E = _mv(R, EA[k])
        f_hat, n_hat = contact.attachment(X0[k], D3[k], C + arm, E, beta, gamma)
        f -= f_hat
        n += np.cross(arm, -f_hat) - n_hat - motor.motor_torque_on_rod(tau[k], E)
    return f, n


def body_load(C: Array, R: Array, anchors: AnchorLoad | None = None, f_ext: Array | None = None,
              n_ext: Array | None = None) -> tuple[Array, Array]:
    """(f^B (3,), n^B (3,) about C): the load that :func:`solve_rigid` balances at (C, R)."""
    return _load(np.asarray(C, float), np.asarray(R, float), *_load_args(anchors, f_ext, n_ext))


def _load_args(anchors: AnchorLoad | None, f_ext: Array | None, n_ext: Array | None) -> tuple:
    """The load's arguments of the compiled kernels: f_ext, n_ext, then the anchor arrays."""
    z = np.zeros(3)
    return (z if f_ext is None else np.asarray(f_ext, dtype=np.float64),
            z if n_ext is None else np.asarray(n_ext, dtype=np.float64),
            *(_NO_ANCHORS if anchors is None else anchors.arrays()))


def solve_rigid(XB: Array, Z: Array, alpha: float, C0: Array, R0: Array, *,
                anchors: AnchorLoad | None = None, f_ext: Array | None = None,
                n_ext: Array | None = None, rtol: float = 1e-15,
                max_iter: int = 60) -> tuple[Array, Array, RigidSolveInfo]:
    """Solve the body balance for (C, R), starting from (C0, R0): the one body solve.

    Parameters
    ----------
    XB : (n_B, 3) fluid-side markers [um]; Z : (n_B, 3) reference shape, sum Z = 0.
    anchors : the attached rods' load (depends on (C, R)); f_ext, n_ext (3,): a constant
        force and torque about C. Everything on the body except the springs.
    rtol : stop when the residual is below rtol * (|f^B| + |n^B|/l + alpha sum|X^B - Y^B|), l the
        body's RMS marker radius (plus a round-off floor), or when it stops decreasing.

    Chord-Newton on (C, rotation increment theta), R = exp([theta]_x) R_prev, compiled. The
    Jacobian is built once per call: the spring part exactly (-alpha n_B I for C; alpha (R S -
    tr(R S) I) for theta, S = Z^T X^B) plus the load's part by one-sided differences, so the
    iteration converges in a few steps even when the load is stiff; it is rebuilt at the current
    iterate whenever an iteration fails to halve the residual (a large torque turns the
    anchors' load with the pose, and a stale Jacobian then converges too slowly: seen at
    τ = −0.006 with imex). The residual is summed from
    the deviations X^B - Y^B, so its round-off is that of the spring forces, not the positions.
    """
    C, R, it, res, scale = _solve_kernel(
        np.ascontiguousarray(XB, dtype=np.float64), np.ascontiguousarray(Z, dtype=np.float64),
        float(alpha), np.array(C0, dtype=np.float64), np.array(R0, dtype=np.float64),
        float(rtol), int(max_iter), *_load_args(anchors, f_ext, n_ext))
    if it < 0:
        raise RuntimeError(f"solve_rigid: no convergence in {max_iter} iterations "
                           f"(residual {res:.3e}, scale {scale:.3e})")
    return C, R, RigidSolveInfo(it, res)


@njit(cache=True)
def _solve_kernel(XB, Z, alpha, C, R, rtol, max_iter, f0, n0, ZA, EA, X0, D3, tau, beta, gamma):
    n_b = Z.shape[0]
    ell = np.sqrt((Z * Z).sum() / n_b)
    floor = 8 * 2.220446049250313e-16 * alpha * np.sqrt(n_b) * np.abs(XB).max()
    res_prev = np.inf
    Jinv = np.zeros((6, 6))
    have_J = False
    res = scale = 0.0
    for it in range(1, max_iter + 1):
        f_ext, n_ext = _load(C, R, f0, n0, ZA, EA, X0, D3, tau, beta, gamma)
        r, sdev = _spring_residual(XB, Z, alpha, C, R, f_ext, n_ext)
        res = np.abs(r[:3]).max() + np.abs(r[3:]).max() / ell
        scale = np.abs(f_ext).max() + np.abs(n_ext).max() / ell + alpha * sdev
        if res <= rtol * scale + floor or (res >= 0.5 * res_prev and res <= 1e-10 * scale):
            return C, R, it, res, scale
        if have_J and res > 0.5 * res_prev:   # the chord stalls (the load's Jacobian has
            have_J = False                      # changed along the way): rebuild it here
        res_prev = res
        if not have_J:
            J = _spring_jacobian(XB, Z, alpha, R)
            for k in range(6):
                h = 1e-7 * ell if k < 3 else 1e-7
                dC = np.zeros(3)
                dth = np.zeros(3)
                if k < 3:
                    dC[k] = h
                else:
                    dth[k - 3] = h
                f1, n1 = _load(C + dC, _mm(rodrigues1(dth), R), f0, n0, ZA, EA, X0, D3, tau, beta,
                               gamma)
                J[:3, k] += (f1 - f_ext) / h
                J[3:, k] += (n1 - n_ext) / h
            Jinv = _gauss_inverse(J)
            have_J = True
        step = np.zeros(6)
        for i in range(6):
            for j in range(6):
                step[i] -= Jinv[i, j] * r[j]
        C = C + step[:3]
        R = _mm(rodrigues1(step[3:].copy()), R)
    return C, R, -1, res, scale
