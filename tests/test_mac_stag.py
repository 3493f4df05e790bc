"""The MAC grid on PETSc DMStag (``backend="dmstag"``, ibsolver/fluids/mac_stag.py; docs/grid.md).

References that do not come from the DMStag code: the slab backend's matrix (assembled
independently from scipy CSR in natural ordering; on one rank the DMStag matrix must be the
same matrix up to the permutation of the four unknowns per cell), the exact FFT-diagonalised
MAC solve, the slab backend's marker velocities, and 1 rank vs 2, 3, 4 ranks with
decompositions in one and two directions (mpirun, oversubscribed).
"""

import numpy as np
import pytest

pytest.importorskip("petsc4py")
pytest.importorskip("mpi4py")
from petsc4py import PETSc  # noqa: E402

from ibsolver.fluids import make_solver  # noqa: E402
from ibsolver.fluids.mac import mac_fft_solve  # noqa: E402


def rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


def csr_of(A):
    import scipy.sparse as sp
    ai, aj, av = A.getValuesCSR()
    return sp.csr_matrix((av, aj, ai), shape=A.getSize())


@pytest.mark.parametrize("walls", [None, "z"])
def test_matrix_is_the_slab_matrix_permuted(walls):
    """One rank: DMStag orders each cell's unknowns by its slots (w, v, u, p on BACK, DOWN,
    LEFT, ELEMENT); the slab matrix orders them u, v, w, p. With walls the DMStag grid also
    holds the top wall's z-faces (Dirichlet rows, decoupled)."""
    n, box = (5, 6, 7), (1.0, 1.2, 0.9)
    kw = dict(mu=0.7, box=box, n=n, kernel="peskin4", walls=walls)
    a = make_solver("mac", **kw)
    b = make_solver("mac", backend="dmstag", **kw)
    g = b._stag.g
    ncell = int(np.prod(n))
    cell = np.arange(ncell)
    perm = np.empty(4 * ncell, dtype=np.int64)     # slab index -> DMStag index
    for c in range(3):
        perm[4 * cell + c] = 4 * cell + g.face_slot[c]
    perm[4 * cell + 3] = 4 * cell + g.p_slot
    As, Ab = csr_of(a.A), csr_of(b.A)
    Ab.eliminate_zeros()   # the explicit zero diagonal of the pressure block
    Ab_cells = Ab[perm][:, perm]
    assert abs(As - Ab_cells).max() < 1e-12 * abs(As).max()
    extra = Ab.shape[0] - 4 * ncell
    assert extra == (n[0] * n[1] if walls else 0)
    if extra:   # the top wall faces: diagonal rows, no coupling
        top = np.arange(4 * ncell, Ab.shape[0])
        blk = Ab[top]
        assert blk.nnz == extra and abs(blk[:, top].diagonal()).min() > 0
        assert abs(Ab[:, top][:4 * ncell]).max() == 0
    assert abs(Ab - Ab.T).max() < 1e-12 * abs(Ab).max()   # symmetric saddle-point matrix
    for s in (a, b):
        s.close()


def test_fields_and_null_space_from_the_dm():
    s = make_solver("mac", kernel="peskin4", mu=1.0, box=1.0, n=6, backend="dmstag")
    assert s.is_u.getSize() == 3 * 6 ** 3 and s.is_p.getSize() == 6 ** 3
    assert len(s.nullspace.getVecs()) == 4 and s.nullspace.test(s.A)
    sub = s.ksp.getPC().getFieldSplitSubKSP()
    assert sub[0].getPC().getType() == "hypre"
    w = make_solver("mac", kernel="peskin4", mu=1.0, box=1.0, n=6, walls="z", backend="dmstag")
    assert len(w.nullspace.getVecs()) == 1 and w.nullspace.test(w.A)
    # 3 (6·6·6) faces + the top wall's 6·6 z-faces
    assert w.is_u.getSize() == 3 * 6 ** 3 + 36
    for x in (s, w):
        x.close()


@pytest.mark.parametrize("n, box", [((16, 16, 16), 1.0), ((16, 12, 20), (1.0, 0.9, 1.1))])
def test_krylov_equals_fft_mac(n, box):
    rng = np.random.default_rng(4)
    s = make_solver("mac", kernel="peskin4", mu=2.0, box=box, n=n, petsc={"ksp_rtol": 1e-12},
                    backend="dmstag")
    g = rng.standard_normal((3,) + n)
    u = s.solve_grid(g)
    ue, _ = mac_fft_solve(g, s.opts.h, 2.0)
    assert rel(u, ue) < 1e-10
    assert s.last_iterations <= 12
    s.close()


