"""Staggered-grid (MAC) Stokes solver with PETSc Krylov methods, registered as ``"mac"``.

Discretisation (docs/grid.md)
---------------------------
Cells (i, j, k), i in [0, n₁) …, spacing h = L/n per dimension. Unknowns: u on x-faces at
(i h₁, (j+½) h₂, (k+½) h₃), v on y-faces, w on z-faces, p at cell centres. Torque density τ and
angular velocity ω live on edges: x-edges at ((i+½)h₁, j h₂, k h₃), y-edges, z-edges. The system

    [ A   G ] [u]   [g]        A = −μ L_h (7-point Laplacian per component)
    [ Gᵀ  0 ] [p] = [0],       G p = ∇_h p (backward differences), Gᵀ = −D (D = ∇_h·)

is symmetric. g = S G_markers + ½ Cᵀ S_e m_markers, where S spreads with an IB kernel at each
component's own staggered location, S_e spreads onto edges and C is the discrete curl faces →
edges (Cᵀ = curl edges → faces, so the torque forcing is discretely divergence-free). Velocities
are interpolated with J = h³ Sᵀ and ω = ½ J_e C u. Every map is paired with its adjoint, so the
grid mobility is symmetric (tested).

Domains: periodic box (``walls=None``), or no-slip walls at z = 0 and z = L₃ (``walls="z"``).
At the walls w = 0 on the boundary faces, tangential ghosts u_g = −u₀ (second order; docs/grid.md);
IB kernels are folded back through the walls (odd for u, v, w, even for the edge torques/ω).

Periodic null space: constant p and constant u, v, w (4 vectors); MatSetNullSpace and removal
from the right-hand side (removing the mean force = a uniform pressure gradient balances the net
force, as in the FFT solver) and from the solution (zero mean velocity and pressure). With walls
only the constant pressure remains.

Linear solver: built from the options database under the prefix (default ``mac_``). Defaults:
FGMRES (rtol 1e−10) + fieldsplit Schur (full factorisation) with hypre BoomerAMG (one V-cycle) on
the velocity block and the user Schur preconditioner Sp = −I/μ with Jacobi. The ``petsc`` setting
(a dict, e.g. the case file's ``[fluid.mac.petsc]`` table) is copied into the database under the
prefix; options already in the database (the command line) win. From a case file only solver,
preconditioner and tolerance options are accepted (ibsolver/fluids/petsc_options.py: no viewers,
monitors or files); called from Python, any option without control characters.
``linear_solver="fft"`` instead solves the periodic MAC system exactly by FFT diagonalisation
(serial; the reference for the Krylov solve).

Blob route (``kernel="blob"``, periodic box): the regularized Stokeslet itself on the staggered
grid, through the Ewald split of ewald.py. The modes of the n-cell grid carry the far part
s(k) = ψ̂_ε φ_ξ: the force density Σ_j s (g_j + ½ i k × m_j) e^{−ik·X_j} (a type-1 NUFFT) is
sampled on each component's own faces (an inverse FFT with the half-cell phase), the MAC system
is solved for it (Krylov or FFT), the face velocities are transformed back (the adjoint phase)
and evaluated at the markers with ω = ½ i k × û (a type-2 NUFFT); the near part (closed-form blob
minus the free-space far kernel, pairs within r_c) is added exactly. Only the MAC
discretisation of the smooth far part differs from the ``fft`` solver, an O((h/ξ)²) error, so
the default ξ (``ewald_xi="auto"``: ewald.box_xi, the widest whose cutoff fits half the box) does
not depend on h and the error falls at second order; where no ξ fits, the modes carry ψ̂_ε
unsplit (logged; docs/grid.md, "The MAC blob route under refinement"). The periodic MAC
operator is diagonal in k, so the mobility stays symmetric. On one process the transforms are
numpy's, on the whole grid. On several ranks they are mpi4py-fft's distributed real
transforms (``PFFT``, when it imports; ranks ≤ n₃): real space in z-slabs (the slab backend's
own; on the DMStag backend one PETSc scatter moves them to and from the DM's boxes), Fourier
space in slabs of the half-spectrum's k_y, so no rank holds a global field; each rank takes the
markers' Fourier sums on its own modes only (a NUFFT of the mode box, modulated:
spreading.fourier_sums_range), evaluates them back at the markers, adds the near part of its
share of the targets, and one Allreduce of the (K, 6) values sums the ranks.

Parallel: the grid is split into slabs of z-planes over the communicator's ranks (PETSc's row
ownership equals the natural ordering then). Markers are replicated: each rank spreads onto its
own planes (plus the one extra edge plane the torque curl needs), interpolates partial sums from
its planes, and one Allreduce adds them; ω needs one ghost plane of u, v from the rank below.
``backend="dmstag"`` instead puts the grid on a PETSc DMStag decomposed in all three directions,
with ghosted spreading and interpolation (mac_stag.py).
"""
from __future__ import annotations

import logging
import sys
import time
from typing import Any, Mapping

import numpy as np
import scipy.sparse as sp

from ibsolver.fluids import ewald as _ew
from ibsolver.fluids import spreading as _s
from ibsolver.fluids.base import Array, Domain, GridSolver, build_settings, register
from ibsolver.fluids.mac_options import MACOptions
from ibsolver.fluids.mac_operators import EDGE_SHIFT, FACE_SHIFT, edge_curl, face_curl_T
from ibsolver.fluids.petsc_options import keep_unread, options_left

