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

__all__ = ["torque_table", "linear_fits", "draw_mode_map", "MODE_COLOURS"]

MODE_COLOURS = {
    "push": "#1f77b4", "pull": "#d62728", "overwhirling": "#17becf", "wrapping": "#ff7f0e",
    "jamming": "#7f7f7f", "cylindrical-enveloping": "#bcbd22", "irregular": "#9467bd",
    "semi-wrapping": "#8c564b", "repelling": "#2ca02c", "transient": "#ffffff", "error": "#000000",
}


def torque_table(sweep_dir: str | Path) -> list[dict[str, Any]]:
    """Summaries of every finished run of a sweep, sorted by (τ1, τ2)."""
    rows = []
    for case in sorted(Path(sweep_dir).glob("case_*")):
        if not (case / "run.h5").is_file():
            continue
        try:
            s = summarize(case)
        except RunError as exc:
            rows.append({"dir": case.name, "mode": "error", "reason": str(exc)})
            continue
        tau = [float(x) for x in s["motor_torque"]]
        rows.append({"dir": case.name, "tau": tau, "speed_um_per_s": s["speed_um_per_s"],
                     "motor_rate_hz": list(s["motor_rate_hz"]), "body_rate_hz": s["body_rate_hz"],
                     "mode": s["mode"], "reason": s.get("mode_reason", "")})
    return sorted(rows, key=lambda r: tuple(r.get("tau", [np.inf])))


def _fit(x: np.ndarray, y: np.ndarray) -> dict[str, float]:
    A = np.stack([x, np.ones_like(x)], axis=1)
    (slope, icpt), *_ = np.linalg.lstsq(A, y, rcond=None)
    ss_res = float(np.sum((y - (slope * x + icpt)) ** 2))
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    return {"slope": float(slope), "intercept": float(icpt),
            "r2": 1.0 - ss_res / ss_tot if ss_tot > 0 else float("nan"), "n": int(len(x))}


def linear_fits(rows: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, float]]]:
    """Fits per branch ('push': τ < 0, 'pull': τ > 0) of equal-torque runs, x = |τ|."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for branch, sign in (("push", -1), ("pull", +1)):
        sel = [r for r in rows if "tau" in r and np.allclose(r["tau"], r["tau"][0])
               and np.sign(r["tau"][0]) == sign]
        if len(sel) < 3:
            continue
        x = np.array([abs(r["tau"][0]) for r in sel])
        out[branch] = {
            "speed_um_per_s": _fit(x, np.array([r["speed_um_per_s"] for r in sel])),
            "motor_rate_hz": _fit(x, np.array([np.mean(np.abs(r["motor_rate_hz"])) for r in sel])),
            "body_rate_hz": _fit(x, np.array([abs(r["body_rate_hz"]) for r in sel])),
        }
    return out


def draw_mode_map(rows: list[dict[str, Any]], path: str | Path) -> Path:
    """Scatter the modes on the (τ1, τ2) plane, mirrored across τ1 = τ2; returns the PNG path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 5.6))
    seen = set()
    for r in rows:
        if "tau" not in r or len(r["tau"]) < 2:
            continue
        t1, t2 = r["tau"][:2]
        for a, b in {(t1, t2), (t2, t1)}:
            label = r["mode"] if r["mode"] not in seen else None
            seen.add(r["mode"])
            ax.scatter(a, b, s=260, marker="s", c=MODE_COLOURS.get(r["mode"], "#000000"),
                       edgecolors="k", linewidths=0.5, label=label)
    ax.axhline(0, color="0.6", lw=0.5)
    ax.axvline(0, color="0.6", lw=0.5)
    ax.plot([-0.0065, 0.0065], [-0.0065, 0.0065], color="0.6", lw=0.5, ls="--")
    ax.set_xlabel(r"$\tau_1$ [g µm$^2$ s$^{-2}$]  (< 0: CCW)")
    ax.set_ylabel(r"$\tau_2$ [g µm$^2$ s$^{-2}$]")
    ax.set_title("swimming modes (mirrored across τ1 = τ2)")
    ax.legend(fontsize=7, loc="center left", bbox_to_anchor=(1.01, 0.5))
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def report(sweep_dir: str | Path, out: str | Path | None = None) -> dict[str, Any]:
    """Table, fits and (if the sweep varies both torques) the mode-map PNG, as a dict."""
    rows = torque_table(sweep_dir)
    if not rows:
        raise RunError(f"{sweep_dir}: no finished runs (case_*/run.h5)")
    res: dict[str, Any] = {"runs": rows, "fits": linear_fits(rows)}
    if out is not None:
        Path(out).mkdir(parents=True, exist_ok=True)
    if any("tau" in r and not np.allclose(r["tau"], r["tau"][0]) for r in rows):
        res["mode_map_png"] = str(draw_mode_map(rows, Path(out or sweep_dir) / "mode_map.png"))
    if out is not None:
        (Path(out) / "sweep_report.json").write_text(json.dumps(res, indent=2))
    return res
