"""Rendered snapshot of one frame (body surface + flagella as tubes + tracers), pyvista
off-screen. Run in its own process by :func:`postprocess.figures.write_figures` because VTK
without a working GL stack can crash the interpreter:

    python -m postprocess.render RUN_DIR OUT.png [--frame K]
    python -m postprocess.render RUN_DIR OUT.gif --movie [--frames N] [--fps F]

The movie is an animated GIF (PIL), the camera following the body centroid.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

from postprocess.data import load_run

__all__ = ["render_snapshot", "render_movie"]


def _scene(p, run, k: int) -> list:
    """Add frame k's body, flagella and tracers to plotter p; returns the actors."""
    import pyvista as pv
    actors = []
    if len(run.faces):
        f = np.hstack([np.full((len(run.faces), 1), 3), run.faces]).ravel()
        actors.append(p.add_mesh(pv.PolyData(run.X_body[k], f), color="indianred",
                                 smooth_shading=True))
    else:
        actors.append(p.add_mesh(pv.PolyData(run.X_body[k]), color="indianred", point_size=6))
    colors = ["gold", "royalblue", "seagreen", "purple", "orange", "gray"]
    for n in range(run.n_flagella):
        line = pv.lines_from_points(run.Xf[k, n])
        actors.append(p.add_mesh(line.tube(radius=0.04), color=colors[n % len(colors)]))
    if run.tracers is not None:
        actors.append(p.add_mesh(pv.PolyData(run.tracers[k]), color="black", point_size=5,
                                 render_points_as_spheres=True))
    actors.append(p.add_text(f"t = {run.t[k]:.4g} s", font_size=12, color="black"))
    return actors


def render_movie(path: str | os.PathLike, out_gif: str | os.PathLike, n_frames: int = 60,
                 fps: float = 15.0, size: tuple[int, int] = (640, 480)) -> Path:
    """Animated GIF of ``n_frames`` frames evenly spaced over the run, camera following C."""
    import pyvista as pv
    from PIL import Image
    pv.OFF_SCREEN = True
    run = load_run(path, min_frames=1)
    idx = np.unique(np.linspace(0, run.n_frames - 1, max(1, n_frames)).round().astype(int))
    p = pv.Plotter(off_screen=True, window_size=list(size))
    p.set_background("white")
    images = []
    offset = None
    for k in idx:
        actors = _scene(p, run, int(k))
        if offset is None:
            p.view_isometric()
            p.reset_camera()
            offset = np.array(p.camera.position) - np.array(p.camera.focal_point)
        p.camera.focal_point = tuple(run.C[k])
        p.camera.position = tuple(run.C[k] + offset)
        p.render()     # else the screenshot is VTK's last render, with the previous camera
        images.append(Image.fromarray(p.screenshot(return_img=True)))
        for a in actors:
            p.remove_actor(a)
    p.close()
    out = Path(out_gif)
    images[0].save(out, save_all=True, append_images=images[1:], loop=0,
                   duration=int(1000 / fps))
    return out


def render_snapshot(path: str | os.PathLike, out_png: str | os.PathLike, frame: int = -1,
                    size: tuple[int, int] = (1000, 700)) -> Path:
    """Render frame ``frame`` of the run at ``path`` into ``out_png``; returns the path."""
    import pyvista as pv
    pv.OFF_SCREEN = True
    run = load_run(path, min_frames=1)
    k = frame % run.n_frames
    p = pv.Plotter(off_screen=True, window_size=list(size))
    p.set_background("white")
    _scene(p, run, k)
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
    ap.add_argument("--movie", action="store_true", help="animated GIF instead of a PNG")
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--fps", type=float, default=15.0)
    a = ap.parse_args(argv)
    if a.movie:
        render_movie(a.run, a.out, a.frames, a.fps)
    else:
        render_snapshot(a.run, a.out, a.frame)
    return 0


if __name__ == "__main__":
    sys.exit(main())
