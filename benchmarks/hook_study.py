"""Hook resolution and attachment sensitivity (issue 15, docs/results.md "Hook resolution and
attachment sensitivity (session 10)"): the numbers of its tables, per run and per time window.

Usage:
  python benchmarks/hook_study.py OUT.json NAME=RUN_DIR [NAME=RUN_DIR ...]
  python benchmarks/hook_study.py --figure OUT.png NAME=RUN_DIR [NAME=RUN_DIR ...]
      (hook bend and base-triad turns relative to the body against t, every flagellum)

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
from hook_whirl import from_run, hook_points  # noqa: E402

from ibsolver import io  # noqa: E402
from ibsolver.kinematics import base_angles  # noqa: E402

from postprocess.bundle import bundle_series  # noqa: E402
from postprocess.data import load_run, run_file, truncate  # noqa: E402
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


def hook_series(path: str) -> dict:
    """t [s], hook bend [deg] (K, n) and base-triad turns relative to the body (K, n)."""
    with io.RunReader(run_file(path)) as r:
        t, R, D, E = np.asarray(r.times), r.series("R"), r.series("D_flagella"), r.static("E_ref")
        fl = ((r.config or {}).get("params") or {})["swimmer"]["flagellum"]
    j = hook_points(fl["hook_length"], fl["ds"])
    bend = np.degrees(np.arccos(np.clip(np.einsum("kna,kna->kn", D[:, :, 0, 2], D[:, :, j, 2]), -1, 1)))
    return {"t": t, "bend": bend, "turns": base_angles(R, D[:, :, 0], E) / (2 * np.pi)}


def figure(out_png: str, runs: list[tuple[str, str]]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for k, (name, path) in enumerate(runs):
        s = hook_series(path)
        for n in range(s["bend"].shape[1]):
            kw = {"color": f"C{k}", "ls": "-" if n == 0 else "--", "label": name if n == 0 else None}
            ax[0].plot(1e3 * s["t"], s["bend"][:, n], **kw)
            ax[1].plot(1e3 * s["t"], s["turns"][:, n], **kw)
    ax[0].set(xlabel="t [ms]", ylabel="hook bend [deg]", title="angle from D3 at the base to D3 at the hook's end")
    ax[1].set(xlabel="t [ms]", ylabel="base-triad turns relative to the body",
              title="spin of the base triad (+ = CCW seen from the distal end)")
    fig.text(0.5, 0.005, "solid: flagellum 0, dashed: flagellum 1", ha="center", fontsize=8)
    ax[0].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)


if __name__ == "__main__":
    if sys.argv[1] == "--figure":
        figure(sys.argv[2], [tuple(a.split("=", 1)) for a in sys.argv[3:]])
    else:
        out = {name: study(p) for name, p in (a.split("=", 1) for a in sys.argv[2:])}
        with open(sys.argv[1], "w") as f:
            json.dump(jsonable(out), f, indent=1)
