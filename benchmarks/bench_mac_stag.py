"""Peak memory per rank and phase times of the MAC solver's two grid backends on 1, 2, 4 ranks.

For each (backend, N, ranks) it starts ``mpirun -n ranks`` on itself (one configuration per
process, so ``ru_maxrss`` is that configuration's peak), builds the periodic MAC solver with the
BKP6 kernel and default PETSc options, and times one marker evaluation (1000 markers, forces and
torques) after a warm-up: spreading, solve, interpolation (max over ranks of the min of
``--repeat`` runs). Memory: peak RSS per rank (resource.getrusage) after the imports (baseline),
after the solver's setup, and at the end. Writes one JSON file. ``--kernel blob`` runs the blob
route instead (ε = ``--eps`` in the unit box, ewald_xi "auto"); ``--blob-fft global`` then keeps
its far part's transforms global and replicated on every rank (the route before mpi4py-fft),
for comparison.
Usage:

    .venv/bin/python benchmarks/bench_mac_stag.py --sizes 32 64 --ranks 1 2 4 \
        --out benchmarks/results/mac-stag-DATE.json
    .venv/bin/python benchmarks/bench_mac_stag.py --kernel blob --sizes 64 --ranks 1 2 \
        --backends slab --out benchmarks/results/mac-blob-memory-DATE.json
"""
from __future__ import annotations

import argparse
import importlib
import json
import os
import re
import resource
import subprocess
import sys
import time


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0   # kB on Linux


def weak_grid(m: int, ranks: int) -> tuple[tuple[int, int, int], tuple[int, int, int]]:
    """Weak scaling: m³ cells per rank on a p₁×p₂×p₃ process grid (doubling z, then y, then x);
    returns (n, p)."""
    p = [1, 1, 1]
    k = ranks
    while k > 1:
        if k % 2:
            raise ValueError(f"ranks: weak scaling needs a power of 2, got {ranks}")
        d = min(range(3), key=lambda i: (p[i], -i))
        p[d] *= 2
        k //= 2
    return tuple(m * q for q in p), tuple(p)


def child(backend: str, N: int, repeat: int, weak: bool = False, kernel: str = "bkp6",
          eps: float = 0.05, blob_fft: str = "auto") -> None:
    import numpy as np
    from mpi4py import MPI

    importlib.import_module("ibsolver.fluids.mac_stag")   # PETSc and numba: in the baseline
    from ibsolver.fluids import mac, make_solver
    if blob_fft == "global":   # the replicated transforms, as before mpi4py-fft
        mac._use_pfft = lambda size, nz: False
    comm = MPI.COMM_WORLD
    base = rss_mb()
    if weak:   # N³ cells and 1000 markers per rank, h = 1/N, the decomposition fixed
        n, p = weak_grid(N, comm.size)
        box, K, extra = tuple(q / N for q in n), 1000 * comm.size, {"ranks": p}
    else:
        n, box, K, extra = N, (1.0, 1.0, 1.0), 1000, {}
    t0 = time.perf_counter()
    if kernel == "blob":
        extra["eps"] = eps
    s = make_solver("mac", mu=1.0, box=box, n=n, kernel=kernel, backend=backend, comm=comm,
                    **extra)
    setup = time.perf_counter() - t0
    after_setup = rss_mb()
    rng = np.random.default_rng(0)
    X = rng.uniform(0, 1, (K, 3)) * np.asarray(box)
    G, M = rng.standard_normal((K, 3)), rng.standard_normal((K, 3))
    s.velocities(X, G, M)                                  # numba / kernel warm-up
    best: dict[str, float] = {}
    for _ in range(repeat):
        comm.Barrier()
        s.velocities(X, G, M)
        for k, v in s.timings.items():
            if k != "setup":
                best[k] = min(best.get(k, np.inf), v)
    its = s.last_iterations
    info = s.info().options
    dist_fft = getattr(s, "_pfft", None) is not None
    s.close()
    row = {"rank": comm.rank, "rss_base_mb": base, "rss_setup_mb": after_setup,
           "rss_peak_mb": rss_mb(), "setup_s": setup,
           **{f"{k}_s": v for k, v in best.items()}}
    rows = comm.gather(row)
    if comm.rank == 0:
        print("RESULT " + json.dumps({"backend": backend, "N": N, "n": n, "markers": K,
                                      "weak": weak, "ranks": comm.size, "kernel": kernel,
                                      "eps": eps if kernel == "blob" else None,
                                      "blob_fft": blob_fft if kernel == "blob" else None,
                                      "distributed_fft": dist_fft if kernel == "blob" else None,
                                      "iterations": its,
                                      "proc_sizes": info.get("proc_sizes"), "per_rank": rows}))


