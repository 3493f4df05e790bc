"""The flow view of a run, pyvista off-screen: body, flagella as tubes at their effective radius
coloured by torsion, |u| on a plane through the body axis that moves with the cell,
streamlines of the in-plane velocity, tracers.

    python -m postprocess view RUN [--out DIR] [--frame K] [--flow lab|swimmer|body]
                                   [--movie] [--frames N] [--fps F]

writes ``DIR/view_<step>.png`` (default DIR = RUN/view; frame K, default the last frame that
has a velocity snapshot, else the last) and, with ``--movie``, ``DIR/view.mp4`` (H.264 through
the ffmpeg that the imageio-ffmpeg package ships) of N frames spread over the run.

* flagella: one tube per flagellum along its points at the filament's effective radius
  0.61 ε (ε: the flagellar blob width, ``static/eps``; a line of regularised Stokeslets acts
  as a slender filament of that radius, docs/parameters.md; 0.061 µm, the default swimmer's,
  for a file without ``static/eps``), coloured by the torsion Ω3
  (``frames/torsion``, half points averaged onto the points) on a diverging map (blue −, red +)
  symmetric about 0, one colour scale for every frame of a movie;
* body: the triangulated surface (``static/faces``) on the body markers;
* the plane (:func:`plane_of`), from the ``velocity`` snapshot at or before the frame's time:
  a field written on a plane is shown as it is (it moves with the cell when written with
  ``[output.field] follow_body = true``); a box is sampled on the plane through the centroid
  spanned by the body's R e_x and R e_z (through the axis and, for the two-flagella swimmer,
  both motors), so it co-moves with the cell whether the box followed the body or not. The
  velocity drawn is chosen by ``flow`` (:func:`relative_velocity`): ``"lab"`` (default) the
  lab-frame u, the flow the cell drives, as measured flow fields of swimming bacteria are
  drawn (centred on the cell, lab frame: a pusher's force dipole shows); ``"swimmer"`` u − V,
  in the frame translating with the centroid; ``"body"`` u − (V + Ω × (x − C)), the flow seen
  by the rigid body (zero on its surface), V and Ω from the trajectory
  (:func:`rigid_velocity`). Its speed is on a logarithmic colour scale, the same for all
  frames, from the 2nd to the 98th percentile over all snapshots (the regularised flow peaks
  on the markers themselves and decays as 1/r² away from the cell: a linear scale leaves most
  of the plane one colour);
* streamlines (:func:`streamlines_on`) of that velocity's in-plane part (w − (w·n) n),
  seeded on a grid over the plane outside the body (with a margin), integrated both ways,
  drawn white;
* tracers: black points.

When the plane moves with the cell the camera does too: it looks along the plane's normal with
the body axis up, so the cell stays put in the picture and the flow turns around it; for a
plane fixed in the lab the camera looks along its normal and follows the centroid.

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
from ibsolver.rotations import rotation_vector
from postprocess.data import RunError, run_file

__all__ = ["ViewData", "Plane", "load_view", "plane_of", "seeds_on", "streamlines_on",
           "rigid_velocity", "relative_velocity", "FLOWS", "movie_frames", "render_view_png",
           "render_view_movie"]

EFFECTIVE_RADIUS_PER_EPS = 0.61   # docs/parameters.md, "Regularization ε"
TORSION_CMAP = "RdBu_r"       # diverging: the sign of Ω3 matters (left-handed helix: < 0)
SPEED_CMAP = "viridis"
SPEED_PERCENTILES = (2.0, 98.0)   # the |u| scale (logarithmic): these percentiles of all snapshots' values
PLANE_OPACITY = 0.75          # the flagella behind the plane stay visible
MAX_PLANE_POINTS = 200        # per side of a plane sampled from a box
SEEDS = (9, 13)               # streamline seed grid over the plane (along e1, e2)
SEED_MARGIN = 0.3             # µm: no seed within this of the body surface
LINE_LIFT = 0.02              # µm: streamlines drawn this far in front of the plane (no z-fight)
SCALE_BAR = 2.0               # µm
FLOWS = ("lab", "swimmer", "body")   # the velocity drawn: relative_velocity
FLOW = "lab"                  # the default: the flow the cell drives, lab frame
# what the caption and the colour bar say of each (VTK's font: no Greek, no "|")
FLOW_CAPTION = {"lab": "lab-frame velocity u",
                "swimmer": "u - V: the frame translating with the cell",
                "body": "u - (V + W x (x - C)): the flow seen by the rigid body"}
FLOW_BAR = {"lab": "flow speed [µm/s], log", "swimmer": "relative speed [µm/s], log",
            "body": "relative speed [µm/s], log"}


@dataclass
class ViewData:
    """What the view needs of a run, read once through :class:`ibsolver.io.RunReader`."""

    t: np.ndarray                  # (T,) [s]
    steps: np.ndarray              # (T,)
    C: np.ndarray                  # (T, 3) [um]
    R: np.ndarray | None           # (T, 3, 3) body -> lab
    X_body: np.ndarray | None      # (T, n_B, 3) [um]
    faces: np.ndarray | None       # (n_T, 3)
    capsule: tuple | None          # (total length, radius) [um] of the body, from static/Z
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

    def rigid_at(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(V, Ω) of the body at frame k (:func:`rigid_velocity`); no rotation for a run
        without R."""
        R = np.broadcast_to(np.eye(3), (len(self.t), 3, 3)) if self.R is None else self.R
        return rigid_velocity(self.t, self.C, R, k)

    def frame_at(self, t: float) -> int:
        """The frame nearest in time to t."""
        if len(self.t) == 1:
            return 0
        j = int(np.clip(np.searchsorted(self.t, t), 1, len(self.t) - 1))
        return j - 1 if abs(self.t[j - 1] - t) <= abs(self.t[j] - t) else j

    def field_frames(self) -> np.ndarray:
        """The frames nearest in time to each velocity snapshot (unique, ascending); all
        frames for a run without a field."""
        if self.field_t is None:
            return np.arange(len(self.t))
        j = np.clip(np.searchsorted(self.t, self.field_t), 1, len(self.t) - 1)
        near = np.where(np.abs(self.t[j - 1] - self.field_t) <= np.abs(self.t[j] - self.field_t),
                        j - 1, j)
        return np.unique(near if len(self.t) > 1 else np.zeros(1, int))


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
        capsule = None
        if "Z" in r.static_names and lay["n_body"] > 0:
            Z = r.static("Z")                 # body frame, axis e_z: the capsule's extent
            capsule = (2 * float(np.abs(Z[:, 2]).max()), float(np.hypot(Z[:, 0], Z[:, 1]).max()))
        fields = ft = None
        if "velocity" in r.field_names and len(r.field_times("velocity")):
            ft = r.field_times("velocity")
            fields = [r.field("velocity", k) for k in range(len(ft))]
        return ViewData(t=r.times, steps=r.steps, C=r.series("C") if "C" in r.keys
                        else Xf[:, :, 0].mean(axis=1), R=r.series("R") if "R" in r.keys
                        else None, X_body=r.series("X_body") if has_body else None,
                        faces=r.static("faces") if has_body else None, capsule=capsule, Xf=Xf,
                        torsion=tors, radius=radius,
                        tracers=r.series("tracers") if "tracers" in r.keys else None,
                        field_t=ft, fields=fields)


