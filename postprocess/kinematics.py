"""Swimming kinematics: velocity along the body axis, motor and body rotation rates, trajectory,
steady-state window and turning angle.

Definitions: :mod:`ibsolver.kinematics` (shared with the runner's summary.json); sign conventions:
  speed     body-centroid velocity along the body axis R e_z, + = body-first (push) [um/s]
  motor     rotation of each base triad relative to the body about its attachment normal E,
            signed like tau: > 0 clockwise seen from the distal end (about -E), < 0 CCW [Hz]
  body      rotation of the body about its axis R e_z, + = right-handed about the body-first
            direction [Hz]
"""
from __future__ import annotations

import numpy as np

from ibsolver.rotations import rotation_vector
from ibsolver import kinematics as _kin

from postprocess.data import RunData

__all__ = ["body_axis", "motor_angles", "motor_rates", "body_rates", "axial_velocity",
           "window", "window_means", "turning_angle", "direction", "trajectory"]

TWO_PI = 2.0 * np.pi


def body_axis(run: RunData) -> np.ndarray:
    """Body-first unit axis R e_z (T, 3), lab frame."""
    return run.R[:, :, 2]


def motor_angles(run: RunData) -> np.ndarray:
    """Unwrapped angle (T, n_F) [rad] of each base director D1 about E_ref, body frame
    (increasing angle = CCW seen from the distal end)."""
    return _kin.base_angles(run.R, run.base_frames, run.E_ref)


def _mid(t: np.ndarray) -> np.ndarray:
    return 0.5 * (t[1:] + t[:-1])


def motor_rates(run: RunData) -> tuple[np.ndarray, np.ndarray]:
    """(t_mid (T-1,), rates (T-1, n_F) [Hz]) between consecutive frames, signed like tau.

    Aliasing: a motor turning more than half a turn between frames is mis-unwrapped; see
    :func:`max_turn_per_frame`."""
    ang = motor_angles(run)
    return _mid(run.t), -np.diff(ang, axis=0) / (TWO_PI * np.diff(run.t)[:, None])


def max_turn_per_frame(run: RunData) -> float:
    """Largest motor or body rotation between consecutive frames [turns], as measured. A true
    rotation of more than half a turn per frame is aliased and *looks* smaller (0.7 turn reads
    as 0.3), so a value above 0.25 already means "possibly aliased"; one above 0.75 turn per
    frame cannot be detected at all."""
    ang = np.abs(np.diff(motor_angles(run), axis=0)).max(initial=0.0) / TWO_PI
    rel = np.einsum("kij,kmj->kim", run.R[1:], run.R[:-1])
    rot = np.linalg.norm(rotation_vector(rel), axis=-1).max(initial=0.0) / TWO_PI
    return float(max(ang, rot))


def body_rates(run: RunData) -> tuple[np.ndarray, np.ndarray]:
    """(t_mid, body rotation rate about its axis (T-1,) [Hz])."""
    rel = np.einsum("kij,kmj->kim", run.R[1:], run.R[:-1])  # R_{k+1} R_k^T
    th = rotation_vector(rel)
    ax = body_axis(run)
    a = ax[1:] + ax[:-1]
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    return _mid(run.t), np.einsum("ki,ki->k", th, a) / (TWO_PI * np.diff(run.t))


def axial_velocity(run: RunData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t_mid, velocity (T-1, 3) [um/s], speed along the body axis (T-1,) [um/s], + body-first)."""
    V = np.diff(run.C, axis=0) / np.diff(run.t)[:, None]
    ax = body_axis(run)
    a = ax[1:] + ax[:-1]
    a /= np.linalg.norm(a, axis=1, keepdims=True)
    return _mid(run.t), V, np.einsum("ki,ki->k", V, a)


def window(run: RunData, turns: float = _kin.SUMMARY_TURNS) -> int:
    """Index i0 of the steady-state window [t[i0], t[-1]]: the last ``turns`` turns at the
    motors' mean |rate|, at most the last half of the run (:func:`ibsolver.kinematics.steady_window`,
    as summary.json)."""
    return _kin.steady_window(run.t, motor_angles(run), turns)


def window_means(run: RunData, i0: int, i1: int | None = None) -> dict[str, object]:
    """Means over frames i0 .. i1 (inclusive; default the last): speed, velocity, motor and body
    rates from end-point differences (:func:`ibsolver.kinematics.window_means`), and torques."""
    out = _kin.window_means(run.t, run.C, run.R, motor_angles(run), i0, i1)
    i1 = len(run.t) - 1 if i1 is None else i1 % len(run.t)
    out["motor_torque"] = run.tau[i0:i1 + 1].mean(axis=0).tolist()
    return out


def direction(run: RunData, t0: float, t1: float, use: str = "displacement") -> np.ndarray:
    """Unit swimming direction (3,) over [t0, t1]: the net displacement of the centroid
    (``use='displacement'``) or the mean body axis (``use='axis'``)."""
    i0, i1 = np.searchsorted(run.t, [t0, t1])
    i1 = min(int(i1), len(run.t) - 1)
    if i1 <= i0:
        raise ValueError(f"direction: no frames in [{t0}, {t1}]")
    if use == "displacement":
        v = run.C[i1] - run.C[i0]
    elif use == "axis":
        v = body_axis(run)[i0:i1 + 1].mean(axis=0)
    else:
        raise ValueError(f"use = {use!r}: 'displacement' or 'axis'")
    n = np.linalg.norm(v)
    if n == 0:
        raise ValueError(f"direction: no displacement over [{t0}, {t1}]")
    return v / n


def turning_angle(run: RunData, first: tuple[float, float], second: tuple[float, float],
                  use: str = "displacement") -> float:
    """Angle [deg] between the swimming directions of two episodes (t0, t1) and (t2, t3)."""
    a, b = direction(run, *first, use=use), direction(run, *second, use=use)
    return float(np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0))))


def trajectory(run: RunData) -> dict[str, np.ndarray]:
    """t (T,), centroid C (T, 3) [um], body axis (T, 3), path length (T,) [um]."""
    d = np.linalg.norm(np.diff(run.C, axis=0), axis=1)
    return {"t": run.t, "C": run.C, "axis": body_axis(run),
            "path_length": np.concatenate([[0.0], np.cumsum(d)])}
