"""Largest stable step of the imex integrator on the default swimmer and variants.

Usage: NUMBA_NUM_THREADS=1 python benchmarks/imex_stability.py [T_RUN] [--guard]
           [--coupling full] [--interval S] [--order 3] [--configs NAME,NAME] [--dts 1e-4,2e-4]

For each configuration (blob width ε relative to ds, filament and hook moduli) and each dt,
runs the default push swimmer, from its state after 2 ms (the start from rest, run with guarded
steps of 2.5e-5 s), for T_RUN more seconds (default 3e-3) with ``method = "imex"`` and
prints one JSON line: stable (finite, flagellar energy below 10x its start value and below the
halving guard's limit), fluid solves per step, halvings, wall time per simulated ms. Without
--guard the step-halving guard is switched off, so the scheme itself is tested. --coupling
full: ``body_coupling = "full"`` (W with every body–flagella block), --interval its
``coupling_interval`` [s] (default 1e-4), --order the imex order (default 2); "body alone" is
the capsule without flagella, its markers kicked by 1e-3 um, "energy" its penalty energy;
--configs: a subset of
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
    "hook bend 3e-4": {"bend_hook": 3e-4},
    "filament a = 1e-3": {"bend_filament": 1e-3, "twist_filament": 1e-3},
    "filament a = 1.75e-3": {"bend_filament": 1.75e-3, "twist_filament": 1.75e-3},
    "hook bend 3e-3": {"bend_hook": 3e-3},
    "hook bend 7e-3": {"bend_hook": 7e-3},
    "body alone": {"n_flagella": 0},
}
BODY_KICK = 1e-3   # um: the body alone starts with its markers displaced at random by this


def _energy(sim) -> float:
    """The flagella's elastic energy, or for the body alone its penalty energy α/2 |X − Y|²
    (Y the solved rigid copy)."""
    if sim.model.layout.n_flagella:
        return sum(e.total for e in total_energy(sim.model, sim.X, sim.D))
    Y = sim.guess.C + sim.model.Z @ sim.guess.R.T
    return 0.5 * sim.model.params.body.alpha * float(((sim.X[:len(Y)] - Y) ** 2).sum())


def one(name: str, fl: dict, dt: float, t_run: float, guard: bool, coupling: str = "none",
        interval: float = 1e-4, order: int = 2) -> dict:
    big = {} if guard else {"max_displacement": 1e6, "max_rotation": 1e6, "max_strain_change": 1e6}
    big.update(body_coupling=coupling, coupling_interval=interval)
    fl = dict(fl)
    n_flagella = fl.pop("n_flagella", 2)
    sw = SwimmerParams(flagellum=FlagellumParams(**fl), n_flagella=n_flagella,
                       motors=SwimmerParams().motors[:n_flagella])
    pre = Simulation(SimulationParams(swimmer=sw, integrator=IntegratorParams(
        method="imex", dt=2.5e-5, body_coupling=coupling, order=order)))
    if n_flagella:
        while pre.t < WARMUP - 1e-12:             # past the start from rest (guarded steps)
            pre.step()
    else:                                         # the body alone: a kick to relax from
        pre.X = pre.X + BODY_KICK * np.random.default_rng(0).normal(size=pre.X.shape)
        pre.t = WARMUP
    sim = Simulation(SimulationParams(swimmer=sw, integrator=IntegratorParams(method="imex", dt=dt, order=order,
                                                                             **big)))
    sim.X, sim.D, sim.t, sim.guess = pre.X, pre.D, pre.t, pre.guess
    t_run = WARMUP + (t_run if n_flagella else max(t_run, 20 * dt))   # the body: 20 steps
    w0 = time.perf_counter()
    E = [] if n_flagella else [_energy(sim)]         # the body: from its kicked state
    stable, why = True, ""
    try:
        while sim.t < t_run - 1e-12:
            sim.step()
            E.append(_energy(sim))
            if not np.isfinite(E[-1]) or E[-1] > 10 * max(E[0], 1e-12):
                stable, why = False, f"energy {E[-1]:.3e} from {E[0]:.3e}"
                break
    except (FloatingPointError, RuntimeError) as exc:
        stable, why = False, str(exc)[:160]
    st = sim.implicit.stats
    wall = time.perf_counter() - w0
    return {"config": name, "flagellum": fl, "n_flagella": n_flagella, "dt": dt, "order": order,
            "guard": guard, "body_coupling": coupling,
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
    order = int(_option(args, "--order", "2"))
    names = _option(args, "--configs", ",".join(CONFIGS)).split(",")
    dts = [float(x) for x in _option(args, "--dts", "5e-5,1e-4,2e-4").split(",")]
    t_run = float(args[0]) if args else 3e-3
    m = machine()
    for name in names:
        for dt in dts:
            r = one(name, CONFIGS[name], dt, t_run, "--guard" in sys.argv, coupling, interval, order)
            r["machine"] = m
            print(json.dumps(r), flush=True)
