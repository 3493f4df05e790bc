"""XDMF sidecars read back by VTK's own reader (vtkXdmfReader through pyvista) and by meshio's
XDMF time-series reader, and the meshio VTK frames with their .pvd indices. Comparisons are
exact: both readers get the float64 bytes of the .h5 files unchanged."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import meshio
import numpy as np
import pytest

pv = pytest.importorskip("pyvista")

from ibsolver import geometry  # noqa: E402
from ibsolver.io import (RunReader, TrajectoryWriter, write_pvd, write_vtk_frame,  # noqa: E402
                         write_xdmf)

LAY = {"n_flagella": 2, "n_points": 7, "n_tracers": 5}


def frame(k: int, nb: int) -> dict:
    rng = np.random.default_rng(50 + k)
    return {"C": rng.normal(size=3), "R": np.eye(3), "X_body": rng.normal(size=(nb, 3)),
            "X_flagella": rng.normal(size=(2, 7, 3)), "D_flagella": rng.normal(size=(2, 7, 3, 3)),
            "tracers": rng.normal(size=(5, 3))}


def field(k: int) -> np.ndarray:
    return np.random.default_rng(90 + k).normal(size=(4, 3, 2, 3))


ORIGIN, SPACING, SHAPE = [1.0, -2.0, 0.5], [0.5, 0.25, 1.0], (4, 3, 2)


@pytest.fixture()
def run_dir(tmp_path):
    """A run with 4 frames and 3 velocity snapshots; the writer is still open (live run)."""
    Z = geometry.capsule_markers(2.0, 0.5, 0.3)
    lay = dict(LAY, n_body=len(Z))
    w = TrajectoryWriter(tmp_path / "run.h5", lay, {"config": {}}, static={"Z": Z})
    for k in range(4):
        w.append(0.25 * (k + 1), k + 1, frame(k, len(Z)))
        if k < 3:
            w.append_field(0.25 * (k + 1), "velocity", ORIGIN, SPACING, SHAPE, field(k), step=k + 1)
    yield tmp_path, w, len(Z)
    w.close()


def read_at(reader, t):
    reader.set_active_time_value(t)
    return reader.read()


def test_vtk_reads_trajectory_xdmf_exactly(run_dir):
    d, w, nb = run_dir
    paths = write_xdmf(d / "run.h5")            # while the writer still holds the file open
    assert [p.name for p in paths] == ["run_body.xdmf", "run_flagella.xdmf", "run_tracers.xdmf",
                                       "run_field_velocity.xdmf"]
    assert not (d / "run.xdmf").exists()        # no combined file: meshio reads one collection
    readers = {part: pv.get_reader(str(d / f"run_{part}.xdmf"))
               for part in ("body", "flagella", "tracers")}
    for reader in readers.values():
        assert type(reader).__name__ == "XdmfReader"      # vtkXdmfReader (XDMF 2)
        assert reader.time_values == [0.25, 0.5, 0.75, 1.0]
    faces = RunReader(d / "run.h5").static("faces")
    for k in (2, 0, 3, 1):                                # out of order: no stale VTK cache
        body, fl, tr = (read_at(readers[part], 0.25 * (k + 1))
                        for part in ("body", "flagella", "tracers"))
        fr = frame(k, nb)
        assert np.array_equal(body.points, fr["X_body"]), f"body points, frame {k}"
        assert body.n_cells == len(faces) and np.all(body.celltypes == pv.CellType.TRIANGLE)
        assert np.array_equal(body.cells.reshape(-1, 4)[:, 1:], faces)
        assert np.array_equal(fl.points, fr["X_flagella"].reshape(-1, 3)), f"flagella, frame {k}"
        assert np.all(fl.celltypes == pv.CellType.POLY_LINE) and fl.n_cells == 2
        assert np.array_equal(fl.cells, np.r_[7, 0:7, 7, 7:14])
        for i in range(3):
            assert np.array_equal(fl.point_data[f"D{i + 1}"],
                                  fr["D_flagella"][:, :, i, :].reshape(-1, 3)), (k, i)
        assert np.array_equal(fl.point_data["flagellum"], np.repeat([0, 1], 7))
        assert np.array_equal(tr.points, fr["tracers"]) and tr.n_cells == 5   # one per tracer
        assert np.all(tr.celltypes == pv.CellType.POLY_VERTEX)


def test_a_combined_file_of_an_earlier_version_is_removed_and_a_users_file_kept(run_dir):
    """run.xdmf (three collections: meshio read the last only) is no longer written; the one
    an earlier version left beside a run (it points into run_xdmf.h5) goes at the next
    update, so no stale frame list stays; a file of that name that is not ours stays."""
    d, w, nb = run_dir
    old = ('<?xml version="1.0" ?>\n<Xdmf Version="3.0">\n <Domain>\n  <Grid Name="body" '
           'GridType="Collection" CollectionType="Temporal"><Grid><Geometry><DataItem Format="HDF">'
           'run_xdmf.h5:/000000/body</DataItem></Geometry></Grid></Grid>\n </Domain>\n</Xdmf>\n')
    (d / "run.xdmf").write_text(old)
    write_xdmf(d / "run.h5")
    assert not (d / "run.xdmf").exists()
    (d / "run.xdmf").write_text("<my notes/>\n")
    write_xdmf(d / "run.h5")
    assert (d / "run.xdmf").read_text() == "<my notes/>\n"


def test_meshio_reads_the_part_files_exactly_while_the_writer_is_open(run_dir):
    d, w, nb = run_dir
    write_xdmf(d / "run.h5")
    faces = RunReader(d / "run.h5").static("faces")
    want = {"body": ("triangle", faces, "X_body"),
            "flagella": ("line", np.arange(14).reshape(2, 7), "X_flagella"),
            "tracers": ("vertex", np.arange(5)[:, None], "tracers")}
    for part, (ctype, conn, key) in want.items():
        with meshio.xdmf.TimeSeriesReader(d / f"run_{part}.xdmf") as r:
            pts, cells = r.read_points_cells()
            assert [c.type for c in cells] == [ctype] and np.array_equal(cells[0].data, conn)
            assert np.array_equal(pts, frame(0, nb)[key].reshape(-1, 3))
            assert r.num_steps == 4
            for k in (3, 0, 2):
                t, pd, _ = r.read_data(k)
                fr = frame(k, nb)
                assert t == 0.25 * (k + 1)
                assert np.array_equal(pd["X"], fr[key].reshape(-1, 3)), (part, k)
                if part == "flagella":
                    for i in range(3):
                        assert np.array_equal(pd[f"D{i + 1}"],
                                              fr["D_flagella"][:, :, i, :].reshape(-1, 3))


# A lab-fixed plane y = 1 with a scalar field (the fixture's box carries a vector field);
# spacings that are not binary fractions, so the points are not trivially exact.
PLANE = ([0.0, 1.0, -0.3], [0.1, 1.0, 0.3], (5, 1, 3))


def pressure(k: int) -> np.ndarray:
    return np.random.default_rng(70 + k).normal(size=PLANE[2])


def grid_of(origin, spacing, shape) -> np.ndarray:
    """origin + (i dx, j dy, l dz), numbered x fastest (point i + nx (j + ny l))."""
    l, j, i = np.meshgrid(*(np.arange(n) for n in shape[::-1]), indexing="ij")
    return np.stack([origin[0] + i * spacing[0], origin[1] + j * spacing[1],
                     origin[2] + l * spacing[2]], axis=-1).reshape(-1, 3)


def x_fastest(values: np.ndarray) -> np.ndarray:
    """(nx, ny, nz[, c]) -> (n_points[, c]) in the grid's point order."""
    v = values.transpose((2, 1, 0) + tuple(range(3, values.ndim)))
    return v.reshape((-1,) + values.shape[3:])