def half_to_points_series(h: np.ndarray) -> np.ndarray:
    """(T, n_F, M-1) -> (T, n_F, M), see :func:`ibsolver.io.vtk.half_to_points`."""
    T, nf, m1 = h.shape
    return half_to_points(h.reshape(T * nf, m1)).reshape(T, nf, m1 + 1)


@dataclass
class Plane:
    """Lab velocity U (n1, n2, 3) [um/s] on the flat grid o + a_i e1 + b_j e2 (NaN where the
    field has no data); ``comoving``: the plane moves with the cell."""

    o: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    a: np.ndarray
    b: np.ndarray
    U: np.ndarray
    comoving: bool
    t: float

    @property
    def n(self) -> np.ndarray:
        """Unit normal e1 × e2."""
        return np.cross(self.e1, self.e2)

    def lab(self, a: np.ndarray, b: np.ndarray, lift: float = 0.0) -> np.ndarray:
        """Lab positions of plane coordinates a, b (same shape), ``lift`` along the normal."""
        return (self.o + np.asarray(a)[..., None] * self.e1 + np.asarray(b)[..., None] * self.e2
                + lift * self.n)

    def points(self) -> np.ndarray:
        """(n1, n2, 3) lab positions of the grid."""
        A, B = np.meshgrid(self.a, self.b, indexing="ij")
        return self.lab(A, B)

    def centre(self) -> np.ndarray:
        return self.lab(0.5 * (self.a[0] + self.a[-1]), 0.5 * (self.b[0] + self.b[-1]))

    def in_plane(self) -> np.ndarray:
        """(n1, n2, 2): the components (U·e1, U·e2) of the velocity's in-plane part."""
        return np.stack([self.U @ self.e1, self.U @ self.e2], axis=-1)


