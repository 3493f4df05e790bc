"""Synthetic runs with prescribed analytic motion, written with ibsolver.io.TrajectoryWriter, so
that the analysis (kinematics, bundle measures, mode classifier) can be checked against known
answers. Used by tests/test_postprocess_*.py; ``write_mode_run(path, mode)`` writes a run that
shows one of the paper's modes.

Body: a capsule (length 2.5 um, radius 0.45 um) rotating about its axis at ``body_hz`` and
translating along it at ``speed``; flagella given in the body frame by a shape function
Y(t) -> (n_F, M, 3); base triads turning about the attachment normals at ``motor_hz`` (signed
like tau: > 0 CW seen from the distal end).
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Callable

import numpy as np

from ibsolver import io
from ibsolver.geometry import attachment_points, capsule_markers

__all__ = ["BODY_LENGTH", "BODY_RADIUS", "HELIX_RADIUS", "PITCH", "DS", "HOOK", "FILAMENT",
           "helix", "write_run", "write_mode_run", "write_turn_run", "tuft_shape", "MODE_TORQUES", "SHAPES"]

BODY_LENGTH, BODY_RADIUS = 2.5, 0.45
HELIX_RADIUS, PITCH, RAMP_C = 0.25, 2.0, 2.0
DS, HOOK, FILAMENT = 0.1, 0.2, 4.0
M = int(round((HOOK + FILAMENT) / DS)) + 1          # 43 points
Z_POLE = -BODY_LENGTH / 2
N_HOOK = int(round(HOOK / DS))                       # points 0..N_HOOK on the hook


def _basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = a / np.linalg.norm(a)
    e1 = np.cross(a, [1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.cross(a, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def helix(origin, axis, radius: float, pitch: float, phase: float, n: int, dz: float,
          handedness: int = -1, ramp_c: float | None = RAMP_C) -> np.ndarray:
    """n points (n, 3) of a helix about the line origin + z axis, z = dz, 2 dz, ..., n dz:
    origin + z a + r(z) (cos p e1 + sin p e2), p = phase + h 2 pi z / pitch, r(z) = radius
    (1 - exp(-c z^2)) (no ramp when ramp_c is None)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    e1, e2 = _basis(a)
    z = dz * np.arange(1, n + 1)
    r = radius * (1 - np.exp(-ramp_c * z ** 2)) if ramp_c else np.full(n, radius)
    p = phase + handedness * 2 * np.pi * z / pitch
    return (np.asarray(origin, float) + z[:, None] * a + r[:, None] * np.cos(p)[:, None] * e1
            + r[:, None] * np.sin(p)[:, None] * e2)