@pytest.fixture()
def fixed_grids(run_dir):
    """{name: (origin, spacing, shape, cell type, what the cells fill)}: the fixture's box
    (velocity, 3 snapshots) and a plane (pressure, 2 snapshots), XDMF written."""
    d, w, nb = run_dir
    for k in range(2):
        w.append_field(0.5 + 0.25 * k, "pressure", *PLANE, pressure(k), step=2 + k,
                       units="g um^-1 s^-2")
    write_xdmf(d / "run.h5")
    box = np.prod(np.multiply(SPACING, np.subtract(SHAPE, 1)))
    plane = PLANE[1][0] * (PLANE[2][0] - 1) * PLANE[1][2] * (PLANE[2][2] - 1)
    return d, {"velocity": (ORIGIN, SPACING, SHAPE, "hexahedron", box),
               "pressure": (*PLANE, "quad", plane)}


def _fixed_grid(fixed_grids, name):
    """(run directory, (origin, h, shape, cell type, size), the snapshots from RunReader)."""
    d, grids = fixed_grids
    with RunReader(d / "run.h5") as run:
        snaps = [run.field(name, k) for k in range(len(run.field_times(name)))]
    return d, grids[name], snaps


@pytest.mark.parametrize("name", ["velocity", "pressure"])
def test_meshio_reads_a_fixed_grid_field_exactly(fixed_grids, name):
    d, (origin, h, shape, ctype, size), snaps = _fixed_grid(fixed_grids, name)
    with meshio.xdmf.TimeSeriesReader(d / f"run_field_{name}.xdmf") as r:
        pts, cells = r.read_points_cells()
        assert np.array_equal(pts, grid_of(origin, h, shape))
        n_cells = int(np.prod([m - 1 for m in shape if m > 1]))
        assert [(c.type, len(c.data)) for c in cells] == [(ctype, n_cells)]
        corners = pts[cells[0].data]                      # (n_cells, 8 or 4, 3)
        ext = np.ptp(corners, axis=1)
        for ax in range(3):                               # each cell spans one grid step
            assert np.allclose(ext[:, ax], h[ax] if shape[ax] > 1 else 0, rtol=1e-12, atol=0)
        assert all(len(np.unique(c, axis=0)) == c.shape[0] for c in corners)
        # VTK's corner order: every edge of the cell (a face's cycle, then bottom to top) is
        # one grid step along one axis, so no face is twisted into a bow tie
        m = corners.shape[1] // 2 if ctype == "hexahedron" else corners.shape[1]
        ring = [(a, (a + 1) % m) for a in range(m)]
        edges = ring if ctype == "quad" else (
            ring + [(a + m, b + m) for a, b in ring] + [(a, a + m) for a in range(m)])
        for a, b in edges:
            assert np.all(np.sum(corners[:, a] != corners[:, b], axis=1) == 1), (a, b)
        assert np.prod(ext, axis=1, where=ext > 0).sum() == pytest.approx(size, rel=1e-12)
        assert r.num_steps == len(snaps)
        for k in range(r.num_steps):
            t, pd, _ = r.read_data(k)
            assert t == snaps[k].t and set(pd) == {name}    # the points do not move: no X
            assert np.array_equal(pd[name], x_fastest(snaps[k].values)), (name, k)


