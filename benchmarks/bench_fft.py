"""Cost of one FFT-solver evaluation (spread + solve + interpolate) against the bare FFTs.

Prints one JSON object. For each (kernel, grid n, markers N) it times a full
``FFTStokes.velocities(X, G, M)`` (forces and torques, so 6 components each way) and, in the
same run, the bare transforms of the same grid that any spectral solve needs:
- IB kernels: 6 real forward FFTs + 6 real inverse FFTs of the n³ grid (scipy.fft);
- blob: the same 12 transforms as complex FFTs of the n³ mode grid. The blob route replaces
  them by a type-1 and a type-2 NUFFT (FINUFFT, upsampled grid (2n)³), so its ratio also
  contains the NUFFT's spreading and larger grid.
- blob-ewald: the blob (ε = 0.1 µm) with the Ewald split at tolerance 1e−8 (ξ from the modes);
  its phases add the near-pair sum.
Usage:

    .venv/bin/python benchmarks/bench_fft.py [--grids 64 128] [--markers 1000 4000] [--repeat 3]
        [--kernels peskin4 bkp6 blob blob-ewald]
"""
from __future__ import annotations

import argparse
import json
import os

import numpy as np
import scipy.fft as sfft

from _machine import best_time, cpu_name, git_commit
from ibsolver.fluids import make_solver, spreading


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--grids", type=int, nargs="+", default=[64, 128])
    ap.add_argument("--markers", type=int, nargs="+", default=[1000, 4000])
    ap.add_argument("--kernels", nargs="+", default=["peskin4", "bkp6", "blob"])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    L, mu = 10.0, 1.0
    rows = []
    for n in args.grids:
        h = L / n
        a = rng.standard_normal((6, n, n, n))
        t_r, _ = best_time(lambda: sfft.irfftn(sfft.rfftn(a, axes=(1, 2, 3)), s=(n, n, n),
                                          axes=(1, 2, 3)), args.repeat)
        t_c, _ = best_time(lambda: sfft.ifftn(sfft.fftn(a, axes=(1, 2, 3)), axes=(1, 2, 3)),
                      args.repeat)
        variants = [(k, {}) for k in args.kernels]
        if "blob" in args.kernels:
            variants.append(("blob", {"nufft_tol": 1e-9,
                                      "nufft_opts": {"upsampfac": 1.25, "nthreads": 1}}))
        if "blob-ewald" in args.kernels:   # the split: ε = 0.1 µm whatever h, modes resolve ξ
            variants = [v for v in variants if v[0] != "blob-ewald"] + [
                ("blob-ewald", {"ewald_xi": "auto", "ewald_tol": 1e-8, "nufft_tol": 1e-9,
                                "nufft_opts": {"upsampfac": 1.25, "nthreads": 1}})]
        for kernel, extra in variants:
            eps = 0.1 if kernel == "blob-ewald" else 4 * h
            kernel = "blob" if kernel == "blob-ewald" else kernel
            s = make_solver("fft", mu=mu, eps=eps, box=L, n=n, kernel=kernel, **extra)
            for N in args.markers:
                X = rng.uniform(0, L, (N, 3))
                G = rng.standard_normal((N, 3))
                M = rng.standard_normal((N, 3))
                s.velocities(X[:5], G[:5], M[:5])            # compile/load outside timing
                phases = []

                def run():
                    out = s.velocities(X, G, M)
                    phases.append(dict(s.timings))
                    return out
                t, _ = best_time(run, args.repeat)
                ph = min(phases, key=lambda p: sum(p.values()))
                base = t_c if kernel == "blob" else t_r
                rows.append({"kernel": kernel, "settings": extra, "n": n, "markers": N,
                             "eps_over_h": eps / h,
                             "ewald": {k: s.info().options.get(k) for k in ("ewald_xi",
                                                                           "ewald_rc")},
                             "total_s": t, "phases_s": ph, "bare_ffts_s": base,
                             "ratio_total_over_bare": t / base,
                             "method": s.info().options.get("nufft") if kernel == "blob"
                             else "real-space spreading (numba)"})
            s.close()
    print(json.dumps({"benchmark": "fft_solver", "commit": git_commit(), "cpu": cpu_name(),
                      "cores": os.cpu_count(), "numpy": np.__version__,
                      "finufft": spreading.have_finufft(),
                      "bare_ffts": "6 forward + 6 inverse transforms of the n^3 grid "
                                   "(real for IB kernels, complex for blob), scipy.fft, 1 thread",
                      "results": rows}, indent=2))


if __name__ == "__main__":
    main()
