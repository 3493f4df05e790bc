"""The staggered (MAC) grid's locations and its discrete curl on arrays, shared by both backends
of the ``mac`` solver: the z-slabs of mac.py and the PETSc DMStag of mac_stag.py (a module of
its own so that neither imports the other; docs/grid.md has the discretisation).
"""
from __future__ import annotations

import numpy as np

from ibsolver.fluids.base import Array

__all__ = ["FACE_SHIFT", "EDGE_SHIFT", "edge_curl", "face_curl_T"]

# staggered locations (node offsets in cell units) of faces u, v, w and edges x, y, z
FACE_SHIFT = ((0.0, 0.5, 0.5), (0.5, 0.0, 0.5), (0.5, 0.5, 0.0))
EDGE_SHIFT = ((0.5, 0.0, 0.0), (0.0, 0.5, 0.0), (0.0, 0.0, 0.5))


# --------------------------------------------------------------------------------------------
# discrete operators on arrays (slabs): faces <-> edges
# --------------------------------------------------------------------------------------------

def edge_curl(u: Array, v: Array, w: Array, h, top_ghost: bool = False
              ) -> tuple[Array, Array, Array]:
    """Discrete curl C: faces → edges, on a slab padded with ghost z-planes.

    Parameters
    ----------
    u, v, w : (n1, n2, m + 1 + t) arrays
        Face values; z-plane 0 is the ghost plane below the slab, t = 1 (``top_ghost``) adds a
        ghost plane above (walls: the top wall's edge plane needs it).
    h : 3 floats
        Grid spacing [µm].

    Returns
    -------
    wx, wy : (n1, n2, m + t) arrays on x-/y-edges of the slab's planes (and the extra plane);
    wz : (n1, n2, m) array on z-edges. Units of u / µm. Periodic in x and y.
    """
    hx, hy, hz = h
    ox = (w[:, :, 1:] - np.roll(w, 1, axis=1)[:, :, 1:]) / hy - (v[:, :, 1:] - v[:, :, :-1]) / hz
    oy = (u[:, :, 1:] - u[:, :, :-1]) / hz - (w[:, :, 1:] - np.roll(w, 1, axis=0)[:, :, 1:]) / hx
    oz = (v[:, :, 1:] - np.roll(v, 1, axis=0)[:, :, 1:]) / hx \
        - (u[:, :, 1:] - np.roll(u, 1, axis=1)[:, :, 1:]) / hy
    return ox, oy, (oz[:, :, :-1] if top_ghost else oz)


def face_curl_T(tx: Array, ty: Array, tz: Array, h, m: int,
                wall_lo: bool = False, wall_hi: bool = False) -> tuple[Array, Array, Array]:
    """Cᵀ: edges → faces, the exact transpose of :func:`edge_curl` (with the wall ghost rules).

    Parameters
    ----------
    tx, ty : (n1, n2, m + 1) arrays
        x-/y-edge values on the slab's planes and the plane above it.
    tz : (n1, n2, m) array
        z-edge values on the slab's planes.
    m : int
        Number of z-planes of the slab.
    wall_lo, wall_hi : bool
        The slab touches the bottom / top wall (ghost u₋₁ = −u₀, u_n = −u_{n−1}).

    Returns
    -------
    gx, gy, gz : (n1, n2, m) face arrays (∇_h × τ; units of τ / µm). gz on a wall face is 0.
    """
    hx, hy, hz = h
    gx = (np.roll(tz, -1, axis=1) - tz) / hy - (ty[:, :, 1:] - ty[:, :, :-1]) / hz
    gy = (tx[:, :, 1:] - tx[:, :, :-1]) / hz - (np.roll(tz, -1, axis=0) - tz) / hx
    gz = ((np.roll(ty, -1, axis=0) - ty)[:, :, :m] / hx
          - (np.roll(tx, -1, axis=1) - tx)[:, :, :m] / hy)
    if wall_lo:
        gx[:, :, 0] += ty[:, :, 0] / hz
        gy[:, :, 0] -= tx[:, :, 0] / hz
        gz[:, :, 0] = 0.0
    if wall_hi:
        gx[:, :, -1] -= ty[:, :, -1] / hz
        gy[:, :, -1] += tx[:, :, -1] / hz
    return gx, gy, gz
