"""Free-space regularized Stokeslets and rotlets: the paper's fluid method.

For a target x and a source X_k carrying a point force g_k and a point torque m_k exerted **on
the fluid**, with r = x − X_k, r = |r| and R² = r² + ε² (docs/model.md §1; Cortez, Fauci & Medovikov
2005; Olson, Lim & Cortez 2013, blob ψ_ε = 15ε⁴ / (8π(r²+ε²)^{7/2})):

    u(x) = (1/μ) Σ_k [ H1 g_k + H2 (g_k·r) r + ½ Q (m_k × r) ]
    w(x) = (1/μ) Σ_k [ ½ Q (g_k × r) + ¼ D1 m_k + ¼ D2 (m_k·r) r ]

    H1 = (r² + 2ε²) / (8π R³)        H2 = 1 / (8π R³)
    Q  = (2r² + 5ε²) / (8π R⁵)
    D1 = (10ε⁴ − 7ε² r² − 2r⁴) / (8π R⁷)
    D2 = (21ε² + 6r²) / (8π R⁷)

w = ½∇×u is the fluid's angular velocity. The self terms (r = 0) are u = g/(4πμε) and
w = 5m/(16πμε³).

Per-marker blob widths
----------------------
``eps`` may be one value or one per marker. A pair (target i, source k) of markers then uses
ε_ik² = (ε_i² + ε_k²)/2, a rule symmetric in i and k, so the mobility stays exactly symmetric
(a per-source ε would break reciprocity). Passive targets (:func:`velocities_at`) carry no blob
of their own and see each source with its own ε_k.

Cost: a direct O(N·K) sum in a numba-parallel kernel, O(N + K) memory (no N×N matrix).

With ``wall = z0`` the images of a no-slip plane z = z0 are added by ibsolver/fluids/wall.py
(the regularized Blakelet and its rotlet, docs/wall.md); markers must stay above the wall.

Arrays: X, G, M, targets are (N, 3) / (K, 3) float64 [µm, g µm s⁻², g µm² s⁻², µm]; U [µm/s],
W [1/s] are returned in the same layout.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

import numba
import numpy as np

from ibsolver.fluids.base import (DEFAULT_KERNEL, Array, Domain, FluidSolver, as_points,
                                  build_settings, register)

__all__ = ["velocities", "velocities_at", "mobility_matrix", "StokesletSolver", "StokesletOptions"]

_INV8PI = 1.0 / (8.0 * np.pi)


@numba.njit(inline="always", cache=True)
def blob_coefficients(r2, e2):
    """(H1, H2, ½Q, ¼D1, ¼D2) of the blob kernel times 8πμ at squared distance r2 and pair ε²
    e2 (module docstring): u = H1 g + H2 (g·r) r + ½Q (m × r), w = ½Q (g × r) + ¼D1 m +
    ¼D2 (m·r) r. The one place of these closed forms (scalars inside kernels, or arrays)."""
    iR = 1.0 / np.sqrt(r2 + e2)
    iR2 = iR * iR
    iR3 = iR * iR2
    iR5 = iR3 * iR2
    iR7 = iR5 * iR2
    return ((r2 + 2.0 * e2) * iR3, iR3, 0.5 * (2.0 * r2 + 5.0 * e2) * iR5,
            0.25 * (10.0 * e2 * e2 - 7.0 * e2 * r2 - 2.0 * r2 * r2) * iR7,
            0.25 * (21.0 * e2 + 6.0 * r2) * iR7)


@numba.njit(parallel=True, fastmath=True, cache=True)
def _sum_kernel(tx, ty, tz, ta, sx, sy, sz, sb, gx, gy, gz, mx, my, mz, inv_mu, U, W):
    """U, W at K targets (tx, ty, tz) from N sources; pair ε² = ta[i] + sb[k] (see module doc).

    Structure-of-arrays inputs so the inner loop over sources vectorizes (one sqrt and one
    division per pair).
    """
    K = tx.shape[0]
    N = sx.shape[0]
    c = inv_mu / (8.0 * np.pi)
    for i in numba.prange(K):
        xi = tx[i]
        yi = ty[i]
        zi = tz[i]
        ai = ta[i]
        ux = 0.0
        uy = 0.0
        uz = 0.0
        wx = 0.0
        wy = 0.0
        wz = 0.0
        for k in range(N):
            rx = xi - sx[k]
            ry = yi - sy[k]
            rz = zi - sz[k]
            h1, h2, q, d1, d2 = blob_coefficients(rx * rx + ry * ry + rz * rz, ai + sb[k])
            fx = gx[k]
            fy = gy[k]
            fz = gz[k]
            nx = mx[k]
            ny = my[k]
            nz = mz[k]
            gr = h2 * (fx * rx + fy * ry + fz * rz)
            mr = d2 * (nx * rx + ny * ry + nz * rz)
            # u: H1 g + H2 (g·r) r + ½Q (m × r)
            ux += h1 * fx + gr * rx + q * (ny * rz - nz * ry)
            uy += h1 * fy + gr * ry + q * (nz * rx - nx * rz)
            uz += h1 * fz + gr * rz + q * (nx * ry - ny * rx)
            # w: ½Q (g × r) + ¼D1 m + ¼D2 (m·r) r
            wx += q * (fy * rz - fz * ry) + d1 * nx + mr * rx
            wy += q * (fz * rx - fx * rz) + d1 * ny + mr * ry
            wz += q * (fx * ry - fy * rx) + d1 * nz + mr * rz
        U[i, 0] = c * ux
        U[i, 1] = c * uy
        U[i, 2] = c * uz
        W[i, 0] = c * wx
        W[i, 1] = c * wy
        W[i, 2] = c * wz


def _eps_array(eps: Any, n: int) -> Array:
    """Return ε as an (n,) positive float64 array, or raise ValueError naming the problem."""
    e = np.asarray(eps, dtype=np.float64)
    if e.ndim == 0:
        e = np.full(n, float(e))
    elif e.shape != (n,):
        raise ValueError(f"eps: expected a scalar or one value per marker ({n},), got shape {e.shape}")
    if not np.all(np.isfinite(e)) or np.any(e <= 0.0):
        raise ValueError("eps: blob widths must be positive and finite "
                         f"(min {np.nanmin(e) if e.size else 'n/a'})")
    return np.ascontiguousarray(e)


def _check_mu(mu: float) -> float:
    mu = float(mu)
    if not np.isfinite(mu) or mu <= 0.0:
        raise ValueError(f"mu: viscosity must be positive and finite, got {mu!r}")
    return mu


def _evaluate(targets: Array, ta: Array, X: Array, sb: Array, G: Array, M: Array | None,
              mu: float, wall: float | None = None) -> tuple[Array, Array]:
    K = targets.shape[0]
    U = np.empty((K, 3))
    W = np.empty((K, 3))
    if M is None:
        M = np.zeros_like(G)
    T = np.ascontiguousarray(targets.T)
    S = np.ascontiguousarray(X.T)
    Gt = np.ascontiguousarray(G.T)
    Mt = np.ascontiguousarray(M.T)
    args = dict(tx=T[0], ty=T[1], tz=T[2], ta=ta, sx=S[0], sy=S[1], sz=S[2], sb=sb,
                gx=Gt[0], gy=Gt[1], gz=Gt[2], mx=Mt[0], my=Mt[1], mz=Mt[2], inv_mu=1.0 / mu)
    _sum_kernel(**args, U=U, W=W)
    if wall is not None:
        from ibsolver.fluids.wall import add_images
        add_images(**args, z0=wall, U=U, W=W)
        solid = targets[:, 2] <= wall      # passive points behind the wall: no fluid there
        U[solid] = 0.0
        W[solid] = 0.0
    return U, W


def velocities(X: Array, G: Array, M: Array | None, eps: Any, mu: float,
               wall: float | None = None) -> tuple[Array, Array]:
    """Velocity U and angular velocity W at every marker, free space or above a no-slip wall.

    Parameters
    ----------
    X : (N, 3) marker positions [µm].
    G : (N, 3) point forces on the fluid [g µm s⁻²].
    M : (N, 3) point torques on the fluid [g µm² s⁻²], or None.
    eps : float or (N,) blob widths [µm]; pairs use ε_ik² = (ε_i² + ε_k²)/2.
    mu : viscosity [g µm⁻¹ s⁻¹].
    wall : None (free space) or z0 [µm]: a no-slip plane z = z0, fluid on z > z0 (images of
        ibsolver/fluids/wall.py); a marker with z ≤ z0 is a ValueError.

    Returns
    -------
    U, W : (N, 3) each [µm s⁻¹], [s⁻¹].
    """
    X = as_points("X", X)
    n = X.shape[0]
    G = as_points("G", G, n)
    M = as_points("M", M, n, allow_none=True)
    e2h = 0.5 * _eps_array(eps, n) ** 2
    wall = _checked_wall(wall, X, eps)
    return _evaluate(X, e2h, X, e2h, G, M, _check_mu(mu), wall)


def velocities_at(targets: Array, X: Array, G: Array, M: Array | None, eps: Any,
                  mu: float, wall: float | None = None) -> tuple[Array, Array]:
    """(U, W) at passive points ``targets`` (K, 3) [µm] from sources (X, G, M) with widths eps.

    A passive target carries no blob: each source is seen with its own ε_k. Use it for flow
    fields on grids and for tracers. Shapes and units as in :func:`velocities`; with a wall,
    targets on or below it get (U, W) = 0 (they are not in the fluid).
    """
    X = as_points("X", X)
    n = X.shape[0]
    targets = as_points("targets", targets)
    G = as_points("G", G, n)
    M = as_points("M", M, n, allow_none=True)
    e2 = _eps_array(eps, n) ** 2
    wall = _checked_wall(wall, X, eps)
    return _evaluate(targets, np.zeros(targets.shape[0]), X, e2, G, M, _check_mu(mu), wall)


def _checked_wall(wall: Any, X: Array, eps: Any) -> float | None:
    """The wall height (or None) after checking that every source marker is above it (and
    warning when one is closer than a fraction of its ε, ibsolver/fluids/wall.py CLOSE)."""
    if wall is None:
        return None
    from ibsolver.fluids.wall import check_above, check_wall, warn_close
    z0 = check_wall(wall)
    check_above("X", X, z0)
    warn_close(X, _eps_array(eps, X.shape[0]), z0)
    return z0


def mobility_matrix(X: Array, eps: Any, mu: float, *, rotlets: bool = True,
                    wall: float | None = None) -> Array:
    """Dense (6N, 6N) mobility: [U; W] = 𝓜 [G; M] with U, W, G, M flattened marker by marker.

    Rows/columns 0…3N−1 are the translational components (x0, y0, z0, x1, …), 3N…6N−1 the
    rotational ones. With ``rotlets=False`` only the (3N, 3N) force-to-velocity block. Filled
    by a numba kernel from the formulas in the module docstring (the same pair rule ε_ik² =
    (ε_i² + ε_k²)/2), for small N (memory 288 N² bytes) and for the local blocks of the
    implicit integrator (ibsolver/implicit.py), which rebuilds them every step. ``wall``: as
    in :func:`velocities` (the images of ibsolver/fluids/wall.py added pair by pair).
    """
    X = as_points("X", X)
    n = X.shape[0]
    e2h = 0.5 * _eps_array(eps, n) ** 2
    out = np.empty((6 * n, 6 * n) if rotlets else (3 * n, 3 * n))
    inv_mu = 1.0 / _check_mu(mu)
    _mobility_kernel(X=X, e2h=e2h, inv_mu=inv_mu, rotlets=rotlets, out=out)
    wall = _checked_wall(wall, X, eps)
    if wall is not None:
        from ibsolver.fluids.wall import add_image_mobility
        add_image_mobility(X, e2h, wall, inv_mu, rotlets, out)
    return out


@numba.njit(cache=True)
def _mobility_kernel(X, e2h, inv_mu, rotlets, out):
    """Fill out (6N, 6N) or (3N, 3N) with the pair blocks of the mobility (see mobility_matrix)."""
    n = X.shape[0]
    c = inv_mu * _INV8PI
    r = np.empty(3)
    for i in range(n):
        for k in range(n):
            for a in range(3):
                r[a] = X[i, a] - X[k, a]
            h1, h2, q, d1, d2 = blob_coefficients(r[0] * r[0] + r[1] * r[1] + r[2] * r[2],
                                                  e2h[i] + e2h[k])
            h1, h2, q, d1, d2 = c * h1, c * h2, c * q, c * d1, c * d2
            for a in range(3):
                for b in range(3):
                    out[3 * i + a, 3 * k + b] = h2 * r[a] * r[b] + (h1 if a == b else 0.0)
            if not rotlets:
                continue
            o = 3 * n
            for a in range(3):
                for b in range(3):
                    out[o + 3 * i + a, o + 3 * k + b] = d2 * r[a] * r[b] + (d1 if a == b else 0.0)
            # ½Q (m × r) = −½Q [r]_x m, and the same block maps g to w
            for a, b, s_ in ((0, 1, -1.0), (0, 2, 1.0), (1, 0, 1.0), (1, 2, -1.0), (2, 0, -1.0),
                             (2, 1, 1.0)):
                comp = 3 - a - b
                v = -q * s_ * r[comp]
                out[3 * i + a, o + 3 * k + b] = v
                out[o + 3 * i + a, 3 * k + b] = v
            for a in range(3):
                out[3 * i + a, o + 3 * k + a] = 0.0
                out[o + 3 * i + a, 3 * k + a] = 0.0


def cross_mobility(T: Array, eps_t: Any, S: Array, eps_s: Any, mu: float) -> Array:
    """Dense (6K, 3N) block of the mobility from point forces at N sources S to the velocities
    and angular velocities [U; W] of K targets T (rows: all u, then all w, target by target;
    columns source by source): the cross block of :func:`mobility_matrix` between two sets of
    markers without building the whole matrix (the implicit integrator's body–flagella
    coupling, ibsolver/implicit.py). Same pair rule for ε."""
    T, S = as_points("T", T), as_points("S", S)
    out = np.empty((6 * T.shape[0], 3 * S.shape[0]))
    _cross_kernel(T=T, e2t=0.5 * _eps_array(eps_t, T.shape[0]) ** 2, S=S,
                  e2s=0.5 * _eps_array(eps_s, S.shape[0]) ** 2, inv_mu=1.0 / _check_mu(mu), out=out)
    return out


@numba.njit(cache=True, parallel=True)
def _cross_kernel(T, e2t, S, e2s, inv_mu, out):
    K, N = T.shape[0], S.shape[0]
    c = inv_mu * _INV8PI
    for i in numba.prange(K):
        r = np.empty(3)
        for k in range(N):
            for a in range(3):
                r[a] = T[i, a] - S[k, a]
            h1, h2, q, d1, d2 = blob_coefficients(r[0] * r[0] + r[1] * r[1] + r[2] * r[2],
                                                  e2t[i] + e2s[k])
            for a in range(3):
                for b in range(3):
                    out[3 * i + a, 3 * k + b] = c * (h2 * r[a] * r[b] + (h1 if a == b else 0.0))
            # w = ½Q (g × r) = −½Q [r]_x g
            o = 3 * K + 3 * i
            out[o, 3 * k] = 0.0
            out[o + 1, 3 * k + 1] = 0.0
            out[o + 2, 3 * k + 2] = 0.0
            out[o, 3 * k + 1] = c * q * r[2]
            out[o, 3 * k + 2] = -c * q * r[1]
            out[o + 1, 3 * k] = -c * q * r[2]
            out[o + 1, 3 * k + 2] = c * q * r[0]
            out[o + 2, 3 * k] = c * q * r[1]
            out[o + 2, 3 * k + 1] = -c * q * r[0]


def _split(n: int, size: int, rank: int) -> tuple[int, int]:
    """Contiguous block [a, b) of n items owned by ``rank`` of ``size``."""
    q, r = divmod(n, size)
    a = rank * q + min(rank, r)
    return a, a + q + (1 if rank < r else 0)


@dataclass(frozen=True)
class StokesletOptions:
    """Settings of the Stokeslet solver: ``kernel`` (the regularization; this backend is the
    blob itself), ``wall`` (None: free space; z0 [µm]: a no-slip plane z = z0, fluid on z > z0,
    docs/wall.md)."""

    KERNELS: ClassVar[tuple[str, ...]] = ("blob",)

    kernel: str = DEFAULT_KERNEL
    wall: float | None = None

    def __post_init__(self) -> None:
        from ibsolver.fluids.wall import check_wall
        if self.kernel not in self.KERNELS:
            raise ValueError(f"kernel: the 'stokeslet' solver is the regularized Stokeslet of "
                             f"blob width eps itself; it takes only 'blob', got {self.kernel!r}")
        object.__setattr__(self, "wall", check_wall(self.wall))


@register("stokeslet")
class StokesletSolver(FluidSolver):
    """Regularized Stokeslet/rotlet sums (the reference backend), free or above a plane wall.

    Settings: ``mu`` [g µm⁻¹ s⁻¹], ``eps`` (float or per-marker (N,) array [µm]), ``comm`` (an
    mpi4py communicator, default none: one process), and those of :class:`StokesletOptions`
    (``wall``). With a communicator of several ranks every rank holds all markers, evaluates a
    contiguous block of the targets and the blocks are all-gathered, so every rank returns the
    full (U, W).
    """

    def __init__(self, *, mu: float, eps: Any, comm: Any = None, **settings: Any) -> None:
        super().__init__(mu)
        self.opts = build_settings(StokesletOptions, "stokeslet", settings)
        self.wall = self.opts.wall
        if self.wall is not None:    # the fluid above the no-slip plane z = wall
            self.domain = Domain("wall", walls=(self.wall,))
        e = np.asarray(eps, dtype=np.float64)
        if e.ndim > 1:
            raise ValueError(f"eps: expected a scalar or a 1-D array, got shape {e.shape}")
        if not np.all(np.isfinite(e)) or np.any(e <= 0.0):
            raise ValueError("eps: blob widths must be positive and finite")
        self.eps = e if e.ndim == 1 else float(e)
        self.comm = comm if (comm is not None and comm.Get_size() > 1) else None

    def velocities_at(self, targets: Array, X: Array, G: Array, M: Array | None = None,
                      *, _self_targets: bool = False) -> tuple[Array, Array]:
        self.n_solves += 1          # each evaluation sums directly: nothing to keep
        if self.comm is None:
            if _self_targets:
                return velocities(X, G, M, self.eps, self.mu, self.wall)
            return velocities_at(targets, X, G, M, self.eps, self.mu, self.wall)
        return self._distributed(targets, X, G, M, _self_targets)

    def _distributed(self, targets: Array, X: Array, G: Array, M: Array | None,
                     self_targets: bool) -> tuple[Array, Array]:
        X = as_points("X", X)
        n = X.shape[0]
        G = as_points("G", G, n)
        M = as_points("M", M, n, allow_none=True)
        targets = X if self_targets else as_points("targets", targets)
        wall = _checked_wall(self.wall, X, self.eps)
        K = targets.shape[0]
        size, rank = self.comm.Get_size(), self.comm.Get_rank()
        a, b = _split(K, size, rank)
        if self_targets:
            e2h = 0.5 * _eps_array(self.eps, n) ** 2
            ta, sb = e2h[a:b], e2h
        else:
            ta, sb = np.zeros(b - a), _eps_array(self.eps, n) ** 2
        Ul, Wl = _evaluate(targets[a:b], ta, X, sb, G, M, self.mu, wall)
        counts = [3 * (_split(K, size, r)[1] - _split(K, size, r)[0]) for r in range(size)]
        U = np.empty((K, 3))
        W = np.empty((K, 3))
        from mpi4py import MPI
        self.comm.Allgatherv(Ul, [U, (counts, None), MPI.DOUBLE])
        self.comm.Allgatherv(Wl, [W, (counts, None), MPI.DOUBLE])
        return U, W

    def _options(self) -> Mapping[str, Any]:
        e = self.eps
        opts: dict[str, Any] = {"eps": e if isinstance(e, float) else
                                {"per_marker": True, "min": float(np.min(e)), "max": float(np.max(e))}}
        opts["kernel"] = self.opts.kernel
        opts["ranks"] = 1 if self.comm is None else self.comm.Get_size()
        if self.wall is not None:
            opts["wall"] = self.wall
        return opts
