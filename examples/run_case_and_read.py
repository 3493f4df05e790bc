"""Run a case directory from Python and read what it wrote.

    python examples/run_case_and_read.py CASE_DIR OUT_DIR [T_END]

The same checks and files as `ibsolver run CASE_DIR --out OUT_DIR --t-end T_END`
(ibsolver.runner.run_case); then the trajectory is read with ibsolver.io.RunReader, and two
of postprocess's plots (the functions `python -m postprocess figures` uses) are drawn into one
figure of our own, OUT_DIR/overview.pdf.
"""
import logging
import sys

import numpy as np

from matplotlib.figure import Figure

from ibsolver.io import RunReader
from ibsolver.runner import run_case
from postprocess import figures
from postprocess.data import load_run

logging.basicConfig(level=logging.INFO, format="%(message)s")   # the run's log on stderr

case, out = sys.argv[1], sys.argv[2]
t_end = float(sys.argv[3]) if len(sys.argv) > 3 else None
summary = run_case(case, out, t_end=t_end, overwrite=True)
print("summary:", {k: summary[k] for k in ("steady_state", "speed_um_per_s", "motor_rate_hz",
                                            "n_evals")})

r = RunReader(f"{out}/run.h5")
t, C = r.series("time"), r.series("C")               # frame times [s], body centroid [um]
print(f"{len(r)} frames from t = {t[0]:.2e} to {t[-1]:.2e} s; "
      f"centroid moved {np.linalg.norm(C[-1] - C[0]):.4f} {r.units('C')}")
energy = r.series("energy")                           # (frames, n_F, 4)
print("elastic energy components:", r.components("energy"), "last frame:", energy[-1].sum(axis=0))

# postprocess's plots into our own axes: kinematics in the left column, the path on the right
fig = Figure(figsize=(11, 7), layout="constrained")
ax = fig.subplots(3, 2)
figures.plot_kinematics(load_run(out), ax=ax[:, 0])
figures.plot_trajectory(load_run(out), ax=ax[:, 1])
fig.savefig(f"{out}/overview.pdf")
print(f"figure: {out}/overview.pdf")
