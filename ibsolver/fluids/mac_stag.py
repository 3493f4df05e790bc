"""The MAC grid on PETSc DMStag: ``make_solver("mac", ..., backend="dmstag")`` (docs/grid.md).

Same discretisation as the slab backend of mac.py (u, v, w on faces, p at cell centres, torques
and ω on edges; the same wall ghost rules and kernel folds), but the grid is a PETSc DMStag:

* decomposition in all three directions chosen by PETSc (or ``ranks`` / ``-<prefix>stag_ranks_x``
  …), ghost exchange by the DM (DMGlobalToLocal, DMLocalToGlobal with ADD), periodic boundaries
  by DM_BOUNDARY_PERIODIC and the z-walls by DM_BOUNDARY_NONE (the top rank then owns the extra
  z-face plane k = n₃, the top wall);
* the Stokes matrix assembled through the DM: entries on DMStag local (ghosted) indices, numbered
  globally by the DM's local-to-global map (the matrix carries that map, so MatSetValuesLocal
  works on it); on one rank it equals the slab backend's matrix permuted (tests/test_mac_stag.py);
* the PCFIELDSPLIT fields from DMCreateFieldDecomposition ("face" = velocity, "element" =
  pressure);
* distributed spreading/interpolation for the IB kernels: markers are replicated; the rank
  owning a marker's cell spreads its whole kernel support into its *ghosted local* vector (the
  ghost layer is wider than the support, so nothing is lost), the DM adds the ghost
  contributions to their owners; velocities and ω = ½ C u are interpolated from the ghosted
  local vector after one DMGlobalToLocal, for the targets whose cell the rank owns, and one
  Allreduce of the (K, 6) marker values makes them the same on every rank. No rank holds the
  global field on this route.

Two DMStags with the same ownership ranges: one with a star stencil of width 1 numbers the
operator (its local-to-global map, its fields), one with a box stencil as wide as the kernel
support plus two cells (the curls) carries spreading and interpolation. Their global vectors
have the same layout.
"""
from __future__ import annotations

from typing import Any, Sequence

import numpy as np
import scipy.sparse as sp

from ibsolver.fluids import kernels as _k
from ibsolver.fluids import spreading as _s
from ibsolver.fluids.mac_operators import EDGE_SHIFT, FACE_SHIFT, edge_curl, face_curl_T

from petsc4py import PETSc

__all__ = ["StagGrid", "ghost_width"]

_SL = PETSc.DMStag.StencilLocation
_B = PETSc.DM.BoundaryType
_BNAME = {_B.PERIODIC: "periodic", _B.NONE: "none"}   # as DMStagGetBoundaryTypes names them
FACE_LOC = (_SL.LEFT, _SL.DOWN, _SL.BACK)     # u on x-faces, v on y-faces, w on z-faces


def ghost_width(kernel: str, sigma: Any) -> int:
    """Ghost cells of the spreading DM: the kernel's half support plus one cell for the staggered
    shift and one for the curls C and Cᵀ (docs/grid.md)."""
    sig = max(np.atleast_1d(sigma)) if np.ndim(sigma) else float(sigma)
    return _k.stencil_width(kernel, sig) // 2 + 2


class _Geom:
    """A DMStag's owned and ghosted boxes and its local (ghosted) index map."""

    def __init__(self, dm):
        (self.s, self.m, self.extra) = (tuple(v) for v in dm.getCorners())
        gs, gm = dm.getGhostCorners()
        self.gs, self.gm = tuple(gs), tuple(gm)
        self.epe = dm.getEntriesPerElement()
        self.face_slot = tuple(dm.getLocationSlot(loc, 0) for loc in FACE_LOC)
        self.p_slot = dm.getLocationSlot(_SL.ELEMENT, 0)

    def local_index(self, i, j, k, slot):
        """Index in the local vector of point (i, j, k) (global, unwrapped element indices)."""
        gs, gm = self.gs, self.gm
        return (((k - gs[2]) * gm[1] + (j - gs[1])) * gm[0] + (i - gs[0])) * self.epe + slot

    def view(self, arr):
        """The local vector's array as (gz, gy, gx, slot)."""
        return arr.reshape(self.gm[2], self.gm[1], self.gm[0], self.epe)