try:  # optional: the blob route's distributed FFT (Debian's python3-mpi4py-fft)
    from mpi4py_fft import PFFT as _PFFT
except ImportError:  # pragma: no cover - then every rank transforms the whole grid
    _PFFT = None

try:
    import petsc4py
    if "petsc4py.PETSc" not in sys.modules:   # the program's own --options are not PETSc's
        petsc4py.init([a for a in sys.argv if not a.startswith("--")])
    from petsc4py import PETSc
except ImportError as exc:  # registry's available() treats this backend as missing
    raise ImportError(f"ibsolver.fluids.mac needs petsc4py: {exc}") from None

__all__ = ["MACStokes", "MACOptions", "mac_fft_solve", "edge_curl", "face_curl_T",
           "DEFAULT_PETSC_OPTIONS"]

LOG = logging.getLogger("ibsolver.fluids.mac")

#: the default linear solver (docs/grid.md); every key can be overridden
DEFAULT_PETSC_OPTIONS: dict[str, str] = {
    "ksp_type": "fgmres",
    "ksp_rtol": "1e-10",
    "ksp_max_it": "500",
    "pc_type": "fieldsplit",
    "pc_fieldsplit_type": "schur",
    "pc_fieldsplit_schur_fact_type": "full",
    "pc_fieldsplit_schur_precondition": "user",
    "fieldsplit_u_ksp_type": "preonly",
    "fieldsplit_u_pc_type": "hypre",
    "fieldsplit_p_ksp_type": "preonly",
    "fieldsplit_p_pc_type": "jacobi",
}

