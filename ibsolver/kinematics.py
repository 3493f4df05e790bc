"""Swimming kinematics from sampled poses: the one definition used by the runner's summary
(:func:`ibsolver.simulation.summary`, summary.json) and by the analysis (postprocess).

Sign conventions:
  speed     body-centroid velocity along the body axis R e_z, + = body-first (push) [um/s]
  motor     rotation of each base triad relative to the body about its attachment normal E,
            signed like tau: > 0 clockwise seen from the distal end (about -E), < 0 CCW [Hz]
  body      rotation of the body about its axis R e_z, + = right-handed about the body-first
            direction [Hz]

Arrays: t (K,) [s]; C (K, 3) centroids; R (K, 3, 3) body rotations; frames (K, n_F, 3, 3) the
flagella's base triads (rows D^1, D^2, D^3); E_ref (n_F, 3) attachment normals, body frame.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ibsolver.rotations import rotation_vector

Array = NDArray[np.float64]

__all__ = ["base_angles", "reached_steady_state", "second_half_turns", "steady_window",
           "window_means", "SUMMARY_TURNS"]

TWO_PI = 2.0 * np.pi

#: the motor turns a steady-state summary averages over unless told otherwise ([run]
#: summary_turns, postprocess --turns)
SUMMARY_TURNS = 5.0


def base_angles(R: Array, frames: Array, E_ref: Array) -> Array:
    """Unwrapped angle (K, n_F) [rad] of each base director D^1 about E_ref, in the body frame
    (increasing angle = CCW seen from the distal end)."""
    v = np.einsum("kba,knb->kna", R, frames[:, :, 0, :])  # R^T d1
    out = np.empty(v.shape[:2])
    for n, E in enumerate(E_ref):
        e1 = np.cross(E, [0.0, 0.0, 1.0]) if abs(E[2]) < 0.9 else np.cross(E, [1.0, 0.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(E, e1)
        out[:, n] = np.unwrap(np.arctan2(v[:, n] @ e2, v[:, n] @ e1))
    return out


def second_half_turns(t: Array, ang: Array) -> float:
    """The motors' mean number of turns over the run's second half, the longest window the
    summary averages: fewer than the turns it asks for, and the run is too short for a
    steady state (:func:`ibsolver.simulation.summary`)."""
    i0 = int(np.searchsorted(t, t[-1] - 0.5 * (t[-1] - t[0]), side="left"))
    if not ang.shape[1] or t[-1] <= t[i0]:
        return 0.0
    return float(np.mean(np.abs(ang[-1] - ang[i0])) / TWO_PI)


def reached_steady_state(t: Array, ang: Array, turns: float = SUMMARY_TURNS) -> tuple[bool, float]:
    """(whether the run is long enough for a steady state, :func:`second_half_turns`): its
    second half must hold the ``turns`` motor turns the summary averages."""
    half = second_half_turns(t, ang)
    return half >= turns, half


def steady_window(t: Array, ang: Array, turns: float = SUMMARY_TURNS) -> int:
    """Index i0 of the steady window [t[i0], t[-1]]: the last ``turns`` motor turns at the
    motors' mean |rate| over the run's second half, at most that second half."""
    i0 = int(np.searchsorted(t, t[-1] - 0.5 * (t[-1] - t[0]), side="left"))
    dt = t[-1] - t[i0]
    if dt > 0:
        rate = second_half_turns(t, ang) / dt
        if rate > 0 and turns / rate < 0.5 * (t[-1] - t[0]):
            i0 = int(np.searchsorted(t, t[-1] - turns / rate, side="left"))
    return min(i0, len(t) - 2)


def window_means(t: Array, C: Array, R: Array, ang: Array, i0: int,
                 i1: int | None = None) -> dict[str, object]:
    """Means over samples i0 .. i1 (inclusive; default the last) from end-point differences
    (exact for any sampling without aliasing): speed along the mean body axis, velocity, motor
    rates and turns, and the body rate (per-interval rotation about the interval's mean axis)."""
    i1 = len(t) - 1 if i1 is None else i1 % len(t)
    dt = t[i1] - t[i0]
    if dt <= 0:
        raise ValueError(f"window {i0}..{i1}: zero duration")
    ax = R[i0:i1 + 1, :, 2].mean(axis=0)
    ax /= np.linalg.norm(ax)
    disp = C[i1] - C[i0]
    rel = np.einsum("kij,kmj->kim", R[i0 + 1:i1 + 1], R[i0:i1])   # R_{k+1} R_k^T
    a = R[i0 + 1:i1 + 1, :, 2] + R[i0:i1, :, 2]
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    return {"t0": float(t[i0]), "t1": float(t[i1]), "duration_s": float(dt),
            "speed_um_per_s": float(disp @ ax / dt),
            "velocity_um_per_s": (disp / dt).tolist(),
            "motor_rate_hz": (-(ang[i1] - ang[i0]) / (TWO_PI * dt)).tolist(),
            "motor_turns": (np.abs(ang[i1] - ang[i0]) / TWO_PI).tolist(),
            "body_rate_hz": float(np.einsum("ki,ki->", rotation_vector(rel), a) / (TWO_PI * dt))}
