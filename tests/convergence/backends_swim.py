"""The same swimmer swimming on the three fluid backends: stokeslet, fft, mac (issue: grid solvers).

A reduced two-flagella push swimmer that a periodic grid on this machine can hold: body 1.5 ×
0.45 µm, filaments of one pitch (2 µm, helix radius 0.25 µm), ds = 0.1 µm and one blob width
ε = 0.2 µm for every marker (the grid solvers take a single ε), τ1 = τ2 = −0.0025 g µm² s⁻².
Each backend runs the same initial-value problem for ``--t-end`` (a few motor turns); the
summary (speed along the body axis, motor and body rates) is averaged over the same final
window. Beside it, the *one-evaluation* difference of each grid backend to the Stokeslet
velocities at the initial state, for the swimmer's own forces and torques — the error those
speeds and rates should show if the difference simply propagates:

* ``fft``: blob kernel (spectral, exact transform), ε/h = 3, box ``--box`` (periodic images
  O((D/L)³) for a force-free swimmer, docs/cross-check.md);
* ``fft-ewald``, ``mac-blob``, ``mac-blob-fine``: the blob itself through the Ewald split
  (ewald.py), spectral and on the MAC grid at h = 1/6 and 1/12 µm with one ξ = 0.41 µm;
* ``mac``: staggered grid, BKP6 kernel with h = ε/1.69 (its far field matches the blob,
  docs/cross-check.md §4; the near field does not). The swimming run solves the MAC system with
  the FFT-diagonalised solver (``linear_solver = "fft"``): same discretisation, ~30× cheaper
  here than the PETSc Krylov solve, which agrees with it to the solver tolerance (tests/test_mac.py)
  — the one-evaluation check below also runs the Krylov solve for the record.

    .venv/bin/python tests/convergence/backends_swim.py --out benchmarks/results/backends_swim.json
    .venv/bin/python tests/convergence/backends_swim.py --t-end 0.02 \
        --backends fft-ewald mac-blob mac-blob-fine stokeslet --out OUT.json
    .venv/bin/python tests/convergence/backends_swim.py --backends mac-blob mac-blob-fine \
        --one-eval-vs fft-ewald --out OUT.json
"""
from __future__ import annotations

import argparse
import json
import time

import numpy as np

from ibsolver.fluids import make_solver
from ibsolver.params import (BodyParams, FlagellumParams, FluidParams, IntegratorParams,
                             SimulationParams, SwimmerParams)
from ibsolver.simulation import Simulation, run, summary
from ibsolver.stability import stable_dt
from ibsolver.structures.motor import TorqueSchedule

EPS = 0.2
MU = 1.0e-6
XI_SPLIT = 0.41   # Ewald split width [µm]: resolved by 6 modes/µm at tol 1e−6, r_c = 1.96 µm


def swimmer_params(dt: float, stages: int) -> SimulationParams:
    sp = SwimmerParams(
        body=BodyParams(length=1.5, radius=0.45, spacing=0.15, eps=EPS),
        flagellum=FlagellumParams(filament_length=2.0, ds=0.1, eps=EPS),
        motors=(TorqueSchedule.constant(-0.0025),) * 2)
    return SimulationParams(swimmer=sp, fluid=FluidParams(mu=MU),
                            integrator=IntegratorParams(method="rkc", dt=dt, stages=stages))


# h of the MAC grid for BKP6: "far" matches the blob's far field (ε = 1.69h, cross-check §4);
# "self" matches the blob's translational self-mobility, a_t = 2ε/3 for this blob and
# R_H = 1.4685h for BKP6 on the MAC grid (docs/grid.md), i.e. ε = 2.203h
MAC_EPS_OVER_H = {"far": 1.69, "self": 1.5 * 1.4685}


def grid_solvers(box: tuple[float, float, float], mac_match: str = "far") -> dict:
    """The grid backends for this swimmer (make_solver arguments)."""
    n_fft = tuple(int(round(3 * b / EPS)) for b in box)
    n_mac = tuple(int(round(MAC_EPS_OVER_H[mac_match] * b / EPS)) for b in box)
    n_split = tuple(int(round(6 * b)) for b in box)   # 6 modes per µm resolve ξ = 0.41 µm
    return {"fft": dict(kernel="blob", eps=EPS, box=box, n=n_fft, nufft_tol=1e-8),
            "mac": dict(kernel="bkp6", eps=EPS, box=box, n=n_mac, linear_solver="fft"),
            # the MAC run's kernel and grid on the spectral solver: separates the kernel's
            # effect (fft-bkp6 vs stokeslet) from the staggered discretisation (mac vs fft-bkp6)
            "fft-bkp6": dict(kernel="bkp6", eps=EPS, box=box, n=n_mac),
            # the blob through the Ewald split: spectral, and on the MAC grid at two spacings
            # with the same ξ (so the near part is shared and only the MAC error O((h/ξ)²)
            # of the far part differs)
            "fft-ewald": dict(kernel="blob", eps=EPS, box=box, n=n_split, ewald_xi=XI_SPLIT,
                              ewald_tol=1e-6),
            "mac-blob": dict(kernel="blob", eps=EPS, box=box, n=n_split, ewald_xi=XI_SPLIT,
                             ewald_tol=1e-6, linear_solver="fft"),
            "mac-blob-fine": dict(kernel="blob", eps=EPS, box=box,
                                  n=tuple(2 * m for m in n_split), ewald_xi=XI_SPLIT,
                                  ewald_tol=1e-6, linear_solver="fft")}


def relative_error(a, b) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def rms_error(a, b) -> float:
    return float(np.sqrt(((a - b) ** 2).sum(1).mean() / (b ** 2).sum(1).mean()))


