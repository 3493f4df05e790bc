"""Near-wall observables of a swimmer above a no-slip plane z = z0 (docs/wall.md).

Small pure functions of sampled poses (times t (T,), body centroid C (T, 3), body-first axis
a (T, 3) = R e_z); the wall is below the fluid, so "seen from the fluid side" is looking down
−z at the wall (the view of a microscope above a cell on a cover slip's upper surface):

  height        C_z − z0 [µm]
  tilt          the angle of the axis toward the wall, asin(−a_z) [rad]: > 0 nose down
  circle        least-squares (Kåsa) circle through the in-plane path (x, y): centre, radius
  sense         +1 counter-clockwise, −1 clockwise seen from the fluid side (from +z): the sign
                of the angle the path sweeps about the fitted circle's centre
  curvature     sense / radius [1/µm]
  heading rate  the least-squares slope of the unwrapped in-plane azimuth of the axis [rad/s]
                (> 0 counter-clockwise from +z): with the in-plane speed U, the radius U/|rate|
                of the circle the cell would swim; usable on runs too short for a circle fit
"""
from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["height", "tilt", "fit_circle", "swept_angle", "sense", "curvature",
           "heading_rate", "near_wall_summary"]


def height(C: np.ndarray, z0: float) -> np.ndarray:
    """Height of the centroid above the wall (T,) [µm]."""
    return np.asarray(C, float)[:, 2] - float(z0)


def tilt(axis: np.ndarray) -> np.ndarray:
    """Angle (T,) [rad] of the body-first axis toward the wall: asin(−a_z/|a|), > 0 nose down."""
    a = np.asarray(axis, float)
    return np.arcsin(np.clip(-a[:, 2] / np.linalg.norm(a, axis=1), -1.0, 1.0))


def fit_circle(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """(centre (2,), radius) of the least-squares circle x² + y² + D x + E y + F = 0 (Kåsa).

    Needs ≥ 3 points not on one line; a straight path gives a ValueError."""
    xy = np.asarray(xy, float)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 3:
        raise ValueError(f"xy: expected (T >= 3, 2) in-plane positions, got shape {xy.shape}")
    A = np.c_[xy, np.ones(len(xy))]
    b = -(xy ** 2).sum(1)
    (D, E, F), _, rank, _ = np.linalg.lstsq(A, b, rcond=None)
    if rank < 3:
        raise ValueError("xy: the path is straight (no finite circle fits it)")
    centre = -0.5 * np.array([D, E])
    r2 = centre @ centre - F
    if not np.isfinite(r2) or r2 <= 0 or np.sqrt(r2) > 1e6 * np.ptp(xy, axis=0).max():
        raise ValueError("xy: the path is straight (no finite circle fits it)")
    return centre, float(np.sqrt(r2))


def swept_angle(xy: np.ndarray, centre: np.ndarray) -> float:
    """Unwrapped angle [rad] swept by the path about ``centre`` (> 0 counter-clockwise seen
    from +z); insensitive to a small wobble, unlike the heading of the path."""
    d = np.asarray(xy, float) - np.asarray(centre, float)
    phi = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    return float(phi[-1] - phi[0])


def sense(xy: np.ndarray) -> int:
    """+1 counter-clockwise, −1 clockwise seen from the fluid side (+z) about the fitted
    circle's centre; 0 for a straight path."""
    try:
        centre, _ = fit_circle(xy)
    except ValueError:
        return 0
    return int(np.sign(swept_angle(xy, centre)))


def curvature(xy: np.ndarray) -> float:
    """Signed curvature [1/µm] of the fitted circle: sense / radius (0 for a straight path)."""
    try:
        centre, r = fit_circle(xy)
    except ValueError:
        return 0.0
    return float(np.sign(swept_angle(xy, centre))) / r


def heading_rate(t: np.ndarray, axis: np.ndarray) -> float:
    """Slope [rad/s] of the unwrapped azimuth atan2(a_y, a_x) of the axis (least squares)."""
    a = np.asarray(axis, float)
    phi = np.unwrap(np.arctan2(a[:, 1], a[:, 0]))
    return float(np.polyfit(np.asarray(t, float), phi, 1)[0])


def near_wall_summary(t: np.ndarray, C: np.ndarray, axis: np.ndarray, z0: float) -> dict:
    """The near-wall numbers of a window of samples: height and tilt (first, last, mean, drift
    rate), the in-plane sense, curvature and fitted radius (None if the path is straight), the
    heading rate, the net in-plane speed and the radius U/|heading rate|."""
    t = np.asarray(t, float)
    z = height(C, z0)
    th = tilt(axis)
    xy = np.asarray(C, float)[:, :2]
    try:
        centre, radius = fit_circle(xy)
        swept = float(np.degrees(swept_angle(xy, centre)))
    except ValueError:
        radius = swept = None
    span = float(t[-1] - t[0])
    rate = heading_rate(t, axis)
    U = float(np.linalg.norm(xy[-1] - xy[0]) / span) if span > 0 else 0.0
    return {"height_um": {"first": float(z[0]), "last": float(z[-1]), "mean": float(z.mean()),
                          "rate_um_per_s": float((z[-1] - z[0]) / span) if span > 0 else None},
            "tilt_deg": {"first": float(np.degrees(th[0])), "last": float(np.degrees(th[-1])),
                         "mean": float(np.degrees(th.mean()))},
            "sense": sense(xy), "curvature_per_um": curvature(xy), "radius_um": radius,
            "swept_deg": swept, "heading_rate_deg_per_s": float(np.degrees(rate)),
            "inplane_speed_um_per_s": U,
            "radius_from_heading_um": U / abs(rate) if rate != 0 else None}


def run_wall_height(config: dict, z0: float | None = None) -> float:
    """The wall z0 of a run: ``z0`` if given, else the run's [fluid] wall; ValueError if none."""
    if z0 is not None:
        return float(z0)
    wall = ((config.get("params") or {}).get("fluid") or {}).get("wall")
    if wall is None:
        raise ValueError("the run has no [fluid] wall; give the plane's height with --z0")
    return float(wall)


def topview_figure(t: np.ndarray, C: np.ndarray, z0: float, fig: Any = None,
                   ax: Any = None) -> Any:
    """Top view (from the fluid side, +z) of the centroid's path coloured by time, with the
    height above the wall against time. Returns the Figure (drawn into ``fig``, a Figure or
    SubFigure, or into the two Axes ``ax`` if given); no pyplot, the backend untouched."""
    if ax is not None:
        if not np.iterable(ax) or len(ax) != 2:
            raise ValueError("ax: topview_figure draws 2 panels, give 2 Axes")
        a, b = ax
        fig = a.get_figure()
    else:
        if fig is None:
            from matplotlib.figure import Figure
            fig = Figure(figsize=(9, 4), layout="constrained")
        a, b = fig.subplots(1, 2, width_ratios=[1.2, 1])
    sc = a.scatter(C[:, 0], C[:, 1], c=1e3 * t, s=4, cmap="viridis")
    a.plot(C[0, 0], C[0, 1], "k+", ms=10)
    a.set_aspect("equal", adjustable="datalim")
    a.set_xlabel("$x$ [µm]")
    a.set_ylabel("$y$ [µm]")
    a.set_title("centroid seen from the fluid side (+z)")
    fig.colorbar(sc, ax=a, label="$t$ [ms]")
    b.plot(1e3 * t, height(C, z0))
    b.set_xlabel("$t$ [ms]")
    b.set_ylabel("height above the wall [µm]")
    return fig
