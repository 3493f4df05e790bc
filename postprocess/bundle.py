"""Bundle geometry of the flagella, frame by frame, in the body frame (axis e_z, flagellated
pole at z_pole < 0, "behind the body" = -e_z).

Per frame (arrays over the chosen frames):
  separation (P,)   mean nearest-point distance between two flagella's filaments (points past
                    the hook, symmetric), in units of the intrinsic helix radius; one entry per
                    pair (0,1), (0,2), ...
  tilt (n_F,)       angle [deg] between a flagellum's direction (first filament point -> centroid
                    of its filament points) and -e_z: ~0 behind the body, 90 sideways, 180 folded
                    forward along the body
  bundle_tilt       the same for all filaments together (mean first point -> common centroid)
  wrap (n_F,)       fraction of a flagellum's filament points beside or ahead of the flagellated
                    pole: body z > z_pole + WRAP_MARGIN_FRAC * body length and within
                    WRAP_SHELL_RADII helix radii of the body surface (radially)
  winding           turns of the vector joining corresponding points of flagella 0 and 1 about
                    the bundle's principal axis, along the filaments past the radius ramp (where
                    a bundle has formed; nearer the motors the joining vector is tied to the
                    bases on the body), signed, + right-handed: ~0 for phase-locked
                    side-by-side helices, ~ -(axial length)/pitch for two left-handed helices
                    twisted about a common axis
  winding_per_um    winding / axial extent of that part [turns/um] (1/pitch for a twisted pair)
  coil (n_F,)       turns a flagellum's points beside the body (those counted in wrap) make
                    about the body axis, |Δφ| along s: a filament coiled around the body
                    (wrapping) turns about it, one folded back along its side (folding) does
                    not (its helix about its own axis moves φ by at most ±asin(R/ρ))
  radius, pitch, handedness (n_F,)  helix fitted to each filament (past the ramp) about its own
                    axis (normal to the second differences): circle fit of the projection,
                    pitch = 2 pi |dz/dphi|
"""
from __future__ import annotations

import itertools

import numpy as np

from postprocess.data import RunData

__all__ = ["WRAP_MARGIN_FRAC", "WRAP_SHELL_RADII", "filament_indices", "helix_axis", "fit_helix",
           "winding_number", "frame_geometry", "bundle_series"]

WRAP_MARGIN_FRAC = 0.2   # a point counts as "beside the body" past 20 % of the body length
WRAP_SHELL_RADII = 4.0   # ... and within 4 helix radii of the body surface
MAX_FRAMES = 300         # geometry is evaluated on at most this many frames of a window


def filament_indices(run: RunData) -> tuple[int, int]:
    """(j0, j1): first point past the hook, first point past the radius ramp (2 / sqrt(c) into
    the filament, where r(s) = R (1 - exp(-c s^2)) > 0.98 R; at most 40 % of the filament)."""
    fp = run.flagellum_params()
    ds, M = fp["ds"], run.n_points
    j0 = min(int(np.ceil(fp["hook_length"] / ds - 1e-9)), M - 2)
    ramp = min(2.0 / np.sqrt(fp["ramp_c"]), 0.4 * fp["filament_length"])
    j1 = min(j0 + int(np.ceil(ramp / ds)), M - 8) if M - 8 > j0 else j0
    return j0, max(j0, j1)