def _rz(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def write_run(path: str | os.PathLike, shape: Callable[[float], np.ndarray], *, t_end: float,
              n_frames: int, tau, motor_hz, body_hz: float = 0.0, speed: float = 0.0,
              orientation: Callable[[float], np.ndarray] | None = None,
              energy: Callable[[float], np.ndarray] | None = None,
              torsion: Callable[[float], np.ndarray] | None = None,
              tracers: Callable[[float], np.ndarray] | None = None) -> Path:
    """Write ``path``/run.h5 and return the run directory.

    shape(t) -> (n_F, M, 3) body-frame flagellar points [um]; tau, motor_hz (n_F,) constant;
    orientation(t) -> (3, 3) extra rotation applied after the spin about e_z (default I);
    energy(t) -> (n_F, 4), torsion(t) -> (n_F, M-1), tracers(t) -> (K, 3) lab points."""
    out = Path(path)
    out.mkdir(parents=True, exist_ok=True)
    tau = np.asarray(tau, float)
    motor_hz = np.asarray(motor_hz, float)
    nf = len(tau)
    Z = capsule_markers(BODY_LENGTH, BODY_RADIUS, 0.25)
    ZF, E = attachment_points(BODY_LENGTH, BODY_RADIUS, 20.0, nf)
    t = np.linspace(0.0, t_end, n_frames)
    Y0 = shape(0.0)
    K = 0 if tracers is None else len(tracers(0.0))
    layout = {"n_body": len(Z), "n_flagella": nf, "n_points": Y0.shape[1], "n_tracers": K}
    cfg = {"params": {"swimmer": {"flagellum": {
        "helix_radius": HELIX_RADIUS, "pitch": PITCH, "ds": DS, "hook_length": HOOK,
        "filament_length": FILAMENT, "ramp_c": RAMP_C, "handedness": -1}}},
        "case": {"name": "synthetic"}}
    extra = {"energy": ((nf, 4), "g um^2 s^-2"), "torsion": ((nf, Y0.shape[1] - 1), "um^-1")}
    if energy is None:
        extra.pop("energy")
    if torsion is None:
        extra.pop("torsion")
    w = io.TrajectoryWriter(out / "run.h5", layout, io.provenance(config=cfg),
                            static={"Z": Z, "ZF": ZF, "E_ref": E}, extra_series=extra)
    C = np.zeros(3)
    e_loc = []
    for n in range(nf):  # the basis ibsolver.kinematics.base_angles uses
        e1 = np.cross(E[n], [0.0, 0.0, 1.0]) if abs(E[n, 2]) < 0.9 else np.cross(E[n], [1.0, 0, 0])
        e1 /= np.linalg.norm(e1)
        e_loc.append((e1, np.cross(E[n], e1)))
    prev = None
    for k, tk in enumerate(t):
        Rk = _rz(2 * np.pi * body_hz * tk)
        if orientation is not None:
            Rk = orientation(tk) @ Rk
        if prev is not None:  # midpoint rule for the centroid along the body axis
            tm = 0.5 * (tk + prev)
            Rm = _rz(2 * np.pi * body_hz * tm)
            if orientation is not None:
                Rm = orientation(tm) @ Rm
            C = C + speed * (tk - prev) * Rm[:, 2]
        prev = tk
        Yb = shape(tk)
        X = C + Yb @ Rk.T
        D = np.empty((nf, Yb.shape[1], 3, 3))
        for n in range(nf):
            th = -2 * np.pi * motor_hz[n] * tk
            e1, e2 = e_loc[n]
            d1 = np.cos(th) * e1 + np.sin(th) * e2
            tri = np.stack([d1, np.cross(E[n], d1), E[n]]) @ Rk.T
            D[n] = tri
        fr = io.frame_from_state(np.concatenate([C + Z @ Rk.T, X.reshape(-1, 3)]), D, C, Rk,
                                 layout, motor_torque=tau)
        if energy is not None:
            fr["energy"] = energy(tk)
        if torsion is not None:
            fr["torsion"] = torsion(tk)
        if K:
            fr["tracers"] = tracers(tk)
        w.append(tk, k, fr, diagnostics={"net_force": 0.0, "net_torque": 0.0})
    w.close()
    return out


# ---------------------------------------------------------------------------- mode shapes
_ZF, _E = attachment_points(BODY_LENGTH, BODY_RADIUS, 20.0, 2)
_HOOK_END = _ZF + HOOK * _E                      # (2, 3)
_HZ = float(_HOOK_END[0, 2])                     # body z of the hook ends
NF_PTS = M - 1 - N_HOOK                          # filament points after the hook end


def _flagellum(n: int, filament: np.ndarray) -> np.ndarray:
    hook = _ZF[n] + np.linspace(0.0, HOOK, N_HOOK + 1)[:, None] * _E[n]
    return np.concatenate([hook, filament])


def _rot_z(v, ang):
    return np.asarray(v, float) @ _rz(ang).T


def _coaxial(t, f_spin, radius, pitch, axis=(0, 0, -1.0), dz=0.09, ramp=True):
    psi = 2 * np.pi * f_spin * t
    o = np.array([0.0, 0.0, _HZ])
    return np.stack([_flagellum(n, helix(o, axis, radius, pitch, psi + n * np.pi, NF_PTS, dz,
                                         ramp_c=RAMP_C if ramp else None)) for n in range(2)])


def _pull(t):      # two helices twisted about a common axis behind the body, R and pitch larger
    return _coaxial(t, 150.0, 0.30, 2.3)


def _jam(t):       # the same, standing still, intrinsic R and pitch
    return _coaxial(0.0, 0.0, HELIX_RADIUS, PITCH)


def _push(t, offset=0.25):  # phase-locked side-by-side copies, R and pitch slightly smaller
    psi = 2 * np.pi * 200.0 * t
    out = []
    for n, sgn in enumerate((1.0, -1.0)):
        o = _rot_z([sgn * offset, 0.0, _HZ], 2 * np.pi * 50.0 * t)
        out.append(_flagellum(n, helix(o, (0, 0, -1.0), 0.24, 1.9, psi, NF_PTS, 0.09)))
    return np.stack(out)


def _coil(t, rho, f=100.0):  # a coil around the body, going forward from the pole
    o = np.array([0.0, 0.0, _HZ])
    return helix(o, (0, 0, 1.0), rho, 5.0, 2 * np.pi * f * t, NF_PTS, 0.07, ramp_c=None)


def _wrapping(t):
    return np.stack([_flagellum(0, _coil(t, 0.68)), _flagellum(1, _coil(t, 0.82))])


def _folding(t):  # a twisted pair folded forward along the body's side: beside it, not coiled
    o = _rot_z([0.75, 0.0, _HZ], 2 * np.pi * 30.0 * t)
    return np.stack([_flagellum(n, helix(o, (0, 0, 1.0), HELIX_RADIUS, PITCH,
                                         2 * np.pi * 200.0 * t + n * np.pi, NF_PTS, 0.07))
                     for n in range(2)])


def _whirl_axis(t, f=80.0, tilt_deg=76.0, phase=0.0):
    a = 2 * np.pi * f * t + phase
    th = np.radians(tilt_deg)
    return np.array([np.sin(th) * np.cos(a), np.sin(th) * np.sin(a), -np.cos(th)])


def _overwhirling(t):
    return _coaxial(t, 200.0, HELIX_RADIUS, PITCH, axis=_whirl_axis(t))


def _cylindrical(t):
    out = []
    for n, sgn in enumerate((1.0, -1.0)):
        o = _rot_z([sgn * 0.7, 0.0, _HZ], 2 * np.pi * 60.0 * t)
        out.append(_flagellum(n, helix(o, (0, 0, -1.0), HELIX_RADIUS, PITCH,
                                       2 * np.pi * 150.0 * t, NF_PTS, 0.09)))
    return np.stack(out)


def _repelling(t):
    out = []
    for n, sgn in enumerate((1.0, -1.0)):
        a = _rot_z([sgn * np.sin(np.radians(35)), 0.0, -np.cos(np.radians(35))],
                   2 * np.pi * 20.0 * t)
        o = _rot_z(_HOOK_END[n], 2 * np.pi * 20.0 * t)
        out.append(_flagellum(n, helix(o, a, HELIX_RADIUS, PITCH, sgn * 2 * np.pi * 200 * t,
                                       NF_PTS, 0.09)))
    return np.stack(out)


def _irregular(t):
    f0 = helix(_HOOK_END[0], (0, 0, -1.0), HELIX_RADIUS, PITCH, -2 * np.pi * 80 * t, NF_PTS, 0.09)
    tilt = 100 + 20 * np.sin(2 * np.pi * 23 * t) + 10 * np.sin(2 * np.pi * 61 * t)
    a = _whirl_axis(t, 40.0, tilt, np.pi)
    f1 = helix(_HOOK_END[1], a, HELIX_RADIUS, PITCH, -2 * np.pi * 400 * t, NF_PTS, 0.09)
    return np.stack([_flagellum(0, f0), _flagellum(1, f1)])


def _semi_wrapping(t):
    a = _whirl_axis(t, 60.0, 80.0, np.pi)
    f1 = helix(_HOOK_END[1], a, HELIX_RADIUS, PITCH, -2 * np.pi * 120 * t, NF_PTS, 0.09)
    return np.stack([_flagellum(0, _coil(t, 0.75)), _flagellum(1, f1)])


def _bundling(t, t_end=0.08):  # push pair closing from 15.5 R apart to 1 R: not steady yet
    return _push(t, offset=0.5 * HELIX_RADIUS * (14.5 * (1 - t / t_end) + 1))


# mode: (shape, tau (2,), motor_hz (2,), body_hz, speed)
SHAPES = {
    "jamming": (_jam, (3e-4, 3e-4), (0.0, 0.0), 0.0, 0.0),
    "cylindrical-enveloping": (_cylindrical, (5e-4, 4e-3), (60.0, 300.0), -30.0, -5.0),
    "pull": (_pull, (2.5e-3, 2.5e-3), (150.0, 150.0), -25.0, -20.0),
    "wrapping": (_wrapping, (5e-3, 5e-3), (250.0, 250.0), -40.0, 15.0),
    "folding": (_folding, (-5e-3, -5e-3), (-250.0, -250.0), 30.0, 2.0),
    "overwhirling": (_overwhirling, (-5e-3, -5e-3), (-250.0, -250.0), 40.0, 3.0),
    "push": (_push, (-2.5e-3, -2.5e-3), (-200.0, -200.0), 30.0, 25.0),
    "irregular": (_irregular, (-1e-3, -6e-3), (-80.0, -400.0), 45.0, 5.0),
    "semi-wrapping": (_semi_wrapping, (5e-3, -2e-3), (250.0, -120.0), -20.0, 2.0),
    "repelling": (_repelling, (3e-3, -3e-3), (200.0, -200.0), 0.0, 0.5),
    "transient": (_bundling, (-2.5e-3, -2.5e-3), (-200.0, -200.0), 30.0, 25.0),
}
MODE_TORQUES = {k: v[1] for k, v in SHAPES.items()}


def _energy(t):
    w = np.sin(2 * np.pi * 200.0 * t)
    row = np.array([1.4e-3 * (1 + 0.1 * w), 1.5e-3 * (1 - 0.1 * w), 2e-6, 1e-7])
    return np.stack([row, 0.8 * row])


def _torsion(t):
    s = DS * (np.arange(M - 1) + 0.5)
    return np.stack([-1.0 + 0.2 * np.sin(2 * np.pi * (s - 100 * t)), -0.9 + 0 * s])


def tuft_shape(groups: list[list[int]], *, spin_hz: float = 150.0, offset: float = 1.5,
               radius: float = 0.30, pitch: float = 2.3):
    """shape(t) of a tuft whose flagella form the given ``groups`` (lists of flagellum indices
    covering 0..n-1): each group of k twisted about its own axis behind the body (phases
    2 pi j / k, the pull bundle's helix); groups sit ``offset`` [um] off the body axis, equally
    spaced in azimuth (one group: on the axis), so that different groups are several helix
    radii apart. Each flagellum: a straight hook along -e_z from the pole region, then its
    filament."""
    nf = sum(len(g) for g in groups)
    if sorted(i for g in groups for i in g) != list(range(nf)):
        raise ValueError(f"groups: must cover 0..n-1 once each, got {groups}")
    centres = [np.zeros(2)] if len(groups) == 1 else [
        offset * np.array([np.cos(a), np.sin(a)])
        for a in 2 * np.pi * np.arange(len(groups)) / len(groups)]

    def shape(t):
        psi = 2 * np.pi * spin_hz * t
        Y = np.empty((nf, M, 3))
        for g, c in zip(groups, centres):
            o = np.array([c[0], c[1], _HZ])
            for j, n in enumerate(g):
                base = o + [0.0, 0.0, HOOK]
                hook = base + np.linspace(0.0, HOOK, N_HOOK + 1)[:, None] * [0.0, 0.0, -1.0]
                Y[n] = np.concatenate([hook, helix(o, (0, 0, -1.0), radius, pitch,
                                                   psi + 2 * np.pi * j / len(g), NF_PTS, 0.09)])
        return Y
    return shape


def write_mode_run(path: str | os.PathLike, mode: str, *, t_end: float = 0.08,
                   n_frames: int = 161, tracers: bool = False) -> Path:
    """A run that shows ``mode`` (a key of SHAPES); energies 1.4e-3/1.5e-3 (+-10 %, 200 Hz)
    bending/twist on flagellum 0 and 0.8 x that on flagellum 1, torsion -1 + 0.2 sin(...)."""
    shape, tau, motor, body, speed = SHAPES[mode]
    p0 = np.stack(np.meshgrid(np.linspace(-2, 2, 3), [0.0], np.linspace(-6, -2, 3)),
                  -1).reshape(-1, 3)

    def orbit(t):
        return p0 + np.array([np.sin(600 * t), 0.0, np.cos(600 * t)]) * 0.3
    return write_run(path, shape, t_end=t_end, n_frames=n_frames, tau=tau, motor_hz=motor,
                     body_hz=body, speed=speed, energy=_energy, torsion=_torsion,
                     tracers=orbit if tracers else None)


def write_turn_run(path: str | os.PathLike, *, angle_deg: float = 90.0, t_end: float = 0.06,
                   n_frames: int = 241, speed: float = 25.0) -> Path:
    """A push run whose body axis turns by ``angle_deg`` about e_y between t_end/3 and
    2 t_end/3 (straight swimming before and after)."""
    def orient(t):
        f = np.clip((t - t_end / 3) / (t_end / 3), 0.0, 1.0)
        a = np.radians(angle_deg) * f
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return write_run(path, _push, t_end=t_end, n_frames=n_frames, tau=(-2.5e-3, -2.5e-3),
                     motor_hz=(-200.0, -200.0), body_hz=30.0, speed=speed, orientation=orient,
                     energy=_energy, torsion=_torsion)
