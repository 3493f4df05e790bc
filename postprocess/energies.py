"""Elastic energies (paper eq. 7) and torsion Omega3(s, t), from the run's extra series.

``energy`` (T, n_F, 4) holds bending, twist, shear, stretch of each flagellum [g um^2 s^-2]
(written by ibsolver.driver: 1/2 sum ds a_i (Omega_i - kappa_i)^2 etc., per flagellum, not
summed); ``torsion`` (T, n_F, M - 1) is Omega3 at the half points s_{j+1/2} [um^-1].
"""
from __future__ import annotations

import numpy as np

from postprocess.data import RunData, RunError

__all__ = ["PARTS", "energy_series", "energy_means", "torsion_kymograph"]

PARTS = ("bending", "twist", "shear", "stretch")


def energy_series(run: RunData) -> dict[str, np.ndarray]:
    """t (T,), per_flagellum (T, n_F, 4), total_per_flagellum (T, n_F), parts_total (T, 4)
    (summed over flagella), total (T,) [g um^2 s^-2]. RunError if the run has no energies."""
    if run.energy is None:
        raise RunError(f"{run.path}: no 'energy' series in this run")
    E = run.energy
    return {"t": run.t, "per_flagellum": E, "total_per_flagellum": E.sum(axis=2),
            "parts_total": E.sum(axis=1), "total": E.sum(axis=(1, 2))}


def energy_means(run: RunData, i0: int) -> dict[str, object] | None:
    """Window means over frames i0.. of each part, per flagellum and summed; plus the relative
    fluctuation (std / mean) of each flagellum's total. None without an energy series."""
    if run.energy is None:
        return None
    E = run.energy[i0:]
    m = E.mean(axis=0)
    tot = E.sum(axis=2)
    per = [dict(zip(PARTS, map(float, row)), total=float(row.sum())) for row in m]
    summed = dict(zip(PARTS, map(float, m.sum(axis=0))), total=float(m.sum()))
    fluct = (tot.std(axis=0) / np.maximum(tot.mean(axis=0), 1e-300)).tolist()
    return {"per_flagellum": per, "total": summed, "relative_fluctuation": fluct,
            "units": "g um^2 s^-2"}


def torsion_kymograph(run: RunData, flagellum: int = 0) -> dict[str, np.ndarray]:
    """t (T,), s (M-1,) half-point arclengths [um], omega (T, M-1) [um^-1] of one flagellum."""
    if run.torsion is None:
        raise RunError(f"{run.path}: no 'torsion' series in this run")
    if not 0 <= flagellum < run.n_flagella:
        raise RunError(f"flagellum {flagellum}: the run has {run.n_flagella}")
    ds = run.flagellum_params()["ds"]
    m = run.torsion.shape[2]
    return {"t": run.t, "s": ds * (np.arange(m) + 0.5), "omega": run.torsion[:, flagellum]}
