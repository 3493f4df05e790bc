"""Time integrators for the massless swimmer dX/dt = u(X, D), dD^i/dt = w(X, D) x D^i.

An integrator is a function ``step(rhs, X, D, t, dt) -> (X_new, D_new, first)`` where
``rhs(X, D, t) -> (U, W, aux)`` evaluates the velocities of all markers (U, W (N, 3); W is used
only at the rows where D lives, see ``frame_rows``) and ``first`` is the aux of the first
evaluation (the state at t, e.g. the solved body pose and the forces).

X (N, 3) [um]; D (n_F, M, 3, 3) triads of the rods, whose points are rows ``frame_rows`` of X.

* :func:`euler_step`: forward Euler, X += dt U, triads rotated by dt W (Rodrigues). The reference.
* :func:`rkc_step`: damped first-order Runge-Kutta-Chebyshev (RKC1; van der Houwen & Sommeijer
  1980, Verwer, Hundsdorfer & Sommeijer 1990). s stages, each one rhs evaluation, stability
  interval along the negative real axis ~ (2 - 4 eta/3) s^2, i.e. ~ s^2 times forward Euler's,
  with no Jacobian and no linear solve. Frames are advanced as rotation vectors theta relative to
  the frames at the start of the step (D = exp([theta]_x) D_n), combined linearly like X, and
  composed back at the end (first order in dt, like the scheme).
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from ibsolver.rotations import rotate_frames

Array = NDArray[np.float64]
Rhs = Callable[[Array, Array, float], tuple[Array, Array, Any]]

__all__ = ["euler_step", "rkc_coefficients", "rkc_step", "rkc_stability_bound"]


def _rotate(D: Array, W: Array, frame_rows: slice, scale: float) -> Array:
    nF, M = D.shape[:2]
    th = scale * W[frame_rows].reshape(nF, M, 3)
    return rotate_frames(D, th)


def euler_step(rhs: Rhs, X: Array, D: Array, t: float, dt: float, *, frame_rows: slice
               ) -> tuple[Array, Array, Any]:
    """One forward-Euler step (the paper's scheme). Returns (X + dt U, D rotated by dt W, aux)."""
    U, W, aux = rhs(X, D, t)
    return X + dt * U, _rotate(D, W, frame_rows, dt), aux


def rkc_coefficients(s: int, eta: float) -> dict[str, Array]:
    """RKC1 coefficients for s stages and damping eta: mu, nu, mu_tilde (index j = 1..s, entry 0
    unused), stage times c_j (fractions of dt), and the stability bound beta (the scheme is
    stable for real eigenvalues lambda dt in [-beta, 0])."""
    if s < 1:
        raise ValueError(f"stages: must be >= 1, got {s}")
    w0 = 1.0 + eta / s ** 2
    T = np.zeros(s + 1)
    dT = np.zeros(s + 1)
    T[0], T[1] = 1.0, w0
    dT[0], dT[1] = 0.0, 1.0
    for j in range(2, s + 1):
        T[j] = 2 * w0 * T[j - 1] - T[j - 2]
        dT[j] = 2 * T[j - 1] + 2 * w0 * dT[j - 1] - dT[j - 2]
    w1 = T[s] / dT[s]
    b = 1.0 / T
    mu = np.zeros(s + 1)
    nu = np.zeros(s + 1)
    mut = np.zeros(s + 1)
    mut[1] = w1 / w0
    for j in range(2, s + 1):
        mu[j] = 2 * w0 * b[j] / b[j - 1]
        nu[j] = -b[j] / b[j - 2]
        mut[j] = 2 * w1 * b[j] / b[j - 1]
    c = w1 * dT / T
    return {"mu": mu, "nu": nu, "mu_tilde": mut, "c": c, "beta": np.array((1.0 + w0) / w1)}


def rkc_stability_bound(s: int, eta: float) -> float:
    """beta(s, eta): RKC1 is stable for real lambda dt in [-beta, 0]; forward Euler's is 2."""
    return float(rkc_coefficients(s, eta)["beta"])


def rkc_step(rhs: Rhs, X: Array, D: Array, t: float, dt: float, *, frame_rows: slice,
             stages: int, damping: float = 0.05) -> tuple[Array, Array, Any]:
    """One RKC1 step of size dt with ``stages`` evaluations of rhs.

    Y_1 = Y_0 + mu~_1 dt F(Y_0);  Y_j = mu_j Y_{j-1} + nu_j Y_{j-2} + mu~_j dt F(Y_{j-1})
    (mu_j + nu_j = 1 for the first-order scheme), F evaluated at t + c_{j-1} dt.
    Y = (X, theta) with D = exp([theta]_x) D_0 per triad.
    """
    k = rkc_coefficients(stages, damping)
    mu, nu, mut, c = k["mu"], k["nu"], k["mu_tilde"], k["c"]
    nF, M = D.shape[:2]
    th0 = np.zeros((nF, M, 3))
    U, W, first = rhs(X, D, t)
    X_prev, th_prev = X, th0
    X_cur = X + mut[1] * dt * U
    th_cur = th0 + mut[1] * dt * W[frame_rows].reshape(nF, M, 3)
    for j in range(2, stages + 1):
        U, W, _ = rhs(X_cur, rotate_frames(D, th_cur), t + c[j - 1] * dt)
        X_new = mu[j] * X_cur + nu[j] * X_prev + mut[j] * dt * U
        th_new = mu[j] * th_cur + nu[j] * th_prev + mut[j] * dt * W[frame_rows].reshape(nF, M, 3)
        X_prev, th_prev, X_cur, th_cur = X_cur, th_cur, X_new, th_new
    return X_cur, rotate_frames(D, th_cur), first
