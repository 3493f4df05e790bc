"""What a real (tiny) run leaves in its output directory, read back as a user would: every
dataset of run.h5 against the schema table, units fixed by the physics, the field steps, file
modes under a umask, the .pvd indices of vtk/, and the XDMF 3 sidecars through both meshio's
and VTK's readers (names, times, point counts, polylines with torsion & co.)."""
from __future__ import annotations

import os
import stat

import h5py
import meshio
import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from ibsolver import io  # noqa: E402
from ibsolver.cli import main  # noqa: E402
from ibsolver.io import schema  # noqa: E402
from ibsolver.io.vtk import half_to_points  # noqa: E402

from test_driver import tiny_case  # noqa: E402

UMASK = 0o027          # group may read, others nothing: modes 0640 (files), not mkstemp's 0600


@pytest.fixture(scope="module")
def run_out(tmp_path_factory):
    """One tiny run (11 frames, 3 field snapshots, tracers, vtk) under umask 0o027."""
    case = tiny_case(tmp_path_factory.mktemp("files"), t_end=2.0e-5,
                     extra="vtk = true\n[output.tracers]\ncounts = [2, 3]\n"
                           "[output.field]\nevery = 1.0e-5\nshape = [3, 1, 4]")
    old = os.umask(UMASK)
    try:
        assert main(["run", str(case)]) == 0
    finally:
        os.umask(old)
    return case / "output"


def datasets(f: h5py.File) -> dict[str, h5py.Dataset]:
    out = {}
    f.visititems(lambda name, obj: out.__setitem__("/" + name, obj)
                 if isinstance(obj, h5py.Dataset) else None)
    return out


def test_every_dataset_has_the_units_and_description_of_the_schema(run_out):
    with h5py.File(run_out / "run.h5", "r") as f:
        ds = datasets(f)
        assert len(ds) > 25
        for path, d in ds.items():
            spec = schema.dataset_spec(path)          # KeyError: a dataset the table lacks
            assert d.attrs["units"] == spec.units, path
            assert d.attrs["description"] == spec.description and spec.description, path
            if spec.components:
                assert d.attrs["components"].split() == list(spec.components), path
                assert d.shape[-1] == len(spec.components), path
        # the physics, written out here and not read from the table
        expect = {"/fields/angular_velocity/values": "s^-1", "/fields/velocity/values": "um s^-1",
                  "/diagnostics/net_force": "g um s^-2", "/diagnostics/net_torque": "g um^2 s^-2",
                  "/frames/energy": "g um^2 s^-2", "/frames/torsion": "um^-1",
                  "/frames/flagellar_force": "g um s^-2", "/scales/time": "s",
                  "/frames/X_flagella": "um", "/static/eps": "um"}
        for path, units in expect.items():
            assert f[path].attrs["units"] == units, path
        assert f["/frames/energy"].attrs["components"] == "bending twist shear stretch"
    with io.RunReader(run_out / "run.h5") as r:
        assert r.units("net_force") == "g um s^-2" and r.units("energy") == "g um^2 s^-2"
        assert r.field("angular_velocity", 0).units == "s^-1"
        assert r.components("energy") == ("bending", "twist", "shear", "stretch")
        assert r.components("C") == () and "centroid" in r.description("C")


def test_field_frames_carry_the_real_step(run_out):
    with io.RunReader(run_out / "run.h5") as r:
        step_at = dict(zip(np.round(r.times, 12), r.steps))
        for name in ("velocity", "angular_velocity"):
            ts = r.field_times(name)
            assert len(ts) == 2                       # t = 0 and 1e-5 (every 1e-5 s)
            for k, t in enumerate(ts):
                fr = r.field(name, k)
                assert fr.step >= 0 and fr.step == step_at[round(float(t), 12)], (name, k)
            assert r.field(name, 1).step == 10        # dt = 1e-6
    xml = (run_out / "run_field_velocity.xdmf").read_text()
    assert '<Information Name="step" Value="10"/>' in xml and 'Value="-1"' not in xml


def test_output_files_honour_the_umask(run_out):
    files = [p for p in run_out.rglob("*") if p.is_file()]
    names = {p.name for p in files}
    assert {"run.h5", "run_flagella.xdmf", "run_field_velocity.xdmf",
            "run_xdmf.h5", "summary.json", "flagella.pvd"} <= names
    for p in files:
        if p.name == "checkpoint.h5":                 # ibsolver/io/checkpoint.py: not this test's
            continue
        assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~UMASK, p.name


