"""Ewald split of the periodic regularized Stokeslet + rotlet sum (the ``fft`` blob route).

Why: the periodic blob sum resolved on the Fourier side needs modes up to εk ≈ 25 (docs/grid.md),
so a box of many swimmer lengths at the filament's ε (0.1 µm) would need ~1000 modes per side.
Splitting the blob's Stokes symbol with the Hasimoto–Beenakker screening

    φ_ξ(k) = (1 + (kξ)²/4) e^{−(kξ)²/4}        (1 − φ_ξ = O(k⁴): the rest is short-ranged)

    ψ̂_ε(k)/(μk²) = ψ̂_ε φ_ξ/(μk²)  [far part: smooth, on the modes]
                  + ψ̂_ε (1 − φ_ξ)/(μk²)  [near part: decays like e^{−r²/ξ²}, summed over pairs]

makes the modes resolve ξ instead of ε. The near part is evaluated as (closed-form blob kernel of
stokeslet.py, exact) − (free-space far kernel, smooth on the scale ξ, tabulated once from 1-D
Hankel transforms of s(k) = ψ̂_ε φ_ξ), for pairs closer than r_c (minimum image, r_c < L/2).
The near part decays like e^{−r²/ξ²} and then algebraically (~r⁻⁹, from the blob's own algebraic
tail): r_c ≈ 4.9ξ for a tolerance 1e−8, 7.8ξ for 1e−10 (ε = 0.1, ξ = 0.5). The sum is
independent of ξ to the tolerance: that is the test of the split. On the MAC grid the far part
carries an O((h/ξ)²) discretisation error instead, so there ξ is fixed by the box (box_xi), not
by the grid (grid_xi); mac_split chooses the route (docs/grid.md).

Radial form of a kernel with symbol s(k)/(μk²) and its curls (point force g, torque m at the
origin, r the displacement to the target; compare stokeslet.py's H1, H2, Q, D1, D2):

    u = a g + b (g·r) r + c (m × r),     w = c (g × r) + d m + e (m·r) r,

    a = 1/(2π²μ) ∫ s [j0(kr) − j1(kr)/(kr)] dk        b = 1/(2π²μ) ∫ s k² j2(kr)/(kr)² dk
    c = 1/(4π²μ) ∫ s k² j1(kr)/(kr) dk
    d = 1/(8π²μ) ∫ s k² [j0(kr) − j1(kr)/(kr)] dk     e = 1/(8π²μ) ∫ s k⁴ j2(kr)/(kr)² dk

(with s = ψ̂_ε these reproduce the closed-form blob kernels: a test). All five are smooth even
functions of r; the far part's are tabulated on a uniform grid (spacing ξ/400) and read with
4-point Lagrange interpolation.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from numba import njit, prange
from scipy.spatial import cKDTree

from ibsolver.fluids.kernels import blob_hat, crossing
from ibsolver.fluids.stokeslet import blob_coefficients

__all__ = ["screen_hat", "far_symbol", "mode_symbol", "radial_coefficients", "closed_form_coefficients",
           "NearTable", "near_cutoff", "near_table", "grid_xi", "box_xi", "mode_truncation",
           "make_split", "mac_split", "check_xi_setting", "XI_SETTINGS", "near_field"]

_NCOEF = 5
_MAX_PAIRS = 2e7   # pair-list bound per chunk of targets (~0.6 GB of pair data)


def screen_hat(k: np.ndarray, xi: float) -> np.ndarray:
    """Hasimoto–Beenakker screening φ_ξ(k) = (1 + (kξ)²/4) e^{−(kξ)²/4} (dimensionless)."""
    q = 0.25 * (np.asarray(k, dtype=np.float64) * xi) ** 2
    return (1.0 + q) * np.exp(-q)


def far_symbol(k: np.ndarray, eps: float, xi: float) -> np.ndarray:
    """s(k) = ψ̂_ε(k) φ_ξ(k), the factor the modes carry in the split."""
    return blob_hat(k, eps) * screen_hat(k, xi)


def mode_symbol(k: np.ndarray, eps: float, split: "NearTable | None") -> np.ndarray:
    """What the modes carry: ψ̂_ε unsplit, ψ̂_ε φ_ξ with the split."""
    return blob_hat(k, eps) if split is None else far_symbol(k, eps, split.xi)


@njit(cache=True, inline="always")
def _series(n, q):
    """j_n(x)/x^n = Σ_m q^m / (m! (2n+2m+1)!!) with q = −x²/2 (9 terms: x < 0.5)."""
    term = 1.0
    for j in range(1, 2 * n + 2, 2):
        term /= j
    acc = 0.0
    for m in range(9):
        acc += term
        term *= q / ((m + 1) * (2 * n + 2 * m + 3))
    return acc


@njit(cache=True, inline="always")
def _bessel_ratios(x):
    """(j0(x), j1(x)/x, j2(x)/x²) (smooth, even); the series below x = 0.5, where the closed
    forms cancel."""
    if x < 0.5:
        q = -0.5 * x * x
        return _series(0, q), _series(1, q), _series(2, q)
    s, c = np.sin(x), np.cos(x)
    return s / x, (s - x * c) / x**3, (3.0 * s - 3.0 * x * c - x * x * s) / x**5


@njit(parallel=True, cache=True)
def _hankel_sums(r, k, wk, out):
    """out[:, i] = the five weighted sums over k of radial_coefficients at r[i] (before the
    2π²μ-type factors); sin and cos once per (r, k)."""
    for i in prange(r.shape[0]):
        a = b = c = d = e = 0.0
        for q in range(k.shape[0]):
            j0, j1x, j2x2 = _bessel_ratios(r[i] * k[q])
            k2w = k[q] * k[q] * wk[q]
            a += (j0 - j1x) * wk[q]
            b += j2x2 * k2w
            c += j1x * k2w
            d += (j0 - j1x) * k2w
            e += j2x2 * k[q] * k[q] * k2w
        out[0, i], out[1, i], out[2, i], out[3, i], out[4, i] = a, b, c, d, e


def radial_coefficients(r: np.ndarray, symbol: Callable[[np.ndarray], np.ndarray], kmax: float,
                        mu: float, *, panels: int = 200, order: int = 24) -> np.ndarray:
    """(5, len(r)) coefficients (a, b, c, d, e) of the free-space kernel with symbol
    s(k)/(μk²), by composite Gauss–Legendre quadrature of the 1-D transforms on [0, kmax]
    (s must be negligible beyond kmax)."""
    r = np.ascontiguousarray(np.abs(np.asarray(r, dtype=np.float64)).ravel())
    t, w = np.polynomial.legendre.leggauss(order)
    edges = np.linspace(0.0, kmax, panels + 1)
    half = 0.5 * np.diff(edges)
    k = (edges[:-1, None] + half[:, None] * (t[None, :] + 1.0)).ravel()
    wk = np.ascontiguousarray((half[:, None] * w[None, :]).ravel() * symbol(k))
    out = np.zeros((_NCOEF, r.size))
    _hankel_sums(r, k, wk, out)
    return out * (np.array([2.0, 2.0, 4.0, 8.0, 8.0]) * np.pi**2 * mu)[:, None] ** -1.0


def closed_form_coefficients(r: np.ndarray, eps: float, mu: float) -> np.ndarray:
    """(5, len(r)) coefficients (a, b, c, d, e) of the blob kernel in closed form (stokeslet.py:
    a = H1, b = H2, c = ½Q, d = ¼D1, e = ¼D2, over μ)."""
    r2 = np.asarray(r, dtype=np.float64) ** 2
    coef = blob_coefficients(np.ascontiguousarray(r2.ravel()), float(eps) ** 2)
    return np.stack(coef).reshape((5,) + r2.shape) / (8.0 * np.pi * mu)


def _scales(eps: float, mu: float) -> np.ndarray:
    """Per-coefficient scales turning (a, b r², c r, d, e r²) into relative sizes: the blob's
    self-mobilities a(0) = 1/(4πμε), d(0) = 5/(64πμε³) and their geometric mean for c."""
    a0 = 1.0 / (4 * np.pi * mu * eps)
    d0 = 5.0 / (64 * np.pi * mu * eps**3)
    return np.array([a0, np.sqrt(a0 * d0), d0])


def _kmax(xi: float) -> float:
    """Wavenumber beyond which φ_ξ < 1e−18 (so s is negligible in every quadrature)."""
    return 13.5 / xi


@dataclass(frozen=True)
class NearTable:
    """What the near sum needs: the split, the cutoff and the far part tabulated.

    Attributes
    ----------
    eps, xi, mu : the split it belongs to. rc : cutoff [µm]. dr : table spacing [µm].
    table : (5, nt) far-part coefficients (a, b, c, d, e) at r_j = (j − 1) dr; index 0 is
        r = −dr (the even extension), so a 4-point stencil is available at r = 0.
    """

    eps: float
    xi: float
    mu: float
    rc: float
    dr: float
    table: np.ndarray


def _near_magnitude(r: np.ndarray, coef: np.ndarray, eps: float, mu: float) -> np.ndarray:
    """Largest relative size of the near kernel at each r (see _scales)."""
    s = _scales(eps, mu)
    u = (np.abs(coef[0]) + np.abs(coef[1]) * r**2) / s[0]
    c = np.abs(coef[2]) * r / s[1]
    w = (np.abs(coef[3]) + np.abs(coef[4]) * r**2) / s[2]
    return np.maximum(np.maximum(u, c), w)


def _probe(eps: float, xi: float) -> np.ndarray:
    """Radii at which the near part is sampled to find r_c: well past e^{−r²/ξ²} and the
    blob's algebraic tail (25 max(ξ, ε)); steps of min(ξ, ε)/20 within 10ε, where the blob has
    structure, and ξ/20 beyond (the blob is a Stokeslet plus smooth corrections there and the
    far kernel is smooth on the scale ξ)."""
    inner = np.arange(0.0, 10.0 * eps, 0.05 * min(xi, eps))
    outer = np.arange(0.0, 25.0 * max(xi, eps) + 0.05 * xi, 0.05 * xi)
    return np.union1d(inner, outer[outer >= 10.0 * eps])


@functools.lru_cache(maxsize=256)
def near_cutoff(eps: float, xi: float, tol: float) -> float | None:
    """r_c [µm]: the smallest probe radius beyond which every near coefficient is below ``tol``
    relative to the blob's self-mobilities (μ cancels); None when the near part is still above
    ``tol`` at the end of the probe."""
    r = _probe(eps, xi)
    near = closed_form_coefficients(r, eps, 1.0) - \
        radial_coefficients(r, lambda k: far_symbol(k, eps, xi), _kmax(xi), 1.0)
    big = np.nonzero(_near_magnitude(r, near, eps, 1.0) >= tol)[0]
    if big.size and big[-1] == r.size - 1:
        return None
    return float(r[big[-1] + 1]) if big.size else float(r[1])


@functools.lru_cache(maxsize=16)
def near_table(eps: float, xi: float, mu: float, tol: float = 1e-10,
               points_per_xi: int = 400) -> NearTable:
    """Tabulate the near kernel for (ε, ξ, μ) with the cutoff r_c of :func:`near_cutoff`. Kept
    for the next solver of the same (ε, ξ, μ, tol) (a run builds its solver for the preflight
    checks and again for the run; the Hankel transforms take seconds); never written."""
    rc = near_cutoff(float(eps), float(xi), float(tol))
    if rc is None:
        raise ValueError(f"ewald: the near part for eps = {eps:g}, xi = {xi:g} µm does not fall "
                         f"below ewald_tol = {tol:g} within {_probe(eps, xi)[-1]:.3g} µm; use a "
                         "larger tolerance or a larger xi")
    dr = xi / points_per_xi
    r = (np.arange(int(np.ceil(rc / dr)) + 4) - 1) * dr
    table = radial_coefficients(r, lambda k: far_symbol(k, eps, xi), _kmax(xi), mu)
    return NearTable(eps=float(eps), xi=float(xi), mu=float(mu), rc=rc, dr=dr,
                     table=np.ascontiguousarray(table))


def mode_cutoff(box: Sequence[float], n: Sequence[int]) -> float:
    """Smallest |k| along an axis that the mode set drops (|m_d| < n_d/2 kept) [µm⁻¹]."""
    return min(2.0 * np.pi * ((int(m) + 1) // 2) / float(L) for L, m in zip(box, n))


def grid_xi(box: Sequence[float], n: Sequence[int], eps: float, tol: float = 1e-10) -> float:
    """Smallest ξ whose far symbol s = ψ̂_ε φ_ξ is below ``tol`` at the first dropped mode
    (so the modes resolve the far part); φ_ξ(k) is decreasing in kξ."""
    kc = mode_cutoff(box, n)
    target = tol / max(float(blob_hat(np.array([kc]), eps)[0]), 1e-300)
    if target >= 1.0:
        return 0.0   # ψ̂ alone is below tol: no split needed
    return crossing(lambda x: screen_hat(np.array([x]), 1.0)[0], target, 60.0) / kc   # x = k_c ξ


def mode_truncation(box: Sequence[float], n: Sequence[int], eps: float,
                    split: NearTable | None) -> float:
    """What the modes carry at the first dropped mode, s(k_c) (ψ̂_ε unsplit; s(0) = 1): the
    relative size of the far part the mode set leaves out."""
    return float(mode_symbol(np.array([mode_cutoff(box, n)]), eps, split)[0])


#: ratio of the widths box_xi picks from, (L_min/4)·2^{−j/8} (j = 0, 1, …) down to ε/4: the
#: same rungs for every n, so ξ does not move under refinement
_RUNG = 2.0 ** (-1.0 / 8.0)


@functools.lru_cache(maxsize=64)
def box_xi(box: tuple[float, ...], eps: float, tol: float) -> float | None:
    """The largest rung ξ whose near cutoff r_c(ξ, tol) is below half the smallest box edge;
    None when no rung down to ε/4 has one (the blob's own algebraic tail, ~ε⁴ξ⁴/r⁹, is then too
    long for the box at this tolerance). r_c grows with ξ (docs/grid.md): a bisection on the
    rungs."""
    half = 0.5 * min(box)
    top = 0.5 * half
    last = int(np.floor(np.log(0.25 * eps / top) / np.log(_RUNG)))   # the rung nearest ε/4
    if last < 0:
        return None

    def fits(j: int) -> bool:
        rc = near_cutoff(float(eps), top * _RUNG**j, float(tol))
        return rc is not None and rc < half

    if not fits(last):
        return None
    lo, hi = -1, last                     # fits(hi); the smallest such j is the widest ξ
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    return top * _RUNG**hi


#: ewald_xi's words: "grid" the smallest ξ the modes resolve; "auto" each backend's default
#: ("fft": "grid", every resolved ξ gives the same sum and the smallest is the cheapest;
#: "mac": box_xi, its error falls as (h/ξ)²)
XI_SETTINGS = ("auto", "grid")


def check_xi_setting(xi: Any) -> None:
    """ValueError unless ξ is None, one of XI_SETTINGS or a positive finite width."""
    if xi is None or (isinstance(xi, str) and xi in XI_SETTINGS):
        return
    if not (isinstance(xi, (int, float)) and not isinstance(xi, bool) and np.isfinite(xi)
            and xi > 0):
        raise ValueError(f"ewald_xi: expected one of {XI_SETTINGS}, a positive width [µm] or "
                         f"none, got {xi!r}")


def make_split(box: Sequence[float], n: Sequence[int], eps: float, mu: float,
               xi: float | str, tol: float) -> NearTable | None:
    """The split for a mode set: ξ ("grid" or "auto": the smallest the modes resolve to tol),
    its near table and r_c; None when the modes resolve ψ̂_ε itself. ValueError naming the
    setting when the modes do not resolve the given ξ or r_c is not below half the smallest box
    edge."""
    xi_modes = grid_xi(box, n, eps, tol)
    x = xi_modes if xi in XI_SETTINGS else float(xi)
    if x == 0.0:
        return None
    if x < xi_modes * (1.0 - 1e-9):
        raise ValueError(f"ewald_xi: {x:.4g} µm is not resolved by n = {tuple(n)} over the box "
                         f"{tuple(box)} to ewald_tol {tol:g}; use ewald_xi ≥ {xi_modes:.4g} µm, "
                         "'grid', or more modes")
    rc = near_cutoff(float(eps), x, float(tol))   # before the table: the cheap refusal
    if rc is not None and rc >= 0.5 * min(box):
        raise ValueError(f"ewald_xi: the near cutoff r_c = {rc:.4g} µm for ξ = {x:.4g} µm "
                         f"must be below half the smallest box edge, {0.5 * min(box):.4g} µm; "
                         "use more modes n (a smaller ξ) or no split")
    return near_table(eps, x, mu, tol)


def mac_split(box: Sequence[float], n: Sequence[int], eps: float, mu: float,
              xi: float | str | None, tol: float) -> tuple[NearTable | None, str]:
    """The MAC blob route's split and a line saying which route it is. None: unsplit (the modes
    carry ψ̂_ε). "auto": ξ = box_xi, fixed for every n (the MAC error of the far part is
    O((h/ξ)²), docs/grid.md), unsplit when no ξ fits the box; "grid" or a width: make_split
    (ValueError where it does not fit)."""
    if xi is None:
        return None, "unsplit (ewald_xi none): the modes carry the blob transform itself"
    if xi != "auto":
        tab = make_split(box, n, eps, mu, xi, tol)
        return tab, (f"split at ewald_xi = {xi!r}: xi = {tab.xi:.4g} µm, r_c = {tab.rc:.4g} µm"
                     if tab is not None else "unsplit: the modes resolve the blob to ewald_tol")
    x = box_xi(tuple(float(L) for L in box), float(eps), float(tol))
    if x is None:
        return None, (f"unsplit: no split width has its near cutoff below half the box "
                      f"({0.5 * min(box):.4g} µm) at ewald_tol = {tol:g} for eps = {eps:g} µm")
    tab = near_table(eps, x, mu, tol)
    return tab, f"split at xi = {x:.4g} µm (ewald_xi 'auto'), r_c = {tab.rc:.4g} µm"


@njit(cache=True, inline="always")
def _lagrange4(tab, q, x):
    """4-point Lagrange interpolation of row q at fractional table index x (≥ 1)."""
    j = int(x)
    t = x - j
    f0, f1, f2, f3 = tab[q, j - 1], tab[q, j], tab[q, j + 1], tab[q, j + 2]
    return (-t * (t - 1.0) * (t - 2.0) / 6.0 * f0 + (t + 1.0) * (t - 1.0) * (t - 2.0) / 2.0 * f1
            - (t + 1.0) * t * (t - 2.0) / 2.0 * f2 + (t + 1.0) * t * (t - 1.0) / 6.0 * f3)


@njit(parallel=True, cache=True)
def _near_sum(start, src, dx, dy, dz, G, M, tab, dr, e2, inv_mu, U, W):
    """U, W at each target i += near kernel (closed-form blob − tabulated far part) of its
    pairs start[i]:start[i+1] (sources src, displacements target − source)."""
    K = start.shape[0] - 1
    c8 = inv_mu / (8.0 * np.pi)
    for i in prange(K):
        ux = uy = uz = wx = wy = wz = 0.0
        for p in range(start[i], start[i + 1]):
            j = src[p]
            rx, ry, rz = dx[p], dy[p], dz[p]
            r2 = rx * rx + ry * ry + rz * rz
            a, b, c, d, e = blob_coefficients(r2, e2)
            x = np.sqrt(r2) / dr + 1.0
            a = c8 * a - _lagrange4(tab, 0, x)
            b = c8 * b - _lagrange4(tab, 1, x)
            c = c8 * c - _lagrange4(tab, 2, x)
            d = c8 * d - _lagrange4(tab, 3, x)
            e = c8 * e - _lagrange4(tab, 4, x)
            gx, gy, gz = G[j, 0], G[j, 1], G[j, 2]
            mx, my, mz = M[j, 0], M[j, 1], M[j, 2]
            gr = gx * rx + gy * ry + gz * rz
            mr = mx * rx + my * ry + mz * rz
            ux += a * gx + b * gr * rx + c * (my * rz - mz * ry)
            uy += a * gy + b * gr * ry + c * (mz * rx - mx * rz)
            uz += a * gz + b * gr * rz + c * (mx * ry - my * rx)
            wx += c * (gy * rz - gz * ry) + d * mx + e * mr * rx
            wy += c * (gz * rx - gx * rz) + d * my + e * mr * ry
            wz += c * (gx * ry - gy * rx) + d * mz + e * mr * rz
        U[i, 0] += ux
        U[i, 1] += uy
        U[i, 2] += uz
        W[i, 0] += wx
        W[i, 1] += wy
        W[i, 2] += wz


def _wrap(P: np.ndarray, box: np.ndarray) -> np.ndarray:
    Q = np.mod(P, box)
    return np.where(Q >= box, 0.0, Q)   # mod can round up to the edge itself


def near_field(tab: NearTable, box: Sequence[float], targets: np.ndarray, X: np.ndarray,
               G: np.ndarray, M: np.ndarray | None, U: np.ndarray, W: np.ndarray) -> int:
    """Add the near part of the split to U, W (K, 3) in place: every (target, source) pair
    within r_c (a marker with itself included), nearest periodic image. Returns the number of
    pairs."""
    L = np.asarray(box, dtype=np.float64)
    if tab.rc >= 0.5 * L.min():
        raise ValueError(f"ewald: the near-field cutoff r_c = {tab.rc:.4g} µm (ξ = "
                         f"{tab.xi:.4g} µm) must be below half the smallest box edge, "
                         f"{0.5 * L.min():.4g} µm; use more modes n (a smaller ξ) or a larger box")
    Mz = np.ascontiguousarray(np.zeros_like(G) if M is None else M)
    ts = cKDTree(_wrap(X, L), boxsize=L)
    # targets in chunks so the pair list stays bounded (flow fields: ~1e5–1e6 passive targets)
    chunk = max(1, int(_MAX_PAIRS // max(1, X.shape[0])))
    total = 0
    for lo in range(0, targets.shape[0], chunk):
        Tc = targets[lo:lo + chunk]
        pairs = cKDTree(_wrap(Tc, L), boxsize=L).sparse_distance_matrix(
            ts, tab.rc, output_type="ndarray")
        i = pairs["i"].astype(np.int64)
        j = pairs["j"].astype(np.int64)
        del pairs
        order = np.argsort(i, kind="stable")
        i, j = i[order], j[order]
        D = Tc[i] - X[j]
        D -= L * np.round(D / L)
        start = np.searchsorted(i, np.arange(Tc.shape[0] + 1)).astype(np.int64)
        _near_sum(start, j, np.ascontiguousarray(D[:, 0]), np.ascontiguousarray(D[:, 1]),
                  np.ascontiguousarray(D[:, 2]), G, Mz, tab.table, tab.dr, tab.eps**2,
                  1.0 / tab.mu, U[lo:lo + chunk], W[lo:lo + chunk])
        total += int(i.size)
    return total
