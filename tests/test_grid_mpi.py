"""MAC solver distributed over MPI ranks: 2 and 3 ranks (3: uneven slabs 6, 5, 5) give the
velocities of 1 rank to 1e−10 (measured 2e−13 periodic, 6e−13 / 1.8e−12 walls), with an IB
kernel and with the blob route; on the blob route no rank holds a global field (its far part's
transforms are mpi4py-fft's).

The grid is split into slabs of z-planes; markers are replicated and each rank spreads and
interpolates on its own planes (mac.py). Launches ``mpirun -n 2`` (as root it needs the
OMPI_ALLOW_RUN_AS_ROOT variables, set here for the child only).
"""

import numpy as np
import pytest

pytest.importorskip("petsc4py")
pytest.importorskip("mpi4py")

pytestmark = pytest.mark.mpi

SCRIPT = r"""
import sys
import numpy as np
from mpi4py import MPI
from ibsolver.fluids import make_solver

def run(comm):
    rng = np.random.default_rng(0)
    X = rng.random((10, 3)) * [8, 8, 6] + [0, 0, 1]
    G = rng.standard_normal((10, 3))
    M = rng.standard_normal((10, 3))
    out = []
    for walls in (None, "z"):
        s = make_solver("mac", mu=0.8, box=8.0, n=(16, 16, 16), kernel="bkp6", walls=walls,
                        petsc={"ksp_rtol": 1e-12}, comm=comm)
        U, W = s.velocities(X, G, M)
        out.append(np.concatenate([U, W], 1))
        s.close()
    # the blob route: distributed transforms (mpi4py-fft) and Krylov solve
    s = make_solver("mac", mu=0.8, eps=0.3, box=8.0, n=(24, 24, 24), kernel="blob",
                    ewald_tol=1e-6, petsc={"ksp_rtol": 1e-12}, comm=comm)
    U, W = s.velocities(X, G, M)
    out.append(np.concatenate([U, W], 1))
    s.close()
    return np.stack(out)

if __name__ == "__main__":
    res = run(MPI.COMM_WORLD)
    allres = MPI.COMM_WORLD.gather(res)
    if MPI.COMM_WORLD.rank == 0:
        # every rank must hold the same (replicated) result
        assert all(np.array_equal(r, allres[0]) for r in allres)
        np.save(sys.argv[1], res)
"""


@pytest.mark.parametrize("ranks", [2, 3])
def test_ranks_equal_one_rank(tmp_path, run_mpi_script, ranks):
    out = tmp_path / "many.npy"
    run_mpi_script(SCRIPT, "mac_mpi.py", ranks, out)
    two = np.load(out)
    # one rank, in this process
    ns = {}
    exec(compile(SCRIPT, "mac_mpi", "exec"), ns)
    from mpi4py import MPI
    one = ns["run"](MPI.COMM_SELF)
    for i, walls in enumerate(("periodic", "walls", "blob")):
        err = np.abs(two[i] - one[i]).max() / np.abs(one[i]).max()
        assert err < 1e-10, (walls, err)


BLOB_SCRIPT = r"""
import json, sys
import numpy as np
from mpi4py import MPI
from ibsolver.fluids import make_solver

GRIDS = ((24, 24, 24), (20, 18, 15))

def markers():
    rng = np.random.default_rng(0)
    X = rng.random((14, 3)) * 8.0
    X[:3] = [[0.05, 7.97, 3.0], [7.9, 0.1, 7.95], [-0.1, 8.2, 16.3]]   # across the boundary
    G, M = rng.standard_normal((2, 14, 3))
    return X, G, M

def run(comm):
    X, G, M = markers()
    out, shapes = [], []
    for n in GRIDS:
        s = make_solver("mac", mu=0.8, eps=0.3, box=8.0, n=n, kernel="blob", ewald_tol=1e-6,
                        petsc={"ksp_rtol": 1e-12}, comm=comm)
        seen = []
        solve = s.solve_grid
        s.solve_grid = lambda g: (seen.append(g.shape), solve(g))[1]   # the field it is given
        for MM in (M, None):
            U, W = s.velocities(X, G, MM)
            out.append(np.concatenate([U, W], 1))
        f = s._pfft
        shapes.append({"pfft": f is not None, "far": s.info().options["far_transforms"],
                       "grid": seen, "modes": list(s._solve(X, G, M).shape),
                       "held": [list(a.shape) for a in [s._bsym, s._bmask] + s._bphase],
                       "fft": [] if f is None else [list(a.shape) for x in f.xfftn for a in (
                           x.forward.input_array, x.forward.output_array,
                           x.backward.input_array, x.backward.output_array)]})
        s.close()
    return np.stack(out), shapes

if __name__ == "__main__":
    res, shapes = run(MPI.COMM_WORLD)
    allres = MPI.COMM_WORLD.gather(res)
    allshapes = MPI.COMM_WORLD.gather(shapes)
    if MPI.COMM_WORLD.rank == 0:
        assert all(np.array_equal(r, allres[0]) for r in allres)
        np.save(sys.argv[1], res)
        print(json.dumps(allshapes))
"""


@pytest.mark.parametrize("ranks", [2, 3])
def test_blob_route_distributed_far_part(tmp_path, run_mpi_script, ranks):
    """The blob route on 2, 3 ranks (z-slabs 12/12 and 8/7, 8/8/8 and 5/5/5 of the two grids)
    gives one rank's forces-and-torques and forces-only velocities to 1e−10, markers across
    the periodic boundary, and every grid or mode array a rank holds is its own share: its
    z-slab in real space, its k_y-rows of the half-spectrum in Fourier space, shares that
    partition the grid."""
    pytest.importorskip("mpi4py_fft")
    out = tmp_path / "many.npy"
    proc = run_mpi_script(BLOB_SCRIPT, "blob_mpi.py", ranks, out)
    import json
    shapes = json.loads(proc.stdout.strip().splitlines()[-1])
    ns = {}
    exec(compile(BLOB_SCRIPT, "blob_mpi", "exec"), ns)
    from mpi4py import MPI
    one, one_shapes = ns["run"](MPI.COMM_SELF)
    many = np.load(out)
    for i in range(len(one)):
        err = np.abs(many[i] - one[i]).max() / np.abs(one[i]).max()
        assert err < 1e-10, (i, err)
    for g, n in enumerate(ns["GRIDS"]):
        assert not one_shapes[g]["pfft"] and one_shapes[g]["far"] == "numpy"   # one process
        half = n[1] // 2 + 1
        z, rows = [], []
        for r in range(ranks):
            sh = shapes[r][g]
            assert sh["pfft"] and sh["far"] == "mpi4py-fft"
            m = sh["grid"][0][3]
            assert all(tuple(x) == (3, n[0], n[1], m) for x in sh["grid"])
            ky = sh["modes"][2]
            assert sh["modes"] == [6, n[0], ky, n[2]]
            assert all(a == [n[0], ky, n[2]] for a in sh["held"]), sh["held"]
            for a in sh["fft"]:   # real (n1, n2, m) or half-spectrum (n1, ky, n3) pieces
                assert a in ([n[0], n[1], m], [n[0], half, m], [n[0], ky, n[2]]), a
            z.append(m)
            rows.append(ky)
        assert sum(z) == n[2] and sum(rows) == half and max(z) < n[2] and max(rows) < half