def plane_of(fr, C: np.ndarray, R: np.ndarray | None) -> Plane | None:
    """The plane to show for a velocity snapshot ``fr`` (:class:`ibsolver.io.FieldFrame`) and
    the body at centroid C, rotation R: a field plane as it is; for a box, the plane through C
    spanned by the body axes R e_x, R e_z (a box that follows the body: its own axes and grid,
    so no interpolation across its x and z); None for a line or a point."""
    shape = np.asarray(fr.shape)
    flat = np.flatnonzero(shape > 1)
    if len(flat) < 2:
        return None
    if len(flat) == 2:
        i, j = flat
        U = fr.values.reshape(shape[i], shape[j], 3)
        return Plane(fr.origin, fr.basis[i], fr.basis[j], fr.spacing[i] * np.arange(shape[i]),
                     fr.spacing[j] * np.arange(shape[j]), U, fr.moving, fr.t)
    if fr.moving:                     # the box's own x–z grid through the centroid
        e1, e2, ny = fr.basis[0], fr.basis[2], fr.basis[1]
        o = fr.origin + ((C - fr.origin) @ ny) * ny
        a, b = fr.spacing[0] * np.arange(shape[0]), fr.spacing[2] * np.arange(shape[2])
    else:                             # a square about C over the box's half-diagonal
        Rb = np.eye(3) if R is None else R
        e1, e2 = Rb[:, 0], Rb[:, 2]
        half = 0.5 * float(np.linalg.norm(fr.spacing * (shape - 1)))
        n = min(MAX_PLANE_POINTS, int(np.ceil(2 * half / fr.spacing.min())) + 1)
        a = b = np.linspace(-half, half, n)
        o = C
    pl = Plane(o, e1, e2, a, b, np.zeros((len(a), len(b), 3)), True, fr.t)
    pl.U = _sample_box(fr, pl.points())
    return pl


def _sample_box(fr, X: np.ndarray) -> np.ndarray:
    """Trilinear interpolation of a box snapshot's values at lab points X (..., 3); NaN outside."""
    from scipy.interpolate import RegularGridInterpolator
    local = (X - fr.origin) @ fr.basis.T         # grid coordinates along the box's axes
    axes = [fr.spacing[d] * np.arange(fr.shape[d]) for d in range(3)]
    ext = np.array([a[-1] for a in axes])
    tol = 1e-9 * max(1.0, float(ext.max()))      # a point on a face is inside, not round-off out
    local = np.where((local < 0) & (local > -tol), 0.0, local)
    local = np.where((local > ext) & (local < ext + tol), ext, local)
    f = RegularGridInterpolator(axes, fr.values, bounds_error=False, fill_value=np.nan)
    return f(local.reshape(-1, 3)).reshape(X.shape[:-1] + (fr.values.shape[-1],))


def seeds_on(pl: Plane, C: np.ndarray | None = None, axis: np.ndarray | None = None,
             capsule: tuple | None = None, counts: tuple = SEEDS,
             margin: float = SEED_MARGIN) -> np.ndarray:
    """(K, 2) plane coordinates of streamline seeds: a ``counts`` grid inset half a cell from
    the edges, without the points where the plane has no data and those inside the body
    capsule (centroid C, unit axis, (length, radius)) grown by ``margin``."""
    a = pl.a[0] + (np.arange(counts[0]) + 0.5) * (pl.a[-1] - pl.a[0]) / counts[0]
    b = pl.b[0] + (np.arange(counts[1]) + 0.5) * (pl.b[-1] - pl.b[0]) / counts[1]
    A, B = (x.ravel() for x in np.meshgrid(a, b, indexing="ij"))
    ia = np.clip(np.searchsorted(pl.a, A), 0, len(pl.a) - 1)
    ib = np.clip(np.searchsorted(pl.b, B), 0, len(pl.b) - 1)
    keep = np.all(np.isfinite(pl.U[ia, ib]), axis=-1)
    if capsule is not None and C is not None and axis is not None:
        length, radius = capsule
        r = pl.lab(A, B) - C
        s = np.clip(r @ axis, -(0.5 * length - radius), 0.5 * length - radius)
        keep &= np.linalg.norm(r - s[:, None] * axis, axis=1) > radius + margin
    return np.stack([A[keep], B[keep]], axis=1)


