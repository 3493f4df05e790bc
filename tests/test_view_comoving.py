"""A flow field that follows the body ([output.field] follow_body = true) and the view's
co-moving plane with streamlines.

Known answers: the field's placement against the trajectory's own C and R at the same step;
the XDMF read back by meshio and by VTK (points, values, cell volumes filling the box);
trilinear sampling of linear fields (exact); streamlines of a rigid rotation (circles) and of
a uniform flow with an out-of-plane part (straight lines); seeds outside the body."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import meshio
import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from ibsolver import io  # noqa: E402
from ibsolver.cli import main  # noqa: E402
from ibsolver.driver import _Field  # noqa: E402
from ibsolver.params import FieldSpec, OutputParams, ParamError  # noqa: E402
from postprocess import view  # noqa: E402

from test_driver import tiny_case  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BODY_ORIGIN, BODY_SIZE, SHAPE = (-2.0, 0.0, -3.0), (4.0, 0.0, 5.0), (9, 1, 11)


@pytest.fixture(scope="module")
def offscreen():
    """Skip when VTK cannot render off-screen here (checked in a child: a broken GL stack can
    kill the interpreter)."""
    code = ("import pyvista as pv; p = pv.Plotter(off_screen=True, window_size=[64, 64]); "
            "p.add_mesh(pv.Sphere()); img = p.screenshot(return_img=True); "
            "assert img.std() > 0")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=300)
    if res.returncode != 0:
        pytest.skip(f"no off-screen rendering: {res.stderr[-300:]}")


@pytest.fixture(scope="module")
def run_out(tmp_path_factory):
    """A tiny run (11 frames) with a plane that follows the body, sampled every second frame,
    and tracers."""
    fmt = lambda v: "[" + ", ".join(str(x) for x in v) + "]"  # noqa: E731
    case = tiny_case(tmp_path_factory.mktemp("comoving"), t_end=2.0e-5,
                     extra="[output.tracers]\ncounts = [2, 3]\n[output.field]\nevery = 4.0e-6\n"
                           f"origin = {fmt(BODY_ORIGIN)}\nsize = {fmt(BODY_SIZE)}\n"
                           f"shape = {fmt(SHAPE)}\nfollow_body = true")
    assert main(["run", str(case), "--quiet"]) == 0
    return case / "output"


def _rotation(axis, angle) -> np.ndarray:
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


# ----------------------------------------------------------------- the field that follows
def test_snapshots_are_placed_on_the_body_of_the_same_step(run_out):
    h = np.array(BODY_SIZE) / np.maximum(np.array(SHAPE) - 1, 1)
    h[1] = 1.0                                   # a count of 1: spacing 1 (FieldSpec.spacing)
    with io.RunReader(run_out / "run.h5") as r:
        C, R, times, steps = r.series("C"), r.series("R"), r.times, r.steps
        n = len(r.field_times("velocity"))
        assert n == 5                            # t = 0, 4, 8, 12, 16 µs (not the final state)
        for k in range(n):
            fr = r.field("velocity", k)
            j = int(np.flatnonzero(times == fr.t)[0])     # the trajectory frame of that step
            assert steps[j] == fr.step and fr.moving
            assert np.allclose(fr.origin, C[j] + R[j] @ BODY_ORIGIN, rtol=0, atol=1e-12)
            assert np.allclose(fr.basis, R[j].T, rtol=0, atol=1e-15)
            assert np.allclose(fr.centre(), C[j] + R[j] @ (np.array(BODY_ORIGIN)
                                                           + 0.5 * np.array(BODY_SIZE)),
                               rtol=0, atol=1e-12)
            X = fr.points()
            assert X.shape == (9, 1, 11, 3)
            i, m = 6, 7
            assert np.allclose(X[i, 0, m], C[j] + R[j] @ (np.array(BODY_ORIGIN)
                                                          + [i * h[0], 0.0, m * h[2]]),
                               rtol=0, atol=1e-12)
            assert r.field("angular_velocity", k).moving
        # the body moved and turned over the run: a lab-fixed box would be off by this much
        first, last = r.field("velocity", 0), r.field("velocity", n - 1)
        assert np.linalg.norm(last.centre() - first.centre()) > 1e-5
        turn = np.arccos(np.clip((np.trace(first.basis @ last.basis.T) - 1) / 2, -1, 1))
        assert turn > 1e-5
        with pytest.raises(ValueError, match="rotated"):
            last.axes()                          # 1-D coordinates only for lab-aligned grids
        assert last.units == "um s^-1"
    import h5py
    with h5py.File(run_out / "run.h5", "r") as f:
        g = f["fields/velocity"]
        assert g.attrs["placement"] == "moving" and "origin" not in g.attrs
        assert g["origin"].attrs["units"] == "um" and g["basis"].attrs["units"] == "1"
        for d in ("origin", "basis"):
            assert io.schema.dataset_spec(f"/fields/velocity/{d}").description == \
                g[d].attrs["description"]


def test_values_are_lab_velocities_at_the_turned_points():
    """_Field with the body turned 90° about x: the stored values are the solver's velocity
    at the lab points C + R (origin + ...), in lab components (here a linear lab field)."""
    A = np.array([[0.1, 2.0, 0.0], [0.0, -0.3, 1.0], [0.5, 0.0, 0.2]])
    c = np.array([1.0, -2.0, 3.0])

    class Solver:                                  # the fluid: a known linear lab flow
        def velocities_at(self, P, X, G, T):
            return P @ A.T + c, np.tile([0.0, 0.0, 0.5], (len(P), 1))

    class Writer:
        def __init__(self):
            self.calls = []

        def append_field(self, t, name, origin, h, shape, V, step, basis):
            self.calls.append((name, origin, h, shape, V, basis))

    spec = FieldSpec(every=1.0, origin=(-1.0, 0.0, -2.0), size=(2.0, 0.0, 3.0),
                     shape=(3, 1, 4), follow_body=True)
    R = _rotation([1, 0, 0], np.pi / 2)
    C = np.array([5.0, 6.0, 7.0])
    w = Writer()
    ev = SimpleNamespace(sim=SimpleNamespace(solver=Solver()), rep=SimpleNamespace(C=C, R=R),
                         X=None, G=None, T=None, t=0.0, step=3)
    _Field(spec, w, np.zeros(3)).observe(ev)
    (name, origin, h, shape, V, basis), (name2, *_, W, _b) = w.calls
    assert name == "velocity" and name2 == "angular_velocity" and shape == (3, 1, 4)
    X = io.fields.grid_points(origin, h, shape, basis)
    assert np.allclose(X[2, 0, 3], C + R @ np.array([1.0, 0.0, 1.0]))   # (i, k) = (2, 3)
    assert np.allclose(V, X @ A.T + c) and np.allclose(W[..., 2], 0.5)
    # the same spec fixed in the lab: the box about the initial centroid, lab axes
    w2 = Writer()
    _Field(FieldSpec(origin=spec.origin, size=spec.size, shape=spec.shape), w2,
           np.array([1.0, 1.0, 1.0])).observe(ev)
    assert w2.calls[0][5] is None and np.allclose(w2.calls[0][1], [0.0, 1.0, -1.0])


def test_follow_body_must_be_a_boolean():
    with pytest.raises(ParamError, match="follow_body") as e:
        OutputParams.from_dict({"field": {"follow_body": "yes"}})
    assert e.value.in_table().startswith("[output.field] follow_body")
    with pytest.raises(ParamError, match="follow_body"):
        FieldSpec.from_dict({"follow_body": 1})
    assert FieldSpec().follow_body is False


def test_a_bad_basis_or_a_change_of_placement_is_refused(tmp_path):
    lay = {"n_body": 0, "n_flagella": 1, "n_points": 3}
    with io.TrajectoryWriter(tmp_path / "a.h5", lay) as w:
        w.append(0.0, 0, {"X_flagella": np.zeros((1, 3, 3))})
        V = np.zeros((2, 1, 2, 3))
        with pytest.raises(ValueError, match="'velocity'.*orthonormal"):
            w.append_field(0.0, "velocity", [0, 0, 0], [1, 1, 1], (2, 1, 2), V,
                           basis=2 * np.eye(3))
        assert w.counts()["field_frames"] == {}
        w.append_field(0.0, "velocity", [0, 0, 0], [1, 1, 1], (2, 1, 2), V, basis=np.eye(3))
        with pytest.raises(ValueError, match="'velocity'.*moving"):
            w.append_field(0.1, "velocity", [0, 0, 0], [1, 1, 1], (2, 1, 2), V)
        with pytest.raises(ValueError, match="'velocity'.*grid"):
            w.append_field(0.1, "velocity", [0, 0, 0], [1, 2, 1], (2, 1, 2), V, basis=np.eye(3))
        assert w.counts()["field_frames"] == {"velocity": 1}


def test_xdmf_of_the_moving_plane_read_by_meshio_and_vtk(run_out):
    path = run_out / "run_field_velocity.xdmf"
    with io.RunReader(run_out / "run.h5") as r:
        snaps = [r.field("velocity", k) for k in range(len(r.field_times("velocity")))]
    # points numbered x fastest (XDMF's z, y, x order)
    lab = [s.points().transpose(2, 1, 0, 3).reshape(-1, 3) for s in snaps]
    vals = [s.values.transpose(2, 1, 0, 3).reshape(-1, 3) for s in snaps]
    with meshio.xdmf.TimeSeriesReader(path) as rd:
        pts0, cells = rd.read_points_cells()
        assert [(c.type, len(c.data)) for c in cells] == [("quad", (9 - 1) * (11 - 1))]
        assert np.array_equal(pts0, lab[0])
        assert rd.num_steps == len(snaps)
        for k in range(rd.num_steps):
            t, pd, _ = rd.read_data(k)
            assert t == snaps[k].t
            assert np.array_equal(pd["X"], lab[k]) and np.array_equal(pd["velocity"], vals[k])
    rd = pv.get_reader(str(path))
    assert np.allclose(rd.time_values, [s.t for s in snaps], rtol=0, atol=0)
    for k, t in enumerate(rd.time_values):
        rd.set_active_time_value(t)
        m = rd.read()
        m = m[0] if isinstance(m, pv.MultiBlock) else m
        assert m.n_cells == 80 and np.array_equal(m.points, lab[k])
        assert np.array_equal(m.point_data["velocity"], vals[k])
        assert np.allclose(m.compute_cell_sizes(length=False, volume=False)
                           .cell_data["Area"].sum(), 4.0 * 5.0, rtol=1e-12)


def test_xdmf_of_a_moving_box_has_hexahedra_filling_it(tmp_path):
    lay = {"n_body": 0, "n_flagella": 1, "n_points": 3}
    shape, h = (3, 4, 2), np.array([0.5, 0.25, 1.5])
    p = tmp_path / "run.h5"
    with io.TrajectoryWriter(p, lay) as w:
        for k in range(2):
            B = _rotation([1, 2, 3], 0.4 + k).T
            o = np.array([1.0, -2.0, 0.5]) * (k + 1)
            w.append(0.1 * k, k, {"X_flagella": np.zeros((1, 3, 3))})
            X = io.fields.grid_points(o, h, shape, B)
            w.append_field(0.1 * k, "velocity", o, h, shape, X, step=k, basis=B)
    io.write_xdmf(p)
    with meshio.xdmf.TimeSeriesReader(tmp_path / "run_field_velocity.xdmf") as rd:
        _, cells = rd.read_points_cells()
        assert [(c.type, len(c.data)) for c in cells] == [("hexahedron", 2 * 3 * 1)]
        for k in range(2):
            _, pd, _ = rd.read_data(k)
            assert np.array_equal(pd["X"], pd["velocity"])      # values = their own points
    rd = pv.get_reader(str(tmp_path / "run_field_velocity.xdmf"))
    for t in rd.time_values:
        rd.set_active_time_value(t)
        m = rd.read()
        m = m[0] if isinstance(m, pv.MultiBlock) else m
        vol = m.compute_cell_sizes(length=False, area=False).cell_data["Volume"]
        assert np.all(vol > 0)                   # VTK's corner order: no inverted cell
        assert vol.sum() == pytest.approx(np.prod(h * (np.array(shape) - 1)), rel=1e-12)
        assert np.allclose(m.points, m.point_data["velocity"])


def test_a_resume_cuts_the_placement_back_with_the_values(tmp_path):
    lay = {"n_body": 0, "n_flagella": 1, "n_points": 3}
    p = tmp_path / "run.h5"
    V = np.ones((2, 1, 2, 3))
    with io.TrajectoryWriter(p, lay) as w:
        for k in range(4):
            w.append(0.1 * k, k, {"X_flagella": np.zeros((1, 3, 3))})
            w.append_field(0.1 * k, "velocity", [k, 0, 0], [1, 1, 1], (2, 1, 2), V * k,
                           step=k, basis=_rotation([0, 0, 1], 0.1 * k).T)
    io.write_xdmf(p)
    w = io.TrajectoryWriter.open_for_resume(p, 2, {"velocity": 2})
    w.append(0.15, 9, {"X_flagella": np.zeros((1, 3, 3))})
    w.append_field(0.15, "velocity", [7, 0, 0], [1, 1, 1], (2, 1, 2), V * 7, step=9,
                   basis=np.eye(3))
    w.close()
    io.write_xdmf(p)
    with io.RunReader(p) as r:
        assert list(r.field_times("velocity")) == [0.0, 0.1, 0.15]
        assert r.field("velocity", 2).origin.tolist() == [7, 0, 0]
        assert np.array_equal(r.field("velocity", 2).basis, np.eye(3))
    with meshio.xdmf.TimeSeriesReader(tmp_path / "run_field_velocity.xdmf") as rd:
        rd.read_points_cells()
        got = [rd.read_data(k) for k in range(rd.num_steps)]
    assert [t for t, _, _ in got] == [0.0, 0.1, 0.15]
    assert got[2][1]["X"][0].tolist() == [7, 0, 0] and got[2][1]["velocity"][0, 0] == 7


# ----------------------------------------------------------------- the view's plane
def _frame(origin, spacing, values, basis=None):
    return io.FieldFrame(0.0, 0, np.asarray(origin, float), np.asarray(spacing, float), values,
                         "um s^-1", np.eye(3) if basis is None else basis, basis is not None)


def test_a_box_is_sampled_on_the_plane_through_the_body_axis():
    A = np.array([[0.1, 2.0, 0.0], [0.0, -0.3, 1.0], [0.5, 0.0, 0.2]])
    c = np.array([1.0, -2.0, 3.0])
    R = _rotation([1, 1, 0], 0.3)
    C = np.array([0.2, -0.1, 0.3])
    for basis in (None, _rotation([0, 1, 1], 0.7).T):
        o = np.array([-3.0, -2.0, -4.0]) if basis is None else C - np.array([3.0, 2.0, 4.0]) @ basis
        h, shape = np.array([0.5, 0.4, 0.5]), (13, 11, 17)
        X = io.fields.grid_points(o, h, shape, basis)
        fr = _frame(o, h, X @ A.T + c, basis)
        pl = view.plane_of(fr, C, R)
        e1, e2 = (R[:, 0], R[:, 2]) if basis is None else (basis[0], basis[2])
        assert np.allclose(pl.e1, e1) and np.allclose(pl.e2, e2) and pl.comoving
        assert abs((C - pl.o) @ pl.n) < 1e-12              # through the centroid
        P, U = pl.points(), pl.U
        ok = np.all(np.isfinite(U), axis=-1)
        assert ok.mean() > (0.3 if basis is None else 0.999)  # a moving box: its own x–z grid
        assert np.allclose(U[ok], P[ok] @ A.T + c, rtol=0, atol=1e-9)   # trilinear: exact
        local = (P[~ok] - o) @ fr.basis.T                  # NaN only outside the box
        ext = h * (np.array(shape) - 1)
        assert np.all(np.any((local < -1e-9) | (local > ext + 1e-9), axis=-1))


def test_a_field_plane_is_shown_as_it_is():
    B = _rotation([0, 0, 1], 0.5).T
    o = np.array([1.0, 2.0, 3.0])
    V = np.random.default_rng(1).normal(size=(5, 1, 4, 3))
    pl = view.plane_of(_frame(o, [0.5, 1.0, 0.25], V, B), o, None)
    assert np.allclose(pl.e1, B[0]) and np.allclose(pl.e2, B[2]) and pl.comoving
    assert np.array_equal(pl.U, V[:, 0]) and np.allclose(pl.b, [0, 0.25, 0.5, 0.75])
    fixed = view.plane_of(_frame(o, [0.5, 1.0, 0.25], V), o, None)
    assert not fixed.comoving and np.array_equal(fixed.e1, [1, 0, 0])
    assert view.plane_of(_frame(o, [1, 1, 1], np.zeros((5, 1, 1, 3))), o, None) is None


def _line_seeds(sl) -> np.ndarray:
    """The seed index of every streamline point (VTK gives one SeedIds per line)."""
    out = np.empty(sl.n_points, dtype=int)
    for i, seed in enumerate(sl.cell_data["SeedIds"]):
        out[sl.get_cell(i).point_ids] = seed
    return out


def _lab_plane(U_of, n=(41, 41), half=2.0):
    a = np.linspace(-half, half, n[0])
    b = np.linspace(-half, half, n[1])
    A, B = np.meshgrid(a, b, indexing="ij")
    X = np.stack([A, np.zeros_like(A), B], axis=-1)         # the lab x–z plane
    return _frame([-half, 0.0, -half], [a[1] - a[0], 1.0, b[1] - b[0]],
                  U_of(X)[:, None], None)


def test_streamlines_of_a_rigid_rotation_are_circles_in_the_plane():
    """u = ω e_y × x plus a uniform out-of-plane part: the in-plane part turns about the
    origin, so each streamline keeps its distance from it and stays in the plane."""
    fr = _lab_plane(lambda X: np.cross([0.0, 30.0, 0.0], X) + [0.0, 5.0, 0.0])
    pl = view.plane_of(fr, np.zeros(3), None)
    seeds = np.array([[0.5, 0.0], [1.0, 0.3], [0.0, -1.5]])     # lab (x, z)
    sl = view.streamlines_on(pl, seeds + 2.0)               # plane coordinates from the corner
    assert sl.n_lines >= 3 and sl.n_points > 100
    assert np.abs(sl.points[:, 1]).max() < 1e-12           # in the plane y = 0
    r = np.hypot(sl.points[:, 0], sl.points[:, 2])
    ids = _line_seeds(sl)
    for i, s in enumerate(seeds):
        ri = r[ids == i]
        assert len(ri) > 20 and np.allclose(ri, np.hypot(*s), rtol=1e-5), i   # measured 3e-7


def test_streamlines_of_a_uniform_flow_are_straight_along_it():
    fr = _lab_plane(lambda X: np.broadcast_to([3.0, -7.0, 0.0], X.shape))
    pl = view.plane_of(fr, np.zeros(3), None)
    sl = view.streamlines_on(pl, np.array([[0.0, 0.5], [0.0, -1.0]]) + 2.0)
    z = sl.points[:, 2]
    ids = _line_seeds(sl)
    assert np.allclose(z[ids == 0], 0.5, atol=1e-9) and np.allclose(z[ids == 1], -1.0, atol=1e-9)
    assert np.ptp(sl.points[:, 0]) > 3.5                    # across the plane (4 µm wide)


def test_seeds_keep_off_the_body():
    fr = _lab_plane(lambda X: np.ones_like(X), n=(81, 81), half=4.0)
    pl = view.plane_of(fr, np.zeros(3), None)
    axis, capsule = np.array([0.0, 0.0, 1.0]), (2.5, 0.45)
    s = view.seeds_on(pl, np.zeros(3), axis, capsule, counts=(20, 20), margin=0.3)
    X = pl.lab(s[:, 0], s[:, 1])
    z = np.clip(X[:, 2], -0.8, 0.8)
    d = np.linalg.norm(X - z[:, None] * axis, axis=1)      # distance to the capsule's segment
    assert len(s) > 300 and d.min() > 0.45 + 0.3
    assert len(s) < 400                                     # some were left out


# ----------------------------------------------------------------- the rendered view
def test_view_draws_the_comoving_plane_with_streamlines(run_out, offscreen):
    v = view.load_view(run_out)
    frames = v.field_frames()
    assert np.array_equal(v.t[frames], v.field_t)           # one frame per snapshot, same time
    assert np.array_equal(view.movie_frames(v, 3), frames[[0, 2, 4]])
    sc = view._Scene(v, (320, 240), frames)
    try:
        sc.show(int(frames[0]))
        sc.image()
        k = int(frames[-1])
        sc.show(k)
        img = sc.image()                       # frame k as drawn, not a stale render
        sc.p.render()
        again = sc.p.screenshot(return_img=True)
        assert np.abs(img.astype(int) - again).mean() < 1e-3
        pl, sl = sc.plane, sc.streamlines
        assert pl.comoving and np.allclose(pl.e2, v.R[k][:, 2])          # body axis up
        assert sl is not None and sl.n_lines > 5 and sl.n_points > 100
        d = (sl.points - pl.o) @ pl.n
        assert np.allclose(d, view.LINE_LIFT, atol=1e-9)                  # on the plane
        loc = (sl.points - pl.o) @ np.stack([pl.e1, pl.e2]).T
        assert loc[:, 0].min() >= pl.a[0] - 1e-9 and loc[:, 0].max() <= pl.a[-1] + 1e-9
        inputs = [a.mapper.dataset for a in sc.actors if getattr(a, "mapper", None) is not None
                  and hasattr(a.mapper, "dataset")]
        assert any(d is sl for d in inputs)
        speed = [a for a in sc.actors if getattr(a, "mapper", None) is not None
                 and getattr(a.mapper, "array_name", None) == "|u|"]
        assert len(speed) == 1 and speed[0].mapper.lookup_table.log_scale
        cam = np.subtract(sc.p.camera.position, sc.p.camera.focal_point)
        assert abs(abs(cam @ pl.n) / np.linalg.norm(cam) - 1) < 1e-9    # along the normal
        assert len(np.unique(img.reshape(-1, img.shape[-1]), axis=0)) > 200
    finally:
        sc.close()


def test_view_command_writes_png_and_mp4_of_the_comoving_run(run_out, tmp_path, offscreen):
    from test_output_files import run_view_command
    img, frames = run_view_command(run_out, tmp_path / "view")
    assert len(np.unique(img.reshape(-1, 3), axis=0)) > 200
    meta = next(frames)
    assert meta["size"] == (960, 720) and len([f for f in frames]) == 3


def test_a_run_with_a_box_that_follows_the_body(tmp_path, offscreen):
    """The driver's box (3-D) that follows the body: hexahedra in the XDMF (meshio, VTK), and
    the view's plane is the box's own x–z layer through the centroid, complete and in-box."""
    case = tiny_case(tmp_path, t_end=8.0e-6,
                     extra="[output.field]\nevery = 4.0e-6\norigin = [-1.5, -1.0, -2.5]\n"
                           "size = [3.0, 2.0, 4.0]\nshape = [7, 5, 9]\nfollow_body = true")
    assert main(["run", str(case), "--quiet"]) == 0
    out = case / "output"
    with io.RunReader(out / "run.h5") as r:
        fr = r.field("velocity", -1)
        j = int(np.flatnonzero(r.times == fr.t)[0])
        C, R = r.series("C")[j], r.series("R")[j]
    assert np.allclose(fr.centre(), C + R @ np.array([0.0, 0.0, -0.5]), rtol=0, atol=1e-12)
    with meshio.xdmf.TimeSeriesReader(out / "run_field_velocity.xdmf") as rd:
        _, cells = rd.read_points_cells()
        assert [(c.type, len(c.data)) for c in cells] == [("hexahedron", 6 * 4 * 8)]
    rd = pv.get_reader(str(out / "run_field_velocity.xdmf"))
    rd.set_active_time_value(rd.time_values[-1])
    m = rd.read()
    m = m[0] if isinstance(m, pv.MultiBlock) else m
    vol = m.compute_cell_sizes(length=False, area=False).cell_data["Volume"]
    assert np.all(vol > 0) and vol.sum() == pytest.approx(3.0 * 2.0 * 4.0, rel=1e-12)
    pl = view.plane_of(fr, C, R)
    assert np.allclose(pl.e1, R[:, 0]) and np.allclose(pl.e2, R[:, 2])
    assert abs((C - pl.o) @ pl.n) < 1e-12 and np.all(np.isfinite(pl.U))
    assert pl.U.shape == (7, 9, 3)
    # the centroid lies on the box's middle layer (j = 2): the plane is that layer's data
    assert np.allclose(pl.U, fr.values[:, 2], rtol=1e-9, atol=1e-9 * np.abs(fr.values).max())
    v = view.load_view(out)
    sc = view._Scene(v, (320, 240), v.field_frames())
    try:
        sc.show(int(v.field_frames()[-1]))
        assert sc.streamlines.n_lines > 5
    finally:
        sc.close()


# ----------------------------------------------------------------- the flow seen by the cell
def _spin(omega):
    """R(t) = exp(t ω×) R0: a rotation at the constant lab angular velocity ω."""
    R0 = _rotation([0.3, -1.0, 0.5], 0.9)
    w = np.linalg.norm(omega)
    return lambda t: _rotation(omega, w * t) @ R0


def test_rigid_velocity_is_exact_for_a_uniform_screw_motion():
    """C = C0 + V t, R = exp(t Ω×) R0 sampled at uneven times: V and Ω exactly, at the ends
    (one-sided) too."""
    V, W = np.array([3.0, -30.0, 12.0]), np.array([40.0, -250.0, 90.0])
    t = np.cumsum(np.r_[0.0, np.random.default_rng(3).uniform(0.5e-4, 1.5e-4, 12)])
    C = np.array([1.0, 2.0, -1.0]) + t[:, None] * V
    R = np.stack([_spin(W)(s) for s in t])
    for k in (0, 5, len(t) - 1, -1):
        Vk, Wk = view.rigid_velocity(t, C, R, k)
        assert np.allclose(Vk, V, rtol=1e-9, atol=0) and np.allclose(Wk, W, rtol=1e-9, atol=0)
    assert [np.all(x == 0) for x in view.rigid_velocity(t[:1], C[:1], R[:1], 0)] == [True, True]


def test_rigid_velocity_converges_at_second_order():
    """A non-uniform motion: C = (sin 2t, cos t, t³), R = R_x(sin t) R_z(t), whose lab angular
    velocity is cos t e_x + R_x(sin t) e_z; halving the frame interval divides the error by 4."""
    def motion(t):
        C = np.stack([np.sin(2 * t), np.cos(t), t ** 3], axis=-1)
        R = np.stack([_rotation([1, 0, 0], np.sin(s)) @ _rotation([0, 0, 1], s) for s in t])
        return C, R
    t0 = 0.7
    V = np.array([2 * np.cos(2 * t0), -np.sin(t0), 3 * t0 ** 2])
    W = np.cos(t0) * np.array([1.0, 0, 0]) + _rotation([1, 0, 0], np.sin(t0)) @ [0, 0, 1.0]
    err = []
    for h in (0.02, 0.01, 0.005):
        t = t0 + h * np.arange(-3, 4)
        Vk, Wk = view.rigid_velocity(t, *motion(t), 3)
        err.append((np.linalg.norm(Vk - V), np.linalg.norm(Wk - W)))
    err = np.array(err)
    order = np.log2(err[:-1] / err[1:])
    assert np.all((order > 1.9) & (order < 2.1)), order


def test_a_rigid_motion_seen_by_the_body_is_at_rest_and_has_no_streamlines():
    """u = V + Ω × (x − C) on a plane through the body: "body" leaves nothing (no relative
    speed, no streamline), "swimmer" leaves the rotation Ω × (x − C), "lab" all of it."""
    C = np.array([0.1, 0.0, -0.2])
    V, W = np.array([2.0, 5.0, -30.0]), np.array([15.0, -40.0, 25.0])
    fr = _lab_plane(lambda X: V + np.cross(W, X - C))
    pl = view.plane_of(fr, C, None)
    X = pl.points()
    lab = pl.U.copy()
    assert np.array_equal(view.relative_velocity(lab, X, C, V, W, "lab"), lab)
    assert np.allclose(view.relative_velocity(lab, X, C, V, W, "swimmer"), np.cross(W, X - C),
                       rtol=0, atol=1e-12)
    rel = view.relative_velocity(lab, X, C, V, W, "body")
    assert np.abs(rel).max() < 1e-12 * np.abs(lab).max()
    pl.U = rel                               # lines stop below 1e-3 of the lab flow's speed
    scale = np.linalg.norm(lab, axis=-1).max()
    assert view.streamlines_on(pl, view.seeds_on(pl), scale).n_lines == 0
    pl.U = lab                               # (control: the lab flow has them)
    assert view.streamlines_on(pl, view.seeds_on(pl), scale).n_lines > 10
    with pytest.raises(ValueError, match="flow: 'cell' is not one of lab, swimmer, body"):
        view.relative_velocity(lab, X, C, V, W, "cell")


def test_the_view_draws_the_flow_relative_to_the_body_when_asked(run_out, offscreen):
    """flow = "body": the plane's velocity is the lab one less the body's rigid velocity at the
    frame (V, Ω from the trajectory), the caption and colour bar say so; an unknown flow is
    refused before anything is drawn."""
    v = view.load_view(run_out)
    k = int(v.field_frames()[-1])
    with pytest.raises(ValueError, match="flow: 'cell'"):
        view._Scene(v, (320, 240), np.array([k]), "cell")
    lab = view.plane_of(v.field_at(k), v.C[k], v.R[k])
    V, W = view.rigid_velocity(v.t, v.C, v.R, k)
    assert np.linalg.norm(W) > 0 and np.linalg.norm(V) > 0
    sc = view._Scene(v, (320, 240), np.array([k]), "body")
    try:
        sc.show(k)
        img = sc.image()
        want = lab.U - V - np.cross(W, lab.points() - v.C[k])
        assert np.allclose(sc.plane.U, want, rtol=0, atol=1e-12 * np.abs(lab.U).max())
        text = " ".join(a.GetText(i) or "" for a in sc.actors if hasattr(a, "GetText")
                        for i in range(8))                  # the caption: a corner annotation
        assert "(u - (V + W x (x - C)): the flow seen by the rigid body)" in text, text
        bar = sc.p.scalar_bars
        assert "relative speed [µm/s], log" in bar.keys()
        assert len(np.unique(img.reshape(-1, img.shape[-1]), axis=0)) > 200
    finally:
        sc.close()
