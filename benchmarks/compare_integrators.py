"""Large-step integrator (RKC1) against forward Euler on the default swimmer: same answer?

Usage: NUMBA_NUM_THREADS=1 python benchmarks/compare_integrators.py T_END WINDOW [configs...]
  config = "euler:DT" or "rkc:DT:STAGES"; prints one JSON object per config with the
  summary() of the run (speed, motor and body rates averaged over the last WINDOW seconds), the
  wall time and the number of velocity evaluations.
All runs start from the same initial state (default push swimmer, tau = -0.0025), so they solve
the same initial-value problem and can be compared sample by sample as well.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _machine import equal_torque_params  # noqa: E402

from ibsolver.params import IntegratorParams  # noqa: E402
from ibsolver.simulation import run, summary  # noqa: E402


def one(cfg: str, t_end: float, window: float, tau: float) -> dict:
    parts = cfg.split(":")
    ip = (IntegratorParams(method="euler", dt=float(parts[1])) if parts[0] == "euler" else
          IntegratorParams(method="rkc", dt=float(parts[1]), stages=int(parts[2])))
    p = equal_torque_params(tau, ip)
    h = run(p, t_end, record_every=1e-5)
    a = h.arrays()
    t = a["t"]
    i0 = int(np.searchsorted(t, t_end - window))
    axis = a["R"][i0:, :, 2].mean(0)
    axis /= np.linalg.norm(axis)
    s = summary(h)
    from ibsolver.kinematics import base_angles
    ang = base_angles(a["R"], a["base_frames"], h.E_ref)
    s.update({
        "config": cfg,
        "window_speed_um_per_s": float((a["C"][-1] - a["C"][i0]) @ axis / (t[-1] - t[i0])),
        "window_motor_rate_hz": [float(x) for x in -(ang[-1] - ang[i0]) / (2 * np.pi * (t[-1] - t[i0]))],
        "C_final": a["C"][-1].tolist(),
        "timers": h.timers,
    })
    return s


if __name__ == "__main__":
    t_end, window = float(sys.argv[1]), float(sys.argv[2])
    tau = -0.0025
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    for cfg in sys.argv[3:]:
        r = one(cfg, t_end, window, tau)
        r.update({"machine": platform.node(), "commit": commit, "t_end": t_end, "tau": tau})
        print(json.dumps(r), flush=True)
