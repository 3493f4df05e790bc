"""Largest stable step of the imex integrator on the default swimmer and variants.

Usage: NUMBA_NUM_THREADS=1 python benchmarks/imex_stability.py [T_RUN] [--guard]
           [--coupling full] [--interval S] [--configs NAME,NAME] [--dts 1e-4,2e-4]

For each configuration (blob width ε relative to ds, filament and hook moduli) and each dt,
runs the default push swimmer, from its state after 2 ms (the start from rest, run with guarded
steps of 2.5e-5 s), for T_RUN more seconds (default 3e-3) with ``method = "imex"`` and
prints one JSON line: stable (finite, flagellar energy below 10x its start value and below the
halving guard's limit), fluid solves per step, halvings, wall time per simulated ms. Without
--guard the step-halving guard is switched off, so the scheme itself is tested. --coupling
full: ``body_coupling = "full"`` (W with every body–flagella block), --interval its
``coupling_interval`` [s] (default 1e-4); --configs: a subset of
CONFIGS by name; --dts: the steps to scan (default 5e-5, 1e-4, 2e-4).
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

WARMUP = 2e-3      # s of guarded imex steps at 2.5e-5 s before the scanned steps

CONFIGS = {
    "default (eps = 2 ds)": {},
    "eps = ds": {"eps": 0.05},
    "eps = 4 ds": {"eps": 0.2},
    "filament a = 7e-3": {"bend_filament": 7e-3, "twist_filament": 7e-3},
    "hook bend 1e-4": {"bend_hook": 1e-4},
}


def one(name: str, fl: dict, dt: float, t_run: float, guard: bool, coupling: str = "none",
        interval: float = 1e-4) -> dict:
    big = {} if guard else {"max_displacement": 1e6, "max_rotation": 1e6}
    big.update(body_coupling=coupling, coupling_interval=interval)
    sw = SwimmerParams(flagellum=FlagellumParams(**fl))
    pre = Simulation(SimulationParams(swimmer=sw, integrator=IntegratorParams(
        method="imex", dt=2.5e-5, body_coupling=coupling)))
    while pre.t < WARMUP - 1e-12:                 # past the start from rest (guarded steps)
        pre.step()
    sim = Simulation(SimulationParams(swimmer=sw, integrator=IntegratorParams(method="imex", dt=dt, **big)))
    sim.X, sim.D, sim.t, sim.guess = pre.X, pre.D, pre.t, pre.guess
    t_run = t_run + WARMUP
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
    return {"config": name, "flagellum": fl, "dt": dt, "guard": guard, "body_coupling": coupling,
            "coupling_interval": interval,
            "stable": stable, "why": why,
            "t_reached": sim.t, "steps": sim.n_steps, "fluid_solves": sim.n_evals,
            "solves_per_step": sim.n_evals / max(1, sim.n_steps), "halvings": st.halvings,
            "wall_s_per_simulated_ms": wall / (1e3 * max(sim.t - WARMUP, 1e-12))}


def _option(args: list, name: str, default: str) -> str:
    if name in args:
        i = args.index(name)
        value = args[i + 1]
        del args[i:i + 2]
        return value
    return default


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--guard"]
    coupling = _option(args, "--coupling", "none")
    interval = float(_option(args, "--interval", "1e-4"))
    names = _option(args, "--configs", ",".join(CONFIGS)).split(",")
    dts = [float(x) for x in _option(args, "--dts", "5e-5,1e-4,2e-4").split(",")]
    t_run = float(args[0]) if args else 3e-3
    m = machine()
    for name in names:
        for dt in dts:
            r = one(name, CONFIGS[name], dt, t_run, "--guard" in sys.argv, coupling, interval)
            r["machine"] = m
            print(json.dumps(r), flush=True)