@pytest.mark.parametrize("walls", [None, "z"])
def test_iterations_flat_in_N(walls):
    """Default options (rtol 1e−10), random face forcing: the slab backend's counts (docs/grid.md:
    6–7 periodic, 11 walls)."""
    rng = np.random.default_rng(0)
    its = []
    for N in (16, 32):
        s = make_solver("mac", kernel="peskin4", mu=1.0, box=1.0, n=N, walls=walls,
                        backend="dmstag")
        s.solve_grid(rng.standard_normal((3, N, N, N)))
        its.append(s.last_iterations)
        s.close()
    assert max(its) <= (10 if walls is None else 14) and abs(its[1] - its[0]) <= 2, its


@pytest.mark.parametrize("walls", [None, "z"])
def test_geometric_multigrid_on_the_velocity_block(walls):
    """-fieldsplit_u_pc_type mg coarsens through a face DMStag (Galerkin coarse operators):
    the hypre solution, with iteration counts flat from 16³ to 32³."""
    rng = np.random.default_rng(3)
    its = []
    for N in (16, 32):
        kw = dict(mu=1.0, box=1.0, n=N, kernel="peskin4", walls=walls, backend="dmstag")
        s = make_solver("mac", petsc={"fieldsplit_u_pc_type": "mg", "ksp_rtol": 1e-12}, **kw)
        h = make_solver("mac", petsc={"ksp_rtol": 1e-12}, **kw)
        g = rng.standard_normal((3, N, N, N))
        u, uh = s.solve_grid(g), h.solve_grid(g)
        assert rel(u, uh) < 1e-9
        sub = s.ksp.getPC().getFieldSplitSubKSP()[0].getPC()
        assert sub.getType() == "mg" and sub.getMGLevels() == (3 if N == 16 else 4)
        assert s.info().options["petsc"]["fieldsplit_u_pc_mg_galerkin"] == "both"
        its.append(s.last_iterations)
        for x in (s, h):
            x.close()
    assert max(its) <= 20 and abs(its[1] - its[0]) <= 2, its


@pytest.mark.parametrize("walls", [None, "z"])
@pytest.mark.parametrize("kernel", ["peskin4", "bkp6"])
def test_marker_velocities_equal_the_slab_backend(walls, kernel):
    """Forces and torques, markers across the periodic boundary and near the walls."""
    rng = np.random.default_rng(1)
    X = rng.random((12, 3)) * [8, 8, 7.6] + [0, 0, 0.2]
    X[:2, :2] = [[0.05, 7.97], [7.9, 0.1]]            # supports wrap in x and y
    G, M = rng.standard_normal((2, 12, 3))
    kw = dict(mu=0.8, box=8.0, n=16, kernel=kernel, walls=walls, petsc={"ksp_rtol": 1e-12})
    a, b = make_solver("mac", **kw), make_solver("mac", backend="dmstag", **kw)
    Ua, Wa = a.velocities(X, G, M)
    Ub, Wb = b.velocities(X + [8.0, -16.0, 0.0], G, M)   # periodic images: same result
    assert rel(Ub, Ua) < 1e-10 and rel(Wb, Wa) < 1e-10
    for s in (a, b):
        s.close()


def test_blob_route_equals_the_slab_backend():
    rng = np.random.default_rng(2)
    X = rng.random((8, 3)) * 8.0
    G, M = rng.standard_normal((2, 8, 3))
    kw = dict(mu=0.8, eps=0.3, box=8.0, n=24, kernel="blob", ewald_tol=1e-6,
              petsc={"ksp_rtol": 1e-12})
    a, b = make_solver("mac", **kw), make_solver("mac", backend="dmstag", **kw)
    Ua, Wa = a.velocities(X, G, M)
    Ub, Wb = b.velocities(X, G, M)
    assert rel(Ub, Ua) < 1e-10 and rel(Wb, Wa) < 1e-10


