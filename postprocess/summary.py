"""Steady-state summary of a run: kinematics, energies, torsion, bundle measures, mode.

``summarize(path)`` returns a JSON-ready dict (NaN -> None); the CLI prints it with
``python -m postprocess summary RUN_DIR --json``.
"""
from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from ibsolver.kinematics import SUMMARY_TURNS, reached_steady_state
from postprocess import kinematics as kin
from postprocess.bundle import bundle_series
from postprocess.data import RunData, load_run, truncate
from postprocess.energies import energy_means
from postprocess.modes import Thresholds, classify

__all__ = ["summarize", "summarize_run", "jsonable"]


def jsonable(x: Any) -> Any:
    """Nested dicts/lists/arrays/numpy scalars -> plain JSON types; NaN/inf -> None."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    return x


def _nanmean(a: np.ndarray, axis=0):
    with np.errstate(all="ignore"):
        import warnings
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            return np.nanmean(a, axis=axis)


def summarize_run(run: RunData, turns: float = SUMMARY_TURNS, th: Thresholds = Thresholds()
                  ) -> dict[str, Any]:
    """Summary of a loaded run over its steady window (last ``turns`` motor turns, at most the
    last half of the run)."""
    i0 = kin.window(run, turns)
    w = kin.window_means(run, i0)
    fp = run.flagellum_params()
    g = bundle_series(run, i0)
    rad, pit = _nanmean(g["radius"]), _nanmean(g["pitch"])
    bundle = {
        "separation_helix_radii": _nanmean(g["separation"]).tolist(),
        "bundled_fraction": None, "bundles": None, "n_bundles": None, "free": None,
        "winding_turns": _nanmean(g["winding"]),
        "winding_per_um": _nanmean(g["winding_per_um"]),
        "radius_um": rad.tolist(), "pitch_um": pit.tolist(),
        "radius_ratio": (rad / fp["helix_radius"]).tolist(),
        "pitch_ratio": (pit / fp["pitch"]).tolist(),
        "handedness": [int(np.sign(x)) for x in _nanmean(g["handedness"])],
        "tilt_deg": g["tilt"].mean(axis=0).tolist(),
        "bundle_tilt_deg": float(g["bundle_tilt"].mean()),
        "wrap_fraction": g["wrap"].mean(axis=0).tolist(),
        "intrinsic": {"helix_radius_um": fp["helix_radius"], "pitch_um": fp["pitch"]},
    }
    cls = classify(run, i0, th, geometry=g)
    if cls["features"] is not None:
        for k in ("bundled_fraction", "bundles", "n_bundles", "free"):
            bundle[k] = cls["features"][k]
    tors = None
    if run.torsion is not None:
        T = run.torsion[i0:]
        tors = {"mean_um^-1": T.mean(axis=(0, 2)).tolist(),
                "mean_abs_um^-1": np.abs(T).mean(axis=(0, 2)).tolist()}
    notes = list(cls["notes"])
    steady, half = reached_steady_state(run.t, kin.motor_angles(run), turns)   # as summary.json
    return jsonable({
        "run": str(run.path), "t_end": float(run.t[-1]), "n_frames": run.n_frames,
        "n_flagella": run.n_flagella,
        "steady_state": bool(steady), "second_half_motor_turns": half,
        "summary_turns": turns,
        "window": {k: w[k] for k in ("t0", "t1", "duration_s", "motor_turns")},
        "speed_um_per_s": w["speed_um_per_s"], "velocity_um_per_s": w["velocity_um_per_s"],
        "motor_rate_hz": w["motor_rate_hz"], "body_rate_hz": w["body_rate_hz"],
        "motor_torque": w["motor_torque"],
        "energy": energy_means(run, i0), "torsion": tors, "bundle": bundle,
        "mode": cls["mode"], "mode_reason": cls["reason"], "mode_halves": cls["halves"],
        "mode_features": cls["features"], "notes": notes,
        "conventions": {
            "speed": "along the body axis R e_z, + = body-first [um/s]",
            "motor_rate_hz": "relative to the body about E, signed like tau (+ CW seen from "
                             "the distal end)",
            "body_rate_hz": "about R e_z, + right-handed about the body-first direction",
            "energy": "per flagellum and summed over flagella, window means",
            "separation": "mean nearest-point distance between filaments / intrinsic helix "
                          "radius"},
    })


def summarize(path: str | os.PathLike, turns: float = SUMMARY_TURNS, until: float | None = None,
              since: float | None = None) -> dict[str, Any]:
    """Load the run at ``path`` (directory with run.h5, or the file) and summarise it; with
    ``since`` / ``until``, only its frames in that time range [s] (one episode of a protocol
    run)."""
    run = load_run(path)
    if since is not None or until is not None:
        run = truncate(run, until, since)
    return summarize_run(run, turns)