def test_atomic_text_write_honours_the_umask(tmp_path):
    from ibsolver.io.xdmf import atomic_write_text
    for mask in (0o022, 0o077, 0o002):
        old = os.umask(mask)
        try:
            atomic_write_text(tmp_path / "a.xdmf", "x")
            (tmp_path / "b.txt").write_text("x")      # what a plain open gives
        finally:
            os.umask(old)
        assert stat.S_IMODE((tmp_path / "a.xdmf").stat().st_mode) == \
            stat.S_IMODE((tmp_path / "b.txt").stat().st_mode) == 0o666 & ~mask
        (tmp_path / "a.xdmf").unlink()
        (tmp_path / "b.txt").unlink()


def test_vtk_directory_has_pvd_indices_with_physical_times(run_out):
    with io.RunReader(run_out / "run.h5") as r:
        times, steps = list(r.times), list(r.steps)
        last = r.frame(-1)
    for kind in ("body", "flagella", "tracers"):
        reader = pv.get_reader(str(run_out / "vtk" / f"{kind}.pvd"))
        assert reader.time_values == pytest.approx(times, rel=1e-15, abs=0), kind
        files = [os.path.basename(d.path) for d in reader.datasets]
        assert files == [f"{kind}_{s:06d}.vtu" for s in steps], kind
    reader = pv.get_reader(str(run_out / "vtk" / "flagella.pvd"))
    reader.set_active_time_value(times[-1])
    fl = reader.read()[0]
    assert np.array_equal(fl.points, last["X_flagella"].reshape(-1, 3))
    assert np.array_equal(fl.point_data["torsion"], half_to_points(last["torsion"]).ravel())
    tube = fl.extract_surface(algorithm=None).strip().tube(radius=0.05)
    assert tube.n_points > 0 and tube.n_cells > 0
    # every .vtu read by meshio as by VTK: the same points, array names and values
    vtus = sorted((run_out / "vtk").glob("*.vtu"))
    assert len(vtus) == 3 * len(times)
    for path in vtus:
        m, g = meshio.read(path), pv.read(path)
        assert np.array_equal(m.points, g.points) and set(m.point_data) == set(g.point_data)
        for name, a in m.point_data.items():
            assert np.array_equal(a, g.point_data[name]), (path.name, name)


def test_vtk_pvd_entries_replayed_after_a_resume_are_replaced(tmp_path):
    frame = {"X_flagella": np.zeros((1, 3, 3))}
    for t, s in ((0.1, 1), (0.2, 2), (0.3, 3), (0.2, 2), (0.25, 5)):   # resumed after t = 0.1
        io.write_vtk_frame(tmp_path, frame, step=s, t=t)
    r = pv.get_reader(str(tmp_path / "flagella.pvd"))
    assert r.time_values == [0.1, 0.2, 0.25]
    assert [os.path.basename(d.path) for d in r.datasets] == \
        ["flagella_000001.vtu", "flagella_000002.vtu", "flagella_000005.vtu"]


def meshio_series(path):
    """(points, cells, [(t, point_data)]) through meshio's XDMF time-series reader."""
    with meshio.xdmf.TimeSeriesReader(path) as r:
        pts, cells = r.read_points_cells()
        return pts, cells, [r.read_data(k)[:2] for k in range(r.num_steps)]


def vtk_at(path, t):
    reader = pv.get_reader(str(path))
    assert type(reader).__name__ == "XdmfReader"
    reader.set_active_time_value(t)
    m = reader.read()
    return reader, (m[0] if isinstance(m, pv.MultiBlock) else m)


