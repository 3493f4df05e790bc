"""Surface triangulation of the body markers, for output only (ParaView, VTK files).

:func:`surface_triangles` turns the body reference markers Z (n_B, 3) [um] of a convex,
star-shaped body (the capsule) into outward-oriented triangles (n_T, 3) that use every marker.

Why not ``scipy.spatial.ConvexHull(Z)`` directly: on the capsule's cylinder the markers of
rings i, i+2, i+4 lie on one straight generator, so the middle ones are on the hull but are not
hull *vertices*; Qhull drops them (186 of 610 markers for a 2 x 0.5 um capsule at spacing 0.1).
Instead each marker is mapped onto the unit sphere (azimuth about the body's long axis, polar
angle proportional to arclength along the capsule's profile), where every point is extreme, and
the convex hull of those images gives the connectivity. The map is a homeomorphism of the
capsule surface onto the sphere, so the triangles tile the capsule without overlaps.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull

__all__ = ["surface_triangles"]


def _sphere_images(P: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unit-sphere images (n, 3) of centred capsule-like points P (n, 3)."""
    w, V = np.linalg.eigh(P.T @ P)
    axis = V[:, np.argmax(w)]
    e1 = np.cross(axis, [1.0, 0.0, 0.0] if abs(axis[0]) < 0.9 else [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    z = P @ axis
    rho = np.hypot(P @ e1, P @ e2)
    r = float(rho.max())
    h = max(float(np.abs(z).max()) - r, 0.0)          # half length of the cylinder part
    L = np.pi * r + 2.0 * h                           # profile length pole to pole
    if not r > 0:
        raise ValueError("body markers Z: degenerate (all on the long axis)")
    s = np.where(z < -h, r * np.arctan2(rho, -(z + h)),            # lower cap
                 np.where(z > h, L - r * np.arctan2(rho, z - h),    # upper cap
                          0.5 * np.pi * r + (z + h)))               # cylinder
    theta = np.pi * np.clip(s / L, 0.0, 1.0)
    phi = np.arctan2(P @ e2, P @ e1)
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi),
                     -np.cos(theta)], axis=1)


def surface_triangles(Z: NDArray[np.float64]) -> NDArray[np.int32]:
    """Outward-oriented triangles (n_T, 3) int32 over all body markers Z (n_B, 3) [um].

    Raises ValueError when Z is not (n_B >= 4, 3) finite or when some marker cannot be placed
    on the surface (two markers with the same sphere image, i.e. coincident markers).
    """
    Z = np.asarray(Z, dtype=np.float64)
    if Z.ndim != 2 or Z.shape[1] != 3 or Z.shape[0] < 4:
        raise ValueError(f"body markers Z: expected shape (n_B >= 4, 3), got {Z.shape}")
    if not np.all(np.isfinite(Z)):
        raise ValueError("body markers Z: non-finite values")
    c = Z.mean(axis=0)
    S = _sphere_images(Z - c)
    hull = ConvexHull(S)
    tri = hull.simplices.astype(np.int32)
    used = np.unique(tri)
    if used.size != Z.shape[0]:
        missing = np.setdiff1d(np.arange(Z.shape[0]), used)
        raise ValueError(f"body markers Z: {missing.size} markers could not be triangulated "
                         f"(first: index {int(missing[0])}); coincident markers?")
    a, b, d = Z[tri[:, 0]], Z[tri[:, 1]], Z[tri[:, 2]]
    n = np.cross(b - a, d - a)
    inward = np.einsum("ij,ij->i", n, (a + b + d) / 3.0 - c) < 0
    tri[inward] = tri[inward][:, [0, 2, 1]]
    return tri
