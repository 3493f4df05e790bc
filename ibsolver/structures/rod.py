"""Generalized Kirchhoff rod: one flagellum (soft hook + helical filament).

Discrete model: MODEL.md section 2 (Lim, Ferent, Wang & Peskin 2008; Olson, Lim & Cortez 2013;
paper eqs. 5-7). Everything this module returns is what the rod exerts ON THE FLUID, per point
(density x ds), so a fluid solver consumes it without sign changes.

Array conventions (the whole module)
------------------------------------
X      (M, 3)       point positions [um]
D      (M, 3, 3)    triads; D[j, i] is director D^(i+1) at point j (rows are directors)
Dh     (M-1, 3, 3)  half-point triads D_{j+1/2} = sqrt(D_{j+1} D_j^T) D_j
Omega  (M-1, 3)     bend-twist strains Omega1, Omega2, Omega3 at half points [1/um]
Gamma  (M-1, 3)     shear-stretch strains D^i . (X_{j+1}-X_j)/ds - delta_{3i} (dimensionless)
F, N   (M-1, 3)     internal force [g um s^-2] and moment [g um^2 s^-2] at half points, lab frame
g, m   (M, 3)       point force [g um s^-2] and point torque [g um^2 s^-2] on the fluid
u, w   (M, 3)       fluid velocity [um/s] and angular velocity [1/s] at the points
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ibsolver.rotations import rotate_frames, sqrt_rotation

Array = NDArray[np.float64]

__all__ = [
    "RodParams", "RodEnergy", "half_point_frames", "strains", "internal_stresses",
    "forces_and_torques", "elastic_energy", "equilibrium_helix", "advance",
    "curvature_torsion",
]


@dataclass(frozen=True, eq=False)
class RodParams:
    """Elastic moduli, intrinsic strains and spacing of one flagellum, per half point.

    Attributes
    ----------
    ds : float
        Point spacing along the rod [um].
    bend_twist : (M-1, 3) array
        a1, a2, a3: bending, bending, twist moduli [g um^3 s^-2]; hook half points hold the
        hook values.
    shear_stretch : (M-1, 3) array
        b1, b2, b3: shear, shear, stretch moduli [g um s^-2].
    intrinsic : (M-1, 3) array
        kappa1, kappa2, kappa3 [1/um]; zero on the hook; kappa3 < 0 makes the filament
        left-handed.
    """

    ds: float
    bend_twist: Array
    shear_stretch: Array
    intrinsic: Array

    def __post_init__(self) -> None:
        if not (np.isfinite(self.ds) and self.ds > 0):
            raise ValueError(f"ds: must be positive, got {self.ds!r}")
        shapes = {}
        for name in ("bend_twist", "shear_stretch", "intrinsic"):
            a = np.ascontiguousarray(getattr(self, name), dtype=np.float64)
            if a.ndim != 2 or a.shape[1] != 3:
                raise ValueError(f"{name}: expected shape (M-1, 3), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name}: non-finite entries")
            object.__setattr__(self, name, a)
            shapes[name] = a.shape[0]
        if len(set(shapes.values())) != 1:
            raise ValueError(f"bend_twist/shear_stretch/intrinsic: lengths differ: {shapes}")
        if shapes["bend_twist"] < 1:
            raise ValueError("a rod needs at least 2 points")
        for name in ("bend_twist", "shear_stretch"):
            if np.any(getattr(self, name) <= 0):
                raise ValueError(f"{name}: moduli must be positive")

    @property
    def n_points(self) -> int:
        """M, the number of points."""
        return self.bend_twist.shape[0] + 1

    @classmethod
    def uniform(cls, n_points: int, ds: float, a: tuple[float, float, float],
                b: tuple[float, float, float],
                kappa: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> "RodParams":
        """A rod with the same moduli a, b and intrinsic strains kappa at every half point."""
        n = n_points - 1
        return cls(ds, np.tile(np.asarray(a, float), (n, 1)), np.tile(np.asarray(b, float), (n, 1)),
                   np.tile(np.asarray(kappa, float), (n, 1)))


@dataclass(frozen=True)
class RodEnergy:
    """Elastic energy of one rod split as in MODEL.md section 6 [g um^2 s^-2]."""

    bending: float
    twist: float
    shear: float
    stretch: float

    @property
    def total(self) -> float:
        return self.bending + self.twist + self.shear + self.stretch


def half_point_frames(D: Array) -> Array:
    """Return Dh (M-1, 3, 3), the half-point triads sqrt(A_j) D_j with A_j = sum_i D^i_{j+1} (D^i_j)^T.

    Uses the quaternion half-angle form (1+q)/|1+q|; exact for rotation angles below pi.
    """
    A = np.einsum("jki,jkl->jil", D[1:], D[:-1])  # A = D_{j+1}^T D_j (columns act on vectors)
    S = sqrt_rotation(A)
    return np.einsum("jik,jlk->jil", D[:-1], S)


def strains(X: Array, D: Array, ds: float, Dh: Array | None = None) -> tuple[Array, Array]:
    """Return (Gamma, Omega), each (M-1, 3): shear-stretch and bend-twist strains at half points,
    components in the half-point frame (MODEL.md section 2)."""
    if Dh is None:
        Dh = half_point_frames(D)
    dX = (X[1:] - X[:-1]) / ds
    Gamma = np.einsum("jik,jk->ji", Dh, dX)
    Gamma[:, 2] -= 1.0
    dD = (D[1:] - D[:-1]) / ds
    Omega = np.empty_like(Gamma)
    Omega[:, 0] = np.einsum("jk,jk->j", dD[:, 1], Dh[:, 2])
    Omega[:, 1] = np.einsum("jk,jk->j", dD[:, 2], Dh[:, 0])
    Omega[:, 2] = np.einsum("jk,jk->j", dD[:, 0], Dh[:, 1])
    return Gamma, Omega


def internal_stresses(X: Array, D: Array, params: RodParams) -> tuple[Array, Array]:
    """Return (F, N), internal force and moment at half points, each (M-1, 3), lab frame (paper eq. 6)."""
    Dh = half_point_frames(D)
    Gamma, Omega = strains(X, D, params.ds, Dh)
    F = np.einsum("ji,jik->jk", params.shear_stretch * Gamma, Dh)
    N = np.einsum("ji,jik->jk", params.bend_twist * (Omega - params.intrinsic), Dh)
    return F, N


def forces_and_torques(X: Array, D: Array, params: RodParams, *,
                       base_moment: Array | None = None) -> tuple[Array, Array]:
    """Return (g, m), each (M, 3), the force and torque the rod exerts on the fluid at each point.

    g_j = F_{j+1/2} - F_{j-1/2};  m_j = N_{j+1/2} - N_{j-1/2} + (1/2)[(X_{j+1}-X_j) x F_{j+1/2}
    + (X_j - X_{j-1}) x F_{j-1/2}], with F and N zero beyond the distal end and F_{-1/2} = 0.

    Parameters
    ----------
    base_moment : (3,) array, optional
        N_{-1/2}, the internal moment at the ghost half point below point 0 [g um^2 s^-2]; point 0
        then exerts -N_{-1/2} on the fluid. None means a free proximal end.
    """
    F, N = internal_stresses(X, D, params)
    M = X.shape[0]
    g = np.zeros((M, 3))
    m = np.zeros((M, 3))
    g[:-1] += F
    g[1:] -= F
    m[:-1] += N
    m[1:] -= N
    tq = 0.5 * np.cross(X[1:] - X[:-1], F)
    m[:-1] += tq
    m[1:] += tq
    if base_moment is not None:
        m[0] -= np.asarray(base_moment, dtype=np.float64)
    return g, m


def elastic_energy(X: Array, D: Array, params: RodParams) -> RodEnergy:
    """Discrete elastic energy (paper eq. 7, MODEL.md section 6) of one rod [g um^2 s^-2].

    g of :func:`forces_and_torques` is exactly -dE/dX (the tests check it by finite differences).
    """
    Gamma, Omega = strains(X, D, params.ds)
    wa = 0.5 * params.ds * params.bend_twist * (Omega - params.intrinsic) ** 2
    wb = 0.5 * params.ds * params.shear_stretch * Gamma ** 2
    return RodEnergy(bending=float(wa[:, :2].sum()), twist=float(wa[:, 2].sum()),
                     shear=float(wb[:, :2].sum()), stretch=float(wb[:, 2].sum()))


def equilibrium_helix(kappa: Array) -> tuple[float, float, int]:
    """Radius [um], pitch [um] and handedness (+1 right, -1 left, 0 planar/straight) of the
    equilibrium of a free rod with constant intrinsic strains kappa (3,):
    radius = |k_perp|/|k|^2, pitch = 2 pi |k3|/|k|^2, right-handed for k3 > 0."""
    k1, k2, k3 = (float(v) for v in kappa)
    k2sum = k1 * k1 + k2 * k2 + k3 * k3
    if k2sum == 0.0:
        return 0.0, float("inf"), 0
    return float(np.hypot(k1, k2) / k2sum), float(2 * np.pi * abs(k3) / k2sum), int(np.sign(k3))


def curvature_torsion(X: Array, ds: float) -> tuple[Array, Array]:
    """Curvature and signed torsion [1/um] of the polyline X (M, 3) from its positions only
    (centred differences; torsion > 0 is right-handed), at interior points 2..M-3, shape (M-4,).
    Independent of the frames: used to check the shape a rod relaxes to."""
    d1 = (X[3:-1] - X[1:-3]) / (2 * ds)
    d2 = (X[3:-1] - 2 * X[2:-2] + X[1:-3]) / ds ** 2
    d3 = (X[4:] - 2 * X[3:-1] + 2 * X[1:-3] - X[:-4]) / (2 * ds ** 3)
    c = np.cross(d1, d2)
    n1 = np.linalg.norm(d1, axis=1)
    nc = np.linalg.norm(c, axis=1)
    kappa = nc / n1 ** 3
    tors = np.einsum("ij,ij->i", c, d3) / np.maximum(nc ** 2, 1e-300)
    return kappa, tors


def advance(X: Array, D: Array, u: Array, w: Array, dt: float) -> tuple[Array, Array]:
    """Forward-Euler move: X + dt u; each triad rotated by |w| dt about w/|w| (Rodrigues), so the
    triads stay orthonormal to round-off. Returns new arrays."""
    return X + dt * u, rotate_frames(D, dt * w)
