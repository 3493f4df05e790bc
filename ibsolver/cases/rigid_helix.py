"""Case type ``rigid-helix``: a force-free rigid helix of regularized Stokeslets turned at a
prescribed rate about its axis, compared with Lighthill's resistive-force theory.

The small real job the foundation's demo runs: it exercises the case file, the fluid solver
and the output folder. Units g, µm, s.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import meshio
import numpy as np

from ibsolver.casefile import CaseError, Field, check_table, positive
from ibsolver.io.space import atomic_write_text
from ibsolver.fluids import make_solver
from ibsolver.fluids.rigid import swim_with_prescribed_rotation

FIELDS = {
    "helix": {
        "radius": Field(0.25, (float,), positive, "helix radius R [µm]"),
        "pitch": Field(2.0, (float,), positive, "helix pitch λ [µm]"),
        "turns": Field(5.0, (float,), positive, "number of turns"),
        "ds": Field(0.025, (float,), positive, "marker spacing along the filament [µm]"),
        "handedness": Field("left", (str,), lambda v: None if v in ("left", "right")
                            else "must be 'left' or 'right'", "helix handedness"),
        "rotation_hz": Field(100.0, (float,), lambda v: None if math.isfinite(v) and v != 0
                             else "must be finite and non-zero",
                             "rotation rate about +z [Hz]; > 0 is counter-clockwise seen from +z"),
    },
    "fluid": {
        "solver": Field("stokeslet", (str,), lambda v: None if v == "stokeslet" else
                        "the rigid-helix case supports only 'stokeslet'"),
        "mu": Field(1.0e-6, (float,), positive, "viscosity [g µm⁻¹ s⁻¹]"),
        "eps": Field(0.05, (float,), positive, "blob width ε [µm]"),
    },
}


def load(data: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Validate the tables of a rigid-helix case (``[case]`` is checked by the caller)."""
    extra = set(data) - set(FIELDS) - {"case"}
    if extra:
        raise CaseError(f"unknown table(s) for a rigid-helix case: {', '.join(sorted(extra))}; "
                        f"valid: case, {', '.join(FIELDS)}")
    cfg = {name: check_table(name, data.get(name), fields) for name, fields in FIELDS.items()}
    h = cfg["helix"]
    n = h["turns"] * math.hypot(2 * math.pi * h["radius"], h["pitch"]) / h["ds"]
    if n < 10:
        raise CaseError(f"[helix] ds = {h['ds']}: only {n:.0f} markers; use ds ≤ arc length / 10")
    if n > 6000:
        raise CaseError(f"[helix] ds = {h['ds']}: {n:.0f} markers exceed the dense solve's limit of 6000")
    return cfg


def helix_markers(radius: float, pitch: float, turns: float, ds: float, handedness: int) -> np.ndarray:
    """(N, 3) markers of a helix along +z starting at the origin; handedness +1 right, −1 left."""
    arc = turns * math.hypot(2 * math.pi * radius, pitch)
    phi = np.linspace(0.0, 2 * math.pi * turns, int(round(arc / ds)) + 1)
    return np.stack([radius * np.cos(phi), handedness * radius * np.sin(phi),
                     pitch * phi / (2 * math.pi)], axis=1)


def lighthill_speed(radius: float, pitch: float, a: float, omega: float, mu: float) -> float:
    """|U| of an infinite rigid helix rotating at ω by Lighthill's (1976) RFT coefficients."""
    theta = math.atan(2 * math.pi * radius / pitch)
    q = 0.09 * pitch / math.cos(theta)
    KN = 4 * math.pi * mu / (math.log(2 * q / a) + 0.5)
    KT = 2 * math.pi * mu / math.log(2 * q / a)
    s, c = math.sin(theta), math.cos(theta)
    return abs(omega) * radius * s * c * (KN - KT) / (KT * c * c + KN * s * s)


def run(cfg: dict[str, dict[str, Any]], out: Path, log, *, resume: bool = False,
        provenance: dict[str, Any] | None = None) -> dict[str, Any]:
    """Solve, write ``summary.json`` and ``helix.vtu`` (markers with their forces) into ``out``."""
    h, f = cfg["helix"], cfg["fluid"]
    hand = -1 if h["handedness"] == "left" else 1
    X = helix_markers(h["radius"], h["pitch"], h["turns"], h["ds"], hand)
    solver = make_solver(f["solver"], mu=f["mu"], eps=f["eps"])  # checks the settings
    omega = 2 * math.pi * h["rotation_hz"]
    log(f"rigid helix: {len(X)} markers, ε = {f['eps']} µm, ω = {omega:.1f} rad/s")
    res = swim_with_prescribed_rotation(X, X.mean(0), [0, 0, 1], omega, f["eps"], f["mu"])
    # forces on the fluid for the solved rigid motion, and a check through the solver interface
    from ibsolver.fluids.rigid import rigid_velocity_basis
    from ibsolver.fluids.stokeslet import mobility_matrix
    V = (rigid_velocity_basis(X, X.mean(0)) @ np.concatenate([res["U"], res["Omega"]]))
    G = np.linalg.solve(mobility_matrix(X, f["eps"], f["mu"], rotlets=False), V).reshape(-1, 3)
    U, _ = solver.velocities(X, G, None)
    residual = float(np.abs(U.ravel() - V).max() / np.abs(V).max())
    solver.close()
    u_rft = lighthill_speed(h["radius"], h["pitch"], 0.61 * f["eps"], omega, f["mu"])
    summary = {
        "case_type": "rigid-helix",
        "markers": int(len(X)),
        "speed_um_per_s": res["speed"],
        "direction": "+z" if res["speed"] > 0 else "-z",
        "rft_speed_um_per_s": math.copysign(u_rft, res["speed"]),
        "speed_vs_rft": abs(res["speed"]) / u_rft - 1.0,
        "motor_torque_g_um2_per_s2": res["torque"],
        "net_force_on_fluid": float(np.linalg.norm(G.sum(0))),
        "velocity_residual": residual,
        "body_rate_hz": h["rotation_hz"],
    }
    # whole or absent (a sweep takes an existing summary.json for a finished case)
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    meshio.write(out / "helix.vtu", meshio.Mesh(
        X, [("line", np.stack([np.arange(len(X) - 1), np.arange(1, len(X))], 1))],
        point_data={"force_on_fluid": G, "velocity": U}))
    return summary
