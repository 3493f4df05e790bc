"""Immersed-boundary delta kernels and the Fourier transform of the regularized-Stokeslet blob.

An IB kernel is a 1-D function φ(r) of the distance r in grid units; the 3-D discrete delta is
δ_h(x) = Π_d φ(x_d / h_d) / h_d (docs/grid.md). Each kernel here is described by its *stencil*:
for a marker at grid coordinate s (position/h, measured from the grid node with index 0) it
touches the W nodes ``i0, i0+1, ..., i0+W-1`` with weights φ(s - i), returned by
:func:`stencil`. Spreading (spreading.py) uses the weights divided by h³, interpolation the
weights themselves, so the two are adjoint up to the factor h³ (the grid inner product).

Kernels
-------
``peskin4``
    Peskin (2002), Acta Numerica 11, eq. (6.27): 4-point support, zero first moment,
    Σφ² = 3/8. Its second moment varies with the position of the marker in the cell.
``bkp6``
    Bao, Kaye & Peskin (2016), J. Comput. Phys. 316, 139: 6-point C³ kernel with zero first and
    third moments, constant second moment K = 59/60 − √29/20 and constant Σφ². It is defined
    implicitly; for each r in [0, 1) the six weights solve five linear moment conditions and the
    quadratic Σφ² = C, where C follows from the symmetric values at r = 0. Solved here
    per point (a 5×5 solve and one quadratic, numba), not tabulated.
``gaussian``
    φ(r) = exp(−r²/(2σ²)) / (√(2π) σ), σ in grid units (default 1), truncated at |r| < 8σ
    (truncation error < 1e−14). Not an exact partition of unity (error ~ exp(−2π²σ²)).

Blob
----
The blob of docs/model.md §1, ψ_ε(r) = 15ε⁴ / (8π (r² + ε²)^{7/2}), has the 3-D Fourier transform
ψ̂(k) = ½ (εk)² K₂(εk), ψ̂(0) = 1 (docs/grid.md), see :func:`blob_hat`.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from numba import njit
from scipy import special

Array = NDArray[np.float64]

__all__ = [
    "IB_KERNELS", "BKP6_K", "BKP6_SUM_SQUARES", "stencil_width", "stencil", "phi", "blob_hat",
]

#: names of the IB kernels (the blob is handled on the Fourier side, see spreading.py)
IB_KERNELS = ("peskin4", "bkp6", "gaussian")

#: second moment Σ(r−j)²φ(r−j) of the BKP 6-point kernel (Bao, Kaye & Peskin 2016)
BKP6_K = 59.0 / 60.0 - math.sqrt(29.0) / 20.0
_B_P2 = (BKP6_K - 0.5) / 8.0            # φ(±2) at r = 0
_B_P1 = 0.25                            # φ(±1) at r = 0
_B_P0 = 0.5 - 2.0 * _B_P2               # φ(0)
#: Σφ(r−j)² of the BKP 6-point kernel (constant in r)
BKP6_SUM_SQUARES = _B_P0**2 + 2.0 * _B_P1**2 + 2.0 * _B_P2**2

_GAUSS_CUT = 8.0  # truncation radius of the Gaussian in units of sigma


def stencil_width(kernel: str, sigma: float = 1.0) -> int:
    """Number W of grid nodes per dimension touched by one marker."""
    if kernel == "peskin4":
        return 4
    if kernel == "bkp6":
        return 6
    if kernel == "gaussian":
        return 2 * int(math.ceil(_GAUSS_CUT * sigma))
    raise ValueError(f"kernel: unknown IB kernel {kernel!r}; known: {', '.join(IB_KERNELS)}")


def _peskin4(r: Array) -> Array:
    a = np.abs(r)
    out = np.zeros_like(a)
    m1 = a < 1.0
    m2 = (a >= 1.0) & (a < 2.0)
    out[m1] = (3.0 - 2.0 * a[m1] + np.sqrt(1.0 + 4.0 * a[m1] - 4.0 * a[m1] ** 2)) / 8.0
    out[m2] = (5.0 - 2.0 * a[m2] - np.sqrt(np.maximum(-7.0 + 12.0 * a[m2] - 4.0 * a[m2] ** 2,
                                                      0.0))) / 8.0
    return out


@njit(cache=True)
def _bkp6_kernel(f, K, C, out):
    """Fill out (P, 6) with the BKP6 weights of fractional parts f (P,); see _bkp6_weights."""
    A = np.empty((5, 5))
    rhs = np.empty((5, 2))
    for p in range(f.shape[0]):
        for c in range(5):
            j = c - 2
            d = f[p] - j
            A[0, c] = 1.0 if j % 2 == 0 else 0.0
            A[1, c] = 1.0 - A[0, c]
            A[2, c] = d
            A[3, c] = d * d
            A[4, c] = d * d * d
        d5 = f[p] - 3.0
        rhs[0, 0], rhs[1, 0], rhs[2, 0], rhs[3, 0], rhs[4, 0] = 0.5, 0.5, 0.0, K, 0.0
        rhs[0, 1], rhs[1, 1], rhs[2, 1], rhs[3, 1], rhs[4, 1] = 0.0, -1.0, -d5, -d5 * d5, \
            -d5 * d5 * d5
        # Gaussian elimination with partial pivoting, two right-hand sides
        for k in range(5):
            piv = k
            for r in range(k + 1, 5):
                if abs(A[r, k]) > abs(A[piv, k]):
                    piv = r
            if piv != k:
                for c in range(5):
                    A[k, c], A[piv, c] = A[piv, c], A[k, c]
                for c in range(2):
                    rhs[k, c], rhs[piv, c] = rhs[piv, c], rhs[k, c]
            for r in range(k + 1, 5):
                m = A[r, k] / A[k, k]
                for c in range(k, 5):
                    A[r, c] -= m * A[k, c]
                for c in range(2):
                    rhs[r, c] -= m * rhs[k, c]
        for k in range(4, -1, -1):
            for c in range(2):
                acc = rhs[k, c]
                for cc in range(k + 1, 5):
                    acc -= A[k, cc] * rhs[cc, c]
                rhs[k, c] = acc / A[k, k]
        qa = 1.0
        qb = 0.0
        qc = -C
        for k in range(5):
            qa += rhs[k, 1] * rhs[k, 1]
            qb += 2.0 * rhs[k, 0] * rhs[k, 1]
            qc += rhs[k, 0] * rhs[k, 0]
        x = (-qb + np.sqrt(max(qb * qb - 4.0 * qa * qc, 0.0))) / (2.0 * qa)
        for k in range(5):
            out[p, k] = rhs[k, 0] + rhs[k, 1] * x
        out[p, 5] = x


def _bkp6_weights(f: Array) -> Array:
    """BKP6 weights for fractional parts f in [0, 1): shape (len(f), 6), column c holds
    φ(f − j) with j = c − 2 (nodes floor(s) − 2 ... floor(s) + 3).

    The five linear moment conditions (even and odd sums ½, moments 0, K, 0) fix the first five
    weights as p + q x in terms of the last one, x = φ(f − 3); the quadratic Σφ² = C then gives
    x, taking the larger root (the branch continuous with x = 0 at f = 0).
    """
    f = np.ascontiguousarray(np.asarray(f, dtype=np.float64).ravel())
    out = np.empty((f.size, 6))
    _bkp6_kernel(f, BKP6_K, BKP6_SUM_SQUARES, out)
    return out


def _gauss(r: Array, sigma: float) -> Array:
    out = np.exp(-0.5 * (r / sigma) ** 2) / (math.sqrt(2.0 * math.pi) * sigma)
    return np.where(np.abs(r) < _GAUSS_CUT * sigma, out, 0.0)


def stencil(kernel: str, s: Array, sigma: float = 1.0) -> tuple[NDArray[np.int64], Array]:
    """Return (i0, w): first node index (P,) and weights (P, W) for grid coordinates s (P,).

    Parameters
    ----------
    kernel : {"peskin4", "bkp6", "gaussian"}
    s : (P,) array
        Marker coordinate in grid units, measured from the node with index 0 (dimensionless).
    sigma : float
        Gaussian width in grid units (ignored by the other kernels).

    Returns
    -------
    i0 : (P,) int64
        Unwrapped index of the first node touched (the caller wraps it periodically).
    w : (P, W) float64
        Weights φ(s − i) for i = i0 … i0 + W − 1 (dimensionless; Σ_i w = 1 up to the kernel's
        partition-of-unity error).
    """
    s = np.asarray(s, dtype=np.float64).ravel()
    W = stencil_width(kernel, sigma)
    fl = np.floor(s)
    f = s - fl
    i0 = fl.astype(np.int64) - (W // 2 - 1)
    if kernel == "bkp6":
        return i0, _bkp6_weights(f)
    r = (s - i0)[:, None] - np.arange(W, dtype=np.float64)[None, :]
    if kernel == "peskin4":
        return i0, _peskin4(r)
    return i0, _gauss(r, sigma)


def phi(kernel: str, r: Array, sigma: float = 1.0) -> Array:
    """The 1-D kernel φ(r) at arbitrary distances r (grid units), for moment checks and plots."""
    r = np.asarray(r, dtype=np.float64)
    if kernel == "peskin4":
        return _peskin4(r)
    if kernel == "gaussian":
        return _gauss(r, sigma)
    if kernel == "bkp6":
        flat = r.ravel()
        out = np.zeros_like(flat)
        inside = np.abs(flat) < 3.0
        x = flat[inside]
        # φ(x) = weight of node j at fractional part f with f − j = x, f in [0, 1)
        jj = np.floor(-x) + 1.0                      # j = ceil(-x) so that f = x + j in [0, 1)
        f = x + jj
        wrap = f >= 1.0
        f[wrap] -= 1.0
        jj[wrap] -= 1.0
        w = _bkp6_weights(f)
        col = (jj + 2).astype(np.int64)
        ok = (col >= 0) & (col < 6)
        vals = np.zeros_like(x)
        vals[ok] = w[np.nonzero(ok)[0], col[ok]]
        out[inside] = vals
        return out.reshape(r.shape)
    raise ValueError(f"kernel: unknown IB kernel {kernel!r}; known: {', '.join(IB_KERNELS)}")


def blob_hat(k: Array, eps: float) -> Array:
    """Fourier transform of the blob, ψ̂(k) = ½ (εk)² K₂(εk), with ψ̂(0) = 1.

    Parameters
    ----------
    k : array
        Wavenumber magnitudes |k| [µm⁻¹], any shape.
    eps : float
        Blob width ε [µm].

    Returns
    -------
    array of the shape of k (dimensionless). Uses the exponentially scaled Bessel function so
    large εk underflows cleanly to 0 (ψ̂ < 1e−15 beyond εk ≈ 40).
    """
    z = np.abs(np.asarray(k, dtype=np.float64)) * float(eps)
    out = np.ones_like(z)
    nz = z > 0.0
    zz = z[nz]
    out[nz] = 0.5 * zz * zz * special.kve(2, zz) * np.exp(-zz)
    return out


def crossing(f, level: float, hi: float, iters: int = 100) -> float:
    """Where a decreasing scalar function f falls to ``level`` on [0, hi] (bisection; hi when
    it never does)."""
    lo = 0.0
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if f(mid) > level:
            lo = mid
        else:
            hi = mid
    return hi
