"""The flow view of a run, pyvista off-screen: body, flagella as tubes at their effective radius
coloured by torsion, a plane of |u| when the run wrote a velocity field, tracers.

    python -m postprocess view RUN [--out DIR] [--frame K] [--movie] [--frames N] [--fps F]

writes ``DIR/view_<step>.png`` (default DIR = RUN/view, frame K = the last) and, with
``--movie``, ``DIR/view.mp4`` (H.264 through the ffmpeg that the imageio-ffmpeg package ships)
of N frames spread over the run, the camera following the body.

* flagella: one tube per flagellum along its points at the filament's effective radius
  0.61 ε (ε: the flagellar blob width, ``static/eps``; a line of regularised Stokeslets acts
  as a slender filament of that radius, docs/parameters.md; 0.061 µm, the default swimmer's,
  for a file without ``static/eps``), coloured by the torsion Ω3
  (``frames/torsion``, half points averaged onto the points) on a diverging map (blue −, red +)
  symmetric about 0, one colour scale for every frame of a movie;
* body: the triangulated surface (``static/faces``) on the body markers;
* |u|: the ``velocity`` field snapshot at or before the frame's time; a plane is shown as it
  is, a box is sliced through the body centroid normal to y; one colour scale for all frames,
  up to the 98th percentile of |u| (the regularised flow peaks on the markers themselves);
* tracers: black points.

Rendering runs in the calling process; :func:`main` is what ``python -m postprocess view``
calls (VTK without a working GL stack can kill the interpreter, so tests call it through a
subprocess).
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ibsolver.io import RunReader
from ibsolver.io.vtk import half_to_points
from postprocess.data import RunError, run_file

__all__ = ["ViewData", "load_view", "render_view_png", "render_view_movie"]

EFFECTIVE_RADIUS_PER_EPS = 0.61   # docs/parameters.md, "Regularization ε"
TORSION_CMAP = "RdBu_r"       # diverging: the sign of Ω3 matters (left-handed helix: < 0)
SPEED_CMAP = "viridis"
SPEED_PERCENTILE = 98.0       # top of the |u| scale: this percentile of all snapshots' values
PLANE_OPACITY = 0.6           # the flagella behind the plane stay visible


@dataclass
class ViewData:
    """What the view needs of a run, read once through :class:`ibsolver.io.RunReader`."""

    t: np.ndarray                  # (T,) [s]
    steps: np.ndarray              # (T,)
    C: np.ndarray                  # (T, 3) [um]
    X_body: np.ndarray | None      # (T, n_B, 3) [um]
    faces: np.ndarray | None       # (n_T, 3)
    Xf: np.ndarray                 # (T, n_F, M, 3) [um]
    torsion: np.ndarray | None     # (T, n_F, M) [um^-1] on the points
    radius: float                  # tube radius [um]
    tracers: np.ndarray | None     # (T, K, 3) [um]
    field_t: np.ndarray | None     # (T_f,) [s]
    fields: list | None            # FieldFrame per snapshot (velocity)

    def field_at(self, k: int):
        """The velocity snapshot at or before frame k's time (None if none)."""
        if self.field_t is None:
            return None
        j = int(np.searchsorted(self.field_t, self.t[k] * (1 + 1e-12), side="right")) - 1
        return self.fields[max(j, 0)]


def load_view(path: str | os.PathLike) -> ViewData:
    p = run_file(path)
    with RunReader(p) as r:
        if r.n_frames == 0:
            raise RunError(f"{p}: no complete frame to show")
        if "X_flagella" not in r.keys:
            raise RunError(f"{p}: no flagella in this run")
        lay = r.layout
        Xf = r.series("X_flagella")
        tors = half_to_points_series(r.series("torsion")) if "torsion" in r.keys else None
        eps = r.static("eps") if "eps" in r.static_names else None
        radius = EFFECTIVE_RADIUS_PER_EPS * float(np.median(eps[lay["n_body"]:])) \
            if eps is not None else EFFECTIVE_RADIUS_PER_EPS * 0.1   # default swimmer's eps_F
        has_body = "X_body" in r.keys and "faces" in r.static_names
        fields = ft = None
        if "velocity" in r.field_names and len(r.field_times("velocity")):
            ft = r.field_times("velocity")
            fields = [r.field("velocity", k) for k in range(len(ft))]
        return ViewData(t=r.times, steps=r.steps, C=r.series("C") if "C" in r.keys
                        else Xf[:, :, 0].mean(axis=1), X_body=r.series("X_body") if has_body
                        else None, faces=r.static("faces") if has_body else None, Xf=Xf,
                        torsion=tors, radius=radius,
                        tracers=r.series("tracers") if "tracers" in r.keys else None,
                        field_t=ft, fields=fields)


def half_to_points_series(h: np.ndarray) -> np.ndarray:
    """(T, n_F, M-1) -> (T, n_F, M), see :func:`ibsolver.io.vtk.half_to_points`."""
    T, nf, m1 = h.shape
    return half_to_points(h.reshape(T * nf, m1)).reshape(T, nf, m1 + 1)


def _speed_slice(fr, centre: np.ndarray):
    """|u| of a field snapshot as pyvista ImageData: the plane itself, or a slice of a box
    through ``centre`` normal to y."""
    import pyvista as pv
    g = pv.ImageData(dimensions=fr.shape, spacing=tuple(fr.spacing), origin=tuple(fr.origin))
    g.point_data["|u|"] = np.linalg.norm(fr.values, axis=-1).ravel(order="F")
    if min(fr.shape) == 1:
        return g
    return g.slice(normal="y", origin=tuple(centre))


