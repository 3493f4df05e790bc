"""Attachment of flagella to the body (position beta, orientation gamma) and steric repulsion.

Attachment (docs/model.md §4, paper eq. 8), for a flagellum whose first point X_0 has tangent
director D^3_0, attached at the body point Y^F with outward normal E:
    f_hat = beta (Y^F - X_0)          applied to the rod's first point (and so to the fluid there)
    n_hat = gamma (D^3_0 x E)         applied to the rod's first point
and -f_hat (at Y^F) and -n_hat are applied to the body.

Repulsion (docs/model.md §5): a soft linear pair force of magnitude C max(1 - d/D, 0) pushing
two points apart (C [g um s^-2] is the force of one pair at contact, D [um] its range), between
  * points of different flagella,
  * points of one flagellum more than ``n_exclude`` points apart along it,
  * flagellum points with index > ``body_skip`` (s > L' = body_skip ds) and body markers.
Each pair force is equal and opposite (adds no net force and no net torque).

Wall contact (docs/wall.md, "Steric wall contact"): the same law between every marker and each
no-slip wall of the fluid's domain (``walls``: one height z0, fluid above; or two, fluid
between), d the marker's distance to the wall: C max(1 - d/D, 0) along the wall's normal into
the fluid. It is an external force: the swimmer is not force-free while it touches a wall (the
net force on the fluid is the wall's reaction).

Arrays: points (n, 3) [um]; forces (n, 3) [g um s^-2] ON THE FLUID at those points.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit
from numpy.typing import NDArray


Array = NDArray[np.float64]

__all__ = ["attachment", "RepulsionParams", "repulsion_forces", "wall_forces", "wall_stiffness"]


@njit(cache=True)
def attachment(X0: Array, D3_0: Array, YF: Array, E: Array, beta: float,
               gamma: float) -> tuple[Array, Array]:
    """(f_hat, n_hat), each (3,) or (n_F, 3): the attachment force [g um s^-2] and torque
    [g um^2 s^-2] applied to the rod's first point; the body gets minus both (compiled: the
    body solve calls it too)."""
    return beta * (YF - X0), gamma * np.cross(D3_0, E)


@dataclass(frozen=True)
class RepulsionParams:
    """Steric repulsion: strength C [g um s^-2] (pair force at contact), range D [um],
    ``n_exclude`` same-flagellum neighbours skipped on each side, ``body_skip`` first points of
    each flagellum that do not feel the body (the paper's L' = 5 ds); ``walls``: the heights z
    [um] of the fluid domain's no-slip planes (fluids/base.Domain.walls: () none, (z0,) fluid
    above, (z_lo, z_hi) between), which every marker is repelled from by the same law."""

    strength: float
    range: float
    n_exclude: int
    body_skip: int = 5
    walls: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if not (self.strength >= 0 and np.isfinite(self.strength)):
            raise ValueError(f"strength: must be >= 0, got {self.strength}")
        if not (self.range > 0 and np.isfinite(self.range)):
            raise ValueError(f"range: must be > 0, got {self.range}")
        if self.n_exclude < 0 or self.body_skip < 0:
            raise ValueError(f"n_exclude/body_skip: must be >= 0, got {self.n_exclude}, {self.body_skip}")
        w = tuple(self.walls)
        if len(w) > 2 or not all(np.isfinite(w)) or list(w) != sorted(w) or len(set(w)) < len(w):
            raise ValueError(f"walls: at most 2 finite ascending heights [um], got {self.walls!r}")


@njit(cache=True, inline="always")
def _pair(P, a, Q, b, C, D, FP, FQ):
    dx = P[a, 0] - Q[b, 0]
    dy = P[a, 1] - Q[b, 1]
    dz = P[a, 2] - Q[b, 2]
    d2 = dx * dx + dy * dy + dz * dz
    if d2 >= D * D or d2 == 0.0:
        return
    d = np.sqrt(d2)
    s = C * (1.0 - d / D) / d
    FP[a, 0] += s * dx
    FP[a, 1] += s * dy
    FP[a, 2] += s * dz
    FQ[b, 0] -= s * dx
    FQ[b, 1] -= s * dy
    FQ[b, 2] -= s * dz


@njit(cache=True)
def _repulsion_kernel(XF, n_points, XB, C, D, n_exclude, body_skip, body_center, body_axis,
                      body_half, body_radius, GF, GB):
    nf = XF.shape[0]
    # flagellum-flagellum (pairs within one flagellum closer than n_exclude along it skipped)
    for a in range(nf):
        fa = a // n_points
        for b in range(a + 1, nf):
            if b // n_points == fa and b - a <= n_exclude:
                continue
            _pair(XF, a, XF, b, C, D, GF, GF)
    # flagellum-body, with a cheap capsule-distance cut
    nb = XB.shape[0]
    for a in range(nf):
        if a % n_points <= body_skip:
            continue
        px = XF[a, 0] - body_center[0]
        py = XF[a, 1] - body_center[1]
        pz = XF[a, 2] - body_center[2]
        t = px * body_axis[0] + py * body_axis[1] + pz * body_axis[2]
        t = min(max(t, -body_half), body_half)
        qx = px - t * body_axis[0]
        qy = py - t * body_axis[1]
        qz = pz - t * body_axis[2]
        if qx * qx + qy * qy + qz * qz > (body_radius + 2.0 * D) ** 2:
            continue
        for i in range(nb):
            _pair(XF, a, XB, i, C, D, GF, GB)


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


@njit(cache=True)
def _wall_kernel(P, walls, C, D, G, K):
    # wall 0 is the floor (fluid above: normal +e_z), wall 1 the ceiling (normal -e_z); the
    # force on the fluid at a marker moves it along the force, so it points into the fluid
    for i in range(P.shape[0]):
        for w in range(walls.shape[0]):
            n = 1.0 if w == 0 else -1.0
            d = n * (P[i, 2] - walls[w])
            if d < D:
                G[i, 2] += n * C * (1.0 - d / D)
                K[i] += C / D


def _wall_terms(P: Array, params: RepulsionParams) -> tuple[Array, Array]:
    P = np.ascontiguousarray(P, dtype=np.float64).reshape(-1, 3)
    G, K = np.zeros_like(P), np.zeros(P.shape[0])
    if params.walls and params.strength > 0:
        _wall_kernel(P, np.asarray(params.walls, dtype=np.float64), float(params.strength),
                     float(params.range), G, K)
    return G, K


def wall_forces(P: Array, params: RepulsionParams) -> Array:
    """Forces (n, 3) [g um s^-2] on the fluid at points P (n, 3) [um] from the steric contact
    with the walls ``params.walls``: C (1 - d/D) along the wall's normal into the fluid for a
    point at distance d < D from a wall (D = ``params.range``, C = ``params.strength``, the
    pair repulsion's law with the wall in place of the other point); zero without walls."""
    return _wall_terms(P, params)[0]


def wall_stiffness(P: Array, params: RepulsionParams) -> Array:
    """k (n,) [g s^-2]: K = -dG/dP of :func:`wall_forces` is k e_z e_z^T at each point, exactly
    (the normal is fixed): C/D within D of a wall (summed over walls), else 0."""
    return _wall_terms(P, params)[1]
