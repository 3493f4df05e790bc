"""Wall time per simulated millisecond of the default two-flagella swimmer, per integrator.

Usage: NUMBA_NUM_THREADS=1 python benchmarks/bench_step.py [N_STEPS_EULER] [RKC_DT] [RKC_STAGES]

Prints one JSON object: machine, commit, marker count, and for each integrator the per-phase
wall times per step (forces = rods + repulsion + body balance + attachment/motors; fluid = the
solver's velocities; update = moving markers, rotating frames, RKC stage combinations), the
bare kernel time (solver.velocities alone on the same markers), the ratio step/kernel, and the
projected wall time per simulated ms and for 0.1 s. Forward Euler uses dt = 1e-7 s (below the
measured limit, docs/stability.md); RKC1 the given dt and stages (default 2e-5 s, 20 stages).
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time

from ibsolver.params import IntegratorParams, SimulationParams
from ibsolver.simulation import Simulation


def bench(ip: IntegratorParams, n_steps: int) -> dict:
    sim = Simulation(SimulationParams(integrator=ip))
    for _ in range(3):  # compile / warm up
        sim.step()
    for k in sim.timers:
        sim.timers[k] = 0.0
    ev0 = sim.n_evals
    t0 = time.perf_counter()
    for _ in range(n_steps):
        sim.step()
    wall = time.perf_counter() - t0
    n_ev = sim.n_evals - ev0
    # bare kernel on the same markers and loads
    G, T, _ = sim.velocities(sim.X, sim.D, sim.t, sim.guess)[2]
    k0 = time.perf_counter()
    n_k = 50
    for _ in range(n_k):
        sim.solver.velocities(sim.X, G, T)
    kernel = (time.perf_counter() - k0) / n_k
    per_step = wall / n_steps
    return {
        "method": ip.method, "dt": ip.dt, "stages": ip.stages if ip.method == "rkc" else 1,
        "steps": n_steps, "evals_per_step": n_ev / n_steps,
        "wall_per_step_s": per_step,
        "phase_per_step_s": {k: v / n_steps for k, v in sim.timers.items()},
        "kernel_s": kernel,
        "step_over_kernel_per_eval": per_step / (kernel * n_ev / n_steps),
        "wall_per_sim_ms_s": per_step * 1e-3 / ip.dt,
        "wall_for_0.1s_s": per_step * 0.1 / ip.dt,
        "n_markers": sim.X.shape[0],
    }


if __name__ == "__main__":
    n_e = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    rkc_dt = float(sys.argv[2]) if len(sys.argv) > 2 else 2e-5
    rkc_s = int(sys.argv[3]) if len(sys.argv) > 3 else 20
    out = {
        "machine": platform.node(), "cpu_count": os.cpu_count(),
        "numba_threads": os.environ.get("NUMBA_NUM_THREADS"),
        "load_average": os.getloadavg(),
        "commit": subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                 text=True).stdout.strip(),
        "backend": "stokeslet",
        "integrators": [bench(IntegratorParams(method="euler", dt=1e-7), n_e),
                        bench(IntegratorParams(method="rkc", dt=rkc_dt, stages=rkc_s), max(5, n_e // rkc_s))],
    }
    print(json.dumps(out, indent=1))