class _Scene:
    """A plotter with the view's fixed colour scales; :meth:`show` draws frame k."""

    def __init__(self, v: ViewData, size: tuple[int, int], frames: np.ndarray) -> None:
        import pyvista as pv
        pv.OFF_SCREEN = True
        self.v = v
        self.p = pv.Plotter(off_screen=True, window_size=list(size))
        self.p.set_background("white")
        tmax = float(np.abs(v.torsion[frames]).max()) if v.torsion is not None else 0.0
        self.tclim = (-tmax, tmax) if tmax > 0 else (-1.0, 1.0)
        self.uclim = None
        if v.fields is not None:
            # the regularised flow peaks on the markers themselves (grid points inside the
            # body or on a flagellum): a scale to the max would leave the plane one colour
            speeds = np.concatenate([np.linalg.norm(f.values, axis=-1).ravel() for f in v.fields])
            umax = float(np.percentile(speeds, SPEED_PERCENTILE))
            self.uclim = (0.0, umax if umax > 0 else 1.0)
        self.actors: list = []
        self.offset = None

    def show(self, k: int) -> None:
        import pyvista as pv
        p, v = self.p, self.v
        for a in self.actors:
            p.remove_actor(a)
        self.actors = []
        bar = dict(vertical=True, position_x=0.86, width=0.06, height=0.38, color="black",
                   title_font_size=14, label_font_size=12, fmt="%.3g")
        if v.X_body is not None:
            tri = np.hstack([np.full((len(v.faces), 1), 3), v.faces]).ravel()
            self.actors.append(p.add_mesh(pv.PolyData(v.X_body[k], tri), color="lightgray",
                                          smooth_shading=True))
        for n in range(v.Xf.shape[1]):
            line = pv.lines_from_points(v.Xf[k, n])
            kw = {}
            if v.torsion is not None:
                line.point_data["torsion"] = v.torsion[k, n]
                kw = dict(scalars="torsion", cmap=TORSION_CMAP, clim=self.tclim,
                          scalar_bar_args=dict(bar, title="torsion [1/µm]", position_y=0.55),
                          show_scalar_bar=n == 0)
            else:
                kw = dict(color="goldenrod")
            self.actors.append(p.add_mesh(line.tube(radius=v.radius, n_sides=16),
                                          smooth_shading=True, **kw))
        fr = v.field_at(k)
        if fr is not None:
            self.actors.append(p.add_mesh(_speed_slice(fr, v.C[k]), scalars="|u|",
                                          cmap=SPEED_CMAP, clim=self.uclim,
                                          opacity=PLANE_OPACITY,
                                          scalar_bar_args=dict(bar, title="flow speed [µm/s]",
                                                               position_y=0.08)))
        if v.tracers is not None:
            self.actors.append(p.add_mesh(pv.PolyData(v.tracers[k]), color="black",
                                          point_size=6, render_points_as_spheres=True))
        self.actors.append(p.add_text(f"t = {v.t[k] * 1e3:.3f} ms   step {int(v.steps[k])}",
                                      font_size=11, color="black"))
        if self.offset is None:          # first frame: fit, then keep the distance and angle
            p.view_xz() if fr is not None and min(fr.shape) == 1 else p.view_isometric()
            p.reset_camera()
            p.camera.zoom(1.1)
            self.offset = np.array(p.camera.position) - np.array(p.camera.focal_point)
        p.camera.focal_point = tuple(v.C[k])
        p.camera.position = tuple(v.C[k] + self.offset)

    def image(self) -> np.ndarray:
        return self.p.screenshot(return_img=True)

    def close(self) -> None:
        self.p.close()


def render_view_png(path: str | os.PathLike, out_dir: str | os.PathLike, frame: int = -1,
                    size: tuple[int, int] = (1024, 768)) -> Path:
    """``out_dir/view_<step>.png`` of frame ``frame``; returns its path."""
    v = load_view(path)
    k = frame % len(v.t)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sc = _Scene(v, size, np.array([k]))
    try:
        sc.show(k)
        png = out / f"view_{int(v.steps[k]):06d}.png"
        sc.p.screenshot(str(png))
    finally:
        sc.close()
    return png


def render_view_movie(path: str | os.PathLike, out_dir: str | os.PathLike, n_frames: int = 60,
                      fps: float = 15.0, size: tuple[int, int] = (960, 720)) -> Path:
    """``out_dir/view.mp4``: ``n_frames`` frames spread evenly over the run (H.264, yuv420p;
    the size is rounded down to multiples of 16 for the encoder); returns its path."""
    import imageio_ffmpeg
    v = load_view(path)
    idx = np.unique(np.linspace(0, len(v.t) - 1, max(1, n_frames)).round().astype(int))
    size = (size[0] // 16 * 16, size[1] // 16 * 16)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mp4 = out / "view.mp4"
    sc = _Scene(v, size, idx)
    writer = imageio_ffmpeg.write_frames(str(mp4), size, fps=fps, codec="libx264",
                                         pix_fmt_out="yuv420p", macro_block_size=16,
                                         ffmpeg_log_level="error")
    writer.send(None)
    try:
        for k in idx:
            sc.show(int(k))
            img = sc.image()
            writer.send(np.ascontiguousarray(img[:size[1], :size[0], :3]))
    finally:
        writer.close()
        sc.close()
    return mp4
