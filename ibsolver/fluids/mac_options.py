"""The settings of the staggered-grid (MAC) solver, :class:`MACOptions` (ibsolver/fluids/mac.py).

Apart from the solver so that they import without PETSc: a case's ``[fluid.mac]`` table is
checked against them wherever the case is read (ibsolver/params.py, docs/parameters.md).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Mapping

import numpy as np

from ibsolver.fluids import ewald as _ew
from ibsolver.fluids import kernels as _k
from ibsolver.fluids.base import DEFAULT_KERNEL, as_real, as_triple, recorded_eps, scalar_eps

__all__ = ["MACOptions", "BACKENDS"]

#: grid backends: z-slabs with a scipy-assembled matrix, or a PETSc DMStag (mac_stag.py)
BACKENDS = ("slab", "dmstag")


@dataclass(frozen=True)
class MACOptions:
    """Settings of the MAC solver, each default defined here once (docs/grid.md).

    box : 3 floats [µm] (a scalar: a cube); with walls "z" the walls are z = 0 and z = box[2].
    n : 3 ints, cells per dimension.
    kernel : "blob" (the default of every backend, base.DEFAULT_KERNEL: the regularized
        Stokeslet itself through the Ewald split; periodic box only) or "peskin4" | "bkp6" |
        "gaussian" (IB kernels spread at each staggered location; needed with walls "z").
    eps : blob width ε [µm] (required for "blob"; IB kernels only record it, one value or
        (min, max)).
    sigma : Gaussian kernel width [µm] (None: one grid spacing).
    walls : None (periodic) or "z" (no-slip walls at z = 0 and z = box[2]).
    linear_solver : "krylov" (PETSc) or "fft" (exact FFT diagonalisation; periodic, serial).
    petsc : PETSc options (without the prefix) copied into the options database.
    prefix : PETSc option prefix.
    ewald_xi, ewald_tol : kernel "blob" only: the split width ξ [µm] and its tolerance.
        "auto": the widest ξ whose near cutoff fits in half the box (ewald.box_xi; the same for
        every n, so the MAC error O((h/ξ)²) falls at second order), the unsplit route where
        none fits; "grid": the smallest ξ the cells' modes resolve (a ValueError where its
        cutoff does not fit); None: unsplit (the modes carry ψ̂_ε). ewald_tol 1e−6: the split's
        own error, far below the MAC error C (h/ξ)² (C ≈ 0.08 measured, ξ ≤ L/6.6) at any grid
        up to ~1000³, while a tighter tolerance shrinks the ξ that fits the box (docs/grid.md).
    backend : "slab" (z-slabs, scipy-assembled matrix) or "dmstag" (PETSc DMStag, mac_stag.py).
    ranks : backend "dmstag": the processor grid (None: PETSc's choice).
    pc_shift : periodic box only: the velocity block of the *preconditioning* matrix is shifted
        by pc_shift · μ (2π/L_max)² so AMG sees a non-singular matrix (measured: 0 stagnates at
        1e−8 for anisotropic cells, 1e−3 gives 8 iterations to rtol 1e−12, 0.1 gives 10, 1
        gives 20); the operator itself is not changed.
    """

    KERNELS: ClassVar[tuple[str, ...]] = _k.IB_KERNELS + ("blob",)

    box: tuple[float, float, float]
    n: tuple[int, int, int]
    kernel: str = DEFAULT_KERNEL
    eps: float | tuple[float, float] | None = None
    sigma: float | None = None
    walls: str | None = None
    linear_solver: str = "krylov"
    petsc: Mapping[str, Any] = field(default_factory=dict)
    prefix: str = "mac_"
    ewald_xi: float | str = "auto"
    ewald_tol: float = 1e-6
    backend: str = "slab"
    ranks: tuple[int, int, int] | None = None
    pc_shift: float = 1e-3

    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731  (frozen)
        set_("box", as_triple("box", self.box, float))
        set_("n", as_triple("n", self.n, int))
        if self.kernel not in self.KERNELS:
            raise ValueError(f"kernel: the MAC solver takes 'blob' or an IB kernel "
                             f"{_k.IB_KERNELS}, got {self.kernel!r}")
        blob = self.kernel == "blob"
        if self.eps is not None or blob:
            set_("eps", (None if self.eps is None else scalar_eps(self.eps)) if blob
                 else recorded_eps(self.eps))
        if self.sigma is not None:
            set_("sigma", as_real("sigma", self.sigma))
        if self.ranks is not None:
            set_("ranks", as_triple("ranks", self.ranks, int))
        set_("ewald_tol", as_real("ewald_tol", self.ewald_tol))
        set_("pc_shift", as_real("pc_shift", self.pc_shift))
        if not (np.isfinite(self.pc_shift) and self.pc_shift >= 0):
            raise ValueError(f"pc_shift: expected a non-negative number, got {self.pc_shift!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend: expected one of {BACKENDS}, got {self.backend!r}")
        if self.ranks is not None and self.backend != "dmstag":
            raise ValueError("ranks: a processor grid is set only with backend 'dmstag'")
        if blob:
            if self.eps is None:
                raise ValueError("eps: kernel 'blob' needs the blob width eps")
            if self.walls is not None:
                raise ValueError("kernel: 'blob' on the MAC grid is for the periodic box only "
                                 "(its far part lives on the grid's Fourier modes); use an IB "
                                 "kernel with walls")
            _ew.check_xi_setting(self.ewald_xi)
            if not (0.0 < self.ewald_tol < 1e-2):
                raise ValueError(f"ewald_tol: expected a value in (0, 1e-2), got "
                                 f"{self.ewald_tol!r}")
        if self.walls not in (None, "z"):
            raise ValueError(f"walls: expected None or 'z', got {self.walls!r}")
        if self.linear_solver not in ("krylov", "fft"):
            raise ValueError("linear_solver: expected 'krylov' or 'fft', got "
                             f"{self.linear_solver!r}")
        if self.linear_solver == "fft" and self.walls is not None:
            raise ValueError("linear_solver: 'fft' handles the periodic box only (walls=None)")
        if not isinstance(self.petsc, Mapping):
            raise ValueError(f"petsc: expected a mapping of PETSc options, got {self.petsc!r}")
        set_("petsc", dict(self.petsc))
        for key, val in self.petsc.items():   # one option each: no spaces, no injected lines
            if not isinstance(key, str) or not key or any(c.isspace() or not c.isprintable()
                                                          for c in key):
                raise ValueError(f"petsc: option name {key!r} must be one word")
            if any(not c.isprintable() for c in str(val)):
                raise ValueError(f"petsc: {key} = {val!r}: control characters are not allowed")
        if not isinstance(self.prefix, str) or not self.prefix or not self.prefix.endswith("_"):
            raise ValueError(f"prefix: expected a PETSc option prefix ending in '_', got "
                             f"{self.prefix!r}")
        w = 3 if blob else _k.stencil_width(
            self.kernel, 1.0 if self.sigma is None else self.sigma / min(self.h))
        if min(self.n) < w + 1:
            raise ValueError(f"n: the {self.kernel} kernel needs at least {w + 1} cells per "
                             f"dimension, got {self.n}")

    @property
    def h(self) -> tuple[float, float, float]:
        """Grid spacing per dimension [µm]."""
        return tuple(L / m for L, m in zip(self.box, self.n))
