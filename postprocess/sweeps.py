"""Sweep-level analysis: speed and rates vs motor torque, and the (τ1, τ2) mode map.

Reads the run directories of an ``ibsolver sweep`` (``OUT/case_NNNN/run.h5``) through
:func:`postprocess.summary.summarize`, i.e. through ``ibsolver.io.RunReader`` only.

* :func:`torque_table` — one row per run: τ1, τ2, speed, motor rates, body rate, mode.
* :func:`linear_fits` — least-squares lines of speed, mean |motor rate| and body rate against
  τ for the push (τ < 0) and pull (τ > 0) branches of an equal-torque sweep, with R².
* :func:`draw_mode_map` — the (τ1, τ2) plane coloured by mode, mirrored across τ1 = τ2 (a
  sweep with ``symmetric`` runs only τ1 ≤ τ2), as the paper draws it.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from postprocess.data import RunError
from postprocess.summary import summarize

__all__ = ["torque_table", "linear_fits", "mode_map_figure", "speed_torque_figure",
           "draw_mode_map", "MODE_COLOURS"]

MODE_COLOURS = {
    "push": "#1f77b4", "pull": "#d62728", "overwhirling": "#17becf", "wrapping": "#ff7f0e",
    "folding": "#e377c2",
    "jamming": "#7f7f7f", "cylindrical-enveloping": "#bcbd22", "irregular": "#9467bd",
    "semi-wrapping": "#8c564b", "repelling": "#2ca02c", "transient": "#ffffff", "error": "#000000",
}


def torque_table(sweep_dir: str | Path, runs: tuple[str | Path, ...] = ()) -> list[dict[str, Any]]:
    """Summaries of every finished run of a sweep, sorted by (τ1, τ2). ``runs``: further run
    directories (holding run.h5), each replacing the sweep's run of the same torques (a case
    rerun or continued outside the sweep, e.g. with a smaller step or to a later time)."""
    rows = [_row(case, case.name) for case in sorted(Path(sweep_dir).glob("case_*"))
            if (case / "run.h5").is_file()]
    for d in runs:
        if not (Path(d) / "run.h5").is_file():
            raise RunError(f"{d}: no run.h5")
        new = _row(Path(d), str(d))
        rows = [r for r in rows if "tau" not in new or "tau" not in r
                or not np.allclose(r["tau"], new["tau"])] + [new]
    return sorted(rows, key=lambda r: tuple(r.get("tau", [np.inf])))


def _row(case: Path, name: str) -> dict[str, Any]:
    """One run's summary as a row of :func:`torque_table`."""
    try:
        s = summarize(case)
    except RunError as exc:
        return {"dir": name, "mode": "error", "reason": str(exc)}
    tau = [float(x) for x in s["motor_torque"]]
    feats = s.get("mode_features") or {}
    return {"dir": name, "tau": tau, "speed_um_per_s": s["speed_um_per_s"],
            "motor_rate_hz": list(s["motor_rate_hz"]), "body_rate_hz": s["body_rate_hz"],
            "mode": s["mode"], "reason": s.get("mode_reason", ""),
            "bundled": feats.get("bundled"), "steady_state": s.get("steady_state"),
            "t_end": s.get("t_end")}


