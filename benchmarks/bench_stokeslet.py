"""Pair interactions per second of the full (U, W) from (G, M) regularized Stokeslet/rotlet sum.

Prints one JSON object: the numba kernel (ibsolver.fluids.stokeslet.velocities) side by side
with a plain vectorised numpy implementation of the same formulas, measured in the same run,
with thread count, CPU and commit. Usage:

    .venv/bin/python benchmarks/bench_stokeslet.py [--sizes 1000 4000 16000] [--repeat 3]
"""
from __future__ import annotations

import argparse
import json
import os

import numba
import numpy as np

from _machine import best_time, cpu_name, git_commit
from ibsolver.fluids.stokeslet import velocities


def numpy_reference(X, G, M, eps, mu, block=256):
    """The docs/model.md §1 sums in plain numpy, a block of targets at a time (O(block·N) memory)."""
    n = len(X)
    U = np.empty((n, 3))
    W = np.empty((n, 3))
    e2 = eps * eps
    c = 1.0 / (8 * np.pi * mu)
    for a in range(0, n, block):
        r = X[a:a + block, None, :] - X[None, :, :]
        r2 = np.einsum("ijk,ijk->ij", r, r)
        R2 = r2 + e2
        iR3 = R2 ** -1.5
        iR5 = iR3 / R2
        iR7 = iR5 / R2
        H1 = (r2 + 2 * e2) * iR3
        Q = 0.5 * (2 * r2 + 5 * e2) * iR5
        D1 = 0.25 * (10 * e2 * e2 - 7 * e2 * r2 - 2 * r2 * r2) * iR7
        D2 = 0.25 * (21 * e2 + 6 * r2) * iR7
        gr = np.einsum("ijk,jk->ij", r, G)
        mr = np.einsum("ijk,jk->ij", r, M)
        U[a:a + block] = c * (H1 @ G + np.einsum("ij,ijk->ik", gr * iR3, r)
                              + np.einsum("ij,ijk->ik", Q, np.cross(M[None, :, :], r)))
        W[a:a + block] = c * (np.einsum("ij,ijk->ik", Q, np.cross(G[None, :, :], r)) + D1 @ M
                              + np.einsum("ij,ijk->ik", mr * D2, r))
    return U, W


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 4000, 16000])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(1)
    mu, eps = 1.0e-6, 0.05
    rows = []
    for n in args.sizes:
        X = rng.uniform(0, 10, (n, 3))
        G = rng.normal(size=(n, 3))
        M = rng.normal(size=(n, 3))
        velocities(X[:10], G[:10], M[:10], eps, mu)  # compile/load outside the timing
        t_nb, (U, W) = best_time(lambda: velocities(X, G, M, eps, mu), args.repeat)
        t_np, (U0, W0) = best_time(lambda: numpy_reference(X, G, M, eps, mu), 1 if n > 4000 else args.repeat)
        err = max(np.abs(U - U0).max() / np.abs(U0).max(), np.abs(W - W0).max() / np.abs(W0).max())
        rows.append({"n": n, "pairs": n * n, "numba_s": t_nb, "numpy_s": t_np,
                     "numba_pairs_per_s": n * n / t_nb, "numpy_pairs_per_s": n * n / t_np,
                     "speedup_vs_numpy": t_np / t_nb, "max_rel_diff": err})
    print(json.dumps({
        "benchmark": "stokeslet_pairs", "commit": git_commit(), "cpu": cpu_name(),
        "cores": os.cpu_count(), "numba_threads": numba.get_num_threads(),
        "numba": numba.__version__, "numpy": np.__version__, "eps": eps, "results": rows,
    }, indent=2))


if __name__ == "__main__":
    main()
