"""Largest stable step of the imex integrator on the default swimmer and variants.

Usage: NUMBA_NUM_THREADS=1 python benchmarks/imex_stability.py [T_RUN]

For each configuration (blob width ε relative to ds, filament and hook moduli) and each dt,
runs the default push swimmer for T_RUN seconds (default 3e-3) with ``method = "imex"`` and
prints one JSON line: stable (finite, flagellar energy below 10x its start value and below the
halving guard's limit), fluid solves per step, halvings, wall time per simulated ms.
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _machine import machine  # noqa: E402

from ibsolver.params import (FlagellumParams, IntegratorParams, SimulationParams,  # noqa: E402
                             SwimmerParams)
from ibsolver.simulation import Simulation  # noqa: E402
from ibsolver.structures.swimmer import total_energy  # noqa: E402

CONFIGS = {
    "default (eps = 2 ds)": {},
    "eps = ds": {"eps": 0.05},
    "eps = 4 ds": {"eps": 0.2},
    "filament a = 7e-3": {"bend_filament": 7e-3, "twist_filament": 7e-3},
    "hook bend 1e-4": {"bend_hook": 1e-4},
}


def one(name: str, fl: dict, dt: float, t_run: float) -> dict:
    p = SimulationParams(swimmer=SwimmerParams(flagellum=FlagellumParams(**fl)),
                         integrator=IntegratorParams(method="imex", dt=dt))
    sim = Simulation(p)
    w0 = time.perf_counter()
    E = []
    stable, why = True, ""
    try:
        while sim.t < t_run - 1e-12:
            sim.step()
            E.append(sum(e.total for e in total_energy(sim.model, sim.X, sim.D)))
            if not np.isfinite(E[-1]) or E[-1] > 10 * max(E[0], 1e-12):
                stable, why = False, f"energy {E[-1]:.3e} from {E[0]:.3e}"
                break
    except (FloatingPointError, RuntimeError) as exc:
        stable, why = False, str(exc)[:160]
    st = sim.implicit.stats
    wall = time.perf_counter() - w0
    return {"config": name, "flagellum": fl, "dt": dt, "stable": stable, "why": why,
            "t_reached": sim.t, "steps": sim.n_steps, "fluid_solves": sim.n_evals,
            "solves_per_step": sim.n_evals / max(1, sim.n_steps), "halvings": st.halvings,
            "wall_s_per_simulated_ms": wall / (1e3 * max(sim.t, 1e-12))}


if __name__ == "__main__":
    t_run = float(sys.argv[1]) if len(sys.argv) > 1 else 3e-3
    m = machine()
    for name, fl in CONFIGS.items():
        for dt in (5e-5, 1e-4, 2e-4):
            r = one(name, fl, dt, t_run)
            r["machine"] = m
            print(json.dumps(r), flush=True)
