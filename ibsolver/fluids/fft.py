"""Periodic spectral (FFT) Stokes solver, registered as ``"fft"`` (docs/grid.md).

Solves μΔu − ∇p + g = 0, ∇·u = 0 in the periodic box [0, L₁)×[0, L₂)×[0, L₃) with, for
point forces g_j and point torques m_j exerted on the fluid at markers X_j,

    g(x) = Σ_j g_j δ(x − X_j) + ½ ∇×(m_j δ(x − X_j)),

where δ is the blob ψ_ε of docs/model.md §1 (``kernel="blob"``) or an IB kernel δ_h (kernels.py).
In Fourier space, k = 2π m / L:

    û(k) = (I − k kᵀ/|k|²) ĝ(k) / (μ |k|²)   (k ≠ 0),     û(0) = 0,     ŵ = ½ i k × û.

Net force (k = 0): a periodic solution needs ∫g = 0, so the k = 0 mode of g is dropped (a
uniform pressure gradient balances the net force) and the mean velocity is set to zero. For a
force-free swimmer nothing is dropped. Torques carry no k = 0 mode.

``kernel="blob"`` (the regularized Stokeslet itself, for cross-checks): spreading and evaluation
happen on the Fourier side with the exact transform ψ̂(k) = ½(εk)²K₂(εk):

    ĝ(k) = (1/V) ψ̂(|k|) Σ_j (g_j + ½ i k × m_j) e^{−i k·X_j},   u(x) = Σ_k û(k) e^{i k·x},

a type-1 then a type-2 NUFFT (FINUFFT when installed, else an exact direct sum), each carrying
two real components per complex transform (3 + 3 transforms for forces and torques). u and w are
evaluated pointwise, so the result is the periodic regularized-Stokeslet sum truncated to the
modes |m_d| < n_d/2 (Nyquist planes dropped so the mode set is conjugate-symmetric). The
truncation error of the self-mobility is 1.4e−5 at ε/h = 4, 3e−8 at 6, 7e−11 at 8 and round-off
from ε/h ≈ 12 on (docs/grid.md). ``n`` is then only the size of the mode set; no real-space grid
is formed.

``ewald_xi`` (blob only): split the blob's Stokes symbol with the screening φ_ξ (ewald.py):
the modes carry ψ̂_ε φ_ξ (so they need to resolve ξ, not ε) and the short-ranged rest is summed
over marker pairs closer than r_c in real space. ``"auto"`` (the same as ``"grid"`` here) picks
the smallest ξ the modes resolve to ``ewald_tol``; the result is the same periodic sum to that
tolerance, at a mode count set by ξ instead of ε (a box of many swimmer lengths at the
filament's ε).

IB kernels (``peskin4``, ``bkp6``, ``gaussian``): forces and torques are spread to the nodes
x_i = i h, the torque density becomes ½∇×(m δ_h) spectrally, and u, w = ½∇×u are interpolated
back with the same kernel (adjoint pair, so the mobility is symmetric).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Mapping

import time

import numpy as np
import scipy.fft as sfft
from numba import njit

from ibsolver.fluids import ewald as _ew
from ibsolver.fluids import kernels as _k
from ibsolver.fluids import spreading as _s
from ibsolver.fluids.base import (DEFAULT_KERNEL, Array, Domain, GridSolver, as_real, as_triple,
                                  build_settings, recorded_eps, register, scalar_eps)

__all__ = ["FFTStokes", "FFTOptions"]

KERNELS = ("blob",) + _k.IB_KERNELS


@dataclass(frozen=True)
class FFTOptions:
    """Settings of the FFT solver, each default defined here once.

    Attributes
    ----------
    box : 3 floats, box edges L_d [µm] (a scalar: a cube).
    n : 3 ints, grid nodes (or Fourier modes) per dimension.
    kernel : "blob" | "peskin4" | "bkp6" | "gaussian".
    eps : float or None, blob width ε [µm] (required for "blob"; IB kernels only record it,
        as one value or (min, max)).
    sigma : float or None, Gaussian kernel width [µm] (default one grid spacing).
    nufft : "auto" | "finufft" | "direct", Fourier-side summation for the blob.
    nufft_tol : float, FINUFFT relative accuracy.
    nufft_opts : dict, further FINUFFT options, e.g. ``{"upsampfac": 1.25, "nthreads": 1}``
        (upsampfac 1.25 is faster and limits the accuracy to ~1e−9; timings in
        docs/performance.md).
    ewald_xi : None (no split: ψ̂_ε resolved on the modes), "auto" or "grid" (the smallest ξ the
        modes resolve to ``ewald_tol``: every resolved ξ gives the same sum, the smallest has the
        fewest near pairs) or a float ξ [µm] (a ValueError if the modes do not resolve
        it): the Ewald split of the blob sum (module docstring; blob only).
    ewald_tol : float, tolerance of the split (near cutoff, and mode resolution of the far part).
    """

    KERNELS: ClassVar[tuple[str, ...]] = KERNELS

    box: tuple[float, float, float]
    n: tuple[int, int, int]
    kernel: str = DEFAULT_KERNEL
    eps: float | tuple[float, float] | None = None
    sigma: float | None = None
    nufft: str = "auto"
    nufft_tol: float = 1e-13
    nufft_opts: Mapping[str, Any] | None = None
    ewald_xi: float | str | None = None
    ewald_tol: float = 1e-10

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen)
        set_("box", as_triple("box", self.box, float))
        set_("n", as_triple("n", self.n, int))
        if self.kernel not in KERNELS:
            raise ValueError(f"kernel: expected one of {KERNELS}, got {self.kernel!r}")
        if self.eps is not None:
            set_("eps", scalar_eps(self.eps) if self.kernel == "blob" else recorded_eps(self.eps))
        if self.sigma is not None:
            set_("sigma", as_real("sigma", self.sigma))
        set_("nufft_tol", as_real("nufft_tol", self.nufft_tol))
        set_("ewald_tol", as_real("ewald_tol", self.ewald_tol))
        if self.kernel == "blob" and self.eps is None:
            raise ValueError("eps: kernel 'blob' needs the blob width eps")
        if self.nufft not in ("auto", "finufft", "direct"):
            raise ValueError(f"nufft: expected 'auto', 'finufft' or 'direct', got {self.nufft!r}")
        if self.nufft == "finufft" and not _s.have_finufft():
            raise ValueError("nufft: 'finufft' requested but the finufft package is not installed")
        if not (0.0 < self.nufft_tol < 1e-2):
            raise ValueError(f"nufft_tol: expected a value in (0, 1e-2), got {self.nufft_tol!r}")
        if self.nufft_opts is not None:
            if not isinstance(self.nufft_opts, Mapping):
                raise ValueError(f"nufft_opts: expected a mapping, got {self.nufft_opts!r}")
            set_("nufft_opts", dict(self.nufft_opts))
        if self.sigma is not None and not self.sigma > 0:
            raise ValueError(f"sigma: must be positive, got {self.sigma!r}")
        if self.ewald_xi is not None:
            if self.kernel != "blob":
                raise ValueError("ewald_xi: the Ewald split is for kernel 'blob' only, got "
                                 f"kernel {self.kernel!r}")
            _ew.check_xi_setting(self.ewald_xi)
        if not (0.0 < self.ewald_tol < 1e-2):
            raise ValueError(f"ewald_tol: expected a value in (0, 1e-2), got {self.ewald_tol!r}")

    @property
    def h(self) -> tuple[float, float, float]:
        """Grid spacing per dimension [µm]."""
        return tuple(L / m for L, m in zip(self.box, self.n))


@register("fft")
class FFTStokes(GridSolver):
    """Periodic spectral Stokes solver (see the module docstring for the method).

    Parameters
    ----------
    mu : float
        Viscosity [g µm⁻¹ s⁻¹].
    eps : float, optional
        Blob width ε [µm]; required with kernel "blob".
    **settings
        Those of :class:`FFTOptions` (box and n required; kernel, sigma, nufft, nufft_tol,
        nufft_opts, ewald_xi, ewald_tol), each with its default defined there.
    """

    def __init__(self, mu: float, eps: Any = None, **settings: Any) -> None:
        super().__init__(mu)
        self.opts = build_settings(FFTOptions, "fft", dict(settings, eps=eps))
        o = self.opts
        self.domain = Domain("periodic", period=o.box)
        self._near = None if o.ewald_xi is None else \
            _ew.make_split(o.box, o.n, o.eps, self.mu, o.ewald_xi, o.ewald_tol)
        self._method = ("finufft" if _s.have_finufft() else "direct") if o.nufft == "auto" \
            else o.nufft
        self._vol = float(np.prod(o.box))
        if o.kernel == "blob":
            kx, ky, kz = np.meshgrid(*_s.wavenumbers(o.box, o.n), indexing="ij", sparse=True)
            _, mask = _s.kept_modes(o.n)
        else:
            k = [2 * np.pi * np.fft.fftfreq(o.n[0], o.h[0]),
                 2 * np.pi * np.fft.fftfreq(o.n[1], o.h[1]),
                 2 * np.pi * np.fft.rfftfreq(o.n[2], o.h[2])]
            kx, ky, kz = np.meshgrid(*k, indexing="ij", sparse=True)
            mask = np.ones((1, 1, 1), dtype=bool)
        self._k = (kx, ky, kz)
        k2 = kx**2 + ky**2 + kz**2
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = np.where(k2 > 0, 1.0 / (self.mu * k2), 0.0)
        if o.kernel == "blob":
            inv = inv * _ew.mode_symbol(np.sqrt(k2), o.eps, self._near) * mask / self._vol
        self._inv = inv * mask
        # odd-derivative symbols (curl) with the Nyquist planes zeroed
        kn = []
        for d, kd in enumerate((kx, ky, kz)):
            m = o.n[d]
            nyq = np.isclose(np.abs(kd), np.pi * m / o.box[d]) if m % 2 == 0 else False
            kn.append(np.where(nyq, 0.0, kd))
        self._kodd = tuple(kn)
        # 1-D copies for the fused numba kernel
        self._k1 = tuple(np.ascontiguousarray(a.ravel()) for a in self._k)
        self._o1 = tuple(np.ascontiguousarray(np.broadcast_to(a, b.shape).ravel())
                         for a, b in zip(self._kodd, self._k))
        self._inv = np.ascontiguousarray(np.broadcast_to(self._inv, k2.shape))
        # Gaussian width in grid units per dimension (default: one grid spacing)
        self._sigma_grid = tuple(o.sigma / hd for hd in o.h) if o.sigma is not None else 1.0

    def _options(self) -> Mapping[str, Any]:
        o = self.opts
        d = {"box": o.box, "n": o.n, "kernel": o.kernel, "eps": o.eps, "sigma": o.sigma,
             "nufft": self._method, "nufft_tol": o.nufft_tol, "nufft_opts": o.nufft_opts}
        if o.ewald_xi is not None:
            d.update(ewald_xi=None if self._near is None else self._near.xi,
                     ewald_rc=None if self._near is None else self._near.rc,
                     ewald_tol=o.ewald_tol)
        return d

    # the Fourier-space Stokes solve shared by both spreading routes
    def _solve_hat(self, Fg: Array, Fm: Array | None) -> Array:
        """(û, ŵ) stacked (6, ...) from force and torque coefficients (3, ...), FFT order."""
        out = np.empty((6,) + Fg.shape[1:], dtype=np.complex128)
        Fg = np.ascontiguousarray(Fg, dtype=np.complex128)
        Fm = Fg[:0] if Fm is None else np.ascontiguousarray(Fm, dtype=np.complex128)
        _stokes_hat(Fg, Fm, *self._k1, *self._o1, self._inv, out)
        return out

    def _solve(self, X: Array, G: Array, M: Array | None) -> Array:
        """The Fourier solve of forces G (N, 3) [g µm s⁻²] and torques M (N, 3) or None
        [g µm² s⁻²] on the fluid at X (N, 3): (û, ŵ) stacked (6, ...) for the blob, the grid
        values (6, n1, n2, n3) of (u, ω) for an IB kernel. The net force is removed (k = 0
        dropped), see the module docstring."""
        o = self.opts
        C = G if M is None else np.concatenate([G, M], axis=1)
        t0 = time.perf_counter()
        if o.kernel == "blob":
            S = _s.fourier_sums_real(X, C, o.box, o.n, method=self._method, tol=o.nufft_tol,
                                     nufft_opts=o.nufft_opts)
            t1 = time.perf_counter()
            solved = self._solve_hat(S[:3], None if M is None else S[3:])
        else:
            f = _s.spread(X, C, h=o.h, n=o.n, kernel=o.kernel, sigma=self._sigma_grid)
            t1 = time.perf_counter()
            Fh = sfft.rfftn(f, axes=(1, 2, 3))
            uw = self._solve_hat(Fh[:3], None if M is None else Fh[3:])
            solved = sfft.irfftn(uw, s=o.n, axes=(1, 2, 3))
        self.timings = {"spread": t1 - t0, "solve": time.perf_counter() - t1}
        return solved

    def _interpolate(self, solved: Array, T: Array, X: Array, G: Array, M: Array | None
                     ) -> tuple[Array, Array]:
        """(U, W), each (K, 3) [µm s⁻¹, s⁻¹], at T (K, 3) from a solve of (X, G, M): the
        modes or grid values, plus the near part of the Ewald split from the sources."""
        o = self.opts
        t2 = time.perf_counter()
        if o.kernel == "blob":
            out = _s.fourier_eval_real(solved, T, o.box, method=self._method,
                                       tol=o.nufft_tol, nufft_opts=o.nufft_opts)
        else:
            out = _s.interpolate(solved, T, h=o.h, kernel=o.kernel, sigma=self._sigma_grid)
        t3 = time.perf_counter()
        self.timings["interpolate"] = t3 - t2
        U, W = np.ascontiguousarray(out[:, :3]), np.ascontiguousarray(out[:, 3:])
        if self._near is not None:
            _ew.near_field(self._near, o.box, T, X, G, M, U, W)
            self.timings["near"] = time.perf_counter() - t3
        return U, W


@njit(cache=True)
def _stokes_hat(Fg, Fm, kx, ky, kz, ox, oy, oz, inv, out):
    """One pass over the modes: g = Fg + ½ i o × Fm; g *= inv; û = (I − k kᵀ/k²) g;
    ŵ = ½ i o × û. k: wavenumbers, o: the same with Nyquist zeroed (odd symbols); inv (…):
    1/(μk²) (times ψ̂/V for the blob), 0 at k = 0. Fm may have 0 components (no torques)."""
    n1, n2, n3 = inv.shape
    has_m = Fm.shape[0] == 3
    for i in range(n1):
        for j in range(n2):
            for l in range(n3):
                c = inv[i, j, l]
                if c == 0.0:
                    for q in range(6):
                        out[q, i, j, l] = 0.0
                    continue
                a, b, e = kx[i], ky[j], kz[l]
                p, r, t = ox[i], oy[j], oz[l]
                g0 = Fg[0, i, j, l]
                g1 = Fg[1, i, j, l]
                g2 = Fg[2, i, j, l]
                if has_m:
                    m0 = Fm[0, i, j, l]
                    m1 = Fm[1, i, j, l]
                    m2 = Fm[2, i, j, l]
                    g0 += 0.5j * (r * m2 - t * m1)
                    g1 += 0.5j * (t * m0 - p * m2)
                    g2 += 0.5j * (p * m1 - r * m0)
                g0 *= c
                g1 *= c
                g2 *= c
                s = (a * g0 + b * g1 + e * g2) / (a * a + b * b + e * e)
                u0 = g0 - a * s
                u1 = g1 - b * s
                u2 = g2 - e * s
                out[0, i, j, l] = u0
                out[1, i, j, l] = u1
                out[2, i, j, l] = u2
                out[3, i, j, l] = 0.5j * (r * u2 - t * u1)
                out[4, i, j, l] = 0.5j * (t * u0 - p * u2)
                out[5, i, j, l] = 0.5j * (p * u1 - r * u0)