@pytest.mark.parametrize("name", ["velocity", "pressure"])
def test_vtk_reads_a_fixed_grid_field_exactly(fixed_grids, name):
    d, (origin, h, shape, ctype, size), snaps = _fixed_grid(fixed_grids, name)
    reader = pv.get_reader(str(d / f"run_field_{name}.xdmf"))
    assert reader.time_values == [s.t for s in snaps]
    cell = {"hexahedron": pv.CellType.HEXAHEDRON, "quad": pv.CellType.QUAD}[ctype]
    for k in reversed(range(len(snaps))):                 # out of order: no stale VTK cache
        g = read_at(reader, snaps[k].t)
        g = g[0] if isinstance(g, pv.MultiBlock) else g
        assert isinstance(g, pv.UnstructuredGrid) and np.all(g.celltypes == cell)
        assert np.array_equal(g.points, grid_of(origin, h, shape))
        assert np.array_equal(g.point_data[name], x_fastest(snaps[k].values)), (name, k)
        key = "Volume" if ctype == "hexahedron" else "Area"
        sizes = g.compute_cell_sizes(length=False, area=key == "Area",
                                     volume=key == "Volume").cell_data[key]
        assert np.all(sizes > 0)                          # VTK's corner order: none inverted
        assert sizes.sum() == pytest.approx(size, rel=1e-12)