def streamlines_on(pl: Plane, seeds: np.ndarray, scale: float | None = None):
    """Streamlines (pyvista PolyData, lab coordinates) of the in-plane velocity from the plane
    coordinates ``seeds`` (K, 2), integrated forwards and backwards (VTK's stream tracer,
    Runge–Kutta 4-5) on the plane's own 2-D grid; none leave the plane. A line stops where the
    speed falls below 1e-3 ``scale`` (default: the largest in-plane speed; give the lab flow's
    for a relative velocity, so that a flow at rest up to round-off draws none). Empty for no
    seeds."""
    import pyvista as pv
    if len(seeds) == 0:
        return pv.PolyData()
    ha = pl.a[1] - pl.a[0]
    hb = pl.b[1] - pl.b[0]
    g = pv.ImageData(dimensions=(len(pl.a), len(pl.b), 1), spacing=(ha, hb, 1.0),
                     origin=(pl.a[0], pl.b[0], 0.0))
    w = np.nan_to_num(pl.in_plane())            # no data: zero speed, a line stops there
    g.point_data["w"] = np.concatenate([w, np.zeros(w.shape[:2] + (1,))], axis=-1) \
        .reshape(-1, 3, order="F")
    speed = np.linalg.norm(w, axis=-1)
    src = pv.PolyData(np.column_stack([seeds, np.zeros(len(seeds))]))
    extent = float(np.hypot(pl.a[-1] - pl.a[0], pl.b[-1] - pl.b[0]))
    sl = g.streamlines_from_source(src, vectors="w", integration_direction="both",
                                   initial_step_length=0.2, max_step_length=0.5,
                                   max_steps=4000, max_length=1.5 * extent,
                                   terminal_speed=1e-3 * float(scale or speed.max() or 1.0),
                                   compute_vorticity=False)
    if sl.n_points:
        P = sl.points
        sl.points = pl.lab(P[:, 0], P[:, 1])
    return sl


