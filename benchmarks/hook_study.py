"""Hook resolution and attachment sensitivity (issue 15, docs/results.md "Hook resolution and
attachment sensitivity (session 10)"): the numbers of its tables, per run and per time window.

Usage:
  python benchmarks/hook_study.py OUT.json NAME=RUN_DIR [NAME=RUN_DIR ...]

For each run: the steady-state summary (postprocess summary: last 5 motor turns, mode), and for
each window of WINDOWS (SHORT_WINDOWS for runs under 10 ms) that the run covers, the hook
measures of benchmarks/hook_whirl.py (base tilt, transverse spectrum, hook bend, base-triad spin
relative to the body, kinematics) and the filament separation [helix radii] and tilts of
postprocess.bundle over the window's frames.
"""
from __future__ import annotations

import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from hook_whirl import from_run  # noqa: E402

from postprocess.bundle import bundle_series  # noqa: E402
from postprocess.data import load_run, truncate  # noqa: E402
from postprocess.summary import jsonable, summarize_run  # noqa: E402

#: analysis windows [s]: the transient, then the (quasi-)steady stretches of 60 ms runs
WINDOWS = ((0.0, 0.01), (0.01, 0.02), (0.02, 0.04), (0.04, 0.06), (0.06, 0.08), (0.08, 0.1))
#: for runs shorter than 10 ms (the |τ| = 0.006 starts, where a hook folds within 1 ms)
SHORT_WINDOWS = ((0.0, 5e-4), (5e-4, 1e-3), (1e-3, 1.5e-3), (1.5e-3, 2e-3), (2e-3, 5e-3))
SUMMARY_KEYS = ("t_end", "window", "speed_um_per_s", "motor_rate_hz", "body_rate_hz", "mode",
                "mode_reason", "mode_halves", "steady_state", "energy", "torsion")
BUNDLE_KEYS = ("separation_helix_radii", "bundled_fraction", "winding_turns", "radius_ratio",
               "pitch_ratio", "tilt_deg", "bundle_tilt_deg", "wrap_fraction")


def window_rows(path: str, run) -> list[dict]:
    """Hook and bundle measures per window of WINDOWS inside the run."""
    rows = []
    for t0, t1 in (WINDOWS if run.t[-1] >= WINDOWS[0][1] - 1e-9 else SHORT_WINDOWS):
        if t1 > run.t[-1] + 1e-9:
            break
        b = bundle_series(truncate(run, t1, t0))
        h = from_run(path, t0, t1)
        rows.append({**{k: h[k] for k in h if k not in ("run", "tau", "hook_length", "bend_hook",
                                                         "polar_angle_deg")},
                     "separation_mean": float(np.nanmean(b["separation"])),
                     "separation_min": float(np.nanmin(b["separation"])),
                     "tilt_deg_filament": np.nanmean(b["tilt"], axis=0).tolist(),
                     "bundle_tilt_deg": float(np.nanmean(b["bundle_tilt"]))})
    return rows


def study(path: str) -> dict:
    run = load_run(path)
    s = summarize_run(run)
    h = from_run(path, None, None)
    return {"run": path, "tau": h["tau"], "hook_length": h["hook_length"],
            "bend_hook": h["bend_hook"], "polar_angle_deg": h["polar_angle_deg"],
            "summary": {**{k: s.get(k) for k in SUMMARY_KEYS},
                        "bundle": {k: s["bundle"].get(k) for k in BUNDLE_KEYS}},
            "windows": window_rows(path, run)}


if __name__ == "__main__":
    out = {name: study(p) for name, p in (a.split("=", 1) for a in sys.argv[2:])}
    with open(sys.argv[1], "w") as f:
        json.dump(jsonable(out), f, indent=1)
