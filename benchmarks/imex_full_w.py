"""Diagnostic: is imex's start-up error made by the explicit part of the mobility?

Runs the default push swimmer with imex (ROS2) whose W uses the FULL mobility 𝓜 of all markers
(body and flagella, every cross block) instead of the two local blocks: W = I + h 𝓜 K, assembled
densely and LU-factorized every step (float64; ~3700 unknowns, slow). If the speed error
against RKC1 stays, it is not the explicit remainder (𝓜 − A)K that makes it.

Usage: NUMBA_NUM_THREADS=1 python benchmarks/imex_full_w.py T_END DT SAVE_DIR
then   python benchmarks/integrator_accuracy.py compare REF.npz SAVE_DIR/<file>.npz --windows ...
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np
import scipy.linalg as sla

sys.path.insert(0, os.path.dirname(__file__))
from _machine import machine, equal_torque_params  # noqa: E402
from integrator_accuracy import window  # noqa: E402

from ibsolver.fluids.stokeslet import mobility_matrix  # noqa: E402
from ibsolver.implicit import RosenbrockW  # noqa: E402
from ibsolver.kinematics import base_angles  # noqa: E402
from ibsolver.params import IntegratorParams  # noqa: E402
from ibsolver.simulation import run  # noqa: E402


def full_solver(self, X, D, rep, h):
    """W⁻¹ with W = I + h 𝓜 (H_yy − U H_qq⁻¹ Uᵀ), 𝓜 the whole blob mobility of the markers."""
    lay, m = self.model.layout, self.model
    nB = lay.n_body
    XF = X[lay.flagella]
    n_all = nB + XF.shape[0]
    Mall = mobility_matrix(np.concatenate([X[:nB], XF]),
                           np.concatenate([m.eps[:nB], m.eps[lay.flagella]]), self.mu)
    idx = np.r_[0:3 * n_all, 3 * n_all + 3 * nB:6 * n_all]        # body x, flagella x, θ
    A = Mall[np.ix_(idx, idx)]
    lu = sla.lu_factor(np.eye(A.shape[0]) + h * A @ self.dense_stiffness(X, D, rep),
                       check_finite=False)
    self.stats.factorizations += 1

    def solve(b):
        self.stats.solves += 1
        return sla.lu_solve(lu, b, check_finite=False)
    return solve


if __name__ == "__main__":
    t_end, dt, save = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
    RosenbrockW._solver = full_solver
    p = equal_torque_params(-0.0025, IntegratorParams(method="imex", dt=dt))
    w0 = time.perf_counter()
    h = run(p, t_end, record_every=1e-5)
    a = h.arrays()
    ang = base_angles(a["R"], a["base_frames"], h.E_ref)
    os.makedirs(save, exist_ok=True)
    np.savez_compressed(os.path.join(save, f"-0.0025_imexfullW_{dt:g}.npz"),
                        t=a["t"], C=a["C"], R=a["R"], ang=ang)
    wins = [(0.005, 0.01), (0.01, 0.015)]
    print(json.dumps({"spec": f"imex full W {dt:g}", "n_evals": h.n_evals, "wall_s": time.perf_counter() - w0,
                      "windows": [window(a["t"], a["C"], a["R"], ang, *w) for w in wins
                                  if w[1] <= t_end + 1e-12], "machine": machine()}), flush=True)
