"""The pull swimmer at the wall with the steric contact (issue 17 part 2, docs/wall.md
"The pull at the wall with the contact"): how close the flagella come to the wall, how long and
how hard they touch it, and whether the two flagella come together (a bundle), in windows.

    python benchmarks/wall_contact_pull.py RUN [--window 0.02] [--phases T0 T1 ...]
                                               [--json OUT.json] [--plot OUT.png]

RUN: a run directory (run.h5) of a case with ``[fluid] wall``. Per frame: the lowest flagellar
point and body marker above the wall, the flagellar points within the contact range D, the wall
contact's force on the fluid (the ``wall_force`` diagnostic), the filaments' separation
(postprocess.bundle, in helix radii); per window their extremes and means, and the speed
along the body axis from the centroid's displacement; per phase [T_k, T_k+1] (``--phases``) the
near-wall observables of postprocess.wall and the mode classifier's summary (postprocess
summary --since T_k --until T_k+1: its speed, rates and mode are means over the phase's last 5
motor turns).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from ibsolver import io  # noqa: E402
from postprocess.bundle import bundle_series  # noqa: E402
from postprocess.data import load_run, truncate  # noqa: E402
from postprocess.summary import jsonable, summarize_run  # noqa: E402
from postprocess.wall import near_wall_summary  # noqa: E402


def gaps(Xf: np.ndarray, Xb: np.ndarray, z0: float) -> tuple[np.ndarray, np.ndarray]:
    """Lowest flagellar point and lowest body marker above the wall z0, per frame (T,) [µm]."""
    return Xf[..., 2].reshape(len(Xf), -1).min(axis=1) - z0, Xb[..., 2].min(axis=1) - z0


def in_contact(Xf: np.ndarray, z0: float, D: float) -> np.ndarray:
    """Number of flagellar points within D of the wall, per frame (T,)."""
    return (Xf[..., 2].reshape(len(Xf), -1) - z0 < D).sum(axis=1)


def axial_speed(t: np.ndarray, C: np.ndarray, R: np.ndarray) -> float:
    """Mean centroid velocity along the body-first axis over the samples [µm/s]."""
    a = R[:, :, 2].mean(axis=0)
    return float((C[-1] - C[0]) @ (a / np.linalg.norm(a)) / (t[-1] - t[0]))


def windows(t, lo_f, lo_b, n_on, fw, sep, C, R, width):
    out = []
    for t0 in np.arange(0.0, t[-1] - 0.5 * width + 1e-12, width):
        m = (t >= t0 - 1e-12) & (t <= t0 + width + 1e-12)
        if m.sum() < 3:
            continue
        out.append({"t0": round(float(t0), 6), "t1": round(float(min(t0 + width, t[-1])), 6),
                    "lowest_flagellum_um": {"min": float(lo_f[m].min()), "mean": float(lo_f[m].mean())},
                    "lowest_body_um": float(lo_b[m].min()),
                    "frames_in_contact": float((n_on[m] > 0).mean()),
                    "points_in_contact_max": int(n_on[m].max()),
                    "wall_force": {"max": float(fw[m].max()), "mean": float(fw[m].mean())},
                    "separation_helix_radii": float(np.nanmean(sep(t0, t0 + width))),
                    "speed_um_per_s": axial_speed(t[m], C[m], R[m])})
    return out


def phase(run, t0: float, t1: float, z0: float) -> dict:
    """Near-wall observables over [t0, t1] and the classifier's summary of that episode."""
    k = (run.t >= t0 - 1e-9) & (run.t <= t1 + 1e-9)
    s = summarize_run(truncate(run, t1, t0))
    b = s["bundle"]
    return {"t0": t0, "t1": t1, "near_wall": near_wall_summary(run.t[k], run.C[k],
                                                                run.R[k][:, :, 2], z0),
            "speed_um_per_s": s["speed_um_per_s"], "motor_rate_hz": s["motor_rate_hz"],
            "body_rate_hz": s["body_rate_hz"], "mode": s["mode"], "mode_reason": s["mode_reason"],
            "separation_helix_radii": b["separation_helix_radii"],
            "bundled_fraction": b["bundled_fraction"], "n_bundles": b["n_bundles"],
            "flagella_tilt_deg": b["tilt_deg"], "summary_window": s["window"]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run")
    ap.add_argument("--window", type=float, default=0.02, help="window width [s]")
    ap.add_argument("--phases", type=float, nargs="*", default=[],
                    help="phase boundaries [s] for the near-wall and mode summaries")
    ap.add_argument("--z0", type=float, default=None,
                    help="the plane for a run without a wall (a free-space control): its "
                         "gaps are measured from it, its wall force is 0")
    ap.add_argument("--json")
    ap.add_argument("--plot")
    a = ap.parse_args(argv)
    run = load_run(a.run)
    cfg = run.config.get("params", {})
    wall = cfg["fluid"].get("wall")
    if (wall is None) == (a.z0 is None):
        ap.error("--z0: give it for a run without a wall (only then)")
    z0 = float(a.z0 if wall is None else wall)
    D = float(cfg["swimmer"]["repulsion"]["range"])
    C_ = float(cfg["swimmer"]["repulsion"]["strength"])
    with io.RunReader(Path(a.run) / "run.h5" if Path(a.run).is_dir() else a.run) as r:
        fw = r.series("wall_force") if wall is not None else np.zeros(r.n_frames)
    lo_f, lo_b = gaps(run.Xf, run.X_body, z0)
    n_on = in_contact(run.Xf, z0, D)
    bs = bundle_series(run, max_frames=400)
    sep_t, sep = bs["t"], np.nanmean(bs["separation"], axis=1)

    def sep_in(t0, t1):
        m = (sep_t >= t0 - 1e-12) & (sep_t <= t1 + 1e-12)
        return sep[m] if m.any() else np.array([np.nan])

    first = np.flatnonzero(n_on > 0)
    res = {"run": str(a.run), "z0_um": z0, "range_um": D, "strength": C_, "t_end": float(run.t[-1]),
           "first_contact_s": float(run.t[first[0]]) if first.size else None,
           "frames_in_contact": float((n_on > 0).mean()),
           "lowest_flagellum_um": float(lo_f.min()), "lowest_body_um": float(lo_b.min()),
           "crossed": bool(lo_f.min() <= 0 or lo_b.min() <= 0),
           "wall_force_max": float(fw.max()), "wall_force_max_over_C": float(fw.max() / C_),
           "windows": windows(run.t, lo_f, lo_b, n_on, fw, sep_in, run.C, run.R, a.window),
           "phases": [phase(run, t0, t1, z0) for t0, t1 in zip(a.phases, a.phases[1:])]}
    text = json.dumps(jsonable(res), indent=1)
    print(text)
    if a.json:
        Path(a.json).write_text(text + "\n")
    if a.plot:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
        ax[0].plot(run.t * 1e3, lo_f, lw=0.8, label="lowest flagellar point")
        ax[0].axhline(D, color="k", ls="--", lw=0.8, label=f"contact range D = {D:g} µm")
        ax[0].set_yscale("log")
        ticks = [0.02, 0.05, 0.1, 0.2, 0.5, 1, 2]
        ax[0].set_yticks(ticks, [f"{v:g}" for v in ticks])
        ax[0].set_ylabel("height above the wall [µm]")
        ax[0].legend(fontsize=8)
        ax[1].plot(run.t * 1e3, fw / C_, lw=0.8)
        ax[1].set_ylabel("wall contact force / C")
        ax[2].plot(sep_t * 1e3, sep, lw=0.8)
        ax[2].set_ylabel("filament separation\n[helix radii]")
        ax[2].set_xlabel("t [ms]")
        what = "at the wall with the steric contact" if wall is not None else \
            f"in free space, heights from the plane z = {z0:g}"
        fig.suptitle(f"pull {what} ({Path(a.run).name})", fontsize=10)
        fig.tight_layout()
        fig.savefig(a.plot, dpi=120)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