def _ghost_map(n: int, W: int, fold, i0, g0: int, gm: int):
    """Kernel node indices i0 + (0..W−1) → positions in a ghosted window [g0, g0 + gm) and
    signs; periodic dimensions are *not* wrapped (a ghost copy of a periodic image is a
    separate local entry, which DMLocalToGlobal adds to its owner). −1 = no contribution."""
    if fold is None:
        idx = i0[:, None] + np.arange(W)[None, :]
        sign = np.ones(idx.shape)
        dropped = np.zeros(idx.shape, bool)
    else:   # reflect through the walls first (the slab backend's folds)
        idx, sign = _s._node_map(n, W, fold, i0)
        dropped = idx < 0          # Dirichlet wall values: no contribution
    idx = idx - g0
    outside = (idx < 0) | (idx >= gm)
    if np.any(outside & ~dropped & (sign != 0)):
        raise RuntimeError("mac (dmstag): a kernel support leaves the ghost region "
                           "(ghost width too small for the kernel)")
    off = outside | dropped
    return np.where(off, -1, idx).astype(np.int64), np.where(off, 0.0, sign)


class StagGrid:
    """DMStag grid, operator and ghosted spreading/interpolation for one MAC solver."""

    def __init__(self, n, h, box, mu: float, walls: bool, kernel: str, sigma, comm,
                 ranks: Sequence[int] | None, prefix: str):
        self.n, self.h, self.box, self.mu = tuple(n), tuple(h), tuple(box), float(mu)
        self.walls, self.kernel, self.sigma = walls, kernel, sigma
        bz = _B.NONE if walls else _B.PERIODIC
        btypes = (_B.PERIODIC, _B.PERIODIC, bz)
        procs = tuple(PETSc.DECIDE for _ in range(3)) if ranks is None else tuple(ranks)
        dm = PETSc.DMStag().create(3, dofs=(0, 0, 1, 1), sizes=self.n, boundary_types=btypes,
                                   stencil_type=PETSc.DMStag.StencilType.STAR, stencil_width=1,
                                   proc_sizes=procs, comm=comm, setUp=False)
        dm.setOptionsPrefix(prefix)
        dm.setFromOptions()          # -<prefix>stag_ranks_x … may choose the decomposition
        dm.setUp()
        if (tuple(dm.getGlobalSizes()) != self.n
                or tuple(dm.getBoundaryTypes()) != tuple(_BNAME[b] for b in btypes)):
            raise ValueError(f"n: the options database changed the DMStag grid to "
                             f"{dm.getGlobalSizes()}, boundaries {dm.getBoundaryTypes()} (expected "
                             f"{self.n}, {btypes}); set the grid with n and walls, not "
                             f"-{prefix}stag_grid_* / -{prefix}stag_boundary_type_*")
        ranges = dm.getOwnershipRanges()
        self.sw = ghost_width(kernel, sigma) if kernel != "blob" else 1
        if min(int(min(r)) for r in ranges) < self.sw and kernel != "blob":
            raise ValueError(f"n: the DMStag decomposition {dm.getProcSizes()} leaves a rank "
                             f"fewer cells than the ghost width {self.sw} of the {kernel} "
                             f"kernel; use fewer ranks or more cells (n = {self.n})")
        self.dm = dm
        self.dmw = PETSc.DMStag().create(3, dofs=(0, 0, 1, 1), sizes=self.n, boundary_types=btypes,
                                         stencil_type=PETSc.DMStag.StencilType.BOX,
                                         stencil_width=self.sw,
                                         proc_sizes=tuple(dm.getProcSizes()), comm=comm,
                                         setUp=False)
        # (petsc4py 3.18's create() asserts on ownership_ranges; the setter works)
        self.dmw.setOwnershipRanges(ranges)
        self.dmw.setUp()
        self.g = _Geom(dm)
        self.gw = _Geom(self.dmw)
        self.proc_sizes = tuple(dm.getProcSizes())
        self._mpi = comm.tompi4py()
        self.lw = self.dmw.createLocalVec()

    # ---------------------------------------------------------------- operator
    def assemble(self) -> PETSc.Mat:
        """The saddle-point matrix [A G; Gᵀ 0] (mac.py) through the DM's local numbering."""
        g, nz, (hx, hy, hz), mu = self.g, self.n[2], self.h, self.mu
        walls = self.walls
        I, J, K = np.meshgrid(*[np.arange(g.s[d], g.s[d] + g.m[d]) for d in range(3)],
                              indexing="ij")
        I, J, K = I.ravel(), J.ravel(), K.ravel()
        hh = (hx, hy, hz)
        rows, cols, vals = [], [], []

        def add(r, c, v, keep=None):
            v = np.broadcast_to(np.asarray(v, float), r.shape)
            if keep is not None:
                r, c, v = r[keep], c[keep], v[keep]
            rows.append(r)
            cols.append(c)
            vals.append(v)

        L = g.local_index
        diag0 = 2.0 * mu * (1 / hx ** 2 + 1 / hy ** 2 + 1 / hz ** 2)
        for c in range(3):
            sl = g.face_slot[c]
            r = L(I, J, K, sl)
            wall_row = (K == 0) if (walls and c == 2) else np.zeros(I.size, bool)
            diag = np.full(I.size, diag0)
            for d in range(3):
                for s in (-1, 1):
                    off = [0, 0, 0]
                    off[d] = s
                    ni, nj, nk = I + off[0], J + off[1], K + off[2]
                    keep = ~wall_row
                    if walls and d == 2:
                        if c < 2:      # cell-centred in z: ghost −u₀ beyond the wall
                            out = (nk < 0) | (nk >= nz)
                            diag = diag + np.where(out & keep, mu / hz ** 2, 0.0)
                            keep = keep & ~out
                        else:          # w: neighbours on the wall planes are Dirichlet zeros
                            keep = keep & (nk > 0) & (nk < nz)
                    add(r, L(ni, nj, np.clip(nk, g.gs[2], None), sl), -mu / hh[d] ** 2, keep)
            add(r, r, diag)
            off = [0, 0, 0]
            off[c] = -1
            keep = ~wall_row
            add(r, L(I, J, K, g.p_slot), 1.0 / hh[c], keep)
            add(r, L(I + off[0], J + off[1], np.clip(K + off[2], g.gs[2], None), g.p_slot),
                -1.0 / hh[c], keep)
        r = L(I, J, K, g.p_slot)
        for c in range(3):
            sl = g.face_slot[c]
            off = [0, 0, 0]
            off[c] = 1
            keep_hi = (K + off[2] < nz) if (walls and c == 2) else None
            keep_lo = (K > 0) if (walls and c == 2) else None
            add(r, L(I + off[0], J + off[1], K + off[2], sl), -1.0 / hh[c], keep_hi)
            add(r, L(I, J, K, sl), 1.0 / hh[c], keep_lo)
        add(r, r, 0.0)                 # explicit zero diagonal of the pressure block
        if walls and g.extra[2]:       # the top wall's z-faces (k = n₃): Dirichlet rows
            It, Jt = (a.ravel() for a in np.meshgrid(np.arange(g.s[0], g.s[0] + g.m[0]),
                                                      np.arange(g.s[1], g.s[1] + g.m[1]),
                                                      indexing="ij"))
            rt = L(It, Jt, np.full(It.size, nz), g.face_slot[2])
            add(rt, rt, diag0)
        R = np.concatenate(rows).astype(PETSc.IntType)
        C = np.concatenate(cols).astype(PETSc.IntType)
        V = np.concatenate(vals)
        # The DM's local-to-global map numbers the entries; the matrix is built from exactly
        # these nonzeros (DMCreateMatrix would store explicit zeros for every dof pair of the
        # stencil, 28 per row instead of ≤ 9, which slowed the solve 3–4×).
        lg = self.dm.getLGMap()
        Rg, Cg = lg.apply(R), lg.apply(C)
        gv = self.dm.createGlobalVec()
        r0, r1 = gv.getOwnershipRange()
        N = gv.getSize()
        gv.destroy()
        M = sp.coo_matrix((V, (Rg - r0, Cg)), shape=(r1 - r0, N)).tocsr()
        M.sum_duplicates()
        M.sort_indices()
        A = PETSc.Mat().createAIJ(size=((r1 - r0, N), (r1 - r0, N)),
                                  csr=(M.indptr.astype(PETSc.IntType),
                                       M.indices.astype(PETSc.IntType), M.data),
                                  comm=self.dm.getComm())
        A.setLGMap(lg, lg)
        A.assemble()
        return A

    def attach_velocity_dm(self, sub: PETSc.KSP, min_coarse: int = 4) -> None:
        """Geometric multigrid on the velocity block (``-<prefix>fieldsplit_u_pc_type mg``): give
        its KSP a face-only DMStag of the same decomposition (box stencil: PETSc 3.18's DMStag
        interpolation fails for a periodic star stencil), so PCMG coarsens through the DM.
        Without ``-<prefix>fieldsplit_u_pc_mg_levels`` the levels go down to ≥ ``min_coarse``
        cells per rank and direction. Coarse operators are Galerkin (mac.py sets the option)."""
        ranges = self.dm.getOwnershipRanges()
        fdm = PETSc.DMStag().create(3, dofs=(0, 0, 1, 0), sizes=self.n,
                                    boundary_types=self.dm.getBoundaryTypes(),
                                    stencil_type=PETSc.DMStag.StencilType.BOX, stencil_width=1,
                                    proc_sizes=self.proc_sizes, comm=self.dm.getComm(),
                                    setUp=False)
        fdm.setOwnershipRanges(ranges)
        fdm.setUp()
        sub.setDM(fdm)
        sub.setDMActive(False)      # the DM coarsens; the operators stay the fieldsplit's
        pc = sub.getPC()
        if pc.getMGLevels() <= 1:
            levels = 1
            while all(int(r) % 2 ** levels == 0 and int(r) // 2 ** levels >= min_coarse
                      for rr in ranges for r in rr):
                levels += 1
            pc.setMGLevels(levels)
        pc.setFromOptions()
        sub.setUp()
        self._fdm = fdm

    def fields(self):
        """(velocity IS, pressure IS) from DMCreateFieldDecomposition."""
        names, ises, dms = self.dm.createFieldDecomposition()
        for d in dms or ():
            if d is not None:
                d.destroy()
        by = dict(zip(names, ises))
        return by["face"], by["element"]

    def constant(self, slots: Sequence[int]) -> PETSc.Vec:
        """Global vector equal to 1 on every owned entry of the given slots (wall faces
        included for the w slot)."""
        lv = self.dm.createLocalVec()
        a = self.g.view(lv.getArray())
        for sl in slots:
            a[..., sl] = 1.0
        gv = self.dm.createGlobalVec()
        gv.set(0.0)
        self.dm.localToGlobal(lv, gv, addv=PETSc.InsertMode.INSERT_VALUES)
        lv.destroy()
        return gv

    def global_vec(self) -> PETSc.Vec:
        return self.dmw.createGlobalVec()

    # ---------------------------------------------------------------- full arrays (checks)
    def scatter_full(self, gfull, vec: PETSc.Vec) -> None:
        """Write a replicated face field (3, n1, n2, n3) into ``vec`` (owned entries only);
        w on the wall faces is set to 0. For the blob route and tests."""
        gw = self.gw
        lv = self.lw
        lv.set(0.0)
        a = gw.view(lv.getArray())
        s, m = gw.s, gw.m
        for c in range(3):
            blk = gfull[c][s[0]:s[0] + m[0], s[1]:s[1] + m[1], s[2]:s[2] + m[2]]
            a[s[2] - gw.gs[2]:s[2] - gw.gs[2] + m[2], s[1] - gw.gs[1]:s[1] - gw.gs[1] + m[1],
              s[0] - gw.gs[0]:s[0] - gw.gs[0] + m[0], gw.face_slot[c]] = blk.transpose(2, 1, 0)
        if self.walls and s[2] == 0:
            a[0 - gw.gs[2], ..., gw.face_slot[2]] = 0.0
        vec.set(0.0)
        self.dmw.localToGlobal(lv, vec, addv=PETSc.InsertMode.INSERT_VALUES)

    def slab_io(self, z0: int, z1: int, vec: PETSc.Vec) -> None:
        """Set up the exchange between this rank's z-slab [z0, z1) of a periodic face field
        (the blob route's mpi4py-fft layout; a Vec in the natural order ((k n₂ + j) n₁ + i) 3 + c)
        and the owned faces of DMStag vectors laid out like ``vec``: one PETSc scatter."""
        if self.walls:
            raise ValueError("walls: the blob route's slab exchange is for the periodic box")
        g, (n1, n2, _) = self.g, self.n
        I, J, K = (a.ravel() for a in np.meshgrid(
            *[np.arange(g.s[d], g.s[d] + g.m[d]) for d in range(3)], indexing="ij"))
        nat = np.concatenate([((K * n2 + J) * n1 + I) * 3 + c for c in range(3)])
        loc = np.concatenate([g.local_index(I, J, K, g.face_slot[c]) for c in range(3)])
        glob = self.dm.getLGMap().apply(loc.astype(PETSc.IntType))
        comm = self.dm.getComm()
        slab = PETSc.Vec().createMPI((3 * n1 * n2 * (z1 - z0), PETSc.DETERMINE), comm=comm)
        src = PETSc.IS().createGeneral(nat.astype(PETSc.IntType), comm=comm)
        dst = PETSc.IS().createGeneral(glob, comm=comm)
        self._slab = (slab, PETSc.Scatter().create(slab, src, vec, dst), (z1 - z0, n2, n1, 3))
        src.destroy()
        dst.destroy()

    def scatter_slab(self, g, vec: PETSc.Vec) -> None:
        """Write this rank's slab (3, n1, n2, z1 − z0) of a face field into the owned faces of
        ``vec`` (other entries 0), wherever the DM puts them."""
        slab, sc, _ = self._slab
        slab.setArray(np.ascontiguousarray(g.transpose(3, 2, 1, 0)).ravel())
        vec.set(0.0)
        sc.scatter(slab, vec, addv=PETSc.InsertMode.INSERT_VALUES,
                   mode=PETSc.ScatterMode.FORWARD)

    def gather_slab(self, vec: PETSc.Vec):
        """This rank's slab (3, n1, n2, z1 − z0) of the face field of ``vec``."""
        slab, sc, shape = self._slab
        sc.scatter(vec, slab, addv=PETSc.InsertMode.INSERT_VALUES,
                   mode=PETSc.ScatterMode.REVERSE)
        return slab.getArray(readonly=True).reshape(shape).transpose(3, 2, 1, 0).copy()

    def gather_full(self, vec: PETSc.Vec):
        """The face field (3, n1, n2, n3) of ``vec`` on every rank (interior faces; Allreduce).
        Holds the global field: for the blob route and checks only."""
        gw = self.gw
        self.dmw.globalToLocal(vec, self.lw, addv=PETSc.InsertMode.INSERT_VALUES)
        a = gw.view(self.lw.getArray(readonly=True))
        out = np.zeros((3,) + self.n)
        s, m = gw.s, gw.m
        for c in range(3):
            blk = a[s[2] - gw.gs[2]:s[2] - gw.gs[2] + m[2], s[1] - gw.gs[1]:s[1] - gw.gs[1] + m[1],
                    s[0] - gw.gs[0]:s[0] - gw.gs[0] + m[0], gw.face_slot[c]]
            out[c, s[0]:s[0] + m[0], s[1]:s[1] + m[1], s[2]:s[2] + m[2]] = blk.transpose(2, 1, 0)
        if self._mpi.Get_size() > 1:
            self._mpi.Allreduce(out.copy(), out)
        return out

    # ---------------------------------------------------------------- markers
    def owned(self, X):
        """Mask of the points whose cell this rank owns (each point has exactly one owner)."""
        gw = self.gw
        mask = np.ones(X.shape[0], bool)
        for d in range(3):
            c = np.clip(np.floor(X[:, d] / self.h[d]).astype(np.int64), 0, self.n[d] - 1)
            mask &= (c >= gw.s[d]) & (c < gw.s[d] + gw.m[d])
        return mask

    def wrapped(self, X):
        """Periodic coordinates mapped into [0, L) (z untouched with walls)."""
        X = np.array(X, dtype=np.float64, copy=True)
        for d in range(3 if not self.walls else 2):
            X[:, d] = np.mod(X[:, d], self.box[d])
        return X

    def _weights(self, X, shift, folds, origin, extent):
        sig = self.sigma
        out = []
        for d in range(3):
            sd = float(sig[d]) if np.ndim(sig) else float(sig)
            i0, w = _k.stencil(self.kernel, X[:, d] / self.h[d] - shift[d], sd)
            idx, sgn = _ghost_map(self.n[d], w.shape[1], folds[d], i0, origin[d], extent[d])
            out.append((np.ascontiguousarray(idx), np.ascontiguousarray(w * sgn)))
        return out

    def spread(self, X, G, M, face_folds, edge_folds) -> PETSc.Vec:
        """Force density g = S G + ½ Cᵀ S_e M of this rank's markers, summed over ranks into a
        global vector by DMLocalToGlobal(ADD)."""
        gw = self.gw
        vol = float(np.prod(self.h))
        shape = gw.gm
        f = np.zeros((3,) + shape)
        for c in range(3):
            (ix, wx), (iy, wy), (iz, wz) = self._weights(X, FACE_SHIFT[c], face_folds(c),
                                                         gw.gs, shape)
            _s._spread_kernel(ix, wx / vol, iy, wy, iz, wz,
                              np.ascontiguousarray(G[:, c:c + 1]), f[c:c + 1])
        if M is not None:
            tau = np.zeros((3,) + shape)
            for c in range(3):
                (ix, wx), (iy, wy), (iz, wz) = self._weights(X, EDGE_SHIFT[c], edge_folds(c),
                                                             gw.gs, shape)
                _s._spread_kernel(ix, wx / vol, iy, wy, iz, wz,
                                  np.ascontiguousarray(M[:, c:c + 1]), tau[c:c + 1])
            wall_lo = self.walls and gw.gs[2] == 0
            wall_hi = self.walls and bool(gw.extra[2])
            gx, gy, gz = face_curl_T(tau[0], tau[1], tau[2][..., :-1], self.h, shape[2] - 1,
                                     wall_lo, wall_hi)
            f[0][..., :-1] += 0.5 * gx
            f[1][..., :-1] += 0.5 * gy
            f[2][..., :-1] += 0.5 * gz
        if self.walls:   # w on the wall faces is a Dirichlet value, never forced
            if gw.gs[2] == 0:
                f[2][..., 0] = 0.0
            if gw.extra[2]:
                f[2][..., -1] = 0.0
        self.lw.set(0.0)
        a = gw.view(self.lw.getArray())
        for c in range(3):
            a[..., gw.face_slot[c]] = f[c].transpose(2, 1, 0)
        b = self.dmw.createGlobalVec()
        b.set(0.0)
        self.dmw.localToGlobal(self.lw, b, addv=PETSc.InsertMode.ADD_VALUES)
        return b

    def interpolate(self, x: PETSc.Vec, T, face_folds, edge_folds):
        """(K, 6) values U = J u, W = ½ J_e C u at the targets T this rank owns (zeros
        elsewhere), from the ghosted local vector of the solution x."""
        gw = self.gw
        self.dmw.globalToLocal(x, self.lw, addv=PETSc.InsertMode.INSERT_VALUES)
        a = gw.view(self.lw.getArray(readonly=True))
        u = [np.ascontiguousarray(a[..., gw.face_slot[c]].transpose(2, 1, 0)) for c in range(3)]
        kstart = gw.gs[2] + 1
        if self.walls:
            if gw.extra[2]:   # plane k = n₃: tangential ghosts −u_{n₃−1}, w = 0 on the wall
                u[0][..., -1] = -u[0][..., -2]
                u[1][..., -1] = -u[1][..., -2]
                u[2][..., -1] = 0.0
            if gw.gs[2] == 0:  # a ghost plane below the bottom wall
                below = [-u[0][..., :1], -u[1][..., :1], np.zeros_like(u[2][..., :1])]
                u = [np.concatenate([below[c], u[c]], axis=2) for c in range(3)]
                kstart = 0
        om = edge_curl(u[0], u[1], u[2], self.h)
        if self.walls and gw.gs[2] == 0:
            u = [uc[..., 1:] for uc in u]
        out = np.zeros((T.shape[0], 6))
        for c in range(3):
            (ix, wx), (iy, wy), (iz, wz) = self._weights(T, FACE_SHIFT[c], face_folds(c),
                                                         gw.gs, u[c].shape)
            _s._interp_kernel(ix, wx, iy, wy, iz, wz, u[c][None], out[:, c:c + 1])
            oc = np.ascontiguousarray(om[c])
            origin = (gw.gs[0], gw.gs[1], kstart)
            (ix, wx), (iy, wy), (iz, wz) = self._weights(T, EDGE_SHIFT[c], edge_folds(c),
                                                         origin, oc.shape)
            _s._interp_kernel(ix, 0.5 * wx, iy, wy, iz, wz, oc[None], out[:, 3 + c:4 + c])
        return out

    def destroy(self) -> None:
        slab = getattr(self, "_slab", None)
        for obj in (self.lw, self.dmw, self.dm, getattr(self, "_fdm", None)) + (
                slab[:2] if slab else ()):
            if obj is not None:
                obj.destroy()
