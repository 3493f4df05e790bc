"""The MAC blob route under grid refinement, against the unsplit periodic blob sum (issue 16).

A cluster of blobs with forces and torques in a periodic cube; for each n the MAC solver with
``kernel="blob"`` (``--linear-solver fft``, the default: the FFT-diagonalised MAC solve, which
the Krylov solve equals to its rtol, tests/test_ewald.py; or ``krylov``) is compared with the
``fft`` blob solver *without* a split, resolved to ε/h_ref = 8 (its truncation is 7e−11 there,
docs/grid.md), which does not share the split's machinery. One JSON line per (setting, n):
the split width ξ actually used (None: the unsplit route), its near cutoff r_c, the relative
errors max|a − b|/max|b| of U and W, the observed order against the previous n of the same
setting, and the wall times of construction and of one evaluation. A setting that raises
prints its message instead.

    NUMBA_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 \
    .venv/bin/python benchmarks/mac_blob_refinement.py --n 16 24 32 48 64 \
        --xi default grid none 1.0 --out OUT.jsonl

``--plot-from RESULTS.json --plot OUT.png`` draws the error against n of the runs stored in
a results file (benchmarks/results/mac-blob-refinement-*.json) and exits.

``--xi default`` uses MACOptions' own defaults (no ewald_xi, no ewald_tol given); the others
pass ``ewald_xi`` ('none': None, the unsplit route) and ``--tol`` (if given).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

MU = 1e-6


def cluster(count: int, box: float, width: float, seed: int):
    """Blob centres uniform in a centred cube of side ``width``; zero-mean forces, torques."""
    rng = np.random.default_rng(seed)
    X = box / 2 + rng.uniform(-width / 2, width / 2, (count, 3))
    G = rng.standard_normal((count, 3))
    return X, G - G.mean(0), 0.5 * rng.standard_normal((count, 3))


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def plot(results: str, out: str) -> None:
    """Error of U against n for every setting of every run in a results file, log–log, with an
    h² guide."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    data = json.loads(Path(results).read_text())
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for name, run in data["runs"].items():
        if run["rows"][0].get("eps") != 0.5:
            continue   # one cluster per figure: the first (ε = 0.5 µm, box 10 µm)
        rows = [r for r in run["rows"] if r.get("what") == "mac blob" and "err_U" in r
                and r.get("linear_solver", "fft") == "fft"]
        for setting in dict.fromkeys(r["xi_setting"] for r in rows):
            pts = sorted((r["n"], r["err_U"]) for r in rows if r["xi_setting"] == setting)
            xi = rows[0].get("ewald_xi") if setting == "default" else None
            label = {"default": f"default 'auto': ξ = {xi:.3g} µm fixed by the box" if xi
                     else "default", "auto": "old 'auto' (now 'grid'): ξ from the grid",
                     "grid": "'grid'", "none": "unsplit (ewald_xi None)"}.get(
                         setting, f"ξ = {setting} µm fixed")
            if name == "after_grid":
                continue   # the same numbers as before_tol6 (the old 'auto' is 'grid')
            tol = run["rows"][1].get("tol") or rows[0].get("ewald_tol")
            ax.loglog(*zip(*pts), "o-", label=f"{label}, τ = {tol:g}")
        failed = [r["n"] for r in run["rows"] if r.get("what") == "mac blob" and "error" in r
                  and r["xi_setting"] == "default"]
        if failed:
            ax.plot([], [], " ", label=f"old default (τ = 1e-10): ValueError at n = "
                    f"{', '.join(map(str, failed))}")
    n = np.array([16, 64])
    ax.loglog(n, 3.0e-2 * (16 / n) ** 2, "k--", lw=0.8, label="h²")
    ax.set_xticks([12, 16, 24, 32, 48, 64])
    ax.get_xaxis().set_major_formatter(matplotlib.ticker.ScalarFormatter())
    ax.minorticks_off()
    ax.set_xlabel("cells per side n (box 10 µm, ε = 0.5 µm)")
    ax.set_ylabel("max |U − U_ref| / max |U_ref|")
    ax.set_title("MAC blob route vs the unsplit blob sum (20 blobs)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out, dpi=120)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, nargs="+", default=[16, 24, 32, 48, 64])
    ap.add_argument("--xi", nargs="+", default=["default"],
                    help="'default', 'auto', 'grid', 'none' (unsplit) or a width [µm]")
    ap.add_argument("--tol", type=float, default=None, help="ewald_tol (default: MACOptions')")
    ap.add_argument("--eps", type=float, default=0.5)
    ap.add_argument("--box", type=float, default=10.0)
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--width", type=float, default=4.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ref-eps-over-h", type=float, default=8.0,
                    help="the reference's resolution ε/h (truncation 7e−11 at 8, 3e−8 at 6)")
    ap.add_argument("--linear-solver", default="fft", choices=("fft", "krylov"))
    ap.add_argument("--out", default=None)
    ap.add_argument("--plot-from", default=None)
    ap.add_argument("--plot", default=None)
    a = ap.parse_args()
    if a.plot_from:
        plot(a.plot_from, a.plot or "mac_blob_refinement.png")
        return
    from _machine import machine

    from ibsolver.fluids import make_solver

    X, G, M = cluster(a.count, a.box, a.width, a.seed)
    n_ref = int(math.ceil(a.ref_eps_over_h * a.box / a.eps))
    t0 = time.perf_counter()
    ref = make_solver("fft", mu=MU, eps=a.eps, box=a.box, n=n_ref)
    Ur, Wr = ref.velocities(X, G, M)
    t_ref = time.perf_counter() - t0
    head = {"what": "reference", "solver": "fft blob, unsplit", "n": n_ref, "eps": a.eps,
            "box": a.box, "markers": a.count, "cluster_width": a.width, "seed": a.seed,
            "time_s": round(t_ref, 2), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            **machine()}
    lines = [head]
    print(json.dumps(head), flush=True)
    for setting in a.xi:
        kw = {}
        if setting != "default":
            kw["ewald_xi"] = None if setting == "none" else \
                setting if setting in ("auto", "grid") else float(setting)
            if a.tol is not None:
                kw["ewald_tol"] = a.tol
        prev = None
        for n in a.n:
            row = {"what": "mac blob", "xi_setting": setting, "tol": a.tol, "n": n,
                   "h": a.box / n, "linear_solver": a.linear_solver}
            try:
                t0 = time.perf_counter()
                s = make_solver("mac", mu=MU, eps=a.eps, box=a.box, n=n, kernel="blob",
                                linear_solver=a.linear_solver, **kw)
                t1 = time.perf_counter()
                U, W = s.velocities(X, G, M)
                t2 = time.perf_counter()
            except ValueError as exc:
                row["error"] = str(exc)
                prev = None
            else:
                o = s.info().options
                row.update(ewald_xi=o.get("ewald_xi"), ewald_rc=o.get("ewald_rc"),
                           ewald_tol=o.get("ewald_tol"), route=o.get("ewald_route"),
                           err_U=rel(U, Ur), err_W=rel(W, Wr),
                           setup_s=round(t1 - t0, 2), eval_s=round(t2 - t1, 2))
                if prev is not None:   # the total error's order, whether or not ξ moved
                    row["order_U"] = math.log(prev[1] / row["err_U"]) / math.log(n / prev[0])
                    row["order_W"] = math.log(prev[2] / row["err_W"]) / math.log(n / prev[0])
                prev = (n, row["err_U"], row["err_W"])
                s.close()
            lines.append(row)
            print(json.dumps(row), flush=True)
    if a.out:
        Path(a.out).write_text("".join(json.dumps(r) + "\n" for r in lines))


if __name__ == "__main__":
    main()
