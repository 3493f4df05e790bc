"""What the rest strains change: push and pull of the default swimmer with the reference
kappa_i(s) (the default) and with the step strains, through the user's path (`ibsolver run`
on a case, then `python -m postprocess summary --json`).

Usage:
  python benchmarks/intrinsic_strains.py WORKDIR [--t-end 0.1] [--method imex --dt 5e-5]
      [--only push-reference,...]

Each run is the default case (cases/push or cases/pull) with `[swimmer.flagellum] intrinsic`
set, and `[integrator]` as given (default imex at 5e-5 s: within 1.4 % (push) / 4.3 % (pull)
of RKC1 in the steady speed, docs/results.md); case directories and outputs go under WORKDIR.
One JSON line per run: the case, the wall time, and the summary (speed, motor and body rates,
bundle tilt, separation, energies over the last motor turns).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.path.dirname(sys.executable)


def case_text(mode: str, intrinsic: str, method: str, dt: float, t_end: float) -> str:
    tau = -0.0025 if mode == "push" else 0.0025
    return f"""[case]
type = "swimmer"
name = "{mode}-{intrinsic}"
description = "default swimmer, {mode}, rest strains '{intrinsic}' (benchmarks/intrinsic_strains.py)"

[swimmer]
n_flagella = 2
motors = [{tau}, {tau}]

[swimmer.flagellum]
intrinsic = "{intrinsic}"

[fluid]
solver = "stokeslet"
mu = 1.0e-6

[integrator]
method = "{method}"
dt = {dt!r}

[run]
t_end = {t_end!r}

[output]
trajectory_every = 1.0e-4
checkpoint_every = 1000
"""


def one(work: str, mode: str, intrinsic: str, method: str, dt: float, t_end: float) -> dict:
    d = os.path.join(work, f"{mode}-{intrinsic}")
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, "case.toml"), "w") as f:
        f.write(case_text(mode, intrinsic, method, dt, t_end))
    w0 = time.perf_counter()
    subprocess.run([os.path.join(BIN, "ibsolver"), "run", d, "--overwrite"], check=True,
                   stdout=subprocess.DEVNULL)
    wall = time.perf_counter() - w0
    out = subprocess.run([sys.executable, "-m", "postprocess", "summary", os.path.join(d, "output"),
                          "--json"], check=True, capture_output=True, text=True, cwd=ROOT).stdout
    return {"mode": mode, "intrinsic": intrinsic, "method": method, "dt": dt, "t_end": t_end,
            "wall_s": wall, "summary": json.loads(out)}


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("work")
    ap.add_argument("--t-end", type=float, default=0.1)
    ap.add_argument("--method", default="imex")
    ap.add_argument("--dt", type=float, default=5e-5)
    ap.add_argument("--only", default="push-reference,push-step,pull-reference,pull-step")
    a = ap.parse_args()
    sys.path.insert(0, os.path.dirname(__file__))
    from _machine import machine
    for name in a.only.split(","):
        mode, intrinsic = name.split("-")
        r = one(os.path.abspath(a.work), mode, intrinsic, a.method, a.dt, a.t_end)
        r["machine"] = machine()
        print(json.dumps(r), flush=True)