def _fit(x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    A = np.stack([x, np.ones_like(x)], axis=1)
    (slope, icpt), *_ = np.linalg.lstsq(A, y, rcond=None)
    ss_res = float(np.sum((y - (slope * x + icpt)) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    return {"slope": float(slope), "intercept": float(icpt),
            "r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan"), "n": int(len(x))}


def _branch(rows: list[dict[str, Any]], sign: int, own_mode: str | None,
            fit: bool = True) -> list[dict[str, Any]]:
    """Equal-torque runs with τ of ``sign``; with ``own_mode`` only those classified so; for a
    fit (``fit``) not the jammed ones (stalled motors are off the linear branch)."""
    return [r for r in rows if "tau" in r and np.allclose(r["tau"], r["tau"][0])
            and np.sign(r["tau"][0]) == sign and (own_mode is None or r.get("mode") == own_mode)
            and not (fit and r.get("mode") == "jamming")]


def linear_fits(rows: list[dict[str, Any]], *, own_mode: bool = False
                ) -> dict[str, dict[str, dict[str, float]]]:
    """Fits per branch ('push': τ < 0, 'pull': τ > 0) of equal-torque runs (not jammed), x = |τ|; with
    ``own_mode`` only the runs classified as the branch's mode (the paper fits "the stable push
    and pull modes"), a branch with fewer than three such runs left out."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for branch, sign in (("push", -1), ("pull", +1)):
        sel = _branch(rows, sign, branch if own_mode else None)
        if len(sel) < 3:
            continue
        x = np.array([abs(r["tau"][0]) for r in sel])
        out[branch] = {
            "speed_um_per_s": _fit(x, np.array([r["speed_um_per_s"] for r in sel])),
            "motor_rate_hz": _fit(x, np.array([np.mean(np.abs(r["motor_rate_hz"])) for r in sel])),
            "body_rate_hz": _fit(x, np.array([abs(r["body_rate_hz"]) for r in sel])),
        }
    return out


def mode_map_figure(rows: list[dict[str, Any]], fig: Any = None, title: str | None = None,
                    ax: Any = None) -> Any:
    """The (τ1, τ2) plane with one marker per run, mirrored across τ1 = τ2 as the paper draws
    it: coloured by mode, circles for bundled and squares for unbundled states (the paper's
    convention), hatched grey for runs without a steady state (``transient``) so they stay
    visible. Returns the Figure (drawn into ``fig``, or into the Axes ``ax``, if given); no
    pyplot."""
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    if ax is not None:
        fig = ax.get_figure()
    else:
        if fig is None:
            fig = Figure(figsize=(8.4, 6.0), layout="constrained")
        ax = fig.subplots()
    modes_seen: list[str] = []
    lim = 0.0
    for r in rows:
        if "tau" not in r or len(r["tau"]) < 2:
            continue
        t1, t2 = r["tau"][:2]
        lim = max(lim, abs(t1), abs(t2))
        mode = r["mode"]
        if mode not in modes_seen:
            modes_seen.append(mode)
        bundled = r.get("bundled")
        if bundled is None:          # reports written before the feature was kept: its reason
            bundled = str(r.get("reason", "")).startswith("bundled")
        marker = "o" if bundled else "s"
        style = ({"facecolors": "0.85", "hatch": "////", "edgecolors": "0.3"} if mode == "transient"
                 else {"c": MODE_COLOURS.get(mode, "#000000"), "edgecolors": "k"})
        for a, b in {(t1, t2), (t2, t1)}:
            ax.scatter(a, b, s=220, marker=marker, linewidths=0.6, **style)
    lim = 1.1 * (lim or 1.0)
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_box_aspect(1)             # a square plane (equal limits); plays well with the layout
    ax.axhline(0, color="0.6", lw=0.5)
    ax.axvline(0, color="0.6", lw=0.5)
    ax.plot([-lim, lim], [-lim, lim], color="0.6", lw=0.5, ls="--")
    ax.set_xlabel(r"$\tau_1$ [g µm$^2$ s$^{-2}$]  ($<0$: CCW)")
    ax.set_ylabel(r"$\tau_2$ [g µm$^2$ s$^{-2}$]")
    ax.set_title(title or f"swimming modes of {sum('tau' in r for r in rows)} runs "
                 r"(mirrored across $\tau_1 = \tau_2$)", fontsize=10)
    handles = [Line2D([], [], ls="", marker="s", ms=9, mec="k",
                      mfc=MODE_COLOURS.get(m, "#000000") if m != "transient" else "0.85",
                      label=m + (" (no steady state)" if m == "transient" else ""))
               for m in modes_seen]
    handles += [Line2D([], [], ls="", marker="o", ms=9, mfc="w", mec="k", label="bundled"),
                Line2D([], [], ls="", marker="s", ms=9, mfc="w", mec="k", label="unbundled")]
    # beside the axes, inside the figure (constrained layout makes room): no marker hidden
    ax.legend(handles=handles, fontsize=8, loc="center left", bbox_to_anchor=(1.02, 0.5),
              frameon=False)
    return fig


def speed_torque_figure(rows: list[dict[str, Any]], fig: Any = None, ax: Any = None) -> Any:
    """The paper's Fig. 4 for equal-torque runs: (a) swimming speed and (b) the mean |motor
    rate| and |body rate| against |τ|, push (τ < 0) and pull (τ > 0); filled markers for runs
    in their branch's mode, open for the others (their mode named beside them), least-squares
    lines of the drawn magnitudes through the runs of a branch that are not jammed (three or
    more). ``ax``: two
    Axes to draw into.
    Returns the Figure; no pyplot."""
    from matplotlib.figure import Figure
    if ax is not None:
        axs = list(ax)
        fig = axs[0].get_figure()
    else:
        fig = fig or Figure(figsize=(10.0, 4.2), layout="constrained")
        axs = list(fig.subplots(1, 2))
    colour = {"push": MODE_COLOURS["push"], "pull": MODE_COLOURS["pull"]}
    series = ((0, "speed", "o", lambda r: abs(r["speed_um_per_s"])),
              (1, "motors", "o", lambda r: float(np.mean(np.abs(r["motor_rate_hz"])))),
              (1, "body", "^", lambda r: abs(r["body_rate_hz"])))
    for branch, sign in (("push", -1), ("pull", +1)):
        sel = _branch(rows, sign, None, fit=False)
        if not sel:
            continue
        fit = np.array([r.get("mode") != "jamming" for r in sel])
        x = np.array([abs(r["tau"][0]) for r in sel])
        for k, label, marker, value in series:
            y = np.array([value(r) for r in sel])
            own = np.array([r.get("mode") == branch for r in sel])
            c = colour[branch]
            axs[k].scatter(x[own], y[own], marker=marker, color=c, edgecolors="k", zorder=3,
                           label=f"{branch} {label}" if k else branch)
            axs[k].scatter(x[~own], y[~own], marker=marker, facecolors="w", edgecolors=c,
                           zorder=3)
            if k == 0:                         # the other modes named once, in (a)
                for xi, yi, r in zip(x[~own], y[~own], [r for r, o in zip(sel, own) if not o]):
                    axs[k].annotate(r.get("mode", "?"), (xi, yi), fontsize=7, color="0.3",
                                    xytext=(4, -9), textcoords="offset points")
            if fit.sum() >= 3:                 # the least-squares line of what is drawn
                f = _fit(x[fit], y[fit])
                xs = np.linspace(0.0, x.max() * 1.05, 2)
                axs[k].plot(xs, f["slope"] * xs + f["intercept"], color=c, lw=1,
                            ls="-" if marker == "o" else "--")
    axs[0].scatter([], [], marker="o", facecolors="w", edgecolors="0.3",
                   label="open: another mode (named)")
    axs[0].set_ylabel(r"$|U|$ [µm s$^{-1}$]")
    axs[1].set_ylabel(r"$|\omega_m|$, $|\omega_b|$ [Hz]")
    from matplotlib.ticker import MaxNLocator
    for a, t in zip(axs, ("(a) swimming speed", "(b) motor (●) and body (▲) rates")):
        a.xaxis.set_major_locator(MaxNLocator(5))
        a.set_xlabel(r"$|\tau|$ [g µm$^2$ s$^{-2}$]")
        a.set_xlim(left=0)
        a.set_ylim(bottom=0)
        a.set_title(t, fontsize=10, loc="left")
        a.legend(fontsize=8, loc="upper left")
    return fig


def draw_mode_map(rows: list[dict[str, Any]], path: str | Path) -> Path:
    """:func:`mode_map_figure` written to ``path`` (format from its suffix); returns the path."""
    path = Path(path)
    mode_map_figure(rows).savefig(path, dpi=150)
    return path


def report(sweep_dir: str | Path, out: str | Path | None = None,
           runs: tuple[str | Path, ...] = ()) -> dict[str, Any]:
    """Table, fits and (if the sweep varies both torques) the mode-map PNG, as a dict; ``runs``
    replace the sweep's runs of the same torques (:func:`torque_table`)."""
    rows = torque_table(sweep_dir, runs)
    if not rows:
        raise RunError(f"{sweep_dir}: no finished runs (case_*/run.h5)")
    res: dict[str, Any] = {"runs": rows, "fits": linear_fits(rows)}
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
    if any("tau" in r and not np.allclose(r["tau"], r["tau"][0]) for r in rows):
        res["mode_map_png"] = str(draw_mode_map(rows, Path(out or sweep_dir) / "mode_map.png"))
    if sum("tau" in r and np.allclose(r["tau"], r["tau"][0]) for r in rows) >= 3:
        path = Path(out or sweep_dir) / "speed_torque.png"
        speed_torque_figure(rows).savefig(path, dpi=150)
        res["speed_torque_png"] = str(path)
    res["fits_own_mode"] = linear_fits(rows, own_mode=True)
    if out is not None:
        (Path(out) / "sweep_report.json").write_text(json.dumps(res, indent=2))
    return res