def test_xdmf_sidecars_read_by_meshio_and_vtk(run_out):
    run = io.RunReader(run_out / "run.h5")
    lay, times = run.layout, list(run.times)
    nf, m = lay["n_flagella"], lay["n_points"]
    n_pts = {"body": lay["n_body"], "flagella": nf * m, "tracers": lay["n_tracers"]}
    key = {"body": "X_body", "flagella": "X_flagella", "tracers": "tracers"}
    cell = {"body": ("triangle", (len(run.static("faces")), 3)), "flagella": ("line", (nf, m)),
            "tracers": ("vertex", (lay["n_tracers"], 1))}
    for part in ("body", "flagella", "tracers"):
        path = run_out / f"run_{part}.xdmf"
        pts, cells, steps = meshio_series(path)
        assert [t for t, _ in steps] == times, part
        assert pts.shape == (n_pts[part], 3), part
        assert [(c.type, c.data.shape) for c in cells] == [cell[part]], part
        for k in (0, len(times) - 1):                 # moving geometry: point vector X per step
            X = run.frame(k)[key[part]].reshape(-1, 3)
            assert np.array_equal(steps[k][1]["X"], X), (part, k)
            reader, g = vtk_at(path, times[k])
            assert reader.time_values == pytest.approx(times, rel=1e-15, abs=0)
            assert g.n_points == n_pts[part] and np.array_equal(g.points, X), (part, k)
    # flagella: polylines with per-point torsion, curvature, twist, force, torque
    pts, cells, steps = meshio_series(run_out / "run_flagella.xdmf")
    assert np.array_equal(cells[0].data, np.arange(nf * m).reshape(nf, m))
    fr = run.frame(-1)
    pd = steps[-1][1]
    assert {"torsion", "curvature", "twist", "force", "torque", "D1", "D2", "D3",
            "flagellum"} <= set(pd)
    for name in ("torsion", "curvature", "twist"):
        assert np.array_equal(pd[name], half_to_points(fr[name]).ravel()), name
    assert np.array_equal(pd["force"], fr["flagellar_force"].reshape(-1, 3))
    assert np.array_equal(pd["torque"], fr["flagellar_torque"].reshape(-1, 3))
    assert np.all(pd["curvature"] >= 0) and np.ptp(pd["torsion"]) > 0
    _, g = vtk_at(run_out / "run_flagella.xdmf", times[-1])
    assert g.n_cells == nf and np.all(g.celltypes == pv.CellType.POLY_LINE)
    for name in ("torsion", "curvature", "twist", "force", "torque"):
        assert np.array_equal(g.point_data[name], pd[name]), name
    lines = g.extract_surface(algorithm=None)
    assert lines.n_lines == nf
    tube = lines.tube(radius=0.05, scalars=None)
    assert tube.n_points >= 3 * nf * m and "torsion" in tube.point_data
    run.close()


# units of every array in the XDMF files, written out here (the physics), not read from the
# schema: positions um, strains um^-1, force on the fluid g um s^-2, torque g um^2 s^-2, u um/s,
# (1/2) curl u 1/s; triads and ids are pure numbers
XDMF_UNITS = {"time": "s", "X": "um", "torsion": "um^-1", "curvature": "um^-1",
              "twist": "um^-1", "force": "g um s^-2", "torque": "g um^2 s^-2", "D1": "1",
              "D2": "1", "D3": "1", "flagellum": "1", "velocity": "um s^-1",
              "angular_velocity": "s^-1"}


def xdmf_units(path) -> dict:
    """The {array: units} of the Domain's ``units`` Information element."""
    import json
    import xml.etree.ElementTree as ET
    info = [e for e in ET.parse(path).getroot().find("Domain") if e.tag == "Information"
            and e.get("Name") == "units"]
    assert len(info) == 1, path
    return json.loads(info[0].get("Value"))


def test_every_xdmf_file_opens_with_meshio_and_vtk_at_every_time(run_out):
    """All the sidecars the run wrote, the lab-fixed field planes included: both readers give
    the run's times, the same array names and points; the fields' values are RunReader.field's,
    exactly; every array's units are in the file. One temporal collection per file, so
    meshio's TimeSeriesReader reads each in full (no combined run.xdmf)."""
    paths = sorted(run_out.glob("*.xdmf"))
    assert {p.name for p in paths} == {"run_body.xdmf", "run_flagella.xdmf",
                                       "run_tracers.xdmf", "run_field_velocity.xdmf",
                                       "run_field_angular_velocity.xdmf"}
    run = io.RunReader(run_out / "run.h5")
    for path in paths:
        pts, cells, steps = meshio_series(path)
        field = path.stem[len("run_field_"):] if path.stem.startswith("run_field_") else None
        times = list(run.field_times(field)) if field else list(run.times)
        assert [t for t, _ in steps] == times, path.name
        reader = pv.get_reader(str(path))
        assert reader.time_values == pytest.approx(times, rel=1e-15, abs=0), path.name
        units = xdmf_units(path)
        for k, t in enumerate(times):
            _, g = vtk_at(path, t)
            X = steps[k][1].get("X", pts)                 # moving parts carry their points
            assert np.array_equal(g.points, X), (path.name, k)
            assert set(g.point_data) == set(steps[k][1]), (path.name, k)
            assert set(units) == {"time", *steps[k][1]}, (path.name, k)
            if field:
                fr = run.field(field, k)
                want = fr.values.transpose(2, 1, 0, 3).reshape(-1, 3)   # x fastest
                assert np.array_equal(pts, fr.points().transpose(2, 1, 0, 3).reshape(-1, 3))
                assert np.array_equal(steps[k][1][field], want), (field, k)
                assert np.array_equal(g.point_data[field], want), (field, k)
        assert units == {n: XDMF_UNITS[n] for n in units}, path.name
        if field:                                         # the fixture's plane, 3 x 1 x 4
            assert [(c.type, c.data.shape) for c in cells] == [("quad", (2 * 3, 4))]
    run.close()