def mac_fft_solve(g: Array, h, mu: float) -> tuple[Array, Array]:
    """Exact solution of the periodic MAC system by FFT diagonalisation (docs/grid.md).

    Parameters
    ----------
    g : (3, n1, n2, n3) array
        Force density on u-, v-, w-faces [g µm⁻² s⁻²]; its mean is removed.
    h : 3 floats
        Grid spacing [µm].
    mu : float
        Viscosity [g µm⁻¹ s⁻¹].

    Returns
    -------
    u : (3, n1, n2, n3) face velocities [µm/s], zero mean; p : (n1, n2, n3) pressure, zero mean.
    """
    n = g.shape[1:]
    k = [2 * np.pi * np.fft.fftfreq(n[d]) for d in range(3)]           # k_d h_d
    ks = np.meshgrid(*k, indexing="ij", sparse=True)
    F = [(np.exp(1j * ks[d]) - 1.0) / h[d] for d in range(3)]          # forward difference
    B = [(1.0 - np.exp(-1j * ks[d])) / h[d] for d in range(3)]         # backward difference
    d2 = sum((2.0 / h[d] * np.sin(ks[d] / 2)) ** 2 for d in range(3))
    gh = np.fft.fftn(g, axes=(1, 2, 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        ph = np.where(d2 > 0, -(F[0] * gh[0] + F[1] * gh[1] + F[2] * gh[2]) / d2, 0.0)
        uh = np.stack([np.where(d2 > 0, (gh[c] - B[c] * ph) / (mu * d2), 0.0) for c in range(3)])
    return np.fft.ifftn(uh, axes=(1, 2, 3)).real, np.fft.ifftn(ph).real


# --------------------------------------------------------------------------------------------
# matrix assembly
# --------------------------------------------------------------------------------------------

def _assemble_rows(n, h, mu, z0, z1, walls):
    """Local CSR rows (cells k in [z0, z1), 4 interleaved dofs u, v, w, p, natural ordering)."""
    nx, ny, nz = n
    hx, hy, hz = h
    I, J, K = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(z0, z1), indexing="ij")
    I, J, K = (a.transpose(2, 1, 0).ravel() for a in (I, J, K))   # natural order: k, j, i
    ncell = I.size

    def gidx(c, i, j, k):
        return (((np.mod(k, nz) * ny + np.mod(j, ny)) * nx + np.mod(i, nx)) * 4 + c)

    rows, cols, vals = [], [], []

    def add(r, cidx, v, mask=None):
        v = np.broadcast_to(np.asarray(v, dtype=np.float64), r.shape)
        if mask is not None:
            r, cidx, v = r[mask], cidx[mask], v[mask]
        rows.append(r)
        cols.append(cidx)
        vals.append(v)

    local = np.arange(ncell)
    hh = (hx, hy, hz)
    diag0 = 2.0 * mu * (1 / hx**2 + 1 / hy**2 + 1 / hz**2)
    for c in range(3):
        r = local * 4 + c
        diag = np.full(ncell, diag0)
        if walls and c == 2:
            wall_row = K == 0
        else:
            wall_row = np.zeros(ncell, bool)
        for d in range(3):
            for s in (-1, 1):
                off = [0, 0, 0]
                off[d] = s
                ni, nj, nk = I + off[0], J + off[1], K + off[2]
                keep = ~wall_row
                if walls and d == 2:
                    if c < 2:   # cell-centred in z: ghost −u₀ beyond the wall
                        out = (nk < 0) | (nk >= nz)
                        diag = diag + np.where(out & keep, mu / hz**2, 0.0)
                        keep = keep & ~out
                    else:       # w: neighbours on the wall planes are Dirichlet zeros
                        keep = keep & (nk > 0) & (nk < nz)
                add(r, gidx(c, ni, nj, nk), -mu / hh[d] ** 2, keep)
        add(r, r + z0 * nx * ny * 4, diag)
        # gradient: (p[i] − p[i − e_c]) / h_c
        off = [0, 0, 0]
        off[c] = -1
        keep = ~wall_row
        add(r, gidx(3, I, J, K), 1.0 / hh[c], keep)
        add(r, gidx(3, I + off[0], J + off[1], K + off[2]), -1.0 / hh[c], keep)
    # pressure rows: −D u = −Σ_c (u_c[i + e_c] − u_c[i]) / h_c, and an explicit zero diagonal
    r = local * 4 + 3
    for c in range(3):
        off = [0, 0, 0]
        off[c] = 1
        hi_k = K + off[2]
        keep_hi = np.ones(ncell, bool)
        keep_lo = np.ones(ncell, bool)
        if walls and c == 2:
            keep_hi = hi_k < nz
            keep_lo = K > 0
        add(r, gidx(c, I + off[0], J + off[1], hi_k), -1.0 / hh[c], keep_hi)
        add(r, gidx(c, I, J, K), 1.0 / hh[c], keep_lo)
    add(r, r + z0 * nx * ny * 4, 0.0)
    R = np.concatenate(rows)
    C = np.concatenate(cols)
    V = np.concatenate(vals)
    N = nx * ny * nz * 4
    M = sp.coo_matrix((V, (R, C)), shape=(ncell * 4, N)).tocsr()
    M.sum_duplicates()
    M.sort_indices()
    return M


def _slabs(nz: int, size: int) -> list[tuple[int, int]]:
    """z-planes [z0, z1) per rank; the first nz mod size ranks take one more plane, as
    mpi4py-fft's block distribution does (so the blob route's PFFT shares the slabs)."""
    if size > nz:
        raise ValueError(f"n: {size} ranks need at least {size} z-planes, got n3 = {nz}")
    q, r = divmod(nz, size)
    cuts = [k * q + min(k, r) for k in range(size + 1)]
    return [(cuts[k], cuts[k + 1]) for k in range(size)]


def _use_pfft(size: int, nz: int) -> bool:
    """The blob route transforms with mpi4py-fft on several ranks (each needs a z-plane)."""
    return _PFFT is not None and 1 < size <= nz


def _global_far_part(size: int, nz: int) -> str | None:
    """Why the blob route on ``size`` ranks transforms the whole grid on every rank (None: it
    does not — one rank, or mpi4py-fft's distributed transforms)."""
    if size == 1 or _use_pfft(size, nz):
        return None
    return ("mpi4py-fft is not installed" if _PFFT is None
            else f"more ranks than the grid's {nz} z-planes")


def _blob_modes(box, n, h, eps, near, rows: slice = slice(None)):
    """Wavenumbers (sparse, kept modes; dropped ones set to 0), far filter s(k)/V (Nyquist
    and k = 0 dropped), kept-mode mask and the faces' half-cell phases, on the FFT-order modes
    with k_y index in ``rows`` (all: the whole grid; a slice: one rank's share)."""
    keep = _s.kept_axes(n)
    k = [np.where(kp, kd, 0.0) for kd, kp in zip(_s.wavenumbers(box, n), keep)]
    k[1], keep[1] = k[1][rows], keep[1][rows]   # only this share's modes are built
    mask = keep[0][:, None, None] & keep[1][None, :, None] & keep[2][None, None, :]
    ks = np.meshgrid(*k, indexing="ij", sparse=True)
    kk = np.sqrt(ks[0] ** 2 + ks[1] ** 2 + ks[2] ** 2)
    sym = _ew.mode_symbol(kk, eps, near) * mask / float(np.prod(box))
    if 0 in range(int(n[1]))[rows]:
        sym[0, 0, 0] = 0.0   # the mean force is removed, as by the null space
    phase = [np.exp(1j * (ks[0] * sh[0] * h[0] + ks[1] * sh[1] * h[1] + ks[2] * sh[2] * h[2]))
             for sh in FACE_SHIFT]
    return ks, sym, mask, phase


def _curl_half(k, a):
    """½ i k × a for mode arrays a (3, ...) and sparse wavenumbers k."""
    return 0.5j * np.stack([k[1] * a[2] - k[2] * a[1], k[2] * a[0] - k[0] * a[2],
                            k[0] * a[1] - k[1] * a[0]])


def _to_comm(comm: Any):
    if comm is None:
        return PETSc.COMM_SELF
    if isinstance(comm, PETSc.Comm):
        return comm
    return PETSc.Comm(comm)   # an mpi4py communicator


@register("mac")
class MACStokes(GridSolver):
    """Staggered-grid Stokes solver (PETSc), periodic or with no-slip walls in z.

    Parameters
    ----------
    mu : float
        Viscosity [g µm⁻¹ s⁻¹].
    eps : float or array, optional
        Blob width(s) of the Stokeslet model [µm]; the blob's width with kernel "blob" (one
        value), recorded only with an IB kernel (the kernel sets the width).
    comm : mpi4py or PETSc communicator, optional
        Default: a single process (PETSc.COMM_SELF).
    **settings
        Those of :class:`~ibsolver.fluids.mac_options.MACOptions` (box and n required; kernel,
        sigma, walls, linear_solver, petsc, prefix, ewald_xi, ewald_tol, backend, ranks,
        pc_shift), each with its default defined there.
    """

    def __init__(self, mu: float, eps: Any = None, comm: Any = None, **settings: Any) -> None:
        super().__init__(mu)
        self.opts = build_settings(MACOptions, "mac", dict(settings, eps=eps))
        o = self.opts
        self.domain = (Domain("periodic", period=o.box) if o.walls is None else  # walls z = 0, L₃
                       Domain("walls_z", period=(o.box[0], o.box[1], None), walls=(0.0, o.box[2])))
        self.comm = _to_comm(comm)
        self._mpi = self.comm.tompi4py()
        self.rank, self.size = self._mpi.Get_rank(), self._mpi.Get_size()
        if o.linear_solver == "fft" and self.size > 1:
            raise ValueError("linear_solver: 'fft' runs on one process only")
        self._sig = 1.0 if o.sigma is None else tuple(o.sigma / hd for hd in o.h)
        self._stag = None
        if o.backend == "dmstag":
            if o.linear_solver != "krylov":
                raise ValueError("linear_solver: backend 'dmstag' solves with PETSc ('krylov')")
            if o.ranks is not None and int(np.prod(o.ranks)) != self.size:
                raise ValueError(f"ranks: {o.ranks} needs {int(np.prod(o.ranks))} processes, "
                                 f"the communicator has {self.size}")
            from ibsolver.fluids.mac_stag import StagGrid
            self._stag = StagGrid(o.n, o.h, o.box, self.mu, o.walls is not None, o.kernel,
                                  self._sig, self.comm, o.ranks, o.prefix)
        self.slabs = _slabs(o.n[2], self.size) if self._stag is None else None
        self.z0, self.z1 = self.slabs[self.rank] if self.slabs else (0, o.n[2])
        self.m = self.z1 - self.z0
        self.last_iterations = 0
        self.last_residual = 0.0
        self.ksp = None
        self._near = None
        self._pfft = None
        if o.kernel == "blob":
            self._setup_blob()
        if self._stag is not None:
            self._setup_stag()
            if self._pfft is not None:
                self._stag.slab_io(*self._bz, self.b)
        elif o.linear_solver == "krylov":
            self._setup_petsc()

    # ---------------------------------------------------------------- PETSc objects
    def _setup_petsc(self) -> None:
        o = self.opts
        nx, ny, nz = o.n
        t0 = time.perf_counter()
        Mloc = _assemble_rows(o.n, o.h, self.mu, self.z0, self.z1, o.walls is not None)
        nloc, N = Mloc.shape[0], nx * ny * nz * 4
        self.A = PETSc.Mat().createAIJ(
            size=((nloc, N), (nloc, N)),
            csr=(Mloc.indptr.astype(PETSc.IntType), Mloc.indices.astype(PETSc.IntType),
                 Mloc.data), comm=self.comm)
        self.A.assemble()
        rstart, rend = self.A.getOwnershipRange()
        loc = np.arange(rstart, rend, dtype=PETSc.IntType)
        self.is_u = PETSc.IS().createGeneral(loc[(loc % 4) < 3], comm=self.comm)
        self.is_p = PETSc.IS().createGeneral(loc[(loc % 4) == 3], comm=self.comm)
        # null space
        vecs = []
        comps = range(4) if o.walls is None else (3,)
        for c in comps:
            v = self.A.createVecLeft()
            a = np.zeros(nloc)
            a[c::4] = 1.0 / np.sqrt(nx * ny * nz)
            v.setArray(a)
            vecs.append(v)
        self.nullspace = PETSc.NullSpace().create(constant=False, vectors=vecs, comm=self.comm)
        self.A.setNullSpace(self.nullspace)
        self.Sp = self._schur_preconditioner(int((loc % 4 == 3).sum()))
        # preconditioning matrix: A with a small shift σ on the velocity diagonal, so that
        # AMG never sees the singular periodic Laplacian (its coarse solve of a singular
        # system stagnates FGMRES at ~1e−8 for anisotropic cells); FGMRES still solves A.
        self.P = self.A.duplicate(copy=True)
        if o.walls is None:
            d = self.P.getDiagonal()
            a = d.getArray()
            a[(loc % 4) < 3] += self._velocity_shift()
            d.setArray(a)
            self.P.setDiagonal(d)
            d.destroy()
        self._build_ksp()
        self.x, self.b = self.A.createVecs()
        self.timings["setup"] = time.perf_counter() - t0

    def _schur_preconditioner(self, npl: int) -> Any:
        """The user Schur preconditioner Sp = −I/μ on the pressure block, ``npl`` rows on
        this rank (numbered after the rows of the ranks below)."""
        ps = self._mpi.exscan(npl) if self.size > 1 else 0
        ps = 0 if ps is None else ps
        Sp = PETSc.Mat().createAIJ(
            size=((npl, None), (npl, None)),
            csr=(np.arange(npl + 1, dtype=PETSc.IntType),
                 np.arange(ps, ps + npl, dtype=PETSc.IntType), np.full(npl, -1.0 / self.mu)),
            comm=self.comm)
        Sp.assemble()
        return Sp

    def _velocity_shift(self) -> float:
        return self.opts.pc_shift * self.mu * min((2 * np.pi / L) ** 2 for L in self.opts.box)

    def _setup_stag(self) -> None:
        """Matrix, fields, null space and KSP on the DMStag grid (mac_stag.py)."""
        o, st = self.opts, self._stag
        t0 = time.perf_counter()
        self.A = st.assemble()
        self.is_u, self.is_p = st.fields()
        slots = st.g.face_slot + (st.g.p_slot,)
        vecs = [st.constant([sl]) for sl in (slots if o.walls is None else slots[3:])]
        for v in vecs:
            v.normalize()
        self.nullspace = PETSc.NullSpace().create(constant=False, vectors=vecs, comm=self.comm)
        self.A.setNullSpace(self.nullspace)
        self.Sp = self._schur_preconditioner(self.is_p.getLocalSize())
        self.P = self.A.duplicate(copy=True)
        if o.walls is None:   # the same shifted preconditioning matrix as the slab backend
            ones = st.constant(st.g.face_slot)
            d = self.P.getDiagonal()
            d.axpy(self._velocity_shift(), ones)
            self.P.setDiagonal(d)
            d.destroy()
            ones.destroy()
        self._build_ksp()
        self.x, self.b = st.global_vec(), st.global_vec()
        self.timings["setup"] = time.perf_counter() - t0

    def _build_ksp(self) -> None:
        """KSP on (A, P) from the options database under the prefix (module docstring)."""
        o = self.opts
        # options database: case-file dict, then defaults, never overriding what is there
        db = PETSc.Options()
        inserted = []
        for src in (o.petsc, DEFAULT_PETSC_OPTIONS):
            for key, val in src.items():
                name = o.prefix + str(key).lstrip("-")
                if db.hasName(name):
                    continue
                if isinstance(val, bool):
                    val = "true" if val else "false"
                db.setValue(name, "" if val is None else str(val))
                inserted.append(name)
        mg = self._stag is not None and \
            db.getString(o.prefix + "fieldsplit_u_pc_type", "") == "mg"
        galerkin = o.prefix + "fieldsplit_u_pc_mg_galerkin"
        if mg and not db.hasName(galerkin):   # the DM gives interpolations, not coarse operators
            db.setValue(galerkin, "both")
            inserted.append(galerkin)
        every = db.getAll()     # not db.getString: that would count them as used by PETSc
        self.resolved_options = {k[len(o.prefix):]: every.get(k, "") for k in inserted}
        ksp = PETSc.KSP().create(comm=self.comm)
        ksp.setOptionsPrefix(o.prefix)
        ksp.setOperators(self.A, self.P)
        pc = ksp.getPC()
        pc.setType("fieldsplit")
        pc.setFieldSplitIS(("u", self.is_u), ("p", self.is_p))
        ksp.setFromOptions()
        if pc.getType() == "fieldsplit" and \
                db.getString(o.prefix + "pc_fieldsplit_schur_precondition", "") == "user":
            pc.setFieldSplitSchurPreType(PETSc.PC.SchurPreType.USER, self.Sp)
        ksp.setUp()
        if mg and pc.getType() == "fieldsplit":   # geometric multigrid on the velocity block
            self._stag.attach_velocity_dm(pc.getFieldSplitSubKSP()[0])
        # the case file's options leave the database here (a later solver must not inherit
        # them): those PETSc never read are kept for the end-of-run warning
        left = dict(options_left() or ())
        given = {o.prefix + str(k).lstrip("-") for k in o.petsc}
        keep_unread({name: left[name] for name in inserted if name in given and name in left})
        for name in inserted:
            db.delValue(name)
        self.ksp = ksp

    def _setup_blob(self) -> None:
        """Mode symbols of the blob route: the far filter s(k)/V (Nyquist and k = 0 dropped),
        the half-cell phases of each face component, and the near table; on several ranks the
        distributed FFT and this rank's share of the modes (module docstring)."""
        o = self.opts
        self._near, route = _ew.mac_split(o.box, o.n, o.eps, self.mu, o.ewald_xi, o.ewald_tol)
        self._truncation = _ew.mode_truncation(o.box, o.n, o.eps, self._near)
        self.route = f"mac blob route: {route}; first dropped mode carries {self._truncation:.2g}"
        (LOG.info if self._truncation <= o.ewald_tol else LOG.warning)(self.route)
        self._nufft = "finufft" if _s.have_finufft() else "direct"
        rows = slice(None)
        why = _global_far_part(self.size, o.n[2])
        if why:   # a change of route must be visible: every rank then holds the whole far field
            LOG.warning("mac blob route on %d ranks: %s, so every rank transforms the whole "
                        "grid (the far field is not distributed)", self.size, why)
        if _use_pfft(self.size, o.n[2]):
            self._pfft = _PFFT(self._mpi, tuple(o.n), axes=(2, 0, 1), dtype=np.float64,
                               grid=(1, 1, 0), collapse=True)   # r2c in y; z-slabs in, y out
            zs = self._pfft.local_slice(False)[2]
            self._bz = (zs.start, zs.stop)   # DMStag: its boxes ↔ these slabs (mac_stag.py)
            if self._stag is None and self._bz != (self.z0, self.z1):
                raise RuntimeError(f"mac: mpi4py-fft's z-slab [{zs.start}, {zs.stop}) is not "
                                   f"the solver's [{self.z0}, {self.z1})")
            rows = self._pfft.local_slice(True)[1]
            m_y = np.arange(rows.start, rows.stop)
            # the half-spectrum in k_y: the k_y < 0 partners are the conjugates, so they
            # count twice in a real sum, k_y = 0 once
            self._bweight = np.where(m_y == 0, 1.0, 2.0)[None, :, None]
            self._brows = rows
        self._bk, self._bsym, self._bmask, self._bphase = _blob_modes(
            o.box, o.n, o.h, o.eps, self._near, rows)

    def _blob_solve(self, X: Array, G: Array, M: Array | None) -> Array:
        """The far modes (û, ω̂) stacked (6, n1, n2, n3) by the blob route (module docstring);
        with mpi4py-fft, this rank's share of the half-spectrum."""
        if self._pfft is not None:
            return self._blob_solve_pfft(X, G, M)
        o = self.opts
        kx, ky, kz = self._bk
        t0 = time.perf_counter()
        C = G if M is None else np.concatenate([G, M], axis=1)
        S = _s.fourier_sums_real(X, C, o.box, o.n, method=self._nufft, tol=1e-13)
        gh = S[:3]
        if M is not None:
            m = S[3:]
            gh = gh + 0.5j * np.stack([ky * m[2] - kz * m[1], kz * m[0] - kx * m[2],
                                       kx * m[1] - ky * m[0]])
        N = float(np.prod(o.n))
        g = np.stack([np.fft.ifftn(gh[c] * self._bsym * self._bphase[c]).real * N
                      for c in range(3)])
        t1 = time.perf_counter()
        if self._stag is not None:   # the far field is global here (no distributed FFT)
            u = self.solve_grid(g)
        else:
            u = self.solve_grid(np.ascontiguousarray(g[:, :, :, self.z0:self.z1]))
            if self.size > 1:
                u = np.concatenate(self._mpi.allgather(u), axis=3)
        t2 = time.perf_counter()
        uh = np.stack([np.fft.fftn(u[c]) / N * np.conj(self._bphase[c]) * self._bmask
                       for c in range(3)])
        wh = 0.5j * np.stack([ky * uh[2] - kz * uh[1], kz * uh[0] - kx * uh[2],
                              kx * uh[1] - ky * uh[0]])
        self.timings.update(spread=t1 - t0, solve=t2 - t1)
        return np.concatenate([uh, wh])

    def _mode_box(self) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
        """First mode and mode counts of this rank's share (x, z centred; y its rows)."""
        n = self.opts.n
        r = self._brows
        return (-(n[0] // 2), r.start, -(n[2] // 2)), (n[0], r.stop - r.start, n[2])

    def _blob_solve_pfft(self, X: Array, G: Array, M: Array | None) -> Array:
        """:meth:`_blob_solve` on this rank's modes and z-slab only (mpi4py-fft)."""
        o = self.opts
        t0 = time.perf_counter()
        C = G if M is None else np.concatenate([G, M], axis=1)
        start, count = self._mode_box()
        S = np.fft.ifftshift(_s.fourier_sums_range(X, C, o.box, start, count,
                                                   method=self._nufft, tol=1e-13), axes=(1, 3))
        gh = S[:3] if M is None else S[:3] + _curl_half(self._bk, S[3:])
        # backward is unnormalised (Σ_k e^{ik·x}) and returns its own buffer: copied
        g = np.stack([self._pfft.backward(gh[c] * self._bsym * self._bphase[c]).copy()
                      for c in range(3)])
        t1 = time.perf_counter()
        if self._stag is not None:   # the slabs into the DM's boxes and back (one scatter)
            self._stag.scatter_slab(g, self.b)
            self._krylov(self.b, self.x)
            u = self._stag.gather_slab(self.x)
        else:
            u = self.solve_grid(g)
        t2 = time.perf_counter()
        N = float(np.prod(o.n))
        uh = np.stack([self._pfft.forward(u[c], normalize=False) / N
                       * np.conj(self._bphase[c]) * self._bmask for c in range(3)])
        self.timings.update(spread=t1 - t0, solve=t2 - t1)
        return np.concatenate([uh, _curl_half(self._bk, uh)])

    def _blob_interpolate(self, uw: Array, T: Array, X: Array, G: Array, M: Array | None
                          ) -> tuple[Array, Array]:
        """(U, W) at T from the blob route's far modes plus its near part (module docstring)."""
        if self._pfft is not None:
            return self._blob_interpolate_pfft(uw, T, X, G, M)
        o = self.opts
        t2 = time.perf_counter()
        out = _s.fourier_eval_real(uw, T, o.box, method=self._nufft, tol=1e-13)
        U, W = np.ascontiguousarray(out[:, :3]), np.ascontiguousarray(out[:, 3:])
        t3 = time.perf_counter()
        if self._near is not None:
            _ew.near_field(self._near, o.box, T, X, G, M, U, W)
        self.timings.update(interpolate=t3 - t2, near=time.perf_counter() - t3)
        return U, W

    def _blob_interpolate_pfft(self, uw: Array, T: Array, X: Array, G: Array, M: Array | None
                               ) -> tuple[Array, Array]:
        """This rank's modes evaluated at all targets, the near part at its block of targets,
        summed over the ranks by one Allreduce."""
        o = self.opts
        t2 = time.perf_counter()
        F = np.fft.fftshift(uw * self._bweight, axes=(1, 3))
        out = np.ascontiguousarray(_s.fourier_eval_range(
            F, T, o.box, self._mode_box()[0], method=self._nufft, tol=1e-13).real)
        t3 = time.perf_counter()
        if self._near is not None:
            lo, hi = (T.shape[0] * r // self.size for r in (self.rank, self.rank + 1))
            U, W = np.zeros((hi - lo, 3)), np.zeros((hi - lo, 3))
            _ew.near_field(self._near, o.box, T[lo:hi], X, G, M, U, W)
            out[lo:hi, :3] += U
            out[lo:hi, 3:] += W
        t4 = time.perf_counter()
        self._mpi.Allreduce(out.copy(), out)
        self.timings.update(interpolate=t3 - t2 + time.perf_counter() - t4, near=t4 - t3)
        return np.ascontiguousarray(out[:, :3]), np.ascontiguousarray(out[:, 3:])

    def _options(self) -> Mapping[str, Any]:
        o = self.opts
        d = {"box": o.box, "n": o.n, "kernel": o.kernel, "eps": o.eps, "sigma": o.sigma,
             "walls": o.walls, "linear_solver": o.linear_solver, "ranks": self.size,
             "backend": o.backend}
        if self._stag is not None:
            d["proc_sizes"] = self._stag.proc_sizes
        if o.kernel == "blob":
            d.update(ewald_xi=None if self._near is None else self._near.xi,
                     ewald_rc=None if self._near is None else self._near.rc,
                     ewald_tol=o.ewald_tol, ewald_route="unsplit" if self._near is None
                     else "split", mode_truncation=self._truncation,
                     far_transforms="mpi4py-fft" if self._pfft is not None else "numpy")
        if self.ksp is not None:
            d["petsc"] = dict(self.resolved_options)
            d["ksp_type"] = self.ksp.getType()
            d["pc_type"] = self.ksp.getPC().getType()
        return d

    def close(self) -> None:
        if not self._closed and self.ksp is not None:
            for obj in (self.ksp, self.A, self.P, self.Sp, self.nullspace, self.is_u, self.is_p,
                        self.x, self.b):
                obj.destroy()
            self.ksp = None
            if self._stag is not None:
                self._stag.destroy()
        if not self._closed and self._pfft is not None:
            self._pfft.destroy()
            self._pfft = None
        super().close()

    # ---------------------------------------------------------------- folds / windows
    def _face_folds(self, c: int):
        if self.opts.walls is None:
            return (None, None, None)
        return (None, None, ("node", -1.0) if c == 2 else ("cell", -1.0))

    def _edge_folds(self, c: int):
        if self.opts.walls is None:
            return (None, None, None)
        return (None, None, ("cell", 1.0) if c == 2 else ("edge", 1.0))

    # ---------------------------------------------------------------- grid-level solve
    def solve_grid(self, g: Array) -> Array:
        """Solve the Stokes system for face forcing g (3, n1, n2, m) on this rank's slab and
        return the face velocities (3, n1, n2, m) [µm/s]. The mean force is removed (periodic)."""
        o = self.opts
        if o.linear_solver == "fft":
            u, _ = mac_fft_solve(g, o.h, self.mu)
            self.last_iterations = 0
            return u
        if self._stag is not None:   # the whole field, on every rank (blob route, checks)
            self._stag.scatter_full(g, self.b)
            self._krylov(self.b, self.x)
            return self._stag.gather_full(self.x)
        nx, ny = o.n[0], o.n[1]
        arr = np.zeros((self.m, ny, nx, 4))
        for c in range(3):
            arr[..., c] = g[c].transpose(2, 1, 0)
        self.b.setArray(arr.ravel())
        self._krylov(self.b, self.x)
        sol = self.x.getArray(readonly=True).reshape(self.m, ny, nx, 4)
        return np.stack([sol[..., c].transpose(2, 1, 0) for c in range(3)])

    def _krylov(self, b, x) -> None:
        """x = A⁺ b with the null space removed from b and x."""
        self.nullspace.remove(b)
        x.set(0.0)
        self.ksp.solve(b, x)
        reason = self.ksp.getConvergedReason()
        self.last_iterations = self.ksp.getIterationNumber()
        self.last_residual = self.ksp.getResidualNorm()
        if reason < 0:
            raise RuntimeError(f"mac: KSP diverged (reason {reason}) after "
                               f"{self.last_iterations} iterations")
        self.nullspace.remove(x)

    def _ghost_below(self, u: Array) -> Array:
        """The face plane just below this slab (3, n1, n2, 1): periodic neighbour or wall ghost."""
        o = self.opts
        top = np.ascontiguousarray(u[:, :, :, -1:])
        if self.size == 1:
            below = top.copy()
        else:
            below = np.empty_like(top)
            self._mpi.Sendrecv(top, dest=(self.rank + 1) % self.size,
                               recvbuf=below, source=(self.rank - 1) % self.size)
        if o.walls is not None and self.z0 == 0:
            below = np.stack([-u[0, :, :, :1], -u[1, :, :, :1], np.zeros_like(u[2, :, :, :1])])
        return below

    def _interpolate_uw(self, u: Array, T: Array) -> Array:
        """This rank's partial sums of (U, W) (K, 6) at targets T from face velocities u
        (3, n1, n2, m) on its slab: U = J u, W = ½ J_e C u (C on the slab's edges plus the top
        wall's edge plane, with one ghost plane of u from the rank below)."""
        o = self.opts
        h, n, ker, sig = o.h, o.n, o.kernel, self._sig
        wall_hi = o.walls is not None and self.z1 == n[2]
        below = self._ghost_below(u)
        pad = [np.concatenate([below[c], u[c]], axis=2) for c in range(3)]
        if wall_hi:
            above = [-u[0, :, :, -1:], -u[1, :, :, -1:], np.zeros_like(u[2, :, :, -1:])]
            pad = [np.concatenate([pad[c], above[c]], axis=2) for c in range(3)]
        om = edge_curl(*pad, h, top_ghost=wall_hi)
        out = np.zeros((T.shape[0], 6))
        for c in range(3):
            out[:, c] += _s.interpolate(u[c:c + 1], T, h=h, kernel=ker, shift=FACE_SHIFT[c],
                                        sigma=sig, folds=self._face_folds(c),
                                        window=(self.z0, self.m), n=n)[:, 0]
            out[:, 3 + c] += 0.5 * _s.interpolate(
                om[c][None], T, h=h, kernel=ker, shift=EDGE_SHIFT[c], sigma=sig,
                folds=self._edge_folds(c), window=(self.z0, om[c].shape[2]), n=n)[:, 0]
        return out

    # ---------------------------------------------------------------- markers
    def _solve(self, X: Array, G: Array, M: Array | None) -> Any:
        """The grid solution of forces G (N, 3) [g µm s⁻²] and torques M (N, 3) or None
        [g µm² s⁻²] on the fluid at X (N, 3): the blob route's far modes, this rank's face
        velocities (3, n1, n2, m), or the DMStag solution vector. Markers are the same on
        every rank."""
        if self.opts.kernel == "blob":
            return self._blob_solve(X, G, M)
        if self._stag is not None:
            return self._stag_solve(X, G, M)
        o = self.opts
        h, n, ker, sig = o.h, o.n, o.kernel, self._sig
        wall_lo = o.walls is not None and self.z0 == 0
        wall_hi = o.walls is not None and self.z1 == n[2]
        t0 = time.perf_counter()
        g = np.zeros((3, n[0], n[1], self.m))
        for c in range(3):
            _s.spread(X, G[:, c:c + 1], h=h, n=n, kernel=ker, shift=FACE_SHIFT[c], sigma=sig,
                      folds=self._face_folds(c), window=(self.z0, self.m), out=g[c:c + 1])
        if M is not None:
            tau = []
            for c in range(3):
                # x-/y-edges: the slab's planes and the plane z1 above it (periodic: wraps)
                wins = [(self.z0, self.m)] + ([(self.z1, 1)] if c < 2 else [])
                tau.append(np.concatenate([
                    _s.spread(X, M[:, c:c + 1], h=h, n=n, kernel=ker, shift=EDGE_SHIFT[c],
                              sigma=sig, folds=self._edge_folds(c), window=win)[0]
                    for win in wins], axis=2))
            gx, gy, gz = face_curl_T(*tau, h, self.m, wall_lo, wall_hi)
            g[0] += 0.5 * gx
            g[1] += 0.5 * gy
            g[2] += 0.5 * gz
        if o.walls is not None and self.z0 == 0:
            g[2, :, :, 0] = 0.0
        t1 = time.perf_counter()
        u = self.solve_grid(g)
        self.timings.update(spread=t1 - t0, solve=time.perf_counter() - t1)
        return u

    def _interpolate(self, solved: Any, T: Array, X: Array, G: Array, M: Array | None
                     ) -> tuple[Array, Array]:
        """(U, W), each (K, 3) [µm s⁻¹, s⁻¹], at targets T (K, 3) from a solve of (X, G, M);
        targets are the same on every rank, and so are the results."""
        if self.opts.kernel == "blob":
            return self._blob_interpolate(solved, T, X, G, M)
        t2 = time.perf_counter()
        if self._stag is not None:
            out = self._stag_interpolate(solved, T)
        else:
            out = self._interpolate_uw(solved, T)
        if self.size > 1:   # partial sums (slabs) or rows of one rank each (DMStag): summed
            self._mpi.Allreduce(np.ascontiguousarray(out).copy(), out)
        self.timings.update(interpolate=time.perf_counter() - t2)
        return np.ascontiguousarray(out[:, :3]), np.ascontiguousarray(out[:, 3:])

    def _retained(self, solved: Any) -> Any:
        # the DMStag route solves into the one vector self.x: keep a copy
        return solved.copy() if self._stag is not None and self.opts.kernel != "blob" else solved

    def _stag_solve(self, X: Array, G: Array, M: Array | None) -> Any:
        """IB-kernel route on the DMStag grid: each rank spreads the markers whose cells it
        owns onto its ghosted local vectors (mac_stag.py) and the system is solved into
        self.x."""
        st = self._stag
        t0 = time.perf_counter()
        Xw = st.wrapped(X)
        mine = st.owned(Xw)
        b = st.spread(Xw[mine], G[mine], None if M is None else M[mine], self._face_folds,
                      self._edge_folds)
        t1 = time.perf_counter()
        self._krylov(b, self.x)
        b.destroy()
        self.timings.update(spread=t1 - t0, solve=time.perf_counter() - t1)
        return self.x

    def _stag_interpolate(self, x: Any, T: Array) -> Array:
        """(K, 6) values at the targets this rank owns (zeros elsewhere) from the solution x."""
        st = self._stag
        Tw = st.wrapped(T)
        tmine = st.owned(Tw)
        out = np.zeros((T.shape[0], 6))
        out[tmine] = st.interpolate(x, Tw[tmine], self._face_folds, self._edge_folds)
        return out
