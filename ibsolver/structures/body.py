"""Rigid cell body coupled to the fluid by penalty springs (MODEL.md section 3; paper eqs. 1-3).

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
from typing import Callable

import numpy as np
from numpy.typing import NDArray

from ibsolver.rotations import rodrigues1

Array = NDArray[np.float64]
Load = Callable[[Array, Array], tuple[Array, Array]]

__all__ = ["rigid_positions", "spring_forces", "balance_residual", "solve_rigid", "RigidSolveInfo"]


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


def solve_rigid(XB: Array, Z: Array, alpha: float, load: Load, C0: Array, R0: Array, *,
                rtol: float = 1e-14, max_iter: int = 50) -> tuple[Array, Array, RigidSolveInfo]:
    """Solve the body balance for (C, R), starting from (C0, R0).

    Parameters
    ----------
    XB : (n_B, 3) fluid-side markers [um]; Z : (n_B, 3) reference shape, sum Z = 0.
    load : callable (C, R) -> (f^B (3,), n^B (3,) about C), everything on the body except the
        springs (attachment reactions, motor counter-torque). It may depend on (C, R).
    rtol : stop when |residual| <= rtol * (alpha * sum|X^B - C| scale), i.e. round-off.

    Newton on (C, rotation increment theta), R = exp([theta]_x) R_prev, with the exact Jacobian
    of the spring terms (-alpha n_B I for C; alpha (R S - tr(R S) I) for theta) and the load's
    dependence on (C, R) left out: that converges linearly at the rate ~ (load stiffness) /
    (alpha n_B), i.e. a few iterations to round-off.
    """
    n_b = Z.shape[0]
    sumX = XB.sum(axis=0)
    S = Z.T @ XB
    C = np.array(C0, dtype=np.float64)
    R = np.array(R0, dtype=np.float64)
    scale = alpha * (np.abs(XB).sum() + n_b) * 1.0
    res = np.inf
    it = 0
    for it in range(1, max_iter + 1):
        f_ext, n_ext = load(C, R)
        r = balance_residual(C, R, sumX, S, n_b, alpha, f_ext, n_ext)
        res = float(np.abs(r).max())
        if res <= rtol * scale:
            break
        C = C + r[:3] / (alpha * n_b)
        P = R @ S
        J = alpha * (P - np.trace(P) * np.eye(3))
        dth = -np.linalg.solve(J, r[3:])
        R = rodrigues1(dth) @ R
    else:
        raise RuntimeError(f"solve_rigid: no convergence in {max_iter} iterations "
                           f"(residual {res:.3e}, scale {scale:.3e})")
    return C, R, RigidSolveInfo(it, res)
