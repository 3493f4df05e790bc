"""Spreading and interpolation between markers and a grid (IB kernels) or a Fourier mode set (blob).

Real-space IB kernels (kernels.py)
----------------------------------
A grid field component lives on nodes x_i = (i + shift) ∘ h, i in [0, n) per dimension (shift in
cell units: 0 for cell corners, ½ for centres; the MAC solver uses one shift per staggered
component). Spreading a per-marker quantity F_j (for example a force [g µm s⁻²]) gives the density

    f(x_i) = Σ_j F_j δ_h(x_i − X_j),         δ_h(x) = Π_d φ(x_d/h_d)/h_d      [F / µm³]

and interpolation of a field f gives  f(X_j) = Σ_i f(x_i) h³ δ_h(x_i − X_j). The two are adjoint
in the grid inner product ⟨a, b⟩_h = h³ Σ_i a_i b_i, so grid mobilities J L⁻¹ S stay symmetric
whenever the grid operator L is (tested).

Per dimension the grid is periodic, or bounded by walls (``fold``): nodes that fall outside
[0, n) are reflected back into the domain with the sign of the boundary condition (docs/grid.md).
For a wall at the node plane i = 0 (a w-face, value fixed at 0) use fold = ("node", −1): node −i
maps to +i with weight sign −1, and node 0 itself receives nothing (it is the Dirichlet value).
For edges lying on the wall planes (kept as unknowns) use fold = ("edge", s): the same mirror
without dropping planes 0 and n. For a wall half-way between nodes (u, v, p at cell centres,
wall at i = −½) use fold = ("cell", s): node −1−i maps to i with sign s (−1 for the no-slip
tangential velocity, +1 for pressure).

Blob (Fourier side, docs/grid.md)
-------------------------------
The blob must not be sampled on the grid. The periodic solvers instead need, for the mode set
k = 2π m / L with |m_d| < n_d/2,

    Ĝ(k) = Σ_j c_j e^{−i k·X_j}            (type-1 NUFFT, :func:`fourier_sums`)
    u(x_p) = Σ_k û(k) e^{+i k·x_p}         (type-2 NUFFT, :func:`fourier_eval`)

Both are done with FINUFFT when it is installed (``method="finufft"``, relative accuracy
``tol``), or by an exact direct sum (``method="direct"``, cost O(P n³), for small problems and as
the test reference). The direct sum is separable: e^{−ik·X} = e^{−ik₁x}e^{−ik₂y}e^{−ik₃z}.
:func:`fourier_sums_real` / :func:`fourier_eval_real` carry two real components per complex
transform (real strengths give Hermitian sums), halving the transforms.
:func:`fourier_sums_range` / :func:`fourier_eval_range` do the same on any box of consecutive
integer modes m_d ∈ [a_d, a_d + M_d) — one rank's share of a distributed FFT — as a centred
NUFFT of M_d modes with the strengths (or the values) modulated by e^{∓i m0·x}, m0 the box's centre.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from numba import njit
from numpy.typing import NDArray

from ibsolver.fluids import kernels as _k

Array = NDArray[np.float64]

__all__ = ["spread", "interpolate", "fourier_sums", "fourier_eval", "have_finufft",
           "wavenumbers", "fourier_sums_real", "fourier_eval_real", "fourier_sums_range",
           "fourier_eval_range"]

try:  # optional dependency: exact (to tol) fast Fourier-side spreading of the blob
    import finufft as _finufft
except ImportError:  # pragma: no cover - exercised only without finufft
    _finufft = None


def have_finufft() -> bool:
    """True when the optional FINUFFT package imports here."""
    return _finufft is not None


# --------------------------------------------------------------------------------------------
# real-space IB kernels
# --------------------------------------------------------------------------------------------

def _node_map(n: int, W: int, fold: tuple[str, float] | None, i0: NDArray[np.int64],
              window: tuple[int, int] | None = None) -> tuple[NDArray[np.int64], Array]:
    """Map unwrapped node indices i0 + (0..W-1) to (local index, sign); index −1 = dropped.

    ``window = (start, m)`` keeps only nodes start … start + m − 1 (wrapped periodically when
    fold is None) and returns indices relative to start: the slab a rank owns.
    """
    idx = i0[:, None] + np.arange(W)[None, :]
    sign = np.ones(idx.shape)
    if fold is None:
        idx = np.mod(idx, n)
        if window is not None:
            idx = np.mod(idx - window[0], n)
            idx = np.where(idx < window[1], idx, -1)
            sign = np.where(idx >= 0, sign, 0.0)
        return idx, sign
    kind, s = fold
    if kind in ("node", "edge"):   # walls on node planes 0 and n (mirror about them)
        lo = idx < 0
        idx = np.where(lo, -idx, idx)
        sign = np.where(lo, s, sign)
        hi = idx > n
        idx = np.where(hi, 2 * n - idx, idx)
        sign = np.where(hi, s, sign)
        drop = (idx < 0) | (idx > n)
        if kind == "node":         # Dirichlet values on the wall planes: not unknowns
            drop |= (idx == 0) | (idx == n)
    elif kind == "cell":        # walls half-way: at −½ and at n − ½
        lo = idx < 0
        idx = np.where(lo, -1 - idx, idx)
        sign = np.where(lo, s, sign)
        hi = idx >= n
        idx = np.where(hi, 2 * n - 1 - idx, idx)
        sign = np.where(hi, s, sign)
        drop = (idx < 0) | (idx >= n)
    else:
        raise ValueError(f"fold: unknown kind {kind!r} (use 'node', 'edge' or 'cell')")
    if window is not None:
        idx = idx - window[0]
        drop |= (idx < 0) | (idx >= window[1])
    idx = np.where(drop, -1, idx)
    return idx, np.where(drop, 0.0, sign)


def _weights(X: Array, h: Sequence[float], n: Sequence[int], shift: Sequence[float],
             kernel: str, sigma: float, folds: Sequence[tuple[str, float] | None],
             window: tuple[int, int] | None = None):
    out = []
    for d in range(3):
        sig = float(sigma[d]) if np.ndim(sigma) else float(sigma)
        i0, w = _k.stencil(kernel, X[:, d] / h[d] - shift[d], sig)
        idx, sgn = _node_map(int(n[d]), w.shape[1], folds[d], i0, window if d == 2 else None)
        out.append((np.ascontiguousarray(idx), np.ascontiguousarray(w * sgn)))
    return out


@njit(cache=True)
def _spread_kernel(ix, wx, iy, wy, iz, wz, F, out):
    P = F.shape[0]
    C = F.shape[1]
    for p in range(P):
        for a in range(ix.shape[1]):
            i = ix[p, a]
            if i < 0:
                continue
            for b in range(iy.shape[1]):
                j = iy[p, b]
                if j < 0:
                    continue
                wab = wx[p, a] * wy[p, b]
                for c in range(iz.shape[1]):
                    k = iz[p, c]
                    if k < 0:
                        continue
                    w = wab * wz[p, c]
                    for q in range(C):
                        out[q, i, j, k] += w * F[p, q]


@njit(cache=True)
def _interp_kernel(ix, wx, iy, wy, iz, wz, f, out):
    P = out.shape[0]
    C = out.shape[1]
    for p in range(P):
        for a in range(ix.shape[1]):
            i = ix[p, a]
            if i < 0:
                continue
            for b in range(iy.shape[1]):
                j = iy[p, b]
                if j < 0:
                    continue
                wab = wx[p, a] * wy[p, b]
                for c in range(iz.shape[1]):
                    k = iz[p, c]
                    if k < 0:
                        continue
                    w = wab * wz[p, c]
                    for q in range(C):
                        out[p, q] += w * f[q, i, j, k]


def spread(X: Array, F: Array, *, h: Sequence[float], n: Sequence[int],
           kernel: str = "peskin4", shift: Sequence[float] = (0.0, 0.0, 0.0), sigma: float = 1.0,
           folds: Sequence[tuple[str, float] | None] = (None, None, None),
           window: tuple[int, int] | None = None, out: Array | None = None) -> Array:
    """Spread per-marker values onto grid nodes with an IB kernel.

    Parameters
    ----------
    X : (P, 3) array
        Marker positions [µm]; the grid origin is the point 0.
    F : (P, C) array
        Per-marker values (forces [g µm s⁻²], torques, …), C components.
    h : 3 floats
        Grid spacing per dimension [µm].
    n : 3 ints
        Number of nodes per dimension.
    kernel : {"peskin4", "bkp6", "gaussian"}
    shift : 3 floats
        Node offset in cell units: node i sits at (i + shift_d) h_d.
    sigma : float or 3 floats
        Gaussian width in grid units (per dimension when a 3-tuple).
    folds : 3 entries, None (periodic) or (kind, sign)
        Wall treatment per dimension, see the module docstring.
    window : (start, m), optional
        Keep only the z-planes start … start + m − 1 (a rank's slab); the output then has m
        planes in z. Markers are replicated, so each rank spreads onto its own planes exactly.
    out : (C, n1, n2, n3 or m) array, optional
        Accumulated into in place when given.

    Returns
    -------
    (C, n1, n2, n3) array: the density Σ_j F_j δ_h(x_i − X_j) [F / µm³].
    """
    X = np.ascontiguousarray(X, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.float64).reshape(X.shape[0], -1)
    shape = [int(v) for v in n]
    if window is not None:
        shape[2] = int(window[1])
    if out is None:
        out = np.zeros((F.shape[1],) + tuple(shape))
    (ix, wx), (iy, wy), (iz, wz) = _weights(X, h, n, shift, kernel, sigma, folds, window)
    vol = float(h[0]) * float(h[1]) * float(h[2])
    _spread_kernel(ix, wx / vol, iy, wy, iz, wz, F, out)
    return out


def interpolate(f: Array, X: Array, *, h: Sequence[float], kernel: str = "peskin4",
                shift: Sequence[float] = (0.0, 0.0, 0.0), sigma: float = 1.0,
                folds: Sequence[tuple[str, float] | None] = (None, None, None),
                window: tuple[int, int] | None = None, n: Sequence[int] | None = None) -> Array:
    """Interpolate grid fields to markers: the adjoint of :func:`spread` (times h³).

    Parameters
    ----------
    f : (C, n1, n2, n3) array
        Grid field(s) on nodes (i + shift) ∘ h.
    X : (P, 3) array
        Marker positions [µm].
    h, kernel, shift, sigma, folds, window
        As in :func:`spread`; with a window, f holds only the window's planes and the global
        node counts ``n`` must be given. The result is then the window's partial sum.

    Returns
    -------
    (P, C) array: Σ_i f_i φ(X/h − shift − i) (units of f).
    """
    X = np.ascontiguousarray(X, dtype=np.float64)
    f = np.ascontiguousarray(f, dtype=np.float64)
    if n is None:
        if window is not None:
            raise ValueError("interpolate: a window needs the global node counts n")
        n = f.shape[1:]
    (ix, wx), (iy, wy), (iz, wz) = _weights(X, h, n, shift, kernel, sigma, folds, window)
    out = np.zeros((X.shape[0], f.shape[0]))
    _interp_kernel(ix, wx, iy, wy, iz, wz, f, out)
    return out


# --------------------------------------------------------------------------------------------
# Fourier side (blob)
# --------------------------------------------------------------------------------------------

def wavenumbers(box: Sequence[float], n: Sequence[int]) -> list[Array]:
    """k_d = 2π m / L_d in FFT order (np.fft.fftfreq), one (n_d,) array per dimension [µm⁻¹]."""
    return [2.0 * np.pi * np.fft.fftfreq(int(n[d]), d=float(box[d]) / int(n[d])) for d in range(3)]


def kept_axes(n: Sequence[int]) -> list[NDArray[np.bool_]]:
    """The conjugate-symmetric mode set of the Fourier-side sums, |m_d| < n_d/2 (Nyquist
    dropped), per dimension: (n_d,) masks in FFT order."""
    return [np.abs(np.fft.fftfreq(int(m)) * int(m)) < int(m) / 2.0 for m in n]


def kept_modes(n: Sequence[int]) -> tuple[list[NDArray[np.bool_]], NDArray[np.bool_]]:
    """:func:`kept_axes` and their (n1, n2, n3) product."""
    keep = kept_axes(n)
    return keep, keep[0][:, None, None] & keep[1][None, :, None] & keep[2][None, None, :]


def _scaled(X: Array, box: Sequence[float]) -> list[Array]:
    return [np.ascontiguousarray(2.0 * np.pi * np.mod(X[:, d], box[d]) / box[d])
            for d in range(3)]


def fourier_sums(X: Array, C: Array, box: Sequence[float], n: Sequence[int], *,
                 method: str = "finufft", tol: float = 1e-14,
                 nufft_opts: dict | None = None) -> Array:
    """Return S[c, k] = Σ_j C[j, c] e^{−i k·X_j} on the mode set of an n-grid, FFT order.

    Parameters
    ----------
    X : (P, 3) array
        Source positions [µm] (any real values; the sum is periodic in the box).
    C : (P, Q) array
        Real or complex strengths, Q components.
    box : 3 floats
        Box edges L_d [µm].
    n : 3 ints
        Mode counts; modes m_d = −n_d/2 … n_d/2 − 1 in np.fft order.
    method : {"finufft", "direct"}
    tol : float
        FINUFFT relative accuracy (ignored by "direct").
    nufft_opts : dict, optional
        Further FINUFFT options (e.g. ``upsampfac``, ``nthreads``).

    Returns
    -------
    (Q, n1, n2, n3) complex array.
    """
    X = np.ascontiguousarray(X, dtype=np.float64)
    C = np.ascontiguousarray(np.asarray(C).reshape(X.shape[0], -1), dtype=np.complex128)
    n = tuple(int(v) for v in n)
    if method == "finufft":
        if _finufft is None:
            raise ImportError("fourier_sums: method 'finufft' needs the finufft package")
        x, y, z = _scaled(X, box)
        out = _finufft.nufft3d1(x, y, z, np.ascontiguousarray(C.T), n, isign=-1, eps=tol,
                                modeord=1, **(nufft_opts or {}))
        return np.asarray(out).reshape((C.shape[1],) + n)
    if method == "direct":
        k = wavenumbers(box, n)
        e = [np.exp(-1j * np.outer(X[:, d], k[d])) for d in range(3)]
        return np.einsum("pq,pa,pb,pc->qabc", C, e[0], e[1], e[2], optimize=True)
    raise ValueError(f"method: expected 'finufft' or 'direct', got {method!r}")


def fourier_eval(F: Array, X: Array, box: Sequence[float], *, method: str = "finufft",
                 tol: float = 1e-14, nufft_opts: dict | None = None) -> Array:
    """Return u[p, c] = Σ_k F[c, k] e^{+i k·X_p} (complex), the adjoint of :func:`fourier_sums`.

    Parameters
    ----------
    F : (Q, n1, n2, n3) complex array
        Fourier coefficients in FFT order.
    X : (P, 3) array
        Evaluation points [µm].
    box, method, tol, nufft_opts
        As in :func:`fourier_sums`.

    Returns
    -------
    (P, Q) complex array.
    """
    X = np.ascontiguousarray(X, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.complex128)
    n = F.shape[1:]
    if method == "finufft":
        if _finufft is None:
            raise ImportError("fourier_eval: method 'finufft' needs the finufft package")
        x, y, z = _scaled(X, box)
        out = _finufft.nufft3d2(x, y, z, F, isign=1, eps=tol, modeord=1, **(nufft_opts or {}))
        return np.asarray(out).reshape(F.shape[0], X.shape[0]).T
    if method == "direct":
        k = wavenumbers(box, n)
        e = [np.exp(1j * np.outer(X[:, d], k[d])) for d in range(3)]
        return np.einsum("qabc,pa,pb,pc->pq", F, e[0], e[1], e[2], optimize=True)
    raise ValueError(f"method: expected 'finufft' or 'direct', got {method!r}")


def _neg_modes(S: Array) -> Array:
    """S(−k) for arrays (Q, n1, n2, n3) in FFT order (index m ↦ −m mod n on each axis)."""
    return np.roll(np.flip(S, axis=(1, 2, 3)), 1, axis=(1, 2, 3))


def fourier_sums_real(X: Array, C: Array, box: Sequence[float], n: Sequence[int], *,
                      method: str = "finufft", tol: float = 1e-14,
                      nufft_opts: dict | None = None) -> Array:
    """:func:`fourier_sums` for real strengths C (P, Q), two components per complex transform.

    Columns a, b are sent as a + i b; since each real column's sums are Hermitian,
    S_a(k) = (S(k) + conj S(−k))/2 and S_b(k) = (S(k) − conj S(−k))/(2i). Returns (Q, n1, n2, n3)
    complex (the unpaired Nyquist modes of even n are not meaningful; callers drop them).
    """
    C = np.asarray(C, dtype=np.float64).reshape(X.shape[0], -1)
    Q = C.shape[1]
    h = (Q + 1) // 2
    Cp = np.zeros((C.shape[0], 2 * h))
    Cp[:, :Q] = C
    S = fourier_sums(X, Cp[:, :h] + 1j * Cp[:, h:], box, n, method=method, tol=tol,
                     nufft_opts=nufft_opts)
    Sn = np.conj(_neg_modes(S))
    out = np.concatenate([0.5 * (S + Sn), -0.5j * (S - Sn)])
    return out[:Q]


def fourier_eval_real(F: Array, X: Array, box: Sequence[float], *, method: str = "finufft",
                      tol: float = 1e-14, nufft_opts: dict | None = None) -> Array:
    """Real fields Σ_k F[c, k] e^{ik·X_p} (P, Q) for Hermitian coefficients F (Q, n1, n2, n3),
    evaluating two fields per complex transform (F_a + i F_b gives u_a + i u_b)."""
    Q = F.shape[0]
    h = (Q + 1) // 2
    Fp = np.zeros((2 * h,) + F.shape[1:], dtype=np.complex128)
    Fp[:Q] = F
    u = fourier_eval(Fp[:h] + 1j * Fp[h:], X, box, method=method, tol=tol, nufft_opts=nufft_opts)
    return np.concatenate([u.real, u.imag], axis=1)[:, :Q]


def _check_method(method: str) -> None:
    if method not in ("finufft", "direct"):
        raise ValueError(f"method: expected 'finufft' or 'direct', got {method!r}")


def _modulation(x: Sequence[Array], start: Sequence[int], count: Sequence[int],
                sign: int) -> Array:
    """e^{sign i m0·x} at the scaled points x, m0 = a + ⌊M/2⌋: it shifts FINUFFT's centred
    modes m' = −⌊M/2⌋ … ⌈M/2⌉ − 1 onto the box [a, a + M)."""
    m0 = np.asarray(start, dtype=np.int64) + np.asarray(count, dtype=np.int64) // 2
    return np.exp(sign * 1j * (m0[0] * x[0] + m0[1] * x[1] + m0[2] * x[2]))


def _range_wavenumbers(box, start, count) -> list[Array]:
    return [2.0 * np.pi * np.arange(int(start[d]), int(start[d]) + int(count[d])) / float(box[d])
            for d in range(3)]


def fourier_sums_range(X: Array, C: Array, box: Sequence[float], start: Sequence[int],
                       count: Sequence[int], *, method: str = "finufft", tol: float = 1e-14,
                       nufft_opts: dict | None = None) -> Array:
    """Return S[c, m] = Σ_j C[j, c] e^{−i k_m·X_j}, k_m = 2π m / L, for the modes
    m_d = start_d … start_d + count_d − 1 (in that order, not FFT order).

    Parameters
    ----------
    X : (P, 3) array
        Source positions [µm].
    C : (P, Q) array
        Real or complex strengths.
    box : 3 floats
        Box edges [µm].
    start, count : 3 ints each
        The first mode and the number of modes per dimension (count may be 0).
    method, tol, nufft_opts
        As in :func:`fourier_sums`.

    Returns
    -------
    (Q, count1, count2, count3) complex array.
    """
    X = np.ascontiguousarray(X, dtype=np.float64)
    C = np.ascontiguousarray(np.asarray(C).reshape(X.shape[0], -1), dtype=np.complex128)
    count = tuple(int(v) for v in count)
    _check_method(method)
    if min(count) == 0 or X.shape[0] == 0:
        return np.zeros((C.shape[1],) + count, dtype=np.complex128)
    if method == "finufft":
        if _finufft is None:
            raise ImportError("fourier_sums_range: method 'finufft' needs the finufft package")
        x = _scaled(X, box)
        mod = _modulation(x, start, count, -1)
        out = _finufft.nufft3d1(x[0], x[1], x[2], np.ascontiguousarray((C * mod[:, None]).T),
                                count, isign=-1, eps=tol, modeord=0, **(nufft_opts or {}))
        return np.asarray(out).reshape((C.shape[1],) + count)
    k = _range_wavenumbers(box, start, count)                       # "direct"
    e = [np.exp(-1j * np.outer(X[:, d], k[d])) for d in range(3)]
    return np.einsum("pq,pa,pb,pc->qabc", C, e[0], e[1], e[2], optimize=True)


def fourier_eval_range(F: Array, X: Array, box: Sequence[float], start: Sequence[int], *,
                       method: str = "finufft", tol: float = 1e-14,
                       nufft_opts: dict | None = None) -> Array:
    """Return u[p, c] = Σ_m F[c, m] e^{+i k_m·X_p} (complex) over the modes of
    :func:`fourier_sums_range` (F's shape gives the counts), its adjoint: (P, Q)."""
    X = np.ascontiguousarray(X, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.complex128)
    count = F.shape[1:]
    _check_method(method)
    if min(count) == 0 or X.shape[0] == 0:
        return np.zeros((X.shape[0], F.shape[0]), dtype=np.complex128)
    if method == "finufft":
        if _finufft is None:
            raise ImportError("fourier_eval_range: method 'finufft' needs the finufft package")
        x = _scaled(X, box)
        out = _finufft.nufft3d2(x[0], x[1], x[2], F, isign=1, eps=tol, modeord=0,
                                **(nufft_opts or {}))
        mod = _modulation(x, start, count, +1)
        return np.asarray(out).reshape(F.shape[0], X.shape[0]).T * mod[:, None]
    k = _range_wavenumbers(box, start, count)                       # "direct"
    e = [np.exp(1j * np.outer(X[:, d], k[d])) for d in range(3)]
    return np.einsum("qabc,pa,pb,pc->pq", F, e[0], e[1], e[2], optimize=True)
