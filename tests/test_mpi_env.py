"""The README's environment runs `mpirun -n 2` with PETSc (as root here, see the Makefile)."""
import os
import shutil
import subprocess
import sys

import pytest

pytestmark = pytest.mark.mpi

SCRIPT = r"""
import petsc4py, sys
petsc4py.init(sys.argv)
from petsc4py import PETSc
from mpi4py import MPI
comm = PETSc.COMM_WORLD
n = 1000
v = PETSc.Vec().createMPI(n, comm=comm)
lo, hi = v.getOwnershipRange()
v.setValues(range(lo, hi), [float(i) for i in range(lo, hi)])
v.assemble()
A = PETSc.Mat().createAIJ([n, n], comm=comm)
A.setPreallocationNNZ(3)
for i in range(lo, hi):
    A[i, i] = 2.0
    if i > 0: A[i, i - 1] = -1.0
    if i < n - 1: A[i, i + 1] = -1.0
A.assemble()
b = A.createVecLeft(); A.mult(v, b)
x = A.createVecRight()
ksp = PETSc.KSP().create(comm); ksp.setOperators(A); ksp.setType("cg")
ksp.getPC().setType("hypre"); ksp.setTolerances(rtol=1e-12); ksp.solve(b, x)
x.axpy(-1.0, v)
err = x.norm() / v.norm()          # collective calls on every rank
total = v.sum()
its = ksp.getIterationNumber()
owned = MPI.COMM_WORLD.allgather(hi - lo)
if comm.rank == 0:
    print(f"size={comm.size} sum={total:.1f} err={err:.2e} its={its} owned={owned}")
"""


@pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun not found")
def test_mpirun_two_ranks_petsc_hypre_solve():
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", OMP_NUM_THREADS="1")
    p = subprocess.run(["mpirun", "-n", "2", sys.executable, "-c", SCRIPT], capture_output=True,
                       text=True, env=env, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    line = [l for l in p.stdout.splitlines() if l.startswith("size=")][0]
    assert "size=2" in line and "sum=499500.0" in line and "owned=[500, 500]" in line, line
    err = float(line.split("err=")[1].split()[0])
    assert err < 1e-9, line


STOKESLET = r"""
import numpy as np
from mpi4py import MPI
from ibsolver.fluids import make_solver
rng = np.random.default_rng(5)
X = rng.uniform(-2, 2, (301, 3)); G = rng.normal(size=(301, 3)); M = rng.normal(size=(301, 3))
eps = rng.uniform(0.05, 0.2, 301); T = rng.uniform(-3, 3, (57, 3))
par = make_solver("stokeslet", mu=1e-6, eps=eps, comm=MPI.COMM_WORLD)
ser = make_solver("stokeslet", mu=1e-6, eps=eps)
U, W = par.velocities(X, G, M); U0, W0 = ser.velocities(X, G, M)
Ut, Wt = par.velocities_at(T, X, G, M); Ut0, Wt0 = ser.velocities_at(T, X, G, M)
err = max(np.abs(U - U0).max() / np.abs(U0).max(), np.abs(W - W0).max() / np.abs(W0).max(),
          np.abs(Ut - Ut0).max() / np.abs(Ut0).max(), np.abs(Wt - Wt0).max() / np.abs(Wt0).max())
err = MPI.COMM_WORLD.allreduce(err, op=MPI.MAX)
if MPI.COMM_WORLD.rank == 0:
    print(f"size={MPI.COMM_WORLD.size} err={err:.3e}")
"""


@pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun not found")
def test_stokeslet_sum_split_over_two_ranks_matches_serial():
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", OMP_NUM_THREADS="1", NUMBA_NUM_THREADS="1")
    p = subprocess.run(["mpirun", "-n", "2", sys.executable, "-c", STOKESLET], capture_output=True,
                       text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    line = [l for l in p.stdout.splitlines() if l.startswith("size=")][0]
    assert "size=2" in line, line
    assert float(line.split("err=")[1]) < 1e-13, line
