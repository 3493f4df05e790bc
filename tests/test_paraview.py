"""ParaView's own readers open what a run writes: every XDMF file with the "XDMF Reader"
(vtkXdmfReader) and both XDMF3 readers (Xdmf3ReaderS, Xdmf3ReaderT), every .pvd with the PVD
reader (scripts/paraview_read.py, run by ParaView's Python). Known answers: run.h5 itself,
through RunReader: the times, point counts, cell types (VTK ids) and the points at the first
and last time. Skipped where pvpython is not installed (scripts/setup.sh does not install
ParaView; Debian: apt-get install python3-paraview)."""
from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from ibsolver import io
from ibsolver.cli import main

from test_driver import tiny_case

ROOT = Path(__file__).resolve().parents[1]
PVPYTHON = shutil.which("pvpython")
pytestmark = pytest.mark.skipif(PVPYTHON is None, reason="ParaView (pvpython) not installed")

VTK_TRIANGLE, VTK_POLY_LINE, VTK_LINE, VTK_VERTEX, VTK_POLY_VERTEX, VTK_QUAD = 5, 4, 3, 1, 2, 9


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    case = tiny_case(tmp_path_factory.mktemp("pv"), t_end=2.0e-5,
                     extra="vtk = true\n[output.tracers]\ncounts = [2, 3]\n"
                           "[output.field]\nevery = 1.0e-5\nshape = [3, 1, 4]")
    assert main(["run", str(case), "--quiet"]) == 0
    out = case / "output"
    res = subprocess.run([PVPYTHON, str(ROOT / "scripts" / "paraview_read.py"), str(out)],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    return out, json.loads(res.stdout)


def test_paraview_opens_every_xdmf_and_pvd_file_with_each_of_its_readers(report):
    out, rep = report
    files = rep["files"]
    want = {f"{p.name}|{kind}" for p in out.glob("*.xdmf")
            for kind in ("XDMFReader", "Xdmf3ReaderS", "Xdmf3ReaderT")}
    want |= {f"vtk/{p.name}|PVDReader" for p in (out / "vtk").glob("*.pvd")}
    assert set(files) == want and len(want) == 5 * 3 + 3
    assert not [k for k, v in files.items() if "error" in v]
    with io.RunReader(out / "run.h5") as r:
        lay, times = r.layout, list(r.times)
        first, last = r.frame(0), r.frame(-1)
        n_faces = len(r.static("faces"))
        ftimes = list(r.field_times("velocity"))
        plane = r.field("velocity", -1).points().transpose(2, 1, 0, 3).reshape(-1, 3)
    nf, m = lay["n_flagella"], lay["n_points"]
    parts = {"body": ("X_body", lay["n_body"], n_faces, [VTK_TRIANGLE]),
             "flagella": ("X_flagella", nf * m, nf, [VTK_POLY_LINE]),
             "tracers": ("tracers", lay["n_tracers"], lay["n_tracers"], [VTK_POLY_VERTEX])}
    pvd_cells = {"body": [VTK_TRIANGLE], "flagella": [VTK_LINE], "tracers": [VTK_VERTEX]}
    for key, got in files.items():
        name, kind = key.split("|")
        part = Path(name).stem.removeprefix("run_")
        if part.startswith("field_"):
            assert got["times"] == pytest.approx(ftimes, rel=1e-15, abs=0), key
            step = got["steps"][repr(got["times"][-1])]
            assert step["cell_types"] == [VTK_QUAD] and step["n_cells"] == 2 * 3, key
            assert np.array_equal(step["points"], plane), key
            assert part.removeprefix("field_") in step["point_arrays"], key
            continue
        series, n_pts, n_cells, cells = parts[part]
        assert got["times"] == pytest.approx(times, rel=1e-15, abs=0), key
        for t, fr in ((got["times"][0], first), (got["times"][-1], last)):
            step = got["steps"][repr(t)]
            assert step["n_points"] == n_pts, key
            assert np.array_equal(step["points"], fr[series].reshape(-1, 3)), (key, t)
            if kind == "PVDReader":
                assert step["cell_types"] == pvd_cells[part], key
            else:
                assert step["cell_types"] == cells and step["n_cells"] == n_cells, key
        if part == "flagella":
            assert {"torsion", "curvature", "twist", "force", "torque"} <= set(step["point_arrays"])
