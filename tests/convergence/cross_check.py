"""Cross-check: periodic FFT solver with the Stokeslet blob vs free-space regularized Stokeslets.

The swimmer does not exist yet, so this uses a force- and torque-free *marker configuration*
built here: a capsule of surface markers (the body) and a ramped helix of markers (a flagellum)
along the capsule axis. Helix markers carry random forces and torques; the body markers carry
forces and torques that cancel the helix's net force and net torque (about the origin), so the
whole configuration exerts no net force and no net torque on the fluid, like a swimmer.

Measured (docs/grid.md, docs/verification.md 'Swimmer cross-check'):
1. box size: for L = 2D … 4D at fixed ε/h, the relative difference of (U, W) between the FFT solver
   and the free-space sum, which should fall as O((D/L)² ε/L) (slope −3 in L);
2. a configuration WITH a net force (the helix alone): raw difference O(1/L), and after the
   Hasimoto correction u_free − 2.837297/(6πμL) ΣG, O(1/L³);
3. grid spacing: at fixed L, ε/h = 2 … 6 against ε/h = 7 (the converged periodic result).

Writes one JSON object (stdout or --out) and optionally a plot (--plot PATH). Runtime on the
2-core development machine: a few minutes (the largest grid is 256³).

    .venv/bin/python tests/convergence/cross_check.py --out benchmarks/results/cross_check.json \
        --plot docs/figures/cross_check.png

``--swimmer`` instead takes the default two-flagella push swimmer (ibsolver.simulation with the
stokeslet solver, 20 RKC steps from the initial state), its markers and the forces and torques
of that time step, and runs the box study for boxes s·(5, 5, 9) µm, s from ``--scales``, at
``--eps-over-h`` (one run per process is the memory-friendly way: 8 GB at s = 1.4, ε/h = 3).
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from ibsolver.fluids import make_solver
from ibsolver.fluids.stokeslet import velocities as free_velocities

HASIMOTO = 2.837297
FAST = {"nufft_tol": 1e-10, "nufft_opts": {"upsampfac": 1.25, "nthreads": 1}}


def capsule(length: float, radius: float, spacing: float) -> np.ndarray:
    """Markers on a capsule surface along z, centred at 0 (cylinder + two hemispheres) (P, 3)."""
    pts = []
    nth = max(6, int(round(2 * np.pi * radius / spacing)))
    for z in np.arange(-length / 2, length / 2 + 1e-12, spacing):
        th = np.arange(nth) * 2 * np.pi / nth + (z / spacing) * 0.5
        pts += list(np.stack([radius * np.cos(th), radius * np.sin(th), np.full(nth, z)], 1))
    nlat = max(2, int(round(np.pi / 2 * radius / spacing)))
    for s in (-1, 1):
        for i in range(1, nlat + 1):
            phi = i * (np.pi / 2) / nlat
            r = radius * np.cos(phi)
            m = max(1, int(round(2 * np.pi * r / spacing)))
            th = np.arange(m) * 2 * np.pi / m
            z = s * (length / 2 + radius * np.sin(phi))
            pts += list(np.stack([r * np.cos(th), r * np.sin(th), np.full(m, z)], 1))
    return np.array(pts)


def helix(z0: float, length: float, R: float, pitch: float, ds: float) -> np.ndarray:
    """Ramped left-handed helix along −z starting at z0 (docs/model.md §2 eq. 4 shape) (P, 3)."""
    s = np.arange(0, length + 1e-12, ds)
    r = R * (1 - np.exp(-2 * (s / (0.2 * length)) ** 2))
    k = 2 * np.pi / pitch
    return np.stack([r * np.cos(-k * s), r * np.sin(-k * s), z0 - s], 1)


def configuration(seed: int = 0):
    """(X, G, M, n_body, D, eps): body + helix, force- and torque-free, extent D ≈ 1."""
    eps = 1.0 / 16
    B = capsule(0.35, 0.12, 0.06)
    H = helix(-0.35 / 2 - 0.12, 0.6, 0.08, 0.22, 0.02)
    X = np.vstack([B, H])
    X -= X.mean(0)
    rng = np.random.default_rng(seed)
    nb = len(B)
    G = np.zeros_like(X)
    M = np.zeros_like(X)
    G[nb:] = rng.standard_normal((len(H), 3))
    M[nb:] = 0.05 * rng.standard_normal((len(H), 3))
    G[:nb] = -G[nb:].sum(0) / nb
    torque = np.cross(X, G).sum(0) + M.sum(0)
    M[:nb] -= torque / nb
    D = np.ptp(X, axis=0).max()
    return X, G, M, nb, D, eps


def rel(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def grid_uw(X, G, M, eps, L, n, fast=True):
    s = make_solver("fft", mu=1.0, eps=eps, box=L, n=n, **(FAST if fast else {}))
    t0 = time.perf_counter()
    U, W = s.velocities(X + L / 2, G, M)
    return U, W, time.perf_counter() - t0


def swimmer_state(steps: int = 20, with_flagella: bool = False):
    """(X, G, M, eps) of the default push swimmer after ``steps`` steps (stokeslet solver);
    with_flagella adds a mask of the flagellum markers."""
    from ibsolver.params import SimulationParams
    from ibsolver.simulation import Simulation
    p = SimulationParams.from_dict({"swimmer": {"n_flagella": 2, "motors": -0.0025},
                                    "fluid": {"solver": "stokeslet", "mu": 1e-6}})
    sim = Simulation(p)
    for _ in range(steps):
        sim.step()
    _, _, (G, M, _) = sim.velocities(sim.X, sim.D, sim.t, sim.guess)
    eps = np.unique(sim.model.eps)
    if eps.size != 1:
        raise ValueError(f"the grid solvers take one blob width; the swimmer has {eps}")
    if with_flagella:
        flag = np.zeros(len(sim.X), dtype=bool)
        flag[sim.model.layout.flagella] = True
        return sim.X, G, M, float(eps[0]), flag
    return sim.X, G, M, float(eps[0])


def swimmer_study(scales, eps_over_h):
    X, G, M, eps = swimmer_state()
    mu = 1e-6
    Uf, Wf = free_velocities(X, G, M, eps, mu)
    c = 0.5 * (X.max(0) + X.min(0))
    rows = []
    for s in scales:
        box = np.array([5.0, 5.0, 9.0]) * s
        n = tuple(int(round(b / eps * eps_over_h / 2)) * 2 for b in box)
        sol = make_solver("fft", mu=mu, eps=eps, box=tuple(box), n=n, **FAST)
        t0 = time.perf_counter()
        U, W = sol.velocities(X - c + box / 2, G, M)
        rows.append({"scale": s, "box": box.tolist(), "n": n, "eps_over_h": eps_over_h,
                     "err_u": rel(U, Uf), "err_w": rel(W, Wf),
                     "time_s": time.perf_counter() - t0})
        print(json.dumps(rows[-1]), flush=True)
        del sol
    return {"markers": len(X), "eps": eps, "extent": np.ptp(X, axis=0).tolist(),
            "net_force": float(np.abs(G.sum(0)).max()),
            "net_torque": float(np.abs(np.cross(X, G).sum(0) + M.sum(0)).max()), "rows": rows}


def _modes_for(L: float, xi: float, eps: float, tol: float) -> int:
    """Smallest even mode count per side whose first dropped mode has ψ̂φ_ξ ≤ tol."""
    from ibsolver.fluids import ewald as ew
    n = 8
    while ew.grid_xi((L,) * 3, (n,) * 3, eps, tol) > xi:
        n += 2
    return n


def swimmer_ewald_study(boxes, xi, xis, tols, tol):
    """The default swimmer in cubic boxes of many swimmer lengths: fft with the Ewald split at
    fixed ξ (so the near part is the same in every box and n ∝ L), against free space."""
    from ibsolver.fluids import ewald as ew
    X, G, M, eps, flag = swimmer_state(with_flagella=True)
    mu = 1e-6
    Uf, Wf = free_velocities(X, G, M, eps, mu)
    c = 0.5 * (X.max(0) + X.min(0))
    D = float(np.ptp(X, axis=0).max())

    def run(L, x, t, Xs=X, Gs=G, Ms=M):
        n = _modes_for(L, x, eps, t)
        sol = make_solver("fft", mu=mu, eps=eps, box=L, n=n, ewald_xi=x, ewald_tol=t)
        t0 = time.perf_counter()
        U, W = sol.velocities(Xs - c + L / 2, Gs, Ms)
        dt = time.perf_counter() - t0
        info = sol.info().options
        kc = ew.mode_cutoff((L,) * 3, (n,) * 3)
        return U, W, {"L": L, "n": n, "h": L / n, "xi": info["ewald_xi"],
                      "rc": info["ewald_rc"], "tol": t,
                      "s_at_cutoff": float(ew.far_symbol(np.array([kc]), eps, x)[0]),
                      "time_s": dt, "timings": dict(sol.timings)}

    res = {"markers": len(X), "flagella_markers": int(flag.sum()), "eps": eps,
           "extent": np.ptp(X, axis=0).tolist(), "D": D, "mu": mu, "tol": tol,
           "net_force": float(np.abs(G.sum(0)).max()),
           "net_torque": float(np.abs(np.cross(X, G).sum(0) + M.sum(0)).max()),
           "scale_u": float(np.abs(Uf).max()), "scale_w": float(np.abs(Wf).max())}
    # 1. box size at fixed ξ (the near part is the same in every box), modes resolving it
    rows = []
    for L in boxes:
        U, W, row = run(L, xi, tol)
        row.update(err_u=rel(U, Uf), err_w=rel(W, Wf))
        rows.append(row)
        print(json.dumps(rows[-1]), flush=True)
    res["box_study"] = rows
    Ls = np.log([r["L"] for r in rows])
    for q in ("u", "w"):
        e = np.log([r["err_" + q] for r in rows])
        res[f"box_slope_{q}"] = float(np.polyfit(Ls, e, 1)[0])
        res[f"box_slope_{q}_last3"] = float(np.polyfit(Ls[-3:], e[-3:], 1)[0])
    Lm = boxes[len(boxes) // 2]
    # 2. the split itself: one box, several ξ (each with the modes it needs)
    rows = []
    for x in xis:
        U, W, row = run(Lm, x, tol)
        if not rows:
            ref = (U, W)
        row.update(diff_u=rel(U, ref[0]), diff_w=rel(W, ref[1]), err_u=rel(U, Uf),
                   err_w=rel(W, Wf))
        rows.append(row)
        print(json.dumps(rows[-1]), flush=True)
    res["xi_study"] = {"L": Lm, "rows": rows}
    # 3. grid spacing: looser tolerances at fixed ξ give coarser modes (and shorter r_c);
    # the error against the converged run should follow s(k_c) = ψ̂φ_ξ at the first dropped mode
    Ur, Wr, _ = run(Lm, xi, min(tols))
    rows = []
    for t in sorted(tols, reverse=True)[:-1]:
        U, W, row = run(Lm, xi, t)
        row.update(diff_u=rel(U, Ur), diff_w=rel(W, Wr))
        rows.append(row)
        print(json.dumps(rows[-1]), flush=True)
    res["mode_study"] = {"L": Lm, "xi": xi, "reference_tol": min(tols), "rows": rows}
    # 4. the flagella alone carry a net force: raw O(1/L), Hasimoto-corrected O(1/L³)
    Xf, Gf, Mf = X[flag], G[flag], M[flag]
    Uff, Wff = free_velocities(Xf, Gf, Mf, eps, mu)
    rows = []
    for L in boxes:
        U, W, row = run(L, xi, tol, Xf, Gf, Mf)
        corr = Uff - HASIMOTO / (6 * np.pi * mu * L) * Gf.sum(0)[None, :]
        row.update(err_u_raw=rel(U, Uff), err_u_hasimoto=rel(U, corr), err_w=rel(W, Wff))
        rows.append(row)
        print(json.dumps(rows[-1]), flush=True)
    res["net_force_study"] = {"net_force": Gf.sum(0).tolist(), "rows": rows}
    for k in ("err_u_raw", "err_u_hasimoto"):
        res["net_force_study"]["slope_" + k] = float(np.polyfit(
            Ls, np.log([r[k] for r in rows]), 1)[0])
    return res


def swimmer_mac_study(L, xi, ns, krylov_n, tol):
    """The default swimmer's one evaluation with the blob on the MAC grid (kernel "blob",
    FFT-MAC solve; one Krylov solve at krylov_n) against fft with the same split."""
    X, G, M, eps = swimmer_state()
    mu = 1e-6
    c = 0.5 * (X.max(0) + X.min(0))
    Xb = X - c + L / 2
    ref = make_solver("fft", mu=mu, eps=eps, box=L, n=_modes_for(L, xi, eps, tol), ewald_xi=xi,
                      ewald_tol=tol)
    Ur, Wr = ref.velocities(Xb, G, M)
    Uf, Wf = free_velocities(X, G, M, eps, mu)
    res = {"L": L, "xi": xi, "tol": tol, "n_fft": ref.opts.n[0],
           "fft_vs_free_u": rel(Ur, Uf), "fft_vs_free_w": rel(Wr, Wf), "rows": []}
    for n in ns:
        for ls in (("fft", "krylov") if n == krylov_n else ("fft",)):
            sol = make_solver("mac", mu=mu, eps=eps, box=L, n=n, kernel="blob", ewald_xi=xi,
                              ewald_tol=tol, linear_solver=ls)
            t0 = time.perf_counter()
            U, W = sol.velocities(Xb, G, M)
            row = {"n": n, "h": L / n, "linear_solver": ls, "time_s": time.perf_counter() - t0,
                   "iterations": sol.last_iterations, "vs_fft_u": rel(U, Ur),
                   "vs_fft_w": rel(W, Wr), "vs_free_u": rel(U, Uf), "vs_free_w": rel(W, Wf)}
            if ls == "krylov":
                row["krylov_vs_fft_mac_u"] = rel(U, res["rows"][-1]["_U"])
                row["krylov_vs_fft_mac_w"] = rel(W, res["rows"][-1]["_W"])
                row["setup_s"] = sol.timings.get("setup")
            else:
                row["_U"], row["_W"] = U, W
            sol.close()
            res["rows"].append(row)
            print(json.dumps({k: v for k, v in row.items() if not k.startswith("_")}), flush=True)
    for row in res["rows"]:
        row.pop("_U", None)
        row.pop("_W", None)
    f = [r for r in res["rows"] if r["linear_solver"] == "fft"]
    for q in ("u", "w"):
        res[f"order_{q}"] = float(np.polyfit(np.log([r["h"] for r in f]),
                                             np.log([r["vs_fft_" + q] for r in f]), 1)[0])
    return res


def plot_swimmer_ewald(res, path):
    """Box study (with L⁻³ guide) and mode study (against the predicted s(k_c))."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(10, 4))
    b = res["box_study"]
    Ls = np.array([r["L"] for r in b])
    ax[0].loglog(Ls, [r["err_u"] for r in b], "o-", label="swimmer: U")
    ax[0].loglog(Ls, [r["err_w"] for r in b], "s-", label="swimmer: W")
    nf = res["net_force_study"]["rows"]
    ax[0].loglog(Ls, [r["err_u_raw"] for r in nf], "^--", label="flagella alone: U raw")
    ax[0].loglog(Ls, [r["err_u_hasimoto"] for r in nf], "v--",
                 label="flagella alone: U Hasimoto-corrected")
    ax[0].loglog(Ls, b[-1]["err_u"] * (Ls / Ls[-1]) ** -3.0, "k:", label="∝ L⁻³")
    ax[0].set_xlabel(f"cubic box edge L [µm] (swimmer extent D = {res['D']:.1f} µm)")
    ax[0].set_ylabel("max |grid − free| / max |free|")
    ax[0].legend(fontsize=7)
    m = res["mode_study"]["rows"]
    h = [r["h"] for r in m]
    ax[1].semilogy(h, [r["diff_u"] for r in m], "o-", label="U vs converged")
    ax[1].semilogy(h, [r["diff_w"] for r in m], "s-", label="W vs converged")
    ax[1].semilogy(h, [r["s_at_cutoff"] for r in m], "k:", label="ψ̂φ_ξ at the first dropped mode")
    ax[1].set_xlabel(f"grid spacing h = L/n [µm] (L = {res['mode_study']['L']:g}, "
                     f"ξ = {res['mode_study']['xi']:g} µm)")
    ax[1].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out")
    ap.add_argument("--plot")
    ap.add_argument("--eps-over-h", type=float, default=4.0)
    ap.add_argument("--boxes", type=float, nargs="+", default=[2.0, 2.5, 3.0, 4.0])
    ap.add_argument("--swimmer", action="store_true")
    ap.add_argument("--scales", type=float, nargs="+", default=[1.0, 1.2, 1.4])
    ap.add_argument("--swimmer-ewald", action="store_true",
                    help="the default swimmer in cubic boxes --ewald-boxes with the Ewald split")
    ap.add_argument("--ewald-boxes", type=float, nargs="+", default=[10, 14, 20, 28, 40])
    ap.add_argument("--xi", type=float, default=0.6)
    ap.add_argument("--xis", type=float, nargs="+", default=[0.6, 0.45, 0.8])
    ap.add_argument("--tols", type=float, nargs="+", default=[1e-3, 1e-4, 1e-6, 1e-8, 1e-10])
    ap.add_argument("--tol", type=float, default=1e-10)
    ap.add_argument("--from-json", help="with --swimmer-ewald: only plot a recorded result")
    ap.add_argument("--swimmer-mac", action="store_true",
                    help="the default swimmer with the blob on the MAC grid vs fft (one box)")
    ap.add_argument("--mac-box", type=float, default=20.0)
    ap.add_argument("--mac-n", type=int, nargs="+", default=[108, 144, 216])
    ap.add_argument("--krylov-n", type=int, default=108)
    args = ap.parse_args()
    if args.swimmer_mac:
        res = swimmer_mac_study(args.mac_box, args.xi, args.mac_n, args.krylov_n, args.tol)
        txt = json.dumps(res, indent=2)
        if args.out:
            open(args.out, "w").write(txt)
        print(txt)
        return
    if args.swimmer_ewald:
        if args.from_json:
            res = json.load(open(args.from_json))
        else:
            res = swimmer_ewald_study(args.ewald_boxes, args.xi, args.xis, args.tols, args.tol)
            txt = json.dumps(res, indent=2)
            if args.out:
                open(args.out, "w").write(txt)
            print(txt)
        if args.plot:
            plot_swimmer_ewald(res, args.plot)
        return
    if args.swimmer:
        res = swimmer_study(args.scales, args.eps_over_h)
        txt = json.dumps(res, indent=2)
        if args.out:
            open(args.out, "w").write(txt)
        print(txt)
        return
    X, G, M, nb, D, eps = configuration()
    res = {"markers": len(X), "body_markers": nb, "D": D, "eps": eps, "mu": 1.0,
           "net_force": np.abs(G.sum(0)).max(),
           "net_torque": np.abs(np.cross(X, G).sum(0) + M.sum(0)).max()}
    Uf, Wf = free_velocities(X, G, M, eps, 1.0)
    # 1. box size, force- and torque-free
    rows = []
    for L in args.boxes:
        n = int(round(L / eps * args.eps_over_h / 2)) * 2
        U, W, t = grid_uw(X, G, M, eps, L, n)
        rows.append({"L": L, "n": n, "eps_over_h": eps * n / L, "err_u": rel(U, Uf),
                     "err_w": rel(W, Wf), "time_s": t})
        print(rows[-1], flush=True)
    res["box_study"] = rows
    Ls = np.array([r["L"] for r in rows])
    res["box_slope_u"] = float(np.polyfit(np.log(Ls), np.log([r["err_u"] for r in rows]), 1)[0])
    res["box_slope_w"] = float(np.polyfit(np.log(Ls), np.log([r["err_w"] for r in rows]), 1)[0])
    res["bound_1p5_D2eps_over_L3"] = [1.5 * D**2 * eps / L**3 for L in Ls]
    # 2. with a net force: helix alone
    Xh, Gh, Mh = X[nb:], G[nb:], M[nb:]
    Ufh, Wfh = free_velocities(Xh, Gh, Mh, eps, 1.0)
    rows = []
    for L in args.boxes:
        n = int(round(L / eps * args.eps_over_h / 2)) * 2
        U, W, _ = grid_uw(Xh, Gh, Mh, eps, L, n)
        corr = Ufh - HASIMOTO / (6 * np.pi * L) * Gh.sum(0)[None, :]
        rows.append({"L": L, "n": n, "err_u_raw": rel(U, Ufh), "err_u_hasimoto": rel(U, corr),
                     "err_w": rel(W, Wfh)})
        print(rows[-1], flush=True)
    res["net_force_study"] = rows
    res["net_force_slope_raw"] = float(np.polyfit(np.log(Ls), np.log([r["err_u_raw"]
                                                                      for r in rows]), 1)[0])
    res["net_force_slope_corrected"] = float(np.polyfit(
        np.log(Ls), np.log([r["err_u_hasimoto"] for r in rows]), 1)[0])
    # 3. grid spacing at L = 2: ε/h = 2 … 6 against ε/h = 7 (truncation ~1e−9)
    L = 2.0
    nref = int(round(L / eps * 7))
    Ur, Wr, _ = grid_uw(X, G, M, eps, L, nref)
    rows = []
    for eh in (2, 3, 4, 5, 6):
        n = int(round(L / eps * eh))
        U, W, t = grid_uw(X, G, M, eps, L, n)
        rows.append({"eps_over_h": eh, "n": n, "err_u_vs_converged": rel(U, Ur),
                     "err_w_vs_converged": rel(W, Wr), "err_u_vs_free": rel(U, Uf),
                     "time_s": t})
        print(rows[-1], flush=True)
    res["grid_study"] = {"L": L, "n_ref": nref, "rows": rows,
                         "converged_vs_free_u": rel(Ur, Uf), "converged_vs_free_w": rel(Wr, Wf)}
    txt = json.dumps(res, indent=2, default=float)
    if args.out:
        open(args.out, "w").write(txt)
    print(txt)
    if args.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(1, 2, figsize=(10, 4))
        b = res["box_study"]
        ax[0].loglog(Ls, [r["err_u"] for r in b], "o-", label="force/torque-free: U")
        ax[0].loglog(Ls, [r["err_w"] for r in b], "s-", label="force/torque-free: W")
        nf = res["net_force_study"]
        ax[0].loglog(Ls, [r["err_u_raw"] for r in nf], "^--", label="helix alone: U raw")
        ax[0].loglog(Ls, [r["err_u_hasimoto"] for r in nf], "v--",
                     label="helix alone: U Hasimoto-corrected")
        ax[0].loglog(Ls, res["bound_1p5_D2eps_over_L3"], "k:", label="1.5 D²ε/L³")
        ax[0].set_xlabel("box L (D ≈ %.2f)" % D)
        ax[0].set_ylabel("max |grid − free| / max |free|")
        ax[0].legend(fontsize=7)
        g = res["grid_study"]["rows"]
        ax[1].semilogy([r["eps_over_h"] for r in g], [r["err_u_vs_converged"] for r in g], "o-",
                       label="U vs ε/h = 7")
        ax[1].semilogy([r["eps_over_h"] for r in g], [r["err_w_vs_converged"] for r in g], "s-",
                       label="W vs ε/h = 7")
        ax[1].semilogy([r["eps_over_h"] for r in g], [r["err_u_vs_free"] for r in g], "^--",
                       label="U vs free space")
        ax[1].set_xlabel("ε/h (L = 2)")
        ax[1].legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(args.plot, dpi=120)


if __name__ == "__main__":
    main()