def rigid_velocity(t: np.ndarray, C: np.ndarray, R: np.ndarray, k: int
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The body's velocity V [µm/s] and angular velocity Ω [rad/s] (lab frame) at frame k, by
    central differences of the frames k − 1, k + 1 (one-sided at the ends): V = ΔC/Δt and
    Ω = log(R_{k+1} R_{k−1}ᵀ)/Δt, exact for a uniform translation and a rotation at constant
    Ω (|Ω| Δt < π), second order in Δt otherwise. Zero for a run of one frame."""
    n = len(t)
    if n < 2:
        return np.zeros(3), np.zeros(3)
    k = k % n
    i, j = max(k - 1, 0), min(k + 1, n - 1)
    dt = float(t[j] - t[i])
    return (C[j] - C[i]) / dt, rotation_vector(R[j] @ R[i].T) / dt


def relative_velocity(U: np.ndarray, X: np.ndarray, C: np.ndarray, V: np.ndarray,
                      Omega: np.ndarray, flow: str = FLOW) -> np.ndarray:
    """The lab velocity U (..., 3) at lab points X (..., 3) as ``flow`` shows it: ``"lab"``
    U; ``"swimmer"`` U − V (the frame translating with the centroid C); ``"body"``
    U − (V + Ω × (X − C)) (the frame of the rigid body, whose surface is then at rest)."""
    if flow == "lab":
        return U
    if flow == "swimmer":
        return U - V
    if flow == "body":
        return U - V - np.cross(Omega, X - C)
    raise ValueError(f"flow: {flow!r} is not one of {', '.join(FLOWS)}")


def speed_range(speeds: np.ndarray) -> tuple[float, float]:
    """(low, high) of the logarithmic |u| colour scale: the SPEED_PERCENTILES of the positive
    speeds, at least a decade wide."""
    pos = speeds[np.isfinite(speeds) & (speeds > 0)]
    if not len(pos):
        return (0.1, 1.0)
    lo, hi = (float(x) for x in np.percentile(pos, SPEED_PERCENTILES))
    return (min(lo, hi / 10), hi)


class _Scene:
    """A plotter with the view's fixed colour scales; :meth:`show` draws frame k."""

    def __init__(self, v: ViewData, size: tuple[int, int], frames: np.ndarray,
                 flow: str = FLOW) -> None:
        import pyvista as pv
        if flow not in FLOWS:
            raise ValueError(f"flow: {flow!r} is not one of {', '.join(FLOWS)}")
        pv.OFF_SCREEN = True
        self.v, self.flow = v, flow
        self.p = pv.Plotter(off_screen=True, window_size=list(size))
        self.p.set_background("white")
        tmax = float(np.abs(v.torsion[frames]).max()) if v.torsion is not None else 0.0
        self.tclim = (-tmax, tmax) if tmax > 0 else (-1.0, 1.0)
        self.uclim = None
        if v.fields is not None:
            # the regularised flow peaks on the markers themselves (grid points inside the
            # body or on a flagellum): a scale to the max would leave the plane one colour
            # and decays as 1/r² away from the cell: a log scale shows the far field too
            speeds = np.concatenate([np.linalg.norm(self._seen(f, f.values, f.points()),
                                                    axis=-1).ravel() for f in v.fields])
            self.uclim = speed_range(speeds)
        self.actors: list = []
        self.camera = None             # (distance, or the offset for a view without a plane)
        self.plane: Plane | None = None
        self.streamlines = None

    def _seen(self, fr, U: np.ndarray, X: np.ndarray) -> np.ndarray:
        """U at X of the snapshot ``fr`` in the view's ``flow``, with the body's velocity at
        the frame nearest the snapshot's time."""
        if self.flow == "lab":
            return U
        k = self.v.frame_at(fr.t)
        V, W = self.v.rigid_at(k)
        return relative_velocity(U, X, self.v.C[k], V, W, self.flow)

    def _body_axis(self, k: int) -> np.ndarray | None:
        return None if self.v.R is None else self.v.R[k][:, 2]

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
        R = None if v.R is None else v.R[k]
        pl = plane_of(fr, v.C[k], R) if fr is not None else None
        scale = None
        if pl is not None:      # lines stop at 1e-3 of the lab flow's speed, whatever is drawn
            scale = float(np.nanmax(np.linalg.norm(pl.U, axis=-1), initial=0.0)) or None
            pl.U = self._seen(fr, pl.U, pl.points())
        self.plane, self.streamlines = pl, None
        if pl is not None:
            grid = pv.StructuredGrid(*np.moveaxis(pl.points()[:, :, None, :], -1, 0))
            grid.point_data["|u|"] = np.linalg.norm(pl.U, axis=-1)[:, :, None].ravel(order="F")
            self.actors.append(p.add_mesh(grid, scalars="|u|", cmap=SPEED_CMAP, clim=self.uclim,
                                          opacity=PLANE_OPACITY, nan_opacity=0.0,
                                          log_scale=True,
                                          scalar_bar_args=dict(bar, title=FLOW_BAR[self.flow],
                                                               position_y=0.08)))
            seeds = seeds_on(pl, v.C[k], self._body_axis(k), v.capsule)
            sl = streamlines_on(pl, seeds, scale)
            self.streamlines = sl
            if sl.n_lines:
                sl.points = sl.points + LINE_LIFT * pl.n      # in front, toward the camera
                self.actors.append(p.add_mesh(sl, color="white", line_width=1.2))
            a0, b0 = pl.a[0] + 0.04 * np.ptp(pl.a), pl.b[0] + 0.04 * np.ptp(pl.b)
            self.actors.append(p.add_ruler(pl.lab(a0, b0, LINE_LIFT), pl.lab(a0 + SCALE_BAR, b0,
                                           LINE_LIFT), title="µm", number_labels=2,
                                           label_format="%.0f", font_size_factor=0.5,
                                           label_color="black", tick_color="black",
                                           show_ticks=True))
        if v.tracers is not None:
            self.actors.append(p.add_mesh(pv.PolyData(v.tracers[k]), color="black",
                                          point_size=6, render_points_as_spheres=True))
        lines = [f"t = {v.t[k] * 1e3:.3f} ms   step {int(v.steps[k])}"]
        if pl is not None:
            # (no "|" in VTK text: its renderer takes it for a markup delimiter)
            lines.append(("flow speed on the plane through the body axis, moving with the cell"
                          if pl.comoving else "flow speed on the field plane, fixed in the lab")
                         + f" ({FLOW_CAPTION[self.flow]})")
            lines.append("white: streamlines of its in-plane part"
                         + ("; black: tracers" if v.tracers is not None else "")
                         + (f"   field at t = {pl.t * 1e3:.3f} ms"
                            if abs(pl.t - v.t[k]) > 1e-9 * max(1.0, abs(v.t[k])) else ""))
        self.actors.append(p.add_text("\n".join(lines), font_size=10, color="black"))
        self._aim(k, pl)

    def _aim(self, k: int, pl: Plane | None) -> None:
        """Camera: along the plane's normal with e2 up (focal point the plane's centre when it
        moves with the cell, else the centroid), the distance fitted on the first frame; no
        plane: isometric, following the centroid."""
        p, v = self.p, self.v
        if pl is None:
            if self.camera is None:
                p.view_isometric()
                p.reset_camera()
                p.camera.zoom(1.1)
                self.camera = np.array(p.camera.position) - np.array(p.camera.focal_point)
            p.camera.focal_point = tuple(v.C[k])
            p.camera.position = tuple(v.C[k] + self.camera)
            return
        focal = pl.centre() if pl.comoving else v.C[k]
        if self.camera is None:
            p.camera.focal_point, p.camera.up = tuple(focal), tuple(pl.e2)
            p.camera.position = tuple(focal + pl.n)
            p.reset_camera()
            p.camera.zoom(1.05)
            self.camera = float(np.linalg.norm(np.subtract(p.camera.position,
                                                           p.camera.focal_point)))
        p.camera.focal_point = tuple(focal)
        p.camera.position = tuple(focal + self.camera * pl.n)
        p.camera.up = tuple(pl.e2)

    def image(self) -> np.ndarray:
        """The frame drawn by the last :meth:`show`, rendered now: without the explicit render
        the screenshot is whatever VTK last rendered (while actors were being added, with the
        previous frame's camera)."""
        self.p.render()
        return self.p.screenshot(return_img=True)

    def close(self) -> None:
        self.p.close()


def render_view_png(path: str | os.PathLike, out_dir: str | os.PathLike, frame: int | None = None,
                    size: tuple[int, int] = (1024, 768), flow: str = FLOW) -> Path:
    """``out_dir/view_<step>.png`` of frame ``frame`` (default: the last frame that has a
    velocity snapshot, the last frame of a run without one), the velocity in ``flow``
    (:func:`relative_velocity`); returns its path."""
    v = load_view(path)
    k = int(v.field_frames()[-1]) if frame is None else frame % len(v.t)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    sc = _Scene(v, size, np.array([k]), flow)
    try:
        sc.show(k)
        png = out / f"view_{int(v.steps[k]):06d}.png"
        sc.p.render()
        sc.p.screenshot(str(png))
    finally:
        sc.close()
    return png


def movie_frames(v: ViewData, n_frames: int) -> np.ndarray:
    """``n_frames`` frames spread evenly over the run; with a velocity field, over the frames
    of its snapshots (so the plane and the body are drawn at the same time)."""
    pool = v.field_frames()
    pick = np.linspace(0, len(pool) - 1, max(1, n_frames)).round().astype(int)
    return pool[np.unique(pick)]


def render_view_movie(path: str | os.PathLike, out_dir: str | os.PathLike, n_frames: int = 60,
                      fps: float = 15.0, size: tuple[int, int] = (960, 720),
                      flow: str = FLOW) -> Path:
    """``out_dir/view.mp4``: ``n_frames`` frames spread over the run (:func:`movie_frames`;
    H.264, yuv420p; the size is rounded down to multiples of 16 for the encoder), the
    velocity in ``flow``; returns its path."""
    import imageio_ffmpeg
    v = load_view(path)
    idx = movie_frames(v, n_frames)
    size = (size[0] // 16 * 16, size[1] // 16 * 16)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    mp4 = out / "view.mp4"
    sc = _Scene(v, size, idx, flow)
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
