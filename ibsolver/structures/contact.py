"""Attachment of flagella to the body (position beta, orientation gamma) and steric repulsion.

Attachment (MODEL.md section 4, paper eq. 8), for a flagellum whose first point X_0 has tangent
director D^3_0, attached at the body point Y^F with outward normal E:
    f_hat = beta (Y^F - X_0)          applied to the rod's first point (and so to the fluid there)
    n_hat = gamma (D^3_0 x E)         applied to the rod's first point
and -f_hat (at Y^F) and -n_hat are applied to the body.

Repulsion (MODEL.md section 5): a soft linear pair force of magnitude C max(1 - d/D, 0) pushing
two points apart (C [g um s^-2] is the force of one pair at contact, D [um] its range), between
  * points of different flagella,
  * points of one flagellum more than ``n_exclude`` points apart along it,
  * flagellum points with index > ``body_skip`` (s > L' = body_skip ds) and body markers.
Each pair force is equal and opposite (adds no net force and no net torque).

Arrays: points (n, 3) [um]; forces (n, 3) [g um s^-2] ON THE FLUID at those points.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = ["attachment", "RepulsionParams", "repulsion_forces"]


def attachment(X0: Array, D3_0: Array, YF: Array, E: Array, beta: float,
               gamma: float) -> tuple[Array, Array]:
    """(f_hat, n_hat), each (3,) or (n_F, 3): the attachment force [g um s^-2] and torque
    [g um^2 s^-2] applied to the rod's first point; the body gets minus both."""
    return beta * (YF - X0), gamma * np.cross(D3_0, E)


@dataclass(frozen=True)
class RepulsionParams:
    """Steric repulsion: strength C [g um s^-2] (pair force at contact), range D [um],
    ``n_exclude`` same-flagellum neighbours skipped on each side, ``body_skip`` first points of
    each flagellum that do not feel the body (the paper's L' = 5 ds)."""

    strength: float
    range: float
    n_exclude: int
    body_skip: int = 5

    def __post_init__(self) -> None:
        if not (self.strength >= 0 and np.isfinite(self.strength)):
            raise ValueError(f"strength: must be >= 0, got {self.strength}")
        if not (self.range > 0 and np.isfinite(self.range)):
            raise ValueError(f"range: must be > 0, got {self.range}")
        if self.n_exclude < 0 or self.body_skip < 0:
            raise ValueError(f"n_exclude/body_skip: must be >= 0, got {self.n_exclude}, {self.body_skip}")


@njit(cache=True)
def _pair(xa, xb, C, D, fa, fb):
    dx = xa[0] - xb[0]
    dy = xa[1] - xb[1]
    dz = xa[2] - xb[2]
    d2 = dx * dx + dy * dy + dz * dz
    if d2 >= D * D or d2 == 0.0:
        return
    d = np.sqrt(d2)
    s = C * (1.0 - d / D) / d
    fa[0] += s * dx
    fa[1] += s * dy
    fa[2] += s * dz
    fb[0] -= s * dx
    fb[1] -= s * dy
    fb[2] -= s * dz


@njit(cache=True)
def _repulsion_kernel(XF, n_points, XB, C, D, n_exclude, body_skip, body_center, body_axis,
                      body_half, body_radius, GF, GB):
    nF = XF.shape[0] // n_points
    nf = XF.shape[0]
    # flagellum-flagellum
    for a in range(nf):
        fa = a // n_points
        ia = a - fa * n_points
        for b in range(a + 1, nf):
            fb_ = b // n_points
            if fa == fb_ and b - a <= n_exclude:
                continue
            _pair(XF[a], XF[b], C, D, GF[a], GF[b])
    # flagellum-body, with a cheap capsule-distance cut
    nb = XB.shape[0]
    for a in range(nf):
        ia = a % n_points
        if ia <= body_skip:
            continue
        px = XF[a, 0] - body_center[0]
        py = XF[a, 1] - body_center[1]
        pz = XF[a, 2] - body_center[2]
        t = px * body_axis[0] + py * body_axis[1] + pz * body_axis[2]
        if t > body_half:
            t = body_half
        elif t < -body_half:
            t = -body_half
        qx = px - t * body_axis[0]
        qy = py - t * body_axis[1]
        qz = pz - t * body_axis[2]
        if np.sqrt(qx * qx + qy * qy + qz * qz) > body_radius + 2.0 * D:
            continue
        for i in range(nb):
            _pair(XF[a], XB[i], C, D, GF[a], GB[i])
    return nF


def repulsion_forces(XF: Array, n_points: int, XB: Array, params: RepulsionParams, *,
                     body_center: Array, body_axis: Array, body_half_length: float,
                     body_radius: float) -> tuple[Array, Array]:
    """Repulsive forces on the fluid at flagellar points and at body markers.

    Parameters
    ----------
    XF : (n_F * M, 3) all flagellar points, flagellum by flagellum, M = ``n_points`` each [um].
    XB : (n_B, 3) body markers [um] (may be empty).
    body_center, body_axis, body_half_length, body_radius : the capsule (centre, unit axis,
        half-length of its cylinder, radius), used only to skip far points (exact cut-off: a
        point further than radius + 2 D from the capsule's axis segment is at least 2 D - (marker
        offset) from every marker).

    Returns
    -------
    GF (n_F * M, 3), GB (n_B, 3): forces on the fluid [g um s^-2].
    """
    XF = np.ascontiguousarray(XF, dtype=np.float64)
    XB = np.ascontiguousarray(XB, dtype=np.float64).reshape(-1, 3)
    GF = np.zeros_like(XF)
    GB = np.zeros_like(XB)
    if params.strength == 0.0:
        return GF, GB
    _repulsion_kernel(XF=XF, n_points=int(n_points), XB=XB, C=float(params.strength),
                      D=float(params.range), n_exclude=int(params.n_exclude),
                      body_skip=int(params.body_skip),
                      body_center=np.ascontiguousarray(body_center, dtype=np.float64),
                      body_axis=np.ascontiguousarray(body_axis, dtype=np.float64),
                      body_half=float(body_half_length), body_radius=float(body_radius),
                      GF=GF, GB=GB)
    return GF, GB
