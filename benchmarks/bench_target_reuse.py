"""What flow-field and tracer output cost on the grid backends, with the step's kept solve
reused for them (the code) and without (each output solving again, as before).

A small swimmer (the tests' tiny one: 2 flagella, 94 markers) runs ``--steps`` forward-Euler
steps with tracers (6 seeds) advected every step and a flow field (12 points) every step, on
fft (blob, Ewald split) and mac (peskin4, Krylov); each configuration is driven twice in this
process, the reuse switched off the second time by making the kept solve match nothing.
Prints one JSON object: wall time of the loop, the solver's solve count and the run's
evaluations, and the largest tracer difference between the two. Usage:

    .venv/bin/python benchmarks/bench_target_reuse.py [--steps 20]
"""
from __future__ import annotations

import argparse
import copy
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import machine  # noqa: E402

from ibsolver import io  # noqa: E402
from ibsolver.driver import drive  # noqa: E402
from ibsolver.fluids import base, make_solver  # noqa: E402
from ibsolver.runner import load_case_data  # noqa: E402
from ibsolver.structures.swimmer import build_model  # noqa: E402

#: the tests' tiny swimmer, with tracers and a field every step
SWIMMER = {"n_flagella": 2, "motors": [-0.0025, -0.002],
           "body": {"length": 1.6, "radius": 0.4, "spacing": 0.25, "eps": 0.2},
           "flagellum": {"hook_length": 0.2, "filament_length": 1.4, "ds": 0.1, "eps": 0.2}}
OUTPUT = {"trajectory_every": 1.0e-5, "checkpoint_every": 100_000,
          "tracers": {"counts": [2, 3]}, "field": {"every": 1.0e-6, "shape": [3, 1, 4]}}
DT = 1.0e-6

CONFIGS = {
    "fft blob (Ewald split), n = 32": {"solver": "fft", "fft": {"box": 12.0, "n": 32,
                                                                "ewald_xi": 1.3,
                                                                "ewald_tol": 1.0e-6}},
    "mac peskin4 (Krylov), n = 24": {"solver": "mac", "kernel": "peskin4",
                                     "mac": {"box": 12.0, "n": 24}},
}


def drive_once(fluid: dict, out: Path, t_end: float) -> dict:
    """One run of ``t_end`` [s] on the backend of ``fluid`` (a [fluid] table) into ``out``."""
    _, cfg = load_case_data({"case": {"type": "swimmer"}, "swimmer": copy.deepcopy(SWIMMER),
                             "fluid": copy.deepcopy(fluid),
                             "integrator": {"method": "euler", "dt": DT},
                             "run": {"t_end": t_end}, "output": copy.deepcopy(OUTPUT)})
    params = cfg["params"]
    fp = params.fluid
    solver = make_solver(fp.solver, mu=fp.mu, eps=build_model(params.swimmer).eps,
                         **fp.solver_settings())
    out.mkdir()
    t0 = time.perf_counter()
    s = drive(params, out, t_end, cfg["output"], log=lambda m: None, progress=False,
              solver=solver)
    wall = time.perf_counter() - t0
    solver.close()
    with io.RunReader(out / "run.h5") as r:
        P = r.series("tracers")
    return {"loop_wall_s": round(wall, 3), "solves": solver.n_solves, "n_evals": s["n_evals"],
            "tracers": P}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=20)
    args = ap.parse_args()
    t_end = args.steps * DT
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, (label, fluid) in enumerate(CONFIGS.items()):
            d = Path(tmp) / str(i)
            d.mkdir()
            drive_once(fluid, d / "warm-up", 2 * DT)             # compile and cache first
            kept = drive_once(fluid, d / "kept", t_end)
            match = base._Kept.solved_for
            base._Kept.solved_for = lambda self, X, G, M: False
            try:
                again = drive_once(fluid, d / "solved again", t_end)
            finally:
                base._Kept.solved_for = match
            diff = float(np.abs(kept.pop("tracers") - again.pop("tracers")).max())
            rows[label] = {"kept solve": kept, "solved again": again,
                           "max tracer difference um": diff,
                           "speed-up": round(again["loop_wall_s"] / kept["loop_wall_s"], 2)}
    print(json.dumps({"steps": args.steps, "machine": machine(), "results": rows}, indent=2))


if __name__ == "__main__":
    main()