def test_a_resume_replaces_the_cut_back_snapshots_of_a_fixed_grid(run_dir, fixed_grids):
    import h5py
    d, w, _ = run_dir
    w.close()
    with h5py.File(d / "run_xdmf.h5", "r") as g:         # the points once, values per snapshot
        v = g["fields/velocity"]
        assert v["points"].shape == (np.prod(SHAPE), 3)
        assert sorted(v) == ["000000", "000001", "000002", "cells", "points", "time"]
        assert all(list(v[k]) == ["values"] for k in ("000000", "000001", "000002"))
        kept = v["000000/values"].id.get_offset()
    with TrajectoryWriter.open_for_resume(d / "run.h5", 2, {"velocity": 1, "pressure": 1}) as w:
        w.append_field(0.3, "velocity", ORIGIN, SPACING, SHAPE, field(7), step=7)
    write_xdmf(d / "run.h5")
    with h5py.File(d / "run_xdmf.h5", "r") as g:         # snapshot 0 kept, not rewritten
        assert g["fields/velocity/000000/values"].id.get_offset() == kept
        assert sorted(g["fields/velocity"]) == ["000000", "000001", "cells", "points", "time"]
    with meshio.xdmf.TimeSeriesReader(d / "run_field_velocity.xdmf") as r:
        r.read_points_cells()
        got = [r.read_data(k)[:2] for k in range(r.num_steps)]
    assert [t for t, _ in got] == [0.25, 0.3]
    assert np.array_equal(got[0][1]["velocity"], x_fastest(field(0)))
    assert np.array_equal(got[1][1]["velocity"], x_fastest(field(7)))


def test_xdmf_rewritten_during_the_run_and_after_moving_the_directory(run_dir, tmp_path_factory):
    d, w, nb = run_dir
    write_xdmf(d / "run.h5")
    w.append(2.0, 10, frame(9, nb))
    write_xdmf(d / "run.h5")
    assert pv.get_reader(str(d / "run_flagella.xdmf")).time_values[-1] == 2.0
    w.close()
    moved = tmp_path_factory.mktemp("moved")
    for name in ("run.h5", "run_flagella.xdmf", "run_xdmf.h5"):
        shutil.copy(d / name, moved / name)
    m = read_at(pv.get_reader(str(moved / "run_flagella.xdmf")), 2.0)
    assert np.array_equal(m.points, frame(9, nb)["X_flagella"].reshape(-1, 3))
    with meshio.xdmf.TimeSeriesReader(moved / "run_flagella.xdmf") as r:
        r.read_points_cells()
        t, pd, _ = r.read_data(r.num_steps - 1)
    assert t == 2.0 and np.array_equal(pd["X"], frame(9, nb)["X_flagella"].reshape(-1, 3))


def test_xdmf_of_a_killed_run_lists_only_complete_frames(run_dir):
    d, w, nb = run_dir
    w.close()
    import h5py
    with h5py.File(d / "run.h5", "a") as f:        # a frame cut by a kill: X_body resized only
        f["frames/X_body"].resize((5, nb, 3))
    write_xdmf(d / "run.h5")
    for part in ("body", "flagella", "tracers"):
        assert pv.get_reader(str(d / f"run_{part}.xdmf")).time_values == [0.25, 0.5, 0.75, 1.0]
        with meshio.xdmf.TimeSeriesReader(d / f"run_{part}.xdmf") as r:
            r.read_points_cells()
            assert [r.read_data(k)[0] for k in range(r.num_steps)] == [0.25, 0.5, 0.75, 1.0]


