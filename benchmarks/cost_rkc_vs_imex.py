"""Wall time per simulated ms of RKC1 (the default) and imex ROS34PW2, interleaved in one process.

Usage: NUMBA_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/cost_rkc_vs_imex.py [BLOCKS]

The default push swimmer is run from rest to 2 ms with ROS34PW2 (3.125e-5 s, body_coupling =
"full"); from that state RKC1 (s = 10, 5e-6 s) and ROS34PW2 each advance on their own copy in
alternating blocks (40 RKC1 steps = 0.2 ms, 8 imex steps = 0.25 ms), so a drifting load on
this shared machine falls on both alike. One JSON line: the median wall time per simulated ms
of each and their ratio (start-up excluded; a run from rest adds the guarded start).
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
from ibsolver.simulation import Simulation, advance  # noqa: E402


def _sim(ip: IntegratorParams) -> Simulation:
    return Simulation(equal_torque_params(-0.0025, ip))


def main() -> None:
    blocks = int(sys.argv[1]) if len(sys.argv) > 1 else 4
    imex = _sim(IntegratorParams(method="imex", dt=3.125e-5, order=3, body_coupling="full"))
    advance(imex, 64, [])                                   # 2 ms from rest
    rkc = _sim(IntegratorParams(method="rkc", dt=5e-6, stages=10))
    rkc.X, rkc.D, rkc.t, rkc.guess = imex.X.copy(), imex.D.copy(), imex.t, imex.guess
    advance(rkc, 2, [])                                     # compiled and warm
    res: dict[str, list[float]] = {"rkc": [], "imex3": []}
    for _ in range(blocks):
        for key, sim, n, dt in (("rkc", rkc, 40, 5e-6), ("imex3", imex, 8, 3.125e-5)):
            t0 = time.perf_counter()
            advance(sim, sim.n_steps + n, [])               # advance() counts steps in total
            res[key].append((time.perf_counter() - t0) / (n * dt * 1e3))
    med = {k: float(np.median(v)) for k, v in res.items()}
    print(json.dumps({"wall_s_per_simulated_ms_median": med,
                      "ratio_rkc_over_imex3": med["rkc"] / med["imex3"], "all": res,
                      "load_average": os.getloadavg(), "machine": machine()}))


if __name__ == "__main__":
    main()
