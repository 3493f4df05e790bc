"""Could the flagella block of the imex W be factorized less often? GMRES on the current
block W_n = I + h A_F K_F with the LU of an older block W_{n-k} as the preconditioner, as is
(lab frame) and turned with each flagellum's best-fit rotation since then: iterations to a
relative residual of 1e-4 and 1e-8, for k = 1, 2, 5, 10, 20 steps of age.

Usage:
  NUMBA_NUM_THREADS=2 python benchmarks/imex_lagged_w.py [T_START] [DT]   (default 0.01 5e-5)

The default push swimmer runs with imex from rest to T_START; then 21 consecutive states are
kept and the blocks compared. One JSON line per age k (mean/max iterations over the right-hand
sides of the run's own first stages), plus the LU and GMRES-iteration wall times.
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

sys.path.insert(0, os.path.dirname(__file__))
from _machine import machine, equal_torque_params  # noqa: E402

from ibsolver.fluids.stokeslet import mobility_matrix  # noqa: E402
from ibsolver.implicit import _add_mob_times_sparse  # noqa: E402
from ibsolver.params import IntegratorParams  # noqa: E402
from ibsolver.simulation import Simulation  # noqa: E402


def block(sim, X, D, rep, h):
    """Dense I + h A_F K_F (float64) at (X, D), the solved pose of rep."""
    imp, fl = sim.implicit, sim.model.layout.flagella
    AF = mobility_matrix(X[fl], sim.model.eps[fl], imp.mu)
    K = imp._stiffness(X, D, rep)
    W = np.eye(AF.shape[0], dtype=np.float32)
    _add_mob_times_sparse(W, AF, K.indptr, K.indices, K.data, h)
    return W.T.astype(np.float64)           # the kernel fills the transpose (Fortran order)


def best_rotation(P, Q):
    """Rotation taking the centred points P onto Q (Kabsch)."""
    p, q = P - P.mean(0), Q - Q.mean(0)
    U, _, Vt = np.linalg.svd(p.T @ q)
    d = np.sign(np.linalg.det(U @ Vt))
    return (U @ np.diag([1, 1, d]) @ Vt).T


def turn_operator(sim, X_old, X_new):
    """Q (block diagonal over points, x then θ) turning vectors of each flagellum by its
    best-fit rotation from X_old to X_new."""
    lay = sim.model.layout
    M, nF = lay.n_points, lay.n_flagella
    Rs = [best_rotation(X_old[lay.flagellum(n)], X_new[lay.flagellum(n)]) for n in range(nF)]
    def apply(v, transpose=False):
        w = v.reshape(2, nF, M, 3).copy()
        for n, Rm in enumerate(Rs):
            w[:, n] = w[:, n] @ (Rm if transpose else Rm.T)
        return w.ravel()
    return apply


def main(t_start: float, dt: float) -> None:
    p = equal_torque_params(-0.0025, IntegratorParams(method="imex", dt=dt))
    sim = Simulation(p)
    while sim.t < t_start - 1e-12:
        sim.step()
    h = sim.implicit.gamma * dt
    fl = sim.model.layout.flagella
    states = []
    for _ in range(21):
        X, D, t = sim.X.copy(), sim.D.copy(), sim.t
        U, Wv, aux = sim.velocities(X, D, t, sim.guess)
        b = dt * np.concatenate([U[fl].ravel(), Wv[fl].ravel()])       # stage-1 right-hand side
        states.append((X, D, aux[2], b))
        t_n = t
        sim.step()
    X_n, D_n, rep_n, b_n = states[-1]
    W_n = block(sim, X_n, D_n, rep_n, h)
    t0 = time.perf_counter()
    lu_n = sla.lu_factor(W_n)
    t_lu = time.perf_counter() - t0
    exact = sla.lu_solve(lu_n, b_n)
    for k in (1, 2, 5, 10, 20):
        X_o, D_o, rep_o, _ = states[-1 - k]
        lu_o = sla.lu_factor(block(sim, X_o, D_o, rep_o, h))
        turn = turn_operator(sim, X_o, X_n)
        row = {"age_steps": k, "t_s": t_n, "dt": dt}
        for name, prec in (("as_is", lambda v: sla.lu_solve(lu_o, v)),
                           ("turned", lambda v: turn(sla.lu_solve(lu_o, turn(v, True))))):
            for tol in (1e-4, 1e-8):
                it = [0]
                def count(_):
                    it[0] += 1
                Mop = spla.LinearOperator(W_n.shape, matvec=prec)
                t0 = time.perf_counter()
                x, info = spla.gmres(W_n, b_n, M=Mop, tol=tol, atol=0.0, restart=50, maxiter=10,
                                     callback=count, callback_type="pr_norm")
                row[f"{name}_tol{tol:g}"] = {
                    "iterations": it[0], "converged": info == 0,
                    "error_vs_direct": float(np.abs(x - exact).max() / np.abs(exact).max()),
                    "wall_s": time.perf_counter() - t0}
        row["lu_wall_s"] = t_lu
        row["machine"] = machine()
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    a = sys.argv[1:]
    main(float(a[0]) if a else 0.01, float(a[1]) if len(a) > 1 else 5e-5)
