"""Does imex need the wall contact's stiffness in W? From the last checkpoint of a wall run (a
flagellum pressed on the wall), N steps with the term C/D e_z e_zᵀ in W ("on") or with it left
out ("off": contact.wall_stiffness replaced by zeros for this process only), at the case's step
or at DT (docs/wall.md "Steric wall contact").

    python benchmarks/wall_contact_w_term.py on|off N [DT] [--case cases/wall_pull]
        [--checkpoint runs/wall_pull_contact/checkpoint.h5]
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from ibsolver import implicit
from ibsolver.io.checkpoint import load_latest_checkpoint
from ibsolver.runner import load_case
from ibsolver.simulation import BodyGuess, Simulation


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("term", choices=("on", "off"))
    ap.add_argument("n", type=int)
    ap.add_argument("dt", type=float, nargs="?")
    ap.add_argument("--case", default="cases/wall_pull")
    ap.add_argument("--checkpoint", default="runs/wall_pull_contact/checkpoint.h5")
    a = ap.parse_args(argv)
    if a.term == "off":
        implicit.contact.wall_stiffness = lambda P, p: np.zeros(len(P))
    sim = Simulation(load_case(Path(a.case))[1]["params"])
    st = load_latest_checkpoint(a.checkpoint)[0]
    sim.X, sim.D, sim.t = st["X"], st["D"], float(st["t"])
    sim.guess = BodyGuess(st["C"], st["R"])
    low, err, w0 = [], [], time.perf_counter()
    for _ in range(a.n):
        sim.step(a.dt)
        low.append(float(sim.X[sim.model.layout.flagella, 2].min()))
        err.append(sim.implicit.last_error[0])
    s = sim.implicit.stats
    print(json.dumps({"wall_term": a.term, "dt": a.dt or sim.params.integrator.dt,
                      "t0": float(st["t"]), "steps": a.n, "lowest_min_um": min(low),
                      "halvings": s.halvings, "max_step_error_um": max(err),
                      "median_step_error_um": float(np.median(err)),
                      "finite": bool(np.isfinite(sim.X).all()),
                      "wall_s": time.perf_counter() - w0}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