def _pca_axis(P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    c = P.mean(axis=0)
    _, _, Vt = np.linalg.svd(P - c, full_matrices=False)
    return c, Vt[0]


def _plane_basis(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    e1 = np.cross(a, [1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.cross(a, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(a, e1)


def helix_axis(P: np.ndarray) -> np.ndarray:
    """Unit axis (3,) of a helix through P (n, 3): the direction normal to all second
    differences X_{j+1} - 2 X_j + X_{j-1} (they point at the axis), i.e. the right singular
    vector of least singular value. Unbiased for partial turns, unlike the principal axis.
    Oriented from P[0] towards P[-1]."""
    dd = P[2:] - 2 * P[1:-1] + P[:-2]
    _, sv, Vt = np.linalg.svd(dd, full_matrices=False)
    a = Vt[-1]
    if len(sv) < 2 or sv[-2] <= 1e-9 * np.linalg.norm(P[-1] - P[0]):  # straight: the chord
        a = P[-1] - P[0]
        a = a / max(np.linalg.norm(a), 1e-300)
    return a if (P[-1] - P[0]) @ a >= 0 else -a


def fit_helix(P: np.ndarray, axis: np.ndarray | None = None) -> dict[str, float]:
    """Helix through points P (n, 3) ordered along the curve: axis (:func:`helix_axis` unless
    given), radius [um] by an algebraic circle fit of the projection, pitch [um] =
    2 pi |dz/dphi| by least squares, handedness +1 right / -1 left, turns. NaN if n < 6."""
    nan = {"radius": np.nan, "pitch": np.nan, "handedness": 0, "turns": np.nan}
    if len(P) < 6:
        return nan
    a = helix_axis(P) if axis is None else np.asarray(axis, float) / np.linalg.norm(axis)
    c = P.mean(axis=0)
    e1, e2 = _plane_basis(a)
    Q = P - c
    x, y, z = Q @ e1, Q @ e2, Q @ a
    A = np.stack([x, y, np.ones_like(x)], 1)
    sol, *_ = np.linalg.lstsq(A, x * x + y * y, rcond=None)
    xc, yc = sol[0] / 2, sol[1] / 2
    r = np.hypot(x - xc, y - yc)
    phi = np.unwrap(np.arctan2(y - yc, x - xc))
    dphi = phi - phi.mean()
    if np.ptp(phi) < 1e-9:
        return dict(nan, radius=float(r.mean()))
    slope = float(dphi @ (z - z.mean()) / (dphi @ dphi))  # dz/dphi
    return {"radius": float(r.mean()), "pitch": float(2 * np.pi * abs(slope)),
            "handedness": int(np.sign(slope)), "turns": float(np.ptp(phi) / (2 * np.pi))}


def winding_number(P0: np.ndarray, P1: np.ndarray, axis: np.ndarray) -> float:
    """Turns of P1_j - P0_j (n, 3) about the unit ``axis`` along j (signed, + right-handed)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    e1, e2 = _plane_basis(a)
    d = P1 - P0
    phi = np.unwrap(np.arctan2(d @ e2, d @ e1))
    return float((phi[-1] - phi[0]) / (2 * np.pi))


def _nearest_mean(A: np.ndarray, B: np.ndarray) -> float:
    d = np.linalg.norm(A[:, None, :] - B[None, :, :], axis=-1)
    return 0.5 * (d.min(axis=1).mean() + d.min(axis=0).mean())


def _coil_turns(P: np.ndarray) -> float:
    """|Δφ| / 2π of points P (k, 3) (body frame, in order along s) about the body axis e_z."""
    if len(P) < 2:
        return 0.0
    phi = np.unwrap(np.arctan2(P[:, 1], P[:, 0]))
    return float(abs(phi[-1] - phi[0]) / (2 * np.pi))


def _tilt(v: np.ndarray) -> float:
    n = np.linalg.norm(v)
    return float(np.degrees(np.arccos(np.clip(-v[2] / n, -1, 1)))) if n > 0 else 0.0


def frame_geometry(Y: np.ndarray, j0: int, j1: int, helix_radius: float,
                   body: dict[str, float]) -> dict[str, object]:
    """Bundle measures of one frame; Y (n_F, M, 3) body-frame flagellar points [um]."""
    nf = Y.shape[0]
    F = Y[:, j0:]
    cen = F.mean(axis=1)
    tilt = [_tilt(cen[n] - F[n, 0]) for n in range(nf)]
    btilt = _tilt(F.reshape(-1, 3).mean(axis=0) - F[:, 0].mean(axis=0))
    rho = np.linalg.norm(F[..., :2], axis=-1)
    beside = (F[..., 2] > body["z_pole"] + WRAP_MARGIN_FRAC * body["length"]) & \
             (rho < body["radius"] + WRAP_SHELL_RADII * helix_radius)
    sep = [_nearest_mean(F[a], F[b]) / helix_radius
           for a, b in itertools.combinations(range(nf), 2)]
    coil = [_coil_turns(F[n, beside[n]]) for n in range(nf)]
    fits = [fit_helix(Y[n, j1:]) for n in range(nf)]
    out = {"tilt": tilt, "bundle_tilt": btilt, "wrap": beside.mean(axis=1).tolist(), "coil": coil,
           "separation": sep, "radius": [f["radius"] for f in fits],
           "pitch": [f["pitch"] for f in fits], "handedness": [f["handedness"] for f in fits],
           "winding": np.nan, "winding_per_um": np.nan}
    if nf >= 2:
        c, a = _pca_axis(F[:2].reshape(-1, 3))
        if (cen[:2].mean(axis=0) - F[:2, 0].mean(axis=0)) @ a < 0:
            a = -a
        B = Y[:2, j1:]
        out["winding"] = winding_number(B[0], B[1], a)
        ext = float(np.ptp(B.reshape(-1, 3) @ a))
        out["winding_per_um"] = out["winding"] / ext if ext > 0 else np.nan
        out["bundle_axis"] = a.tolist()
    return out


def bundle_series(run: RunData, i0: int = 0, i1: int | None = None,
                  max_frames: int = MAX_FRAMES) -> dict[str, np.ndarray]:
    """:func:`frame_geometry` over frames i0..i1 (at most ``max_frames`` evenly spaced), as
    arrays: t (K,), tilt (K, n_F), bundle_tilt (K,), wrap, coil (K, n_F), separation (K, P),
    winding (K,), radius, pitch, handedness (K, n_F)."""
    i1 = run.n_frames - 1 if i1 is None else i1 % run.n_frames
    idx = np.unique(np.linspace(i0, i1, min(max_frames, i1 - i0 + 1)).round().astype(int))
    fp, body = run.flagellum_params(), run.body_params()
    j0, j1 = filament_indices(run)
    Y = run.Xf[idx] - run.C[idx, None, None, :]
    Xb = np.einsum("kji,knpj->knpi", run.R[idx], Y)  # R^T (X - C)
    rows = [frame_geometry(Xb[k], j0, j1, fp["helix_radius"], body) for k in range(len(idx))]
    keys = ("tilt", "bundle_tilt", "wrap", "coil", "separation", "radius", "pitch", "handedness",
            "winding", "winding_per_um")
    out = {k: np.array([r[k] for r in rows], dtype=float) for k in keys}
    out["t"], out["index"] = run.t[idx], idx
    return out
