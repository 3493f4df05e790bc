"""MAC solver distributed over MPI ranks: 2 and 3 ranks (3: uneven slabs 5, 5, 6) give the
velocities of 1 rank to 1e−10 (measured 2e−13 periodic, 6e−13 / 1.8e−12 walls), with an IB
kernel and with the blob route.

The grid is split into slabs of z-planes; markers are replicated and each rank spreads and
interpolates on its own planes (mac.py). Launches ``mpirun -n 2`` (as root it needs the
OMPI_ALLOW_RUN_AS_ROOT variables, set here for the child only).
"""
import os
import shutil
import subprocess
import sys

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
    # the blob route: global transforms on every rank, the Krylov solve distributed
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
def test_ranks_equal_one_rank(tmp_path, ranks):
    mpirun = shutil.which("mpirun") or "/usr/bin/mpirun"
    if not os.path.exists(mpirun):
        pytest.skip("mpirun not found")
    script = tmp_path / "mac_mpi.py"
    script.write_text(SCRIPT)
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               PYTHONPATH=os.getcwd() + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = tmp_path / "many.npy"
    proc = subprocess.run([mpirun, "--oversubscribe", "-n", str(ranks), sys.executable, str(script),
                           str(out)], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    two = np.load(out)
    # one rank, in this process
    ns = {}
    exec(compile(SCRIPT, "mac_mpi", "exec"), ns)
    from mpi4py import MPI
    one = ns["run"](MPI.COMM_SELF)
    for i, walls in enumerate(("periodic", "walls", "blob")):
        err = np.abs(two[i] - one[i]).max() / np.abs(one[i]).max()
        assert err < 1e-10, (walls, err)
