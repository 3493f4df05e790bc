"""Krylov iterations and wall time per MAC Stokes solve versus N, and the speed-up on MPI ranks.

Prints one JSON object. For each N it builds the periodic MAC solver (default options: FGMRES +
Schur fieldsplit + hypre, rtol 1e−10), solves for a random face forcing and for a marker
configuration (1000 markers, forces and torques, BKP6 kernel), and records setup time, solve
time, iterations and the error against the FFT-diagonalised exact MAC solution (serial only).
With ``--ranks K`` it re-runs itself under ``mpirun -n K`` and reports the speed-up of the solve
measured in the same invocation. Usage:

    .venv/bin/python benchmarks/bench_mac.py [--sizes 16 32 48 64] [--ranks 2] [--walls]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np
from mpi4py import MPI

from ibsolver.fluids import make_solver
from ibsolver.fluids.mac import mac_fft_solve


def measure(N: int, walls: bool, comm, repeat: int) -> dict:
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    s = make_solver("mac", mu=1.0, box=1.0, n=N, kernel="bkp6", walls="z" if walls else None,
                    comm=comm)
    t_setup = time.perf_counter() - t0
    g_full = rng.standard_normal((3, N, N, N))
    g = g_full[:, :, :, s.z0:s.z1].copy()
    times, its = [], []
    for _ in range(repeat):
        comm.Barrier()
        t0 = time.perf_counter()
        u = s.solve_grid(g)
        comm.Barrier()
        times.append(time.perf_counter() - t0)
        its.append(s.last_iterations)
    row = {"N": N, "unknowns": 4 * N**3, "setup_s": t_setup, "solve_s": min(times),
           "iterations": its[0]}
    if comm.Get_size() == 1 and not walls:
        ue, _ = mac_fft_solve(g_full, s.opts.h, 1.0)
        row["rel_err_vs_fft_mac"] = float(np.abs(u - ue).max() / np.abs(ue).max())
    X = rng.uniform(0, 1, (1000, 3)) * [1, 1, 0.8] + [0, 0, 0.1]
    G, M = rng.standard_normal((1000, 3)), rng.standard_normal((1000, 3))
    s.velocities(X, G, M)                                     # numba/kernel warm-up
    t0 = time.perf_counter()
    s.velocities(X, G, M)
    row["markers_1000_total_s"] = time.perf_counter() - t0
    row["markers_phases_s"] = dict(s.timings)
    s.close()
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[16, 32, 48, 64])
    ap.add_argument("--ranks", type=int, default=0, help="also run under mpirun -n RANKS")
    ap.add_argument("--walls", action="store_true")
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    comm = MPI.COMM_WORLD
    rows = [measure(N, args.walls, comm, args.repeat) for N in args.sizes]
    if args.child:
        if comm.rank == 0:
            print(json.dumps(rows))
        return
    out = {"benchmark": "mac_solver", "ranks": comm.Get_size(), "walls": args.walls,
           "options": "defaults (FGMRES, Schur full, hypre on velocity, Sp = -I/mu, rtol 1e-10)",
           "kernel": "bkp6", "cores": os.cpu_count(),
           "commit": subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                    text=True).stdout.strip(), "serial": rows}
    if args.ranks > 1:
        env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
        cmd = ["mpirun", "--oversubscribe", "-n", str(args.ranks), sys.executable, __file__,
               "--child", "--repeat", str(args.repeat), "--sizes", *map(str, args.sizes)]
        if args.walls:
            cmd.append("--walls")
        p = subprocess.run(cmd, env=env, capture_output=True, text=True)
        par = json.loads(p.stdout.strip().splitlines()[-1])
        out["parallel"] = par
        out["speedup_solve"] = {r["N"]: s["solve_s"] / r["solve_s"] for r, s in zip(par, rows)}
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
