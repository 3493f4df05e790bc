"""IB-kernel markers vs regularized-Stokeslet blobs in the far field (docs/grid.md).

No single ε makes an IB marker equal a blob; BKP6 matches the blob's far field at ε ≈ 1.69h.
In one periodic box (L = 64h) this compares, at 40 random directions at distance r from a
force- and torque-carrying pair of markers (forces ±F, so no net force; random torques), the
(U, W) of
  fft-bkp6, mac-bkp6 (exact FFT-MAC), fft-peskin4, mac-peskin4   (grid n = 64)
against the blob solver with ε = 1.69h resolved on n = 224 modes (ε/h_b = 5.9), so the periodic
images are identical and only the kernels differ. Prints one line per r:
max|U − U_blob|/max|U_blob| and the same for W, per solver. Runtime ≈ 1 min.

    .venv/bin/python tests/convergence/far_field.py
"""
import json

import numpy as np

from ibsolver.fluids import make_solver


def main():
    n, L, mu = 64, 64.0, 1.0
    rng = np.random.default_rng(0)
    X = np.array([[32.3, 31.7, 32.1], [33.9, 32.5, 31.2]])
    F = rng.standard_normal(3)
    G = np.array([F, -F])
    M = 0.5 * rng.standard_normal((2, 3))
    dirs = rng.standard_normal((40, 3))
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    blob = make_solver("fft", mu=mu, eps=1.69, box=L, n=224, nufft_tol=1e-9,
                       nufft_opts={"upsampfac": 1.25, "nthreads": 1})
    sols = [("fft-bkp6", make_solver("fft", mu=mu, box=L, n=n, kernel="bkp6")),
            ("mac-bkp6", make_solver("mac", mu=mu, box=L, n=n, kernel="bkp6",
                                     linear_solver="fft")),
            ("fft-peskin4", make_solver("fft", mu=mu, box=L, n=n, kernel="peskin4")),
            ("mac-peskin4", make_solver("mac", mu=mu, box=L, n=n, kernel="peskin4",
                                        linear_solver="fft"))]
    rows = []
    for r in (4.0, 8.0, 12.0, 16.0, 24.0):
        T = X.mean(0) + r * dirs
        Ub, Wb = blob.velocities_at(T, X, G, M)
        row = {"r_over_h": r}
        for name, s in sols:
            U, W = s.velocities_at(T, X, G, M)
            row[name] = {"U": float(np.abs(U - Ub).max() / np.abs(Ub).max()),
                         "W": float(np.abs(W - Wb).max() / np.abs(Wb).max())}
        rows.append(row)
        print(json.dumps(row), flush=True)


if __name__ == "__main__":
    main()