def test_xdmf_data_file_is_updated_incrementally_and_rebuilt_when_broken(tmp_path):
    p = tmp_path / "run.h5"
    lay = {"n_body": 0, "n_flagella": 1, "n_points": 3}
    with io.TrajectoryWriter(p, lay) as w:
        for k in range(3):
            w.append(0.1 * (k + 1), k + 1, {"X_flagella": np.full((1, 3, 3), float(k))})
        io.write_xdmf(p)
        with h5py.File(tmp_path / "run_xdmf.h5", "r") as g:
            ids = {k: g[k]["flagella"].id.get_offset() for k in ("000000", "000002")}
        w.append(0.4, 4, {"X_flagella": np.full((1, 3, 3), 3.0)})
        io.write_xdmf(p)
        with h5py.File(tmp_path / "run_xdmf.h5", "r") as g:
            assert g["000000"]["flagella"].id.get_offset() == ids["000000"]    # kept, not rewritten
            assert np.array_equal(g["time"][()], w._f["scales/time"][()])
    (tmp_path / "run_xdmf.h5").write_bytes(b"garbage: a kill during an update")
    io.write_xdmf(p)
    _, _, steps = meshio_series(tmp_path / "run_flagella.xdmf")
    assert [float(s[1]["X"][0, 0]) for s in steps] == [0.0, 1.0, 2.0, 3.0]
    w = io.TrajectoryWriter.open_for_resume(p, 2)          # cut back: frames 3, 4 replaced
    w.append(0.35, 9, {"X_flagella": np.full((1, 3, 3), 7.0)})
    w.close()
    io.write_xdmf(p)
    _, _, steps = meshio_series(tmp_path / "run_flagella.xdmf")
    assert [(t, float(d["X"][0, 0])) for t, d in steps] == [(0.1, 0.0), (0.2, 1.0), (0.35, 7.0)]


def run_view_command(run_out, out, frames: int = 3):
    """``python -m postprocess view RUN --movie`` off-screen: (the PNG as an RGB int array,
    the MP4's frame reader); the PNG is the last velocity snapshot's frame (the default)."""
    import subprocess
    import sys
    from pathlib import Path

    from PIL import Image
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    res = subprocess.run([sys.executable, "-m", "postprocess", "view", str(run_out), "--out",
                          str(out), "--movie", "--frames", str(frames)],
                         cwd=Path(__file__).resolve().parents[1], capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-2000:]
    with io.RunReader(run_out / "run.h5") as r:
        last_step = r.field("velocity", -1).step
    png = out / f"view_{last_step:06d}.png"
    assert res.stdout.split() == [str(png), str(out / "view.mp4")]
    img = np.asarray(Image.open(png).convert("RGB")).astype(int)
    assert img.shape == (768, 1024, 3)
    return img, imageio_ffmpeg.read_frames(str(out / "view.mp4"))


def test_view_script_writes_a_nonblank_png_and_mp4(run_out, tmp_path):
    """``python -m postprocess view`` off-screen on the tiny run (which has a |u| plane)."""
    img, frames = run_view_command(run_out, tmp_path / "view")
    colours = np.unique(img.reshape(-1, 3), axis=0)
    assert len(colours) > 200, "blank or nearly uniform picture"
    white = np.all(img > 245, axis=-1).mean()
    assert 0.05 < white < 0.95, white
    blue = (img[..., 2] - img[..., 0] > 60) & (img[..., 2] > 90)   # torsion < 0, RdBu_r
    assert blue.sum() > 500
    meta = next(frames)
    imgs = [np.frombuffer(f, np.uint8) for f in frames]
    with io.RunReader(run_out / "run.h5") as r:     # frames at the 2 velocity snapshots only
        n_snap = len(r.field_times("velocity"))
    assert meta["size"] == (960, 720) and len(imgs) == min(3, n_snap) == 2
    assert all(np.ptp(f) > 100 and len(np.unique(f)) > 100 for f in imgs)


