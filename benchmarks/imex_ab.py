"""Wall time of the imex step of two versions of ibsolver/implicit.py, interleaved in one process.

Usage:
  NUMBA_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/imex_ab.py REV
      [--tau -0.0025] [--dt 3.125e-5] [--order 3] [--t0 0.002] [--blocks 6] [--steps 8]

REV is a git revision whose ibsolver/implicit.py is loaded beside the working tree's (the rest
of the package is the working tree's). The default push swimmer (body_coupling = "full") is run
from rest to t0 with the working tree's integrator; from that state both versions advance on
their own copies in alternating blocks of ``steps`` steps, so a load that drifts on this shared
machine falls on both alike. One JSON line: the median wall time per step of each, their ratio,
the work counts per step (fluid solves, factorizations: equal unless the versions differ in
work) and the largest difference of the two trajectories' marker positions at the end [µm].
"""
from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _machine import machine, equal_torque_params  # noqa: E402

from ibsolver.params import IntegratorParams  # noqa: E402
from ibsolver.simulation import Simulation, advance  # noqa: E402


def load_revision(rev: str):
    """ibsolver/implicit.py at ``rev`` as a module of its own."""
    root = subprocess.run(["git", "rev-parse", "--show-toplevel"], capture_output=True, text=True,
                          check=True, cwd=os.path.dirname(os.path.abspath(__file__))).stdout.strip()
    src = subprocess.run(["git", "show", f"{rev}:ibsolver/implicit.py"], capture_output=True,
                         text=True, check=True, cwd=root).stdout
    with tempfile.NamedTemporaryFile("w", suffix=".py", delete=False) as f:
        f.write(src)
    spec = importlib.util.spec_from_file_location("implicit_" + rev.replace("~", "_"), f.name)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod
    spec.loader.exec_module(mod)
    os.unlink(f.name)
    return mod


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev")
    ap.add_argument("--tau", type=float, default=-0.0025)
    ap.add_argument("--dt", type=float, default=3.125e-5)
    ap.add_argument("--order", type=int, default=3)
    ap.add_argument("--t0", type=float, default=0.002)
    ap.add_argument("--blocks", type=int, default=6)
    ap.add_argument("--steps", type=int, default=8)
    a = ap.parse_args()
    ip = IntegratorParams(method="imex", dt=a.dt, order=a.order, body_coupling="full")
    p = equal_torque_params(a.tau, ip)
    new = Simulation(p)
    advance(new, int(round(a.t0 / a.dt)), [])
    old = Simulation(p)
    old.X, old.D, old.t, old.guess = new.X.copy(), new.D.copy(), new.t, new.guess
    old.n_steps = new.n_steps
    mod = load_revision(a.rev)
    old.implicit = mod.RosenbrockW(old.model, p.fluid.mu, order=ip.order,
                                   max_displacement=ip.max_displacement,
                                   max_rotation=ip.max_rotation, jacobian=ip.jacobian,
                                   near_xi=ip.near_xi, body_coupling=ip.body_coupling,
                                   coupling_interval=ip.coupling_interval)
    old._step = old.implicit.step
    new.implicit.stats = type(new.implicit.stats)()
    for sim in (old, new):                     # compile and warm both before timing
        advance(sim, sim.n_steps + 1, [])
    times: dict[str, list[float]] = {"rev": [], "tree": []}
    for _ in range(a.blocks):
        for key, sim in (("rev", old), ("tree", new)):
            t0 = time.perf_counter()
            advance(sim, sim.n_steps + a.steps, [])   # advance() counts steps in total
            times[key].append((time.perf_counter() - t0) / a.steps)
    med = {k: float(np.median(v)) for k, v in times.items()}
    per_step = {k: {"solves": s.implicit.stats.solves / s.implicit.stats.steps,
                    "factorizations": s.implicit.stats.factorizations / s.implicit.stats.steps}
                for k, s in (("rev", old), ("tree", new))}
    print(json.dumps({"rev": a.rev, "tau": a.tau, "dt": a.dt, "order": a.order, "t0": a.t0,
                      "blocks": a.blocks, "steps_per_block": a.steps,
                      "median_wall_per_step_s": med, "ratio_rev_over_tree": med["rev"] / med["tree"],
                      "all_wall_per_step_s": times, "work_per_step": per_step,
                      "max_position_difference_um": float(np.abs(old.X - new.X).max()),
                      "load_average": os.getloadavg(), "machine": machine()}))


if __name__ == "__main__":
    main()
