"""Forward-Euler (and RKC1) stability limits, measured: prints one JSON object per line.

Usage: NUMBA_NUM_THREADS=1 python benchmarks/stability_limits.py [rod|rkc|body|swimmer|all]

A configuration is "stable at dt" when n steps from the stated start stay finite and the
elastic (or penalty) energy never exceeds 2x its initial value; the limit reported is the bracket
(largest stable, smallest unstable) on a grid of dt values spaced by a factor 1.5.
  rod:     a free rod of 60 points, ds = 0.05 um, relaxing from a straight line towards the
           intrinsic helix of the default filament (kappa = (0, 1.526, -1.943) um^-1), 3000 steps;
  body:    the default capsule alone (h_B = 0.1 um), X^B displaced from Y^B by 1e-3 um at
           random, 1500 steps;
  swimmer: the default two-flagella swimmer, push torque, 1500 steps.
"""
from __future__ import annotations

import json
import sys

import numpy as np

from ibsolver import integrators
from ibsolver.fluids import make_solver
from ibsolver.geometry import capsule_markers, helix_strains
from ibsolver.structures import body, rod

MU = 1.0e-6
GRID = [1e-8 * 1.5 ** k for k in range(0, 22)]


def bracket(stable_at):
    lo, hi = None, None
    for dt in GRID:
        if stable_at(dt):
            lo = dt
        else:
            hi = dt
            break
    return lo, hi


def rod_case(eps_ds=2.0, b=0.8, a=3.5e-3, method="euler", stages=1, n=3000, damping=0.05):
    M, ds = 60, 0.05
    p = rod.RodParams.uniform(M, ds, (a, a, a), (b, b, b), helix_strains(0.25, 2.0, -1))
    solver = make_solver("stokeslet", mu=MU, eps=eps_ds * ds)

    def rhs(X, D, t):
        g, m = rod.forces_and_torques(X, D[0], p)
        U, W = solver.velocities(X, g, m)
        return U, W, None

    def stable_at(dt):
        X = np.zeros((M, 3))
        X[:, 2] = ds * np.arange(M)
        D = np.tile(np.eye(3), (1, M, 1, 1))
        E0 = rod.elastic_energy(X, D[0], p).total
        try:
            with np.errstate(all="ignore"):
                for k in range(n):
                    if method == "euler":
                        X, D, _ = integrators.euler_step(rhs, X, D, 0.0, dt, frame_rows=slice(0, M))
                    else:
                        X, D, _ = integrators.rkc_step(rhs, X, D, 0.0, dt, frame_rows=slice(0, M),
                                                       stages=stages, damping=damping)
                    if k % 50 == 0 or k == n - 1:
                        if not np.all(np.isfinite(X)) or rod.elastic_energy(X, D[0], p).total > 2 * E0:
                            return False
        except (ValueError, FloatingPointError):  # non-finite forces refused by the solver
            return False
        return True

    lo, hi = bracket(stable_at)
    return {"case": "rod", "M": M, "ds": ds, "eps": eps_ds * ds, "a": a, "b": b, "method": method,
            "stages": stages, "damping": damping, "stable_dt": lo, "unstable_dt": hi, "steps": n}


def body_case(alpha=0.1, eps=0.1, n=1500):
    Z = capsule_markers(2.5, 0.45, 0.1)
    solver = make_solver("stokeslet", mu=MU, eps=eps)
    rng = np.random.default_rng(0)

    def stable_at(dt):
        XB = Z + 1e-3 * rng.normal(size=Z.shape)
        C, R = np.zeros(3), np.eye(3)
        e0 = None
        for k in range(n):
            C, R, _ = body.solve_rigid(XB, Z, alpha, C, R)
            F = body.spring_forces(XB, C, R, Z, alpha)
            e = float((F * F).sum())
            e0 = e if e0 is None else e0
            if not np.isfinite(e) or e > 2 * e0:
                return False
            U, _ = solver.velocities(XB, -F, None)
            XB = XB + dt * U
        return True

    lo, hi = bracket(stable_at)
    return {"case": "body", "n_B": Z.shape[0], "alpha": alpha, "eps": eps, "stable_dt": lo,
            "unstable_dt": hi, "steps": n}


def swimmer_case(n=1500, **flag):
    from ibsolver.params import FlagellumParams, IntegratorParams, SimulationParams, SwimmerParams
    from ibsolver.simulation import Simulation
    from ibsolver.structures.swimmer import total_energy

    def stable_at(dt):
        sp = SwimmerParams(flagellum=FlagellumParams(**flag))
        sim = Simulation(SimulationParams(swimmer=sp, integrator=IntegratorParams(method="euler", dt=dt)))
        E0 = sum(e.total for e in total_energy(sim.model, sim.X, sim.D))
        try:
            for k in range(n):
                sim.step()
                if k % 50 == 0 and sum(e.total for e in total_energy(sim.model, sim.X, sim.D)) > 2 * E0:
                    return False
        except (FloatingPointError, RuntimeError):
            return False
        return True

    lo, hi = bracket(stable_at)
    return {"case": "swimmer", **flag, "stable_dt": lo, "unstable_dt": hi, "steps": n}


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "all"
    if what in ("rod", "all"):
        for e in (1.0, 2.0, 3.0, 4.0):
            print(json.dumps(rod_case(eps_ds=e)), flush=True)
        for b in (0.2, 3.2):
            print(json.dumps(rod_case(eps_ds=2.0, b=b)), flush=True)
        print(json.dumps(rod_case(eps_ds=2.0, a=3.5e-2)), flush=True)
    if what in ("rod", "rkc", "all"):
        for s in (5, 10, 20):
            print(json.dumps(rod_case(eps_ds=2.0, method="rkc", stages=s, n=600)), flush=True)
    if what in ("body", "all"):
        for alpha in (0.1, 1.0, 10.0):
            print(json.dumps(body_case(alpha=alpha)), flush=True)
    if what in ("swimmer", "all"):
        print(json.dumps(swimmer_case()), flush=True)
