"""A contact event of the default pull swimmer, rerun at several steps, with and without the
strain guard.

Usage:
  NUMBA_NUM_THREADS=1 python benchmarks/contact_event.py [DT ...] [--no-guard] [--t-run 1e-3]

The state (docs/data/pull_contact_state_0.15625s.npz) is the checkpoint of a default pull run
(τ = +0.0025 on both motors, ROS34PW2 at 3.125e-5 s, `body_coupling = "full"`) at 0.15625 s,
where the two flagella's proximal segments are pressed to 0.023 µm (a fifth of the repulsion
range). From it, for each DT (default 3.125e-5 1.5625e-5 7.8125e-6), the same integrator runs
for t_run and one JSON line reports the largest stretch strain |ℓ/ds − 1| of any flagellar
segment over the run, the closest approach of the two flagella at the start and the end, the
halvings and whether the run finished. --no-guard sets max_strain_change out of reach (the
integrator as it was before the strain guard).
"""
from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.dirname(__file__))
from _machine import machine, equal_torque_params  # noqa: E402

from ibsolver.params import IntegratorParams  # noqa: E402
from ibsolver.simulation import BodyGuess, Simulation  # noqa: E402

STATE = os.path.join(os.path.dirname(__file__), "..", "docs", "data",
                     "pull_contact_state_0.15625s.npz")


def closest_approach(sim: Simulation) -> float:
    lay = sim.model.layout
    return float(cKDTree(sim.X[lay.flagellum(0)]).query(sim.X[lay.flagellum(1)])[0].min())


def max_stretch(sim: Simulation) -> float:
    lay, ds = sim.model.layout, sim.model.rod.ds
    return max(float(np.abs(np.linalg.norm(np.diff(sim.X[lay.flagellum(n)], axis=0), axis=1)
                            / ds - 1).max()) for n in range(lay.n_flagella))


def one(dt: float, t_run: float, guard: bool) -> dict:
    st = np.load(STATE)
    kw = {} if guard else {"max_strain_change": 1e6}
    ip = IntegratorParams(method="imex", dt=dt, order=3, body_coupling="full", **kw)
    p = equal_torque_params(0.0025, ip)
    sim = Simulation(p)
    sim.X, sim.D, sim.t = st["X"].copy(), st["D"].copy(), float(st["t"])
    sim.guess = BodyGuess(st["C"].copy(), st["R"].copy())
    t0, d0, worst, error = sim.t, closest_approach(sim), max_stretch(sim), None
    try:
        while sim.t < t0 + t_run - 1e-12:
            sim.step()
            worst = max(worst, max_stretch(sim))
    except (FloatingPointError, RuntimeError) as exc:
        error = str(exc)[:200]
    return {"dt": dt, "guard": guard, "t0": t0, "t_reached": sim.t, "finished": error is None,
            "error": error, "max_stretch_strain": worst, "closest_approach_start_um": d0,
            "closest_approach_end_um": closest_approach(sim),
            "halvings": sim.implicit.stats.halvings, "steps": sim.implicit.stats.steps}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dts", nargs="*", type=float, default=[3.125e-5, 1.5625e-5, 7.8125e-6])
    ap.add_argument("--no-guard", action="store_true")
    ap.add_argument("--t-run", type=float, default=1e-3)
    a = ap.parse_args()
    m = machine()
    for dt in a.dts:
        r = one(dt, a.t_run, not a.no_guard)
        r["machine"] = m
        print(json.dumps(r), flush=True)


if __name__ == "__main__":
    main()