def log_view_counts(path: str) -> dict:
    """From a -log_view file: the largest per-rank totals of PETSc's messages, message bytes and
    MPI reductions over the run, and the KSPSolve / MatMult / PCApply / VecScatterBegin rows
    (calls on one rank, messages summed over all ranks, average message length [bytes],
    reductions). VecScatterBegin holds every ghost exchange (the DM's and MatMult's). PETSc does
    not see hypre's own MPI traffic (inside PCApply)."""
    text = open(path).read()
    out: dict = {}
    for key, name in (("MPI Msg Count:", "messages"), (r"MPI Msg Len \(bytes\):", "bytes"),
                      ("MPI Reductions:", "reductions")):
        m = re.search(rf"^{key}\s+(\S+)", text, re.M)
        if m:   # the largest per-rank total (messages, bytes) or count (reductions)
            out[name + "_per_rank_max"] = float(m.group(1))
    for ev in ("KSPSolve", "MatMult", "PCApply", "VecScatterBegin"):
        m = re.search(rf"^{ev}\s+(\d+)\s.*$", text, re.M)
        if m:   # Count ratio Time ratio Flop ratio Mess AvgLen Reduct ...
            f = m.group(0).split()
            out[ev] = {"count": int(f[1]), "messages": float(f[7]), "avg_len": float(f[8]),
                       "reductions": float(f[9])}
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[32, 64])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2, 4])
    ap.add_argument("--backends", nargs="+", default=["dmstag", "slab"])
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--out", default=None)
    ap.add_argument("--weak", action="store_true",
                    help="weak scaling: --sizes are cells per rank and direction (m³ per rank)")
    ap.add_argument("--log-view", metavar="DIR", default=None,
                    help="PETSc -log_view of each run into DIR (messages, lengths, reductions)")
    ap.add_argument("--petsc", default="", help="more PETSc options for every run, e.g. "
                    "'-mac_fieldsplit_u_pc_type mg' (the solver's prefix is mac_)")
    ap.add_argument("--kernel", choices=["bkp6", "blob"], default="bkp6")
    ap.add_argument("--eps", type=float, default=0.05, help="blob width (unit box) [µm]")
    ap.add_argument("--blob-fft", choices=["auto", "global"], default="auto",
                    help="global: the blob route's far part replicated on every rank")
    ap.add_argument("--child", nargs=2, default=None)
    a = ap.parse_args()
    if a.child:
        child(a.child[0], int(a.child[1]), a.repeat, a.weak, a.kernel, a.eps, a.blob_fft)
        return
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               NUMBA_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", OMP_NUM_THREADS="1")
    out = {"machine": os.uname().nodename, "cpus": os.cpu_count(),
           "load_avg_start": os.getloadavg(), "date": time.strftime("%Y-%m-%d %H:%M:%S UTC",
                                                                       time.gmtime()),
           "runs": []}
    for backend in a.backends:
        for N in a.sizes:
            for K in a.ranks:
                cmd = ["mpirun", "--oversubscribe", "-n", str(K), sys.executable, __file__,
                       "--child", backend, str(N), "--repeat", str(a.repeat),
                       "--kernel", a.kernel, "--eps", str(a.eps), "--blob-fft", a.blob_fft] + (
                           ["--weak"] if a.weak else [])
                log = None
                env["PETSC_OPTIONS"] = a.petsc
                if a.log_view:
                    os.makedirs(a.log_view, exist_ok=True)
                    tag = "-mg" if "mg" in a.petsc.split() else ""
                    log = os.path.join(a.log_view,
                                       f"{backend}{tag}-{N}{'w' if a.weak else ''}-{K}.txt")
                    env["PETSC_OPTIONS"] = f"{a.petsc} -log_view :{log}"
                p = subprocess.run(cmd, env=env, capture_output=True, text=True)
                line = [x for x in p.stdout.splitlines() if x.startswith("RESULT ")]
                if p.returncode or not line:
                    print(p.stdout[-2000:], p.stderr[-2000:], file=sys.stderr)
                    continue
                r = json.loads(line[0][7:])
                r["load_avg"] = os.getloadavg()
                if log:
                    r["log_view"] = log_view_counts(log)
                out["runs"].append(r)
                pr = r["per_rank"]
                print(f"{backend:6s} N={N:3d} ranks={K}: peak RSS/rank "
                      f"{max(x['rss_peak_mb'] for x in pr):7.1f} MB (base "
                      f"{max(x['rss_base_mb'] for x in pr):6.1f}, setup "
                      f"{max(x['rss_setup_mb'] for x in pr):6.1f}); spread "
                      f"{max(x['spread_s'] for x in pr):.3f} solve "
                      f"{max(x['solve_s'] for x in pr):.3f} interp "
                      f"{max(x['interpolate_s'] for x in pr):.3f} s, {r['iterations']} its, "
                      f"procs {r['proc_sizes']}", flush=True)
    text = json.dumps(out, indent=1)
    if a.out:
        with open(a.out, "w") as f:
            f.write(text + "\n")
    else:
        print(text)


if __name__ == "__main__":
    main()
