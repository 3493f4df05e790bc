"""Rendered snapshot of one frame (body surface + flagella as tubes + tracers), pyvista
off-screen. Run in its own process by :func:`postprocess.figures.write_figures` because VTK
without a working GL stack can crash the interpreter:

    python -m postprocess.render RUN_DIR OUT.png [--frame K]
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from postprocess.data import load_run

__all__ = ["render_snapshot"]


def render_snapshot(path: str | os.PathLike, out_png: str | os.PathLike, frame: int = -1,
                    size: tuple[int, int] = (1000, 700)) -> Path:
    """Render frame ``frame`` of the run at ``path`` into ``out_png``; returns the path."""
    import pyvista as pv
    pv.OFF_SCREEN = True
    run = load_run(path, min_frames=1)
    k = frame % run.n_frames
    p = pv.Plotter(off_screen=True, window_size=list(size))
    p.set_background("white")
    if len(run.faces):
        f = np.hstack([np.full((len(run.faces), 1), 3), run.faces]).ravel()
        p.add_mesh(pv.PolyData(run.X_body[k], f), color="indianred", smooth_shading=True)
    else:
        p.add_mesh(pv.PolyData(run.X_body[k]), color="indianred", point_size=6)
    colors = ["gold", "royalblue", "seagreen", "purple", "orange", "gray"]
    for n in range(run.n_flagella):
        line = pv.lines_from_points(run.Xf[k, n])
        p.add_mesh(line.tube(radius=0.04), color=colors[n % len(colors)])
    if run.tracers is not None:
        p.add_mesh(pv.PolyData(run.tracers[k]), color="black", point_size=5,
                   render_points_as_spheres=True)
    p.add_text(f"t = {run.t[k]:.4g} s", font_size=12, color="black")
    p.view_isometric()
    out = Path(out_png)
    p.screenshot(str(out))
    p.close()
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m postprocess.render")
    ap.add_argument("run")
    ap.add_argument("out")
    ap.add_argument("--frame", type=int, default=-1)
    a = ap.parse_args(argv)
    render_snapshot(a.run, a.out, a.frame)
    return 0


if __name__ == "__main__":
    sys.exit(main())
