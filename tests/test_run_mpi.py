"""`mpirun -n 2 ibsolver run CASE`: one case on two ranks.

The fluid solver is distributed over the ranks ('mac': z-slabs of the grid, or a DMStag
decomposition with backend = "dmstag"; 'stokeslet': blocks of targets), every rank steps the
same simulation and only rank 0 writes; the trajectory must be the one-process trajectory. A
solver that cannot be shared is refused before anything is written (two ranks writing one run.h5
would corrupt it).
"""
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from ibsolver.io import RunReader

pytestmark = pytest.mark.mpi

CASE = """
[case]
type = "swimmer"
name = "tiny"

[swimmer]
n_flagella = 2
motors = [-0.0025, -0.0025]

[swimmer.body]
length = 1.5
radius = 0.45
spacing = 0.3
eps = 0.25

[swimmer.flagellum]
filament_length = 1.0
ds = 0.125
eps = 0.25

[fluid]
solver = "{solver}"
mu = 1.0e-6
{options}

[integrator]
dt = 2.0e-5
stages = 10

[run]
t_end = 1.0e-4

[output]
trajectory_every = 2.0e-5
"""

SOLVERS = {   # test id: (solver, [fluid.options] table)
    "stokeslet": ("stokeslet", ""),
    "mac": ("mac", '[fluid.options]\nkernel = "peskin4"\nbox = 8.0\nn = 16'),
    "mac-dmstag": ("mac", '[fluid.options]\nkernel = "peskin4"\nbox = 8.0\nn = 16\n'
                          'backend = "dmstag"'),
}


def env():
    return dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
                OMPI_MCA_rmaps_base_oversubscribe="1", OMP_NUM_THREADS="1",
                NUMBA_NUM_THREADS="1",
                PYTHONPATH=os.getcwd() + os.pathsep + os.environ.get("PYTHONPATH", ""))


def ibsolver(args, ranks=None):
    cmd = [sys.executable, "-m", "ibsolver.cli"] + args
    if ranks:
        cmd = [shutil.which("mpirun") or "mpirun", "-n", str(ranks)] + cmd
    return subprocess.run(cmd, capture_output=True, text=True, env=env(), timeout=600)


@pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun not found")
@pytest.mark.parametrize("which", sorted(SOLVERS))
def test_two_ranks_give_the_one_process_trajectory(tmp_path, which):
    solver, options = SOLVERS[which]
    case = tmp_path / "case"
    case.mkdir()
    (case / "case.toml").write_text(CASE.format(solver=solver, options=options))
    one = ibsolver(["run", str(case), "--out", str(tmp_path / "one")])
    assert one.returncode == 0, one.stderr[-3000:]
    two = ibsolver(["run", str(case), "--out", str(tmp_path / "two")], ranks=2)
    assert two.returncode == 0, two.stdout[-2000:] + two.stderr[-3000:]
    assert two.stdout.count('"speed_um_per_s"') <= 1          # one summary, from rank 0
    with RunReader(tmp_path / "one" / "run.h5") as a, RunReader(tmp_path / "two" / "run.h5") as b:
        assert len(a) == len(b) > 1
        Xa, Xb = a.markers(len(a) - 1), b.markers(len(b) - 1)
        assert np.abs(Xa - Xb).max() < 1e-10 * np.abs(Xa).max()
        assert b.config["params"]["fluid"]["solver"] == solver
        assert b.config["mpi"]["ranks"] == 2 and "mpi" not in a.config
    leftovers = [p for p in os.listdir(tmp_path) if p.startswith("ibsolver-rank")]
    assert not leftovers


@pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun not found")
def test_a_solver_that_cannot_be_shared_is_refused_before_writing(tmp_path):
    case = tmp_path / "case"
    case.mkdir()
    (case / "case.toml").write_text(CASE.format(
        solver="fft", options='[fluid.options]\nkernel = "peskin4"\nbox = 8.0\nn = 16'))
    out = tmp_path / "out"
    p = ibsolver(["run", str(case), "--out", str(out)], ranks=2)
    assert p.returncode == 2
    assert "launched on 2 MPI ranks, but the 'fft' solver runs on one process" in p.stderr
    assert p.stderr.count("ibsolver run:") == 1               # said once, by rank 0
    assert not out.exists()


CHANNEL = os.path.join(os.path.dirname(__file__), os.pardir, "cases", "channel_push")


@pytest.mark.slow   # ≈ 75 s: two processes start, compile and take 2 steps of 10 grid solves each
@pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun not found")
def test_channel_swimmer_on_two_ranks_is_the_one_process_swimmer(tmp_path):
    """cases/channel_push (MAC grid on DMStag, walls z = 0 and z = L_z): 2 steps on 1 and on 2
    ranks give the same markers, the swimmer is force- and torque-free on the fluid (round-off
    against its largest marker force), and every marker stays between the walls."""
    runs = {}
    for ranks in (None, 2):
        out = tmp_path / f"ranks{ranks or 1}"
        p = ibsolver(["run", CHANNEL, "--steps", "2", "--out", str(out)], ranks=ranks)
        assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
        runs[ranks or 1] = RunReader(out / "run.h5")
    a, b = runs[1], runs[2]
    try:
        assert b.config["mpi"]["ranks"] == 2
        assert b.config["params"]["fluid"]["mac"]["backend"] == "dmstag"
        assert len(a) == len(b) == 2
        Xa, Xb = a.markers(1), b.markers(1)
        assert np.abs(Xa - a.markers(0)).max() > 1e-4            # the swimmer moved
        assert np.abs(Xa - Xb).max() < 1e-10 * np.abs(Xa).max()
        L_z = b.config["params"]["fluid"]["mac"]["box"][2]
        for r in (a, b):
            g = np.abs(r.frame(1)["flagellar_force"]).max()
            assert r.series("net_force").max() < 1e-10 * g
            assert r.series("net_torque").max() < 1e-10 * g * L_z
            for k in range(len(r)):
                z = r.markers(k)[:, 2]
                assert z.min() > 0.0 and z.max() < L_z
    finally:
        a.close()
        b.close()
