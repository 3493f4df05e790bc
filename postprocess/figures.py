"""Standard plots of a run (matplotlib, Agg) and a rendered snapshot (pyvista, off-screen, in a
child process). ``write_figures(path, out_dir)`` returns {name: file} of what was written and
a list of notes for what was skipped (no energies, no tracers, no GL...)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from postprocess import kinematics as kin
from postprocess.bundle import bundle_series
from postprocess.data import RunData, load_run
from postprocess.energies import PARTS, energy_series, torsion_kymograph

__all__ = ["write_figures", "plot_kinematics", "plot_energies", "plot_torsion",
           "plot_trajectory", "plot_bundle", "plot_tracers", "FORMATS"]

FORMATS = ("png", "pdf", "svg")


def _figure(fig: Any, size: tuple[float, float]) -> Any:
    """The Figure (or SubFigure) to draw into: the caller's, or a new one with constrained
    layout. No pyplot: nothing global changes (backend, current figure)."""
    if fig is not None:
        return fig
    from matplotlib.figure import Figure
    return Figure(figsize=size, layout="constrained")


def _panels(fig: Any, ax: Any, n: int, size: tuple[float, float], what: str,
            **subplots: Any) -> tuple[Any, np.ndarray]:
    """(figure, the n Axes to draw into): the caller's ``ax`` (one Axes, or a sequence of n,
    any layout; the figure is theirs), else new subplots of ``fig`` (:func:`_figure`)."""
    if ax is not None:
        axs = np.array(ax, dtype=object).ravel() if np.iterable(ax) else np.array([ax], object)
        if len(axs) != n:
            raise ValueError(f"ax: {what} draws {n} panel(s), got {len(axs)} Axes")
        return axs[0].get_figure(), axs
    fig = _figure(fig, size)
    return fig, np.array(fig.subplots(**subplots), dtype=object).ravel()


def _shade_window(ax: Any, run: RunData) -> None:
    """Shade the averaging window of the summary (the last motor turns, docs/postprocess.md)."""
    i0 = kin.window(run)
    if 0 <= i0 < len(run.t) - 1:
        ax.axvspan(run.t[i0] * 1e3, run.t[-1] * 1e3, color="0.9", zorder=0,
                   label="averaging window")


def plot_kinematics(run: RunData, fig: Any = None, ax: Any = None) -> Any:
    """Speed along the body axis, motor rates, body rate vs time; the summary's averaging
    window shaded. Returns the Figure (drawn into ``fig``, a Figure or SubFigure, or into the
    3 Axes ``ax`` if given)."""
    fig, ax = _panels(fig, ax, 3, (7, 7), "plot_kinematics", nrows=3, ncols=1, sharex=True)
    tm, _, sp = kin.axial_velocity(run)
    ax[0].plot(tm * 1e3, sp, lw=0.8)
    ax[0].set_ylabel("$U$ along axis [µm s$^{-1}$]\n(+ body-first)")
    tm, r = kin.motor_rates(run)
    for n in range(run.n_flagella):
        ax[1].plot(tm * 1e3, r[:, n], lw=0.8, label=f"motor {n + 1}")
    ax[1].set_ylabel("$\\omega_m$ [Hz]\n(+ CW from distal end)")
    tm, wb = kin.body_rates(run)
    ax[2].plot(tm * 1e3, wb, lw=0.8, color="k")
    ax[2].set_ylabel("$\\omega_b$ [Hz]")
    ax[2].set_xlabel("$t$ [ms]")
    for a in ax:
        a.axhline(0, color="gray", lw=0.5)
        _shade_window(a, run)
    ax[1].legend(fontsize=8, loc="best")
    return fig


def plot_energies(run: RunData, fig: Any = None, ax: Any = None) -> Any:
    """Bending, twist, shear, stretch energy of each flagellum and the total vs time (n_F + 1
    panels; ``fig``, ``ax`` as for :func:`plot_kinematics`)."""
    e = energy_series(run)
    nf = run.n_flagella
    fig, ax = _panels(fig, ax, nf + 1, (7, 2.2 * (nf + 1)), "plot_energies", nrows=nf + 1,
                      ncols=1, sharex=True)
    t = e["t"] * 1e3
    for n in range(nf):
        for i, name in enumerate(PARTS):
            ax[n].plot(t, e["per_flagellum"][:, n, i], lw=0.8, label=name)
        ax[n].set_ylabel(f"flagellum {n + 1}\n[g µm$^2$ s$^{{-2}}$]")
    ax[0].legend(fontsize=7, ncol=4, loc="best")
    ax[nf].plot(t, e["total"], color="k", lw=0.8)
    ax[nf].set_ylabel("total (all flagella)\n[g µm$^2$ s$^{-2}$]")
    ax[nf].set_xlabel("$t$ [ms]")
    return fig


def plot_torsion(run: RunData, fig: Any = None, ax: Any = None) -> Any:
    """Kymograph of the torsion Ω3(s, t) of each flagellum: one diverging colour scale shared
    by all panels, white at zero (the sign is the handedness of the local twist); n_F panels,
    ``fig``, ``ax`` as for :func:`plot_kinematics`."""
    nf = run.n_flagella
    fig, ax = _panels(fig, ax, nf, (4 * nf + 1, 4), "plot_torsion", nrows=1, ncols=nf,
                      sharey=True)
    # colour range from the filament (past the hook: the hook's Ω3 is near 0 and would wash out
    # the filament's variation), 99th percentile of |Ω3|
    j0 = int(np.ceil(run.flagellum_params()["hook_length"] / run.flagellum_params()["ds"]))
    body = run.torsion[:, :, j0:] if run.torsion.shape[2] > j0 else run.torsion
    from matplotlib.colors import TwoSlopeNorm
    lo, hi = (float(x) for x in np.percentile(body, [1, 99]))
    tiny = 0.05 * max(abs(lo), abs(hi), 1e-12)
    # zero stays white and each sign gets its full colour range: a left-handed filament is all
    # blue, and where it turns right-handed (overwhirling) it shows red however little it does
    norm = TwoSlopeNorm(vcenter=0.0, vmin=min(lo, -tiny), vmax=max(hi, tiny))
    im = None
    for n in range(nf):
        k = torsion_kymograph(run, n)
        im = ax[n].pcolormesh(k["t"] * 1e3, k["s"], k["omega"].T, shading="nearest",
                              cmap="RdBu_r", norm=norm)
        ax[n].set_xlabel("$t$ [ms]")
        ax[n].set_title(f"flagellum {n + 1}")
    ax[0].set_ylabel("$s$ [µm] (from the motor)")
    fig.colorbar(im, ax=list(ax), label="torsion $\\Omega_3$ [µm$^{-1}$]")
    return fig


def plot_trajectory(run: RunData, fig: Any = None, ax: Any = None) -> Any:
    """Centroid trajectory: the three coordinate projections, coloured by time (3 panels;
    ``fig``, ``ax`` as for :func:`plot_kinematics`)."""
    C, t = run.C, run.t * 1e3
    fig, ax = _panels(fig, ax, 3, (12, 4), "plot_trajectory", nrows=1, ncols=3)
    sc = None
    for a, (i, j, lab) in zip(ax, [(0, 1, "xy"), (0, 2, "xz"), (1, 2, "yz")]):
        sc = a.scatter(C[:, i], C[:, j], c=t, s=4, cmap="viridis")
        a.plot(C[:, i], C[:, j], lw=0.4, color="gray")
        a.set_xlabel(f"${lab[0]}$ [µm]")
        a.set_ylabel(f"${lab[1]}$ [µm]")
        a.set_aspect("equal", adjustable="datalim")
    fig.colorbar(sc, ax=list(ax), label="$t$ [ms]")
    return fig


def plot_bundle(run: RunData, fig: Any = None, ax: Any = None) -> Any:
    """Separation, winding, tilt and wrapped fraction vs time (4 panels; ``fig``, ``ax`` as
    for :func:`plot_kinematics`)."""
    g = bundle_series(run)
    t = g["t"] * 1e3
    fig, ax = _panels(fig, ax, 4, (7, 8), "plot_bundle", nrows=4, ncols=1, sharex=True)
    ax[0].plot(t, g["separation"], lw=0.8)
    ax[0].set_ylabel("separation\n[helix radii]")
    ax[1].plot(t, g["winding"], lw=0.8, color="k")
    ax[1].set_ylabel("winding [turns]")
    tilt, wrap = np.asarray(g["tilt"]).reshape(len(t), -1), np.asarray(g["wrap"]).reshape(len(t), -1)
    for n in range(tilt.shape[1]):
        ax[2].plot(t, tilt[:, n], lw=0.8, label=f"flagellum {n + 1}")
        ax[3].plot(t, wrap[:, n], lw=0.8)
    ax[2].plot(t, g["bundle_tilt"], lw=1.0, color="k", ls="--", label="bundle")
    ax[2].set_ylabel("tilt from $-$axis [deg]")
    ax[2].legend(fontsize=7, loc="best")
    ax[3].set_ylabel("fraction beside body")
    ax[3].set_xlabel("$t$ [ms]")
    for a in ax:
        _shade_window(a, run)
    return fig


def plot_tracers(run: RunData, fig: Any = None, ax: Any = None) -> Any:
    """Tracer paths coloured by time (the paper's fluid-marker picture): (left) projected on
    the lab x-z plane with the last frame's flagella and body; (right) projected on the plane
    normal to the mean body axis, relative to the centroid's path (2 panels; ``fig``, ``ax``
    as for :func:`plot_kinematics`)."""
    P, t = run.tracers, run.t * 1e3
    fig, ax = _panels(fig, ax, 2, (11, 5.5), "plot_tracers", nrows=1, ncols=2)
    for k in range(P.shape[1]):
        ax[0].scatter(P[:, k, 0], P[:, k, 2], c=t, s=2, cmap="viridis")
    ax[0].scatter(P[-1, :, 0], P[-1, :, 2], color="k", s=6)
    for n in range(run.n_flagella):
        ax[0].plot(run.Xf[-1, n, :, 0], run.Xf[-1, n, :, 2], lw=1.5)
    ax[0].plot(run.X_body[-1, :, 0], run.X_body[-1, :, 2], ".", color="indianred", ms=2)
    ax[0].set_xlabel("$x$ [µm]")
    ax[0].set_ylabel("$z$ [µm]")
    a = kin.body_axis(run).mean(axis=0)
    a /= np.linalg.norm(a)
    e1 = np.cross(a, [1.0, 0, 0]) if abs(a[0]) < 0.9 else np.cross(a, [0, 1.0, 0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(a, e1)
    Q = P - run.C[:, None, :]
    sc = None
    for k in range(P.shape[1]):
        sc = ax[1].scatter(Q[:, k] @ e1, Q[:, k] @ e2, c=t, s=2, cmap="viridis")
    ax[1].plot([0], [0], "o", color="indianred")
    ax[1].set_xlabel("$e_1$ [µm] (normal to the body axis)")
    ax[1].set_ylabel("$e_2$ [µm]")
    for x in ax:
        x.set_aspect("equal", adjustable="datalim")
    if sc is not None:
        fig.colorbar(sc, ax=list(ax), label="$t$ [ms]")
    return fig


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=150)
    return path


def _snapshot(run_path: Path, out: Path, frame: int, timeout: float = 120.0,
              movie_frames: int = 0) -> str | None:
    """Render in a child process (a GIF of ``movie_frames`` frames if > 0); None on success,
    else why it failed."""
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parent.parent)
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    try:
        extra = ["--movie", "--frames", str(movie_frames)] if movie_frames else []
        p = subprocess.run([sys.executable, "-m", "postprocess.render", str(run_path), str(out),
                            "--frame", str(frame), *extra], capture_output=True, text=True,
                           timeout=timeout, env=env)
    except subprocess.TimeoutExpired:
        return f"{out.name}: renderer timed out after {timeout:.0f} s"
    if p.returncode != 0 or not out.is_file():
        tail = (p.stderr or "").strip().splitlines()[-1:] or ["no message"]
        return f"{out.name}: renderer failed (exit {p.returncode}: {tail[0][:200]})"
    return None


def write_figures(path: str | os.PathLike, out_dir: str | os.PathLike | None = None, *,
                  snapshot: bool = True, frame: int = -1, movie_frames: int = 0,
                  fmt: str = "png") -> tuple[dict[str, Path], list[str]]:
    """Write the standard figures of the run at ``path`` into ``out_dir`` (default
    RUN_DIR/figures) in format ``fmt`` (png, pdf, svg), and movie.gif of ``movie_frames``
    frames if > 0. Returns ({name: path}, notes)."""
    if fmt not in FORMATS:
        raise ValueError(f"figure format {fmt!r}: one of {', '.join(FORMATS)}")
    run = load_run(path)
    out = Path(out_dir) if out_dir is not None else run.path.parent / "figures"
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    notes: list[str] = []
    written["kinematics"] = _save(plot_kinematics(run), out / f"kinematics.{fmt}")
    written["trajectory"] = _save(plot_trajectory(run), out / f"trajectory.{fmt}")
    if run.n_flagella >= 1:
        written["bundle"] = _save(plot_bundle(run), out / f"bundle.{fmt}")
    if run.energy is not None:
        written["energies"] = _save(plot_energies(run), out / f"energies.{fmt}")
    else:
        notes.append("no energy series: energies.png skipped")
    if run.torsion is not None:
        written["torsion"] = _save(plot_torsion(run), out / f"torsion_kymograph.{fmt}")
    else:
        notes.append("no torsion series: torsion_kymograph.png skipped")
    if run.tracers is not None:
        written["tracers"] = _save(plot_tracers(run), out / f"tracers.{fmt}")
    if snapshot:
        why = _snapshot(run.path, out / "snapshot.png", frame)
        if why is None:
            written["snapshot"] = out / "snapshot.png"
        else:
            notes.append(why)
    if movie_frames > 0:
        why = _snapshot(run.path, out / "movie.gif", frame, timeout=600.0,
                        movie_frames=movie_frames)
        if why is None:
            written["movie"] = out / "movie.gif"
        else:
            notes.append(why)
    return written, notes
