"""Case type ``swimmer``: the bacterium of the paper (capsule body, flagella, motors).

Tables: ``[swimmer]`` (with sub-tables body, flagellum, attachment, repulsion; motors),
``[fluid]``, ``[integrator]`` — exactly the fields of :class:`ibsolver.params.SimulationParams`
— and ``[run]`` (duration and sampling). Units g, µm, s.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from ibsolver.casefile import CaseError, Field, check_table, positive
from ibsolver.params import SimulationParams

RUN_FIELDS = {
    "t_end": Field(0.01, (float,), positive, "simulated time [s]"),
    "record_every": Field(1.0e-5, (float,), positive, "sampling interval of the kinematics [s]"),
    "summary_turns": Field(5.0, (float,), positive, "motor turns averaged by the summary"),
    "progress_every": Field(0.05, (float,), positive, "fraction of the run between progress lines"),
}
TABLES = ("case", "swimmer", "fluid", "integrator", "run")


def load(data: dict[str, Any]) -> dict[str, Any]:
    """Validate a swimmer case; returns {"params": SimulationParams, "run": {...}}."""
    extra = sorted(set(data) - set(TABLES))
    if extra:
        raise CaseError(f"unknown table(s) for a swimmer case: {', '.join(extra)}; "
                        f"valid: {', '.join(TABLES)}")
    run = check_table("run", data.get("run"), RUN_FIELDS)
    try:
        params = SimulationParams.from_dict({k: data[k] for k in ("swimmer", "fluid", "integrator")
                                             if k in data})
    except (ValueError, TypeError) as exc:
        raise CaseError(str(exc)) from None
    if run["record_every"] > run["t_end"]:
        raise CaseError(f"[run] record_every = {run['record_every']}: longer than t_end = {run['t_end']}")
    return {"params": params, "run": run}


def run(cfg: dict[str, Any], out: Path, log) -> dict[str, Any]:
    """Run to t_end, write ``summary.json`` (and ``history.npz``) into ``out``."""
    import numpy as np

    from ibsolver.simulation import run as run_simulation, summary

    params, r = cfg["params"], cfg["run"]
    t_end = r["t_end"]
    n_steps = int(math.ceil(t_end / params.integrator.dt - 1e-9))
    log(f"swimmer: {params.swimmer.n_flagella} flagella, solver {params.fluid.solver}, "
        f"{params.integrator.method} dt = {params.integrator.dt:.2e} s, {n_steps} steps to {t_end} s")
    every = max(1, int(n_steps * r["progress_every"]))

    def progress(sim) -> None:
        if sim.n_steps % every == 0 or sim.n_steps == n_steps:
            log(f"  step {sim.n_steps}/{n_steps}  t = {sim.t:.4e} s  "
                f"C = ({sim.C[0]:+.3f}, {sim.C[1]:+.3f}, {sim.C[2]:+.3f}) µm")

    hist = run_simulation(params, t_end, record_every=r["record_every"], callback=progress)
    s = summary(hist, turns=r["summary_turns"])
    np.savez_compressed(out / "history.npz", **hist.arrays())
    (out / "summary.json").write_text(json.dumps(s, indent=2) + "\n")
    log(f"speed {s['speed_um_per_s']:+.3f} µm/s, motor rates "
        f"{', '.join(f'{x:+.1f}' for x in s['motor_rate_hz'])} Hz, body {s['body_rate_hz']:+.1f} Hz")
    return s
