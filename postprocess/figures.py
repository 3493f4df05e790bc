"""Standard plots of a run (matplotlib, Agg) and a rendered snapshot (pyvista, off-screen, in a
child process). ``write_figures(path, out_dir)`` returns {name: file} of what was written and
a list of notes for what was skipped (no energies, no tracers, no GL...)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from postprocess import kinematics as kin
from postprocess.bundle import bundle_series
from postprocess.data import RunData, load_run
from postprocess.energies import PARTS, energy_series, torsion_kymograph

__all__ = ["write_figures", "plot_kinematics", "plot_energies", "plot_torsion",
           "plot_trajectory", "plot_bundle", "plot_tracers"]


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    _plt().close(fig)
    return path


def plot_kinematics(run: RunData, path: Path) -> Path:
    """Speed along the body axis, motor rates, body rate vs time."""
    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(7, 7), sharex=True)
    tm, _, sp = kin.axial_velocity(run)
    ax[0].plot(tm * 1e3, sp, lw=0.8)
    ax[0].set_ylabel("speed along axis [µm/s]\n(+ body-first)")
    tm, r = kin.motor_rates(run)
    for n in range(run.n_flagella):
        ax[1].plot(tm * 1e3, r[:, n], lw=0.8, label=f"motor {n + 1}")
    ax[1].set_ylabel("motor rate ω_m [Hz]\n(+ CW from distal end)")
    ax[1].legend(fontsize=8)
    tm, wb = kin.body_rates(run)
    ax[2].plot(tm * 1e3, wb, lw=0.8, color="k")
    ax[2].set_ylabel("body rate ω_b [Hz]")
    ax[2].set_xlabel("t [ms]")
    for a in ax:
        a.axhline(0, color="gray", lw=0.5)
    return _save(fig, path)


def plot_energies(run: RunData, path: Path) -> Path:
    """Bending, twist, shear, stretch energy of each flagellum and the total vs time."""
    plt = _plt()
    e = energy_series(run)
    nf = run.n_flagella
    fig, ax = plt.subplots(nf + 1, 1, figsize=(7, 2.2 * (nf + 1)), sharex=True)
    t = e["t"] * 1e3
    for n in range(nf):
        for i, name in enumerate(PARTS):
            ax[n].plot(t, e["per_flagellum"][:, n, i], lw=0.8, label=name)
        ax[n].set_ylabel(f"flagellum {n + 1}\n[g µm² s⁻²]")
        ax[n].legend(fontsize=7, ncol=4)
    ax[nf].plot(t, e["total"], color="k", lw=0.8)
    ax[nf].set_ylabel("total (all flagella)")
    ax[nf].set_xlabel("t [ms]")
    return _save(fig, path)


def plot_torsion(run: RunData, path: Path) -> Path:
    """Kymograph of the torsion Ω3(s, t) of each flagellum."""
    plt = _plt()
    nf = run.n_flagella
    fig, ax = plt.subplots(1, nf, figsize=(4 * nf, 4), squeeze=False)
    # colour range from the filament (past the hook: the hook's Ω3 is near 0 and would wash out
    # the filament's variation), 1st-99th percentile
    j0 = int(np.ceil(run.flagellum_params()["hook_length"] / run.flagellum_params()["ds"]))
    body = run.torsion[:, :, j0:] if run.torsion.shape[2] > j0 else run.torsion
    vmin, vmax = np.percentile(body, [1, 99])
    if vmax <= vmin:
        vmin, vmax = vmin - 1.0, vmax + 1.0
    for n in range(nf):
        k = torsion_kymograph(run, n)
        im = ax[0, n].pcolormesh(k["t"] * 1e3, k["s"], k["omega"].T, shading="nearest",
                                 cmap="viridis", vmin=vmin, vmax=vmax)
        ax[0, n].set_xlabel("t [ms]")
        ax[0, n].set_ylabel("s [µm] (from the motor)")
        ax[0, n].set_title(f"torsion Ω3, flagellum {n + 1}")
        fig.colorbar(im, ax=ax[0, n], label="µm⁻¹")
    return _save(fig, path)


def plot_trajectory(run: RunData, path: Path) -> Path:
    """Centroid trajectory: the three coordinate projections, coloured by time."""
    plt = _plt()
    C, t = run.C, run.t * 1e3
    fig, ax = plt.subplots(1, 3, figsize=(12, 4))
    for a, (i, j, lab) in zip(ax, [(0, 1, "xy"), (0, 2, "xz"), (1, 2, "yz")]):
        sc = a.scatter(C[:, i], C[:, j], c=t, s=4, cmap="viridis")
        a.plot(C[:, i], C[:, j], lw=0.4, color="gray")
        a.set_xlabel(f"{lab[0]} [µm]")
        a.set_ylabel(f"{lab[1]} [µm]")
        a.set_aspect("equal", adjustable="datalim")
    fig.colorbar(sc, ax=ax, label="t [ms]")
    fig.savefig(path, dpi=120)
    _plt().close(fig)
    return path


def plot_bundle(run: RunData, path: Path) -> Path:
    """Separation, winding, tilt and wrapped fraction vs time."""
    plt = _plt()
    g = bundle_series(run)
    t = g["t"] * 1e3
    fig, ax = plt.subplots(4, 1, figsize=(7, 8), sharex=True)
    ax[0].plot(t, g["separation"], lw=0.8)
    ax[0].set_ylabel("separation\n[helix radii]")
    ax[1].plot(t, g["winding"], lw=0.8, color="k")
    ax[1].set_ylabel("winding [turns]")
    ax[2].plot(t, g["tilt"], lw=0.8)
    ax[2].plot(t, g["bundle_tilt"], lw=1.0, color="k", ls="--", label="bundle")
    ax[2].set_ylabel("tilt from −axis [deg]")
    ax[2].legend(fontsize=7)
    ax[3].plot(t, g["wrap"], lw=0.8)
    ax[3].set_ylabel("fraction beside body")
    ax[3].set_xlabel("t [ms]")
    return _save(fig, path)


def plot_tracers(run: RunData, path: Path) -> Path:
    """Tracer paths coloured by time (the paper's fluid-marker picture): (left) projected on
    the lab x-z plane with the last frame's flagella and body; (right) projected on the plane
    normal to the mean body axis, relative to the centroid's path."""
    plt = _plt()
    P, t = run.tracers, run.t * 1e3
    fig, ax = plt.subplots(1, 2, figsize=(11, 5.5))
    for k in range(P.shape[1]):
        ax[0].scatter(P[:, k, 0], P[:, k, 2], c=t, s=2, cmap="viridis")
    ax[0].scatter(P[-1, :, 0], P[-1, :, 2], color="k", s=6)
    for n in range(run.n_flagella):
        ax[0].plot(run.Xf[-1, n, :, 0], run.Xf[-1, n, :, 2], lw=1.5)
    ax[0].plot(run.X_body[-1, :, 0], run.X_body[-1, :, 2], ".", color="indianred", ms=2)
    ax[0].set_xlabel("x [µm]")
    ax[0].set_ylabel("z [µm]")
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
    ax[1].set_xlabel("e1 [µm] (normal to the body axis)")
    ax[1].set_ylabel("e2 [µm]")
    for x in ax:
        x.set_aspect("equal", adjustable="datalim")
    if sc is not None:
        fig.colorbar(sc, ax=ax, label="t [ms]")
    fig.savefig(path, dpi=120)
    _plt().close(fig)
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
                  snapshot: bool = True, frame: int = -1, movie_frames: int = 0
                  ) -> tuple[dict[str, Path], list[str]]:
    """Write the standard figures of the run at ``path`` into ``out_dir`` (default
    RUN_DIR/figures), and movie.gif of ``movie_frames`` frames if > 0. Returns
    ({name: path}, notes)."""
    run = load_run(path)
    out = Path(out_dir) if out_dir is not None else run.path.parent / "figures"
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    notes: list[str] = []
    written["kinematics"] = plot_kinematics(run, out / "kinematics.png")
    written["trajectory"] = plot_trajectory(run, out / "trajectory.png")
    if run.n_flagella >= 1:
        written["bundle"] = plot_bundle(run, out / "bundle.png")
    if run.energy is not None:
        written["energies"] = plot_energies(run, out / "energies.png")
    else:
        notes.append("no energy series: energies.png skipped")
    if run.torsion is not None:
        written["torsion"] = plot_torsion(run, out / "torsion_kymograph.png")
    else:
        notes.append("no torsion series: torsion_kymograph.png skipped")
    if run.tracers is not None:
        written["tracers"] = plot_tracers(run, out / "tracers.png")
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
