"""Accuracy and cost of an integrator on the default swimmer against a small-step reference.

Usage:
  NUMBA_NUM_THREADS=1 python benchmarks/integrator_accuracy.py TAU T_END SPEC [SPEC ...]
      [--windows 0.010:0.015,0.015:0.020,0.050:0.060] [--save DIR]

SPEC = "method:dt[:key=value...]" for ``[integrator]`` (e.g. "rkc:5e-6:stages=10",
"imex:5e-5", "euler:1e-7"); TAU the torque of both motors [g um^2 s^-2] (< 0 push, > 0 pull).
Every run starts from the same initial state. For each SPEC one JSON line: the integrator, the
number of velocity evaluations (fluid solves) and steps, the wall time, and per window
[t0, t1] the body speed along its axis, both motor rates (relative to the body) and the body rate,
from samples every 1e-5 s. With --save the samples go to DIR/<tau>_<spec>.npz, so a later run
can be compared sample by sample (python benchmarks/integrator_accuracy.py compare A.npz B.npz).
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _machine import machine, equal_torque_params  # noqa: E402

from ibsolver.params import IntegratorParams  # noqa: E402
from ibsolver.kinematics import base_angles, window_means  # noqa: E402
from ibsolver.simulation import History, Recorder, Simulation, advance  # noqa: E402


def parse_spec(spec: str) -> IntegratorParams:
    parts = spec.split(":")
    kw: dict = {"method": parts[0], "dt": float(parts[1])}
    for p in parts[2:]:
        k, v = p.split("=")
        kw[k] = int(v) if v.lstrip("-").isdigit() else (v if v.isalpha() else float(v))
    return IntegratorParams(**kw)


def window(t, C, R, ang, t0: float, t1: float) -> dict:
    """Speed along the mean body axis, motor rates (signed like tau) and body rate over the
    samples in [t0, t1] (ibsolver.kinematics.window_means, the summary's definitions)."""
    i0, i1 = int(np.searchsorted(t, t0 - 1e-12)), int(np.searchsorted(t, t1 + 1e-12)) - 1
    w = window_means(t, C, R, ang, i0, i1)
    return {k: w[k] for k in ("t0", "t1", "speed_um_per_s", "motor_rate_hz", "body_rate_hz")}


def one(spec: str, tau: float, t_end: float, windows, save: str | None) -> dict:
    """One run; a run that fails keeps its samples up to the failure and says where."""
    ip = parse_spec(spec)
    p = equal_torque_params(tau, ip)
    w0 = time.perf_counter()
    sim = Simulation(p)
    h = History(E_ref=sim.model.E_ref.copy(), params=p)
    failed = None
    try:
        advance(sim, int(np.ceil(t_end / ip.dt - 1e-9)), [Recorder(h, 1e-5)])
    except (FloatingPointError, RuntimeError) as exc:
        failed = f"at t = {sim.t:.6e} s: {exc}"
    h.n_steps, h.n_evals, h.timers = sim.n_steps, sim.n_evals, dict(sim.timers)
    wall = time.perf_counter() - w0
    a = h.arrays()
    ang = base_angles(a["R"], a["base_frames"], h.E_ref)
    t_end = float(a["t"][-1]) if failed else t_end
    if save:
        os.makedirs(save, exist_ok=True)
        np.savez_compressed(os.path.join(save, f"{tau:+.4f}_{spec.replace(':', '_')}.npz"),
                            t=a["t"], C=a["C"], R=a["R"], ang=ang)
    return {"spec": spec, "tau": tau, "t_end": t_end, "n_steps": h.n_steps, "n_evals": h.n_evals,
            "evals_per_simulated_s": h.n_evals / t_end, "wall_s": wall,
            "wall_s_per_simulated_ms": wall / (1e3 * t_end),
            "max_net_force": float(a["net_force"].max()), "max_net_torque": float(a["net_torque"].max()),
            "windows": [window(a["t"], a["C"], a["R"], ang, t0, t1) for t0, t1 in windows
                        if t1 <= t_end + 1e-12],
            "timers": h.timers, "failed": failed}


def compare(ref: str, other: str, windows) -> dict:
    """Relative differences of the window kinematics of two saved runs."""
    A, B = np.load(ref), np.load(other)
    out = []
    for t0, t1 in windows:
        if t1 > min(A["t"][-1], B["t"][-1]) + 1e-12:
            continue
        wa = window(A["t"], A["C"], A["R"], A["ang"], t0, t1)
        wb = window(B["t"], B["C"], B["R"], B["ang"], t0, t1)
        rel = lambda x, y: float((y - x) / abs(x))  # noqa: E731
        out.append({"t0": t0, "t1": t1,
                    "speed": rel(wa["speed_um_per_s"], wb["speed_um_per_s"]),
                    "motor": [rel(x, y) for x, y in zip(wa["motor_rate_hz"], wb["motor_rate_hz"])],
                    "body": rel(wa["body_rate_hz"], wb["body_rate_hz"])})
    return {"ref": ref, "other": other, "relative_difference": out}


def _windows(arg: str):
    return [tuple(float(x) for x in w.split(":")) for w in arg.split(",")]


if __name__ == "__main__":
    args = sys.argv[1:]
    wins = _windows("0.010:0.015,0.015:0.020,0.050:0.060")
    save = None
    if "--windows" in args:
        i = args.index("--windows")
        wins = _windows(args[i + 1])
        del args[i:i + 2]
    if "--save" in args:
        i = args.index("--save")
        save = args[i + 1]
        del args[i:i + 2]
    if args[0] == "compare":
        for other in args[2:]:
            print(json.dumps(compare(args[1], other, wins)), flush=True)
        sys.exit(0)
    tau, t_end = float(args[0]), float(args[1])
    for spec in args[2:]:
        r = one(spec, tau, t_end, wins, save)
        r["machine"] = machine()
        print(json.dumps(r), flush=True)