def test_view_colours_flagella_by_torsion_on_a_symmetric_diverging_scale(run_out):
    from postprocess import view
    v = view.load_view(run_out)
    with io.RunReader(run_out / "run.h5") as r:
        eps, nb = r.static("eps"), r.layout["n_body"]
        assert np.array_equal(v.torsion, view.half_to_points_series(r.series("torsion")))
    assert v.radius == pytest.approx(0.61 * 0.2)          # tiny case: flagellar eps 0.2 um
    assert np.all(eps[nb:] == 0.2)
    assert v.fields is not None and v.field_at(len(v.t) - 1).t == v.field_t[-1]
    sc = view._Scene(v, (320, 240), np.arange(len(v.t)))
    try:
        sc.show(len(v.t) - 1)
        tmax = float(np.abs(v.torsion).max())
        tubes = [a for a in sc.actors if getattr(a, "mapper", None) is not None
                 and a.mapper.array_name == "torsion"]
        assert len(tubes) == v.Xf.shape[1]
        for a in tubes:
            assert a.mapper.scalar_range == pytest.approx((-tmax, tmax))
        assert view.TORSION_CMAP in ("RdBu_r", "coolwarm", "seismic", "bwr")   # diverging
    finally:
        sc.close()


def test_a_run_written_before_the_new_series_resumes_with_its_own_keys(tmp_path):
    """A run.h5 without curvature, twist, flagellar_force/_torque (what the driver wrote
    before) is resumed by the present driver: the writer keeps the file's frame keys."""
    from test_driver import tiny_case
    case = tiny_case(tmp_path, t_end=2.0e-5, ckpt=10)
    assert main(["run", str(case)]) == 0
    h5 = case / "output" / "run.h5"
    new = ("curvature", "twist", "flagellar_force", "flagellar_torque")
    with h5py.File(h5, "a") as f:
        n0 = f["scales/time"].shape[0]
        for k in new:
            del f["frames"][k]
    assert main(["run", str(case), "--resume", "--t-end", "3.0e-5"]) == 0
    with io.RunReader(h5) as r:
        assert r.n_frames > n0 and r.times[-1] == pytest.approx(3.0e-5)
        assert not set(new) & set(r.keys) and "torsion" in r.keys
    _, _, steps = meshio_series(case / "output" / "run_flagella.xdmf")
    assert "torsion" in steps[-1][1] and "curvature" not in steps[-1][1]


def test_units_that_contradict_the_schema_are_refused_before_anything_is_written(tmp_path):
    lay = {"n_body": 0, "n_flagella": 1, "n_points": 3}
    with pytest.raises(ValueError, match="DIAGNOSTICS"):
        io.TrajectoryWriter(tmp_path / "a.h5", lay, diagnostic_units={"net_force": "1"})
    with pytest.raises(ValueError, match="KNOWN_SERIES"):
        io.TrajectoryWriter(tmp_path / "b.h5", lay, extra_series={"torsion": ((1, 2), "1")})
    assert not (tmp_path / "a.h5").exists() and not (tmp_path / "b.h5").exists()
    with io.TrajectoryWriter(tmp_path / "c.h5", lay) as w:
        w.append(0.0, 0, {"X_flagella": np.zeros((1, 3, 3))}, {"net_force": 0.0, "mine": 1.0})
        with pytest.raises(ValueError, match="FIELDS"):
            w.append_field(0.0, "angular_velocity", [0, 0, 0], [1, 1, 1], (1, 1, 1),
                           np.zeros((1, 1, 1, 3)), units="um s^-1")
        with pytest.raises(ValueError, match="give its units"):
            w.append_field(0.0, "pressure", [0, 0, 0], [1, 1, 1], (1, 1, 1), np.zeros((1, 1, 1)))
        assert w.counts()["field_frames"] == {}
    with io.RunReader(tmp_path / "c.h5") as r:
        assert r.units("net_force") == "g um s^-2" and r.units("mine") == "1"
        assert r.description("mine") == "user diagnostic"
