"""Would a sparse W (the near part of an Ewald split of the flagella's mobility) keep the step?

Usage: NUMBA_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/near_w_split.py
           [--t-state 0.02] [--xis 0.1,0.2,0.4,0.6,0.8,1.2] [--dts 3.125e-5,1e-4] [--out FILE]

The question of docs/results.md ("Why the 60 s target cannot be met with this W"): the dense
LU of the flagella block I + h 𝓜_FF K_F costs more per step than the target allows; the
Tornberg–Shelley route keeps only the local part of the mobility in W. Here that part is the
near part N_ξ = 𝓜 − F_ξ of the Hasimoto split of the blob kernel (ibsolver/fluids/ewald.py:
positive, decaying like e^{−r²/ξ²}, zero beyond the cutoff r_c), the far part F_ξ explicit.

The default push swimmer is run with ROS34PW2 (3.125e-5 s, body coupled) to ``--t-state``
(bundled by 20 ms); at that state, for the linear model dY/dt = −𝓜_FF K_F Y of the flagella
(the body frozen, K_F the integrator's own stiffness: rods, attachment, contacts), this script
computes the spectral radius of one step's amplification matrix for linearly implicit Euler
and ROS2 with W from the whole block (today's scheme, the baseline) and from N_ξ, plus the
size of the explicit remainder ρ(F_ξ K_F) dt, the fraction of point pairs within r_c, and the
sparse LU's fill and time against the dense LU's. One JSON line per (ξ, dt).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
import scipy.sparse.linalg as spla

sys.path.insert(0, os.path.dirname(__file__))
from _machine import machine, equal_torque_params  # noqa: E402

from ibsolver.fluids.ewald import closed_form_coefficients, near_table  # noqa: E402
from ibsolver.fluids.stokeslet import mobility_matrix  # noqa: E402
from ibsolver.params import IntegratorParams  # noqa: E402
from ibsolver.simulation import Simulation, advance  # noqa: E402
from ibsolver.structures.swimmer import forces_on_fluid  # noqa: E402

TOL = 1e-4   # as the integrator's own near table (implicit.py): W needs a positive split only


def assemble(X: np.ndarray, coef: np.ndarray) -> np.ndarray:
    """(6N, 6N) [U; W] = 𝓜 [G; M] from the five radial coefficients (a, b, c, d, e) of every
    ordered pair, coef (5, N, N), r = X_i − X_j (ewald.py's module docstring):
    u = a g + b (g·r) r + c (m × r), w = c (g × r) + d m + e (m·r) r."""
    n = X.shape[0]
    r = X[:, None, :] - X[None, :, :]
    a, b, c, d, e = coef
    eye = np.eye(3)
    rr = r[..., :, None] * r[..., None, :]
    sk = np.zeros((n, n, 3, 3))                  # [r]_x, so that (m × r) = −[r]_x m
    sk[..., 0, 1], sk[..., 0, 2], sk[..., 1, 2] = -r[..., 2], r[..., 1], -r[..., 0]
    sk -= np.swapaxes(sk, -1, -2)
    UG = a[..., None, None] * eye + b[..., None, None] * rr
    UM = -c[..., None, None] * sk                # m × r = −[r]_x m
    WG = -c[..., None, None] * sk                # g × r = −[r]_x g
    WM = d[..., None, None] * eye + e[..., None, None] * rr
    out = np.zeros((6 * n, 6 * n))
    for blk, (r0, c0) in ((UG, (0, 0)), (UM, (0, 3 * n)), (WG, (3 * n, 0)), (WM, (3 * n, 3 * n))):
        out[r0:r0 + 3 * n, c0:c0 + 3 * n] = blk.transpose(0, 2, 1, 3).reshape(3 * n, 3 * n)
    return out


def far_coefficients(dist: np.ndarray, eps: float, xi: float, mu: float) -> tuple[np.ndarray, float]:
    """(5, N, N) coefficients of the far part F_ξ at the pair distances, and r_c: the tabulated
    far kernel within r_c, the blob itself beyond (where the near part is below TOL)."""
    tab = near_table(eps, xi, mu, tol=TOL)
    grid = (np.arange(tab.table.shape[1]) - 1) * tab.dr
    far = closed_form_coefficients(dist, eps, mu)
    inside = dist < tab.rc
    for q in range(5):
        far[q][inside] = np.interp(dist[inside], grid, tab.table[q])
    return far, tab.rc


def amplification(J: np.ndarray, WA: np.ndarray, h: float, order: int) -> float:
    """Spectral radius of one step of linearly implicit Euler (order 1, W = I + h A K) or ROS2
    (order 2, W = I + γ h A K) on dY/dt = −J Y; WA = A K."""
    n = J.shape[0]
    if order == 1:
        S = -h * np.linalg.solve(np.eye(n) + h * WA, J)
        T = np.eye(n) + S
    else:
        g = 1.0 + 1.0 / np.sqrt(2.0)
        lu = sla.lu_factor(np.eye(n) + g * h * WA)
        S = -h * sla.lu_solve(lu, J)
        T = np.eye(n) + 2.0 * S + 0.5 * S @ S - sla.lu_solve(lu, S)
    return float(np.max(np.abs(np.linalg.eigvals(T))))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-state", type=float, default=0.02)
    ap.add_argument("--xis", default="0.1,0.2,0.4,0.6,0.8,1.2")
    ap.add_argument("--dts", default="3.125e-5,1e-4")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    sim = Simulation(equal_torque_params(-0.0025, IntegratorParams(
        method="imex", dt=3.125e-5, order=3, body_coupling="full")))
    advance(sim, int(round(args.t_state / 3.125e-5)), [])
    model, imp = sim.model, sim.implicit
    fl = model.layout.flagella
    X, D = sim.X, sim.D
    rep = forces_on_fluid(model, X, D, sim.t, sim.guess.C, sim.guess.R)[2]
    K = imp._stiffness(X, D, rep)
    XF = X[fl]
    eps, mu = float(model.params.flagellum.eps), sim.params.fluid.mu
    Mfull = mobility_matrix(XF, eps, mu)
    dist = np.linalg.norm(XF[:, None] - XF[None], axis=2)
    check = np.max(np.abs(assemble(XF, closed_form_coefficients(dist, eps, mu)) - Mfull)) / np.max(np.abs(Mfull))
    J = (K.T @ Mfull.T).T                                   # 𝓜 K, dense
    t0 = time.perf_counter()
    sla.lu_factor(np.eye(J.shape[0], dtype=np.float32) + np.float32(3.125e-5) * J.astype(np.float32))
    dense_lu_s = time.perf_counter() - t0
    out = open(args.out, "a") if args.out else sys.stdout
    head = {"t_state": sim.t, "n_points": int(XF.shape[0]), "assembly_check": float(check),
            "dense_lu_float32_s": dense_lu_s, "load_average": os.getloadavg(), "machine": machine()}
    base = {h: {o: amplification(J, J, h, o) for o in (1, 2)} for h in map(float, args.dts.split(","))}
    print(json.dumps({**head, "xi": None, "baseline_rho": base}), file=out, flush=True)
    for xi in map(float, args.xis.split(",")):
        far, rc = far_coefficients(dist, eps, xi, mu)
        F = assemble(XF, far)
        N = Mfull - F
        NK = (K.T @ N.T).T
        FK = (K.T @ F.T).T
        rho_far = float(np.max(np.abs(np.linalg.eigvals(FK))))
        within = dist < rc
        pair_frac = float((within.sum() - XF.shape[0]) / (XF.shape[0] * (XF.shape[0] - 1)))
        # the sparse W: N truncated at r_c (it is below TOL there), times the sparse K
        mask = np.kron(np.ones((2, 2)), np.kron(within, np.ones((3, 3)))).astype(bool)
        Ns = sp.csc_matrix(np.where(mask, N, 0.0))
        for h in map(float, args.dts.split(",")):
            Wsp = (sp.identity(J.shape[0], format="csc") + h * (Ns @ K)).tocsc()
            t0 = time.perf_counter()
            lu = spla.splu(Wsp)
            sparse_lu_s = time.perf_counter() - t0
            row = {"xi": xi, "rc": rc, "dt": h, "pair_fraction_within_rc": pair_frac,
                   "nnz_W": int(Wsp.nnz), "nnz_LU": int(lu.L.nnz + lu.U.nnz),
                   "dense_entries": int(J.size), "sparse_lu_s": sparse_lu_s,
                   "rho_far_K_dt": rho_far * h,
                   "rho_euler": amplification(J, NK, h, 1), "rho_ros2": amplification(J, NK, h, 2),
                   "baseline_rho_euler": base[h][1], "baseline_rho_ros2": base[h][2]}
            print(json.dumps(row), file=out, flush=True)


if __name__ == "__main__":
    main()
