"""Rotations: Rodrigues' formula, quaternions, the square root of a rotation, frame utilities.

Conventions (whole module)
--------------------------
theta  (..., 3)     rotation vector: angle |theta| [rad] about the unit axis theta/|theta|
Rm     (..., 3, 3)  rotation matrix acting on column vectors (v_new = Rm @ v)
q      (..., 4)     unit quaternion (w, x, y, z), scalar first, w >= 0 after :func:`quat_from_matrix`
D      (..., 3, 3)  a triad; D[..., i, :] is director D^(i+1) (rows are directors)

A triad is rotated by Rm as D_new = D @ Rm.T (each row d -> Rm d).
"""
from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = [
    "skew", "rodrigues", "rotate_frames", "quat_from_matrix", "matrix_from_quat",
    "sqrt_rotation", "rotation_vector", "orthonormalize", "cross", "rodrigues1",
    "dexp_inv",
]


def cross(a: Array, b: Array) -> Array:
    """a x b for (..., 3) arrays; cheaper than np.cross on the small arrays used per step."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


@njit(cache=True)
def rodrigues1(theta: Array) -> Array:
    """rodrigues() for one rotation vector (3,) -> (3, 3) with scalar arithmetic; compiled, so
    it serves both Python callers and numba kernels."""
    x, y, z = theta[0], theta[1], theta[2]
    a2 = x * x + y * y + z * z
    if a2 < 1e-8:
        c1 = 1.0 - a2 / 6.0 + a2 * a2 / 120.0
        c2 = 0.5 - a2 / 24.0 + a2 * a2 / 720.0
    else:
        a = np.sqrt(a2)
        c1 = np.sin(a) / a
        c2 = (1.0 - np.cos(a)) / a2
    R = np.empty((3, 3))
    R[0, 0] = 1.0 - c2 * (y * y + z * z)
    R[0, 1] = -c1 * z + c2 * x * y
    R[0, 2] = c1 * y + c2 * x * z
    R[1, 0] = c1 * z + c2 * x * y
    R[1, 1] = 1.0 - c2 * (x * x + z * z)
    R[1, 2] = -c1 * x + c2 * y * z
    R[2, 0] = -c1 * y + c2 * x * z
    R[2, 1] = c1 * x + c2 * y * z
    R[2, 2] = 1.0 - c2 * (x * x + y * y)
    return R


def skew(v: Array) -> Array:
    """Cross-product matrix [v]_x with [v]_x @ a = v x a; v (..., 3) -> (..., 3, 3)."""
    v = np.asarray(v, dtype=np.float64)
    S = np.zeros(v.shape + (3,), dtype=np.float64)
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


def rodrigues(theta: Array) -> Array:
    """Rotation matrices exp([theta]_x) (..., 3, 3) from rotation vectors theta (..., 3).

    R = I + sin(a)/a K + (1 - cos(a))/a^2 K^2 with K = [theta]_x, a = |theta|; the small-angle
    branch uses the Taylor series, so R is orthogonal to round-off for every input.
    """
    theta = np.asarray(theta, dtype=np.float64)
    a2 = np.einsum("...i,...i->...", theta, theta)
    a = np.sqrt(a2)
    small = a < 1e-4
    a_safe = np.where(small, 1.0, a)
    c1 = np.where(small, 1.0 - a2 / 6.0 + a2 * a2 / 120.0, np.sin(a_safe) / a_safe)
    c2 = np.where(small, 0.5 - a2 / 24.0 + a2 * a2 / 720.0, (1.0 - np.cos(a_safe)) / (a_safe * a_safe))
    K = skew(theta)
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + c1[..., None, None] * K + c2[..., None, None] * (K @ K)


def rotate_frames(D: Array, theta: Array) -> Array:
    """Rotate each triad D (..., 3, 3) (rows = directors) by the lab-frame rotation vector
    theta (..., 3): d -> exp([theta]_x) d. Orthonormality is kept to round-off."""
    Rm = rodrigues(theta)
    return np.einsum("...ik,...jk->...ij", D, Rm)


def quat_from_matrix(Rm: Array) -> Array:
    """Unit quaternions (..., 4) = (w, x, y, z), w >= 0, of rotation matrices (..., 3, 3).

    Shepperd's method (pick the largest of w, x, y, z to divide by), robust for all angles.
    """
    Rm = np.asarray(Rm, dtype=np.float64)
    shp = Rm.shape[:-2]
    R = Rm.reshape(-1, 3, 3)
    tr = R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2]
    cand = np.stack([tr, R[:, 0, 0], R[:, 1, 1], R[:, 2, 2]], axis=1)
    k = np.argmax(cand, axis=1)
    q = np.empty((R.shape[0], 4))
    # k == 0
    s = np.sqrt(np.maximum(1.0 + tr, 1e-300)) * 2.0
    q0 = np.stack([0.25 * s, (R[:, 2, 1] - R[:, 1, 2]) / s, (R[:, 0, 2] - R[:, 2, 0]) / s,
                   (R[:, 1, 0] - R[:, 0, 1]) / s], axis=1)
    s = np.sqrt(np.maximum(1.0 + R[:, 0, 0] - R[:, 1, 1] - R[:, 2, 2], 1e-300)) * 2.0
    q1 = np.stack([(R[:, 2, 1] - R[:, 1, 2]) / s, 0.25 * s, (R[:, 0, 1] + R[:, 1, 0]) / s,
                   (R[:, 0, 2] + R[:, 2, 0]) / s], axis=1)
    s = np.sqrt(np.maximum(1.0 + R[:, 1, 1] - R[:, 0, 0] - R[:, 2, 2], 1e-300)) * 2.0
    q2 = np.stack([(R[:, 0, 2] - R[:, 2, 0]) / s, (R[:, 0, 1] + R[:, 1, 0]) / s, 0.25 * s,
                   (R[:, 1, 2] + R[:, 2, 1]) / s], axis=1)
    s = np.sqrt(np.maximum(1.0 + R[:, 2, 2] - R[:, 0, 0] - R[:, 1, 1], 1e-300)) * 2.0
    q3 = np.stack([(R[:, 1, 0] - R[:, 0, 1]) / s, (R[:, 0, 2] + R[:, 2, 0]) / s,
                   (R[:, 1, 2] + R[:, 2, 1]) / s, 0.25 * s], axis=1)
    q = np.where((k == 0)[:, None], q0, np.where((k == 1)[:, None], q1,
                 np.where((k == 2)[:, None], q2, q3)))
    q *= np.where(q[:, :1] < 0.0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(shp + (4,))


def matrix_from_quat(q: Array) -> Array:
    """Rotation matrices (..., 3, 3) of unit quaternions q (..., 4) = (w, x, y, z)."""
    q = np.asarray(q, dtype=np.float64)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - z * w)
    R[..., 0, 2] = 2 * (x * z + y * w)
    R[..., 1, 0] = 2 * (x * y + z * w)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - x * w)
    R[..., 2, 0] = 2 * (x * z - y * w)
    R[..., 2, 1] = 2 * (y * z + x * w)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def sqrt_rotation(Rm: Array) -> Array:
    """Principal square root of rotations (..., 3, 3): same axis, half the angle.

    Quaternion form: with q the quaternion of Rm (w >= 0), sqrt(q) = (1 + q)/|1 + q|, exact for
    rotation angles below pi (docs/model.md §2).
    """
    q = quat_from_matrix(Rm)
    q = q.copy()
    q[..., 0] += 1.0
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return matrix_from_quat(q)


def dexp_inv(theta: Array, w: Array) -> Array:
    """Rates of the rotation vector theta (..., 3) of exp([theta]_x) D whose triads turn at the
    lab-frame angular velocity w (..., 3): dθ/dt = w − ½ θ × w + c(|θ|) θ × (θ × w) with
    c = (1 − (a/2) cot(a/2)) / a² (1/12 + a²/720 near 0). The charts of the implicit stages
    need it exactly: the first two terms alone are the first-order chart of a second-order
    method."""
    theta, w = np.asarray(theta, dtype=np.float64), np.asarray(w, dtype=np.float64)
    a2 = np.einsum("...i,...i->...", theta, theta)
    small = a2 < 1e-6
    a = np.sqrt(np.where(small, 1.0, a2))
    c = np.where(small, 1.0 / 12.0 + a2 / 720.0, (1.0 - 0.5 * a / np.tan(0.5 * a)) / (a * a))
    tw = np.cross(theta, w)
    return w - 0.5 * tw + c[..., None] * np.cross(theta, tw)


def rotation_vector(Rm: Array) -> Array:
    """Rotation vectors theta (..., 3) with rodrigues(theta) == Rm, |theta| <= pi (log map)."""
    q = quat_from_matrix(Rm)
    w = np.clip(q[..., 0], -1.0, 1.0)
    v = q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    ang = 2.0 * np.arctan2(s, w)
    fac = np.where(s < 1e-12, 2.0 / np.maximum(w, 1e-300), ang / np.where(s < 1e-12, 1.0, s))
    return fac[..., None] * v


def orthonormalize(D: Array) -> Array:
    """Nearest proper orthonormal triads (..., 3, 3) to D by the polar decomposition (SVD)."""
    U, _, Vt = np.linalg.svd(D)
    Q = U @ Vt
    det = np.linalg.det(Q)
    if np.any(det < 0):
        raise ValueError("orthonormalize: a triad is left-handed (det < 0)")
    return Q