def one_eval_versus(base: str, names, solvers: dict, layout, X, G, T) -> dict:
    """Max-norm and per-part RMS differences of each backend's (U, W) to ``base``'s."""
    def uw(name):
        s = make_solver(name.split("-")[0], mu=MU, **solvers[name])
        out = s.velocities(X, G, T)
        s.close()
        return out
    Ub, Wb = uw(base)
    res = {"reference": base, "rows": {}}
    for name in names:
        U, W = uw(name)
        row = {"U_max": relative_error(U, Ub), "W_max": relative_error(W, Wb)}
        for part in ("body", "flagella"):
            sl = getattr(layout, part)
            row[f"U_rms_{part}"] = rms_error(U[sl], Ub[sl])
            row[f"W_rms_{part}"] = rms_error(W[sl], Wb[sl])
        res["rows"][name] = row
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--t-end", type=float, default=6e-3)
    ap.add_argument("--dt", type=float, default=4e-5)
    ap.add_argument("--stages", type=int, default=10)
    ap.add_argument("--box", type=float, nargs=3, default=(4.0, 4.0, 8.0))
    ap.add_argument("--turns", type=float, default=2.0, help="averaging window in motor turns")
    ap.add_argument("--backends", nargs="+", default=["stokeslet", "fft", "mac"],
                    help="stokeslet, fft, mac, fft-bkp6")
    ap.add_argument("--mac-match", choices=sorted(MAC_EPS_OVER_H), default="far",
                    help="MAC grid spacing: match the blob's far field or its self-mobility")
    ap.add_argument("--one-eval-vs", metavar="BACKEND",
                    help="only the one-evaluation differences of --backends to this grid "
                         "backend (same periodic images), no runs")
    ap.add_argument("--out")
    a = ap.parse_args(argv)
    box = tuple(a.box)
    params = swimmer_params(a.dt, a.stages)
    ref = Simulation(params)
    X0 = ref.X.copy()                 # the grids are periodic: no need to centre the swimmer
    extent = (X0.max(0) - X0.min(0)).tolist()
    U0, W0, (G0, T0, _) = ref.velocities(X0, ref.D, 0.0, ref.guess)
    if a.one_eval_vs:
        res = one_eval_versus(a.one_eval_vs, a.backends, grid_solvers(box, a.mac_match),
                              ref.model.layout, X0, G0, T0)
        print(json.dumps(res, indent=1))
        if a.out:
            json.dump(res, open(a.out, "w"), indent=1)
        return 0
    result = {"markers": int(X0.shape[0]), "extent_um": extent, "box_um": box, "eps": EPS,
              "dt": a.dt, "stages": a.stages, "t_end": a.t_end, "mac_match": a.mac_match,
              "net_force": float(np.abs(G0.sum(0)).max()), "runs": {}}
    solvers = {"stokeslet": None, **grid_solvers(box, a.mac_match)}
    for name in a.backends:
        opts = solvers[name]
        solver = None if opts is None else make_solver(name.split("-")[0], mu=MU, **opts)
        est = stable_dt(Simulation(params, solver), params.integrator)
        row = {"solver": name, "options": {k: (list(v) if isinstance(v, tuple) else v)
                                           for k, v in (opts or {}).items()},
               "dt_max_estimate": est.dt_max}
        if solver is not None:
            t0 = time.perf_counter()
            U, W = solver.velocities(X0, G0, T0)
            row["solve_s"] = time.perf_counter() - t0
            row["one_eval_U_error"] = relative_error(U, U0)
            row["one_eval_W_error"] = relative_error(W, W0)
            lay = ref.model.layout
            for part in ("body", "flagella"):
                sl = getattr(lay, part)
                row[f"one_eval_U_rms_{part}"] = rms_error(U[sl], U0[sl])
                row[f"one_eval_W_rms_{part}"] = rms_error(W[sl], W0[sl])
            if name.startswith("mac"):
                kry = make_solver("mac", mu=MU, **{**opts, "linear_solver": "krylov"})
                Uk, Wk = kry.velocities(X0, G0, T0)
                row["krylov_vs_fft_mac_U"] = relative_error(Uk, U)
                row["krylov_vs_fft_mac_W"] = relative_error(Wk, W)
                kry.close()
        if a.dt > est.dt_max:
            row["skipped"] = f"dt {a.dt} above the estimated limit {est.dt_max:.3g}"
            result["runs"][name] = row
            print(json.dumps(row), flush=True)
            continue
        t0 = time.perf_counter()
        hist = run(params, a.t_end, record_every=a.dt, solver=solver)
        s = summary(hist, turns=a.turns)
        row.update({k: s[k] for k in ("speed_um_per_s", "motor_rate_hz", "body_rate_hz",
                                      "window_s", "max_net_force", "max_net_torque")})
        row["wall_s"] = time.perf_counter() - t0
        result["runs"][name] = row
        print(json.dumps(row), flush=True)
        if solver is not None:
            solver.close()
    base = result["runs"].get("stokeslet")
    if base and "speed_um_per_s" in base:
        for name, row in result["runs"].items():
            if name == "stokeslet" or "speed_um_per_s" not in row:
                continue
            row["speed_rel_diff"] = row["speed_um_per_s"] / base["speed_um_per_s"] - 1
            row["motor_rel_diff"] = [m / mb - 1 for m, mb in zip(row["motor_rate_hz"],
                                                                 base["motor_rate_hz"])]
            row["body_rel_diff"] = row["body_rate_hz"] / base["body_rate_hz"] - 1
    print(json.dumps(result, indent=1))
    if a.out:
        json.dump(result, open(a.out, "w"), indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
