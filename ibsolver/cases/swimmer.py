"""Case type ``swimmer``: the bacterium of the paper (capsule body, flagella, motors).

Tables: ``[swimmer]`` (with sub-tables body, flagellum, attachment, repulsion; motors),
``[fluid]``, ``[integrator]`` — exactly the fields of :class:`ibsolver.params.SimulationParams`
— ``[run]`` (duration) and ``[output]`` (cadences, flow field, tracers:
:class:`ibsolver.params.OutputParams`, written by :mod:`ibsolver.driver`). Units g, µm, s.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

from ibsolver.casefile import CaseError
from ibsolver.driver import drive
from ibsolver.io.space import atomic_write_text
from ibsolver.params import OutputParams, ParamError, RunParams, SimulationParams

SUPPORTS_RESUME = True

TABLES = ("case", "swimmer", "fluid", "integrator", "run", "output")


def load(data: dict[str, Any]) -> dict[str, Any]:
    """Validate a swimmer case; returns {"params": SimulationParams, "run": {...}}."""
    extra = sorted(set(data) - set(TABLES))
    if extra:
        raise CaseError(f"unknown table(s) for a swimmer case: {', '.join(extra)}; "
                        f"valid: {', '.join(TABLES)}")
    _check_motors(data.get("swimmer", {}))
    try:
        params = SimulationParams.from_dict({k: data[k] for k in ("swimmer", "fluid", "integrator")
                                             if k in data})
        run = dataclasses.asdict(RunParams.from_dict(data.get("run")))
        output = OutputParams.from_dict(data.get("output"))
    except ParamError as exc:
        raise CaseError(exc.in_table()) from None
    except (ValueError, TypeError) as exc:
        raise CaseError(str(exc)) from None
    _check_fluid(params.fluid)
    if params.integrator.dt > run["t_end"]:
        raise CaseError(f"[integrator] dt = {params.integrator.dt}: longer than [run] t_end = {run['t_end']}")
    return {"params": params, "run": run, "output": output}


def _check_motors(swimmer: Any) -> None:
    if not isinstance(swimmer, dict) or "motors" not in swimmer:
        return
    m = swimmer["motors"]
    ok = lambda v: (isinstance(v, (int, float, dict)) and not isinstance(v, bool))  # noqa: E731
    if not (ok(m) or (isinstance(m, list) and all(ok(v) for v in m))):
        raise CaseError(f"[swimmer] motors = {m!r}: expected a torque [g µm² s⁻²], a schedule "
                        "table, or a list of those (one per flagellum)")


def _check_fluid(fluid: Any) -> None:
    """The selected backend imports here (its name, tables and keys are checked by
    FluidParams; the values when the solver is built)."""
    from ibsolver.fluids.base import _load
    try:
        _load(fluid.solver)
    except ImportError as exc:
        raise CaseError(f"[fluid] solver = {fluid.solver!r}: not available here ({exc})") from None


def preflight(cfg: dict[str, Any]) -> dict[str, Any]:
    """Checks that need the built swimmer, before any output exists: the time step against
    the integrator's stability limit estimated for this swimmer (ibsolver.stability)."""
    if not cfg["run"]["check_stability"]:
        return {}
    ip = cfg["params"].integrator
    if ip.method == "imex":
        # no explicit limit from the stiff terms; a step that moves too far is halved by the
        # guard (ibsolver/implicit.py). Warn above the largest step measured stable.
        from ibsolver.implicit import MEASURED_STABLE_DT, MEASURED_STABLE_DT_STIFF_HOOK
        from ibsolver.params import FlagellumParams
        limit, on = MEASURED_STABLE_DT[ip.order], "the default swimmer"
        bend_hook = cfg["params"].swimmer.flagellum.bend_hook
        if bend_hook > FlagellumParams().bend_hook and MEASURED_STABLE_DT_STIFF_HOOK < limit:
            limit, on = MEASURED_STABLE_DT_STIFF_HOOK, (
                f"a hook stiffer than the default ({bend_hook:.3g} g µm³ s⁻²)")
        if ip.dt > limit:
            return {"warning": f"[integrator] dt = {ip.dt:.3g} s is above the largest imex step "
                               f"(order {ip.order}) measured stable on {on}, {limit:.3g} s "
                               "(docs/stability.md); the step-halving guard may act often"}
        return {}
    from ibsolver.simulation import Simulation
    from ibsolver.stability import stable_dt

    params = cfg["params"]
    try:
        sim = Simulation(params)
    except ParamError as exc:
        raise CaseError(exc.in_table()) from None
    except (ValueError, TypeError) as exc:
        raise CaseError(str(exc)) from None
    est = stable_dt(sim)
    sim.solver.close()
    ip = params.integrator
    name = "forward Euler" if ip.method == "euler" else f"RKC1 (s = {ip.stages}, damping {ip.damping})"
    if ip.dt > est.dt_max:
        raise CaseError(
            f"[integrator] dt = {ip.dt:.3g} s exceeds the estimated stability limit of {name} for "
            f"this swimmer, {est.dt_max:.3g} s (|λ|max = {est.spectral_radius:.3g} 1/s; "
            "docs/stability.md); lower dt, use method = 'rkc' or more stages, or set "
            "[run] check_stability = false to run anyway")
    return {"dt_max_estimate_s": est.dt_max, "spectral_radius_per_s": est.spectral_radius}


def run(cfg: dict[str, Any], out: Path, log, *, resume: bool = False,
        provenance: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run (or resume) to t_end; ``run.h5``, XDMF sidecars, ``checkpoint.h5``, ``summary.json``."""
    params, r = cfg["params"], cfg["run"]
    t_end = r["t_end"]
    n_steps = int(math.ceil(t_end / params.integrator.dt - 1e-9))
    log(f"swimmer: {params.swimmer.n_flagella} flagella, solver {params.fluid.solver}, "
        f"{params.integrator.method} dt = {params.integrator.dt:.2e} s, {n_steps} steps to {t_end} s")
    if "warning" in cfg.get("preflight", {}):
        log("warning: " + cfg["preflight"]["warning"])
    if "dt_max_estimate_s" in cfg.get("preflight", {}):
        log(f"estimated stability limit of the integrator: dt_max = "
            f"{cfg['preflight']['dt_max_estimate_s']:.3g} s")
    s = drive(params, out, t_end, cfg["output"], resume=resume, log=log, provenance=provenance,
              summary_turns=r["summary_turns"])
    # whole or absent (a sweep takes an existing summary.json for a finished case)
    atomic_write_text(out / "summary.json", json.dumps(s, indent=2) + "\n")
    if not s.get("steady_state", True):   # too short for a speed to mean much: say so
        log(s.get("note", "no summary"))
        return s
    log(f"speed {s['speed_um_per_s']:+.3f} µm/s, motor rates "
        f"{', '.join(f'{x:+.1f}' for x in s['motor_rate_hz'])} Hz, body {s['body_rate_hz']:+.1f} Hz")
    return s
