"""Generalized Kirchhoff rod: one flagellum (soft hook + helical filament).

Discrete model: docs/model.md §2 (Lim, Ferent, Wang & Peskin 2008; Olson, Lim & Cortez 2013;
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
from numba import njit
from numpy.typing import NDArray

from ibsolver.rotations import sqrt_rotation

Array = NDArray[np.float64]

__all__ = [
    "RodParams", "RodEnergy", "half_point_frames", "strains", "internal_stresses",
    "forces_and_torques", "elastic_energy", "equilibrium_helix",
    "curvature_torsion", "stress_free_positions",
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
        kappa1, kappa2, kappa3 [1/um]: the bend-twist strains of the rest shape (for the
        swimmer: those of its discrete reference flagellum, zero on the straight hook, or the
        constant helix values on the filament; ``FlagellumParams.intrinsic``); kappa3 < 0 makes
        the filament left-handed.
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
    """Elastic energy of one rod split as in docs/model.md §6 [g um^2 s^-2]."""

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


def stress_free_positions(base: Array, D: Array, ds: float) -> Array:
    """Points X (M, 3) from ``base`` (3,) with X_{j+1} = X_j + ds D^3_{j+1/2}: the positions
    for which the triads D (M, 3, 3) have zero shear and stretch strain (Gamma = 0 exactly), so
    that (X, D) with the intrinsic strains of :func:`strains` is an exactly stress-free rod."""
    steps = ds * half_point_frames(D)[:, 2]
    return np.asarray(base, float) + np.concatenate([np.zeros((1, 3)), np.cumsum(steps, axis=0)])


def strains(X: Array, D: Array, ds: float, Dh: Array | None = None) -> tuple[Array, Array]:
    """Return (Gamma, Omega), each (M-1, 3): shear-stretch and bend-twist strains at half points,
    components in the half-point frame (docs/model.md §2)."""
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


def forces_and_torques(X: Array, D: Array, params: RodParams) -> tuple[Array, Array]:
    """Return (g, m), each (M, 3), the force and torque the rod exerts on the fluid at each point.

    g_j = F_{j+1/2} - F_{j-1/2};  m_j = N_{j+1/2} - N_{j-1/2} + (1/2)[(X_{j+1}-X_j) x F_{j+1/2}
    + (X_j - X_{j-1}) x F_{j-1/2}], with F and N zero beyond the distal end and F_{-1/2} = 0
    (docs/model.md §2). Computed by one numba kernel; :func:`internal_stresses` is the numpy
    form of the same formulas (the tests compare them). Both ends are free; a motor adds
    :func:`ibsolver.structures.motor.motor_torque_on_rod` at point 0.
    """
    X = np.ascontiguousarray(X, dtype=np.float64)
    D = np.ascontiguousarray(D, dtype=np.float64)
    M = X.shape[0]
    g = np.zeros((M, 3))
    m = np.zeros((M, 3))
    _forces_kernel(X=X, D=D, a=params.bend_twist, b=params.shear_stretch, kappa=params.intrinsic,
                   ds=float(params.ds), g=g, m=m)
    return g, m


@njit(cache=True)
def _forces_kernel(X, D, a, b, kappa, ds, g, m):
    """Fill g, m (M, 3) in place (zeroed by the caller). Private: only forces_and_torques calls it."""
    M = X.shape[0]
    A = np.empty((3, 3))
    Rh = np.empty((3, 3))
    Dh = np.empty((3, 3))
    F = np.empty(3)
    N = np.empty(3)
    for j in range(M - 1):
        # A = D_{j+1}^T D_j : rotation taking triad j to triad j+1
        for i in range(3):
            for l in range(3):
                acc = 0.0
                for k in range(3):
                    acc += D[j + 1, k, i] * D[j, k, l]
                A[i, l] = acc
        # quaternion of A (Shepperd), then half-angle (1 + q)/|1 + q|
        tr = A[0, 0] + A[1, 1] + A[2, 2]
        if tr >= A[0, 0] and tr >= A[1, 1] and tr >= A[2, 2]:
            sq = 2.0 * np.sqrt(1.0 + tr)
            qw = 0.25 * sq
            qx = (A[2, 1] - A[1, 2]) / sq
            qy = (A[0, 2] - A[2, 0]) / sq
            qz = (A[1, 0] - A[0, 1]) / sq
        elif A[0, 0] >= A[1, 1] and A[0, 0] >= A[2, 2]:
            sq = 2.0 * np.sqrt(1.0 + A[0, 0] - A[1, 1] - A[2, 2])
            qw = (A[2, 1] - A[1, 2]) / sq
            qx = 0.25 * sq
            qy = (A[0, 1] + A[1, 0]) / sq
            qz = (A[0, 2] + A[2, 0]) / sq
        elif A[1, 1] >= A[2, 2]:
            sq = 2.0 * np.sqrt(1.0 + A[1, 1] - A[0, 0] - A[2, 2])
            qw = (A[0, 2] - A[2, 0]) / sq
            qx = (A[0, 1] + A[1, 0]) / sq
            qy = 0.25 * sq
            qz = (A[1, 2] + A[2, 1]) / sq
        else:
            sq = 2.0 * np.sqrt(1.0 + A[2, 2] - A[0, 0] - A[1, 1])
            qw = (A[1, 0] - A[0, 1]) / sq
            qx = (A[0, 2] + A[2, 0]) / sq
            qy = (A[1, 2] + A[2, 1]) / sq
            qz = 0.25 * sq
        if qw < 0.0:
            qw, qx, qy, qz = -qw, -qx, -qy, -qz
        qw += 1.0
        nq = np.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        qw /= nq
        qx /= nq
        qy /= nq
        qz /= nq
        Rh[0, 0] = 1 - 2 * (qy * qy + qz * qz)
        Rh[0, 1] = 2 * (qx * qy - qz * qw)
        Rh[0, 2] = 2 * (qx * qz + qy * qw)
        Rh[1, 0] = 2 * (qx * qy + qz * qw)
        Rh[1, 1] = 1 - 2 * (qx * qx + qz * qz)
        Rh[1, 2] = 2 * (qy * qz - qx * qw)
        Rh[2, 0] = 2 * (qx * qz - qy * qw)
        Rh[2, 1] = 2 * (qy * qz + qx * qw)
        Rh[2, 2] = 1 - 2 * (qx * qx + qy * qy)
        for i in range(3):
            for k in range(3):
                Dh[i, k] = Rh[k, 0] * D[j, i, 0] + Rh[k, 1] * D[j, i, 1] + Rh[k, 2] * D[j, i, 2]
        dx0 = (X[j + 1, 0] - X[j, 0]) / ds
        dx1 = (X[j + 1, 1] - X[j, 1]) / ds
        dx2 = (X[j + 1, 2] - X[j, 2]) / ds
        # strains
        o0 = 0.0
        o1 = 0.0
        o2 = 0.0
        for k in range(3):
            o0 += (D[j + 1, 1, k] - D[j, 1, k]) * Dh[2, k]
            o1 += (D[j + 1, 2, k] - D[j, 2, k]) * Dh[0, k]
            o2 += (D[j + 1, 0, k] - D[j, 0, k]) * Dh[1, k]
        cN0 = a[j, 0] * (o0 / ds - kappa[j, 0])
        cN1 = a[j, 1] * (o1 / ds - kappa[j, 1])
        cN2 = a[j, 2] * (o2 / ds - kappa[j, 2])
        cF0 = b[j, 0] * (Dh[0, 0] * dx0 + Dh[0, 1] * dx1 + Dh[0, 2] * dx2)
        cF1 = b[j, 1] * (Dh[1, 0] * dx0 + Dh[1, 1] * dx1 + Dh[1, 2] * dx2)
        cF2 = b[j, 2] * (Dh[2, 0] * dx0 + Dh[2, 1] * dx1 + Dh[2, 2] * dx2 - 1.0)
        for k in range(3):
            F[k] = cF0 * Dh[0, k] + cF1 * Dh[1, k] + cF2 * Dh[2, k]
            N[k] = cN0 * Dh[0, k] + cN1 * Dh[1, k] + cN2 * Dh[2, k]
        ex = X[j + 1, 0] - X[j, 0]
        ey = X[j + 1, 1] - X[j, 1]
        ez = X[j + 1, 2] - X[j, 2]
        t0 = 0.5 * (ey * F[2] - ez * F[1])
        t1 = 0.5 * (ez * F[0] - ex * F[2])
        t2 = 0.5 * (ex * F[1] - ey * F[0])
        for k in range(3):
            g[j, k] += F[k]
            g[j + 1, k] -= F[k]
            m[j, k] += N[k]
            m[j + 1, k] -= N[k]
        m[j, 0] += t0
        m[j, 1] += t1
        m[j, 2] += t2
        m[j + 1, 0] += t0
        m[j + 1, 1] += t1
        m[j + 1, 2] += t2


def elastic_energy(X: Array, D: Array, params: RodParams) -> RodEnergy:
    """Discrete elastic energy (paper eq. 7, docs/model.md §6) of one rod [g um^2 s^-2].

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