def test_bad_settings():
    kw = dict(mu=1.0, box=1.0, n=8, kernel="peskin4")
    with pytest.raises(ValueError, match="backend"):
        make_solver("mac", **kw, backend="dmda")
    with pytest.raises(ValueError, match="ranks"):
        make_solver("mac", **kw, ranks=(1, 1, 1))          # slab backend
    with pytest.raises(ValueError, match="ranks"):
        make_solver("mac", **kw, backend="dmstag", ranks=(2, 1, 1))
    with pytest.raises(ValueError, match="linear_solver"):
        make_solver("mac", **kw, backend="dmstag", linear_solver="fft")
    db = PETSc.Options()   # the grid is set by n, not by the DM's own options
    db.setValue("mac_stag_grid_x", "10")
    try:
        with pytest.raises(ValueError, match="n: the options database changed"):
            make_solver("mac", **kw, backend="dmstag")
    finally:
        db.delValue("mac_stag_grid_x")


# ------------------------------------------------------------------------------ MPI
SCRIPT = r"""
import sys, json
import numpy as np
from mpi4py import MPI
from ibsolver.fluids import make_solver

def cases():
    rng = np.random.default_rng(0)
    X = rng.random((14, 3)) * [8, 8, 6] + [0, 0, 1]
    X[:2, :2] = [[0.05, 7.97], [7.9, 0.1]]
    G, M = rng.standard_normal((2, 14, 3))
    for walls in (None, "z"):
        yield (f"bkp6-{walls}", dict(mu=0.8, box=8.0, n=(16, 16, 16), kernel="bkp6",
                                     walls=walls), X, G, M)
    yield ("peskin4-aniso-z", dict(mu=0.8, box=(8.0, 6.0, 9.0), n=(16, 12, 18),
                                   kernel="peskin4", walls="z"), X * [1, 0.75, 1.2], G, M)
    yield ("blob", dict(mu=0.8, eps=0.3, box=8.0, n=(24, 24, 24), kernel="blob",
                        ewald_tol=1e-6), X, G, M)

def run(comm, ranks=None):
    out = {}
    for name, kw, X, G, M in cases():
        s = make_solver("mac", backend="dmstag", petsc={"ksp_rtol": 1e-12}, comm=comm,
                        ranks=ranks if comm.Get_size() > 1 else None, **kw)
        U, W = s.velocities(X, G, M)
        out[name] = (np.concatenate([U, W], 1), s._stag.proc_sizes, s._pfft is not None)
        s.close()
    return out

if __name__ == "__main__":
    ranks = None if sys.argv[2] == "auto" else tuple(int(v) for v in sys.argv[2].split(","))
    res = run(MPI.COMM_WORLD, ranks)
    allres = MPI.COMM_WORLD.gather({k: v[0] for k, v in res.items()})
    if MPI.COMM_WORLD.rank == 0:
        assert all(np.array_equal(r[k], allres[0][k]) for r in allres for k in r)
        np.savez(sys.argv[1], **{k: v[0] for k, v in res.items()})
        print(json.dumps({k: v[1:] for k, v in res.items()}))
"""


@pytest.fixture(scope="module")
def one_rank():
    ns = {}
    exec(compile(SCRIPT, "mac_stag_mpi", "exec"), ns)
    from mpi4py import MPI
    one = ns["run"](MPI.COMM_SELF)
    # the slab backend (independent assembly and spreading) agrees on one rank
    for name, kw, X, G, M in ns["cases"]():
        s = make_solver("mac", petsc={"ksp_rtol": 1e-12}, **kw)
        U, W = s.velocities(X, G, M)
        assert rel(one[name][0], np.concatenate([U, W], 1)) < 1e-10, name
        s.close()
    return {k: v[0] for k, v in one.items()}


@pytest.mark.mpi
@pytest.mark.parametrize("ranks, procs", [(2, "auto"), (3, "auto"), (4, "2,2,1"),
                                          (4, "1,2,2")])
def test_ranks_equal_one_rank(tmp_path, run_mpi_script, one_rank, ranks, procs):
    out = tmp_path / "many.npz"
    proc = run_mpi_script(SCRIPT, "stag_mpi.py", ranks, out, procs, timeout=600)
    import json
    used = json.loads(proc.stdout.strip().splitlines()[-1])
    # the blob route's far part on mpi4py-fft's slabs (scattered to the DM's boxes)
    import importlib.util
    have = importlib.util.find_spec("mpi4py_fft") is not None
    assert all(pfft == (name == "blob" and have) for name, (_, pfft) in used.items())
    used = {k: v[0] for k, v in used.items()}
    if procs != "auto":
        assert all(tuple(v) == tuple(int(p) for p in procs.split(",")) for v in used.values())
    else:
        assert all(int(np.prod(v)) == ranks for v in used.values())
    many = np.load(out)
    for name, ref in one_rank.items():
        assert rel(many[name], ref) < 1e-10, (name, rel(many[name], ref))