def test_vtk_frames_and_pvd(run_dir):
    d, w, nb = run_dir
    run = RunReader(d / "run.h5")
    entries = []
    for k in range(2):
        fr = run.frame(k)
        paths = write_vtk_frame(d / "vtk", fr, step=fr["step"], faces=run.static("faces"))
        assert [p.name for p in paths] == [f"body_{k + 1:06d}.vtu", f"flagella_{k + 1:06d}.vtu",
                                           f"tracers_{k + 1:06d}.vtu"]
        entries.append((fr["t"], paths[1]))
        body, fl = pv.read(paths[0]), pv.read(paths[1])
        assert np.array_equal(body.points, fr["X_body"]) and body.n_cells == len(run.static("faces"))
        assert np.array_equal(fl.points, fr["X_flagella"].reshape(-1, 3))
        assert fl.n_cells == 2 * 6 and np.all(fl.celltypes == pv.CellType.LINE)
        assert np.array_equal(fl.point_data["D3"], fr["D_flagella"][:, :, 2].reshape(-1, 3))
        assert np.array_equal(pv.read(paths[2]).points, fr["tracers"])
    pvd = write_pvd(d / "vtk" / "flagella.pvd", entries)
    r = pv.get_reader(str(pvd))
    assert r.time_values == [0.25, 0.5]
    r.set_active_time_value(0.5)
    assert np.array_equal(r.read()[0].points, run.frame(1)["X_flagella"].reshape(-1, 3))
    with pytest.raises(ValueError, match="expected \\(n_T, 3\\) indices"):
        write_vtk_frame(d / "vtk", run.frame(0), step=0, faces=np.array([[0, 1, nb]]))
    run.close()


def test_no_sidecar_without_frames(tmp_path):
    """vtkXdmfReader segfaults on an XDMF Domain without grids: write none (and drop a stale
    one when a resume cuts the run back to 0 frames)."""
    p = tmp_path / "run.h5"
    with TrajectoryWriter(p, {"n_body": 0, "n_flagella": 1, "n_points": 3}) as w:
        assert write_xdmf(p) == [] and not list(tmp_path.glob("*.xdmf"))
        w.append(0.0, 0, {"X_flagella": np.zeros((1, 3, 3))})
        assert write_xdmf(p) == [tmp_path / "run_flagella.xdmf"]
    TrajectoryWriter.open_for_resume(p, 0).close()
    assert write_xdmf(p) == [] and not list(tmp_path.glob("*.xdmf"))
    assert not (tmp_path / "run_flagella.xdmf").exists() and not (tmp_path / "run_xdmf.h5").exists()


LIVE_WRITER = textwrap.dedent("""
    import sys, time, numpy as np
    sys.path.insert(0, {root!r})
    from ibsolver.io import TrajectoryWriter, write_xdmf
    w = TrajectoryWriter({path!r}, dict(n_body=0, n_flagella=2, n_points=50))
    k = 0
    while True:
        w.append(0.01 * (k + 1), k + 1, {{"X_flagella": np.full((2, 50, 3), float(k)),
                                          "D_flagella": np.full((2, 50, 3, 3), float(k))}})
        if k % 5 == 4:
            write_xdmf({path!r})
            print(k, flush=True)
        k += 1
        time.sleep(0.002)
""")


def test_vtk_reads_a_run_another_process_is_writing(tmp_path):
    """What ParaView does with a live run: a second process reads the latest frame while the
    writer appends and rewrites the sidecar (the writer holds no HDF5 lock).

    Best effort, not guaranteed: without SWMR a read that coincides with a flush can fail
    (VTK logs "Cannot open run.h5" or "... run_xdmf.h5" and returns uninitialised points or no
    point data for that step); reading again works. So: most reads exact, the run seen
    advancing.
    """
    root = Path(__file__).resolve().parents[1]
    p = tmp_path / "run.h5"
    proc = subprocess.Popen([sys.executable, "-c", LIVE_WRITER.format(root=str(root), path=str(p))],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline(), "writer died"
        exact, n_reads = set(), 16
        n_ok = 0
        for _ in range(n_reads):
            r = pv.get_reader(str(tmp_path / "run_flagella.xdmf"))
            t = r.time_values[-1]
            fl = read_at(r, t)
            k = round(t / 0.01) - 1
            if "D2" in fl.point_data and np.all(fl.points == k) and np.all(fl.point_data["D2"] == k):
                exact.add(k)
                n_ok += 1
            time.sleep(0.02)
        assert n_ok >= n_reads // 2, f"only {n_ok} of {n_reads} live reads exact"
        assert len(exact) > 1, "the reader saw the run advance"
        for attempt in range(3):                # our reader on the live file, same caveat
            try:
                with RunReader(p) as run:
                    last = run.frame(-1)["X_flagella"]
                    assert np.all(last == run.n_frames - 1), run.n_frames
                break
            except (OSError, ValueError, KeyError):
                if attempt == 2:
                    raise
                time.sleep(0.05)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
