"""Immersed-boundary delta kernels and the Fourier transform of the regularized-Stokeslet blob.

An IB kernel is a 1-D function φ(r) of the distance r in grid units; the 3-D discrete delta is
δ_h(x) = Π_d φ(x_d / h_d) / h_d (GRID.md §3). Each kernel here is described by its *stencil*:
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
    numerically (batched SVD null vector + the root that is continuous), not tabulated.
``gaussian``
    φ(r) = exp(−r²/(2σ²)) / (√(2π) σ), σ in grid units (default 1), truncated at |r| < 8σ
    (truncation error < 1e−14). Not an exact partition of unity (error ~ exp(−2π²σ²)).

Blob
----
The blob of MODEL.md §1, ψ_ε(r) = 15ε⁴ / (8π (r² + ε²)^{7/2}), has the 3-D Fourier transform
ψ̂(k) = ½ (εk)² K₂(εk), ψ̂(0) = 1 (GRID.md §1), see :func:`blob_hat`.
"""
from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray
from scipy import special

Array = NDArray[np.float64]

__all__ = [
    "IB_KERNELS", "BKP6_K", "BKP6_SUM_SQUARES", "stencil_width", "stencil", "phi", "blob_hat",
    "blob_hat_negligible",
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


def _bkp6_weights(f: Array) -> Array:
    """BKP6 weights for fractional parts f in [0, 1): shape (len(f), 6), column c holds
    φ(f − j) with j = c − 2 (nodes floor(s) − 2 ... floor(s) + 3)."""
    f = np.asarray(f, dtype=np.float64).ravel()
    j = np.arange(-2, 4, dtype=np.float64)
    d = f[:, None] - j[None, :]                                   # (P, 6)
    even = np.broadcast_to((j % 2 == 0).astype(np.float64), d.shape)
    odd = 1.0 - even
    A = np.stack([even, odd, d, d**2, d**3], axis=1)              # (P, 5, 6)
    b = np.array([0.5, 0.5, 0.0, BKP6_K, 0.0])
    # particular solution of minimum norm and the null vector, from one SVD per point
    U, S, Vt = np.linalg.svd(A)                                   # Vt (P, 6, 6)
    ap = np.einsum("pij,pi,pi->pj", Vt[:, :5, :], np.einsum("pij,i->pj", U, b), 1.0 / S)
    n = Vt[:, 5, :]
    n = n * np.sign(n[:, 5])[:, None]                             # orient: n[5] > 0
    qa = np.einsum("pj,pj->p", n, n)
    qb = 2.0 * np.einsum("pj,pj->p", ap, n)
    qc = np.einsum("pj,pj->p", ap, ap) - BKP6_SUM_SQUARES
    t = (-qb + np.sqrt(np.maximum(qb * qb - 4.0 * qa * qc, 0.0))) / (2.0 * qa)
    return ap + t[:, None] * n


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


def blob_hat_negligible(eps: float, tol: float = 1e-16) -> float:
    """Smallest wavenumber [µm⁻¹] beyond which ψ̂ < tol (ψ̂ is monotone decreasing)."""
    lo, hi = 0.0, 200.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if blob_hat(np.array([mid]), 1.0)[0] > tol:
            lo = mid
        else:
            hi = mid
    return hi / float(eps)
