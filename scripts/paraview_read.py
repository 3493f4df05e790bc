"""Open every XDMF and PVD file of a run directory with ParaView's own readers and print what
they give, as JSON: run with ParaView's Python, ``pvpython scripts/paraview_read.py RUN_DIR``
(Debian: ``apt-get install python3-paraview``; not installed by scripts/setup.sh).

For each file and reader (XDMF: "XDMF Reader" = vtkXdmfReader, and the XDMF3 readers
Xdmf3ReaderS / Xdmf3ReaderT; .pvd: the PVD reader): the time values and, at the first and last
time, the number of points and cells, the point-array names and the points themselves, so a
test (tests/test_paraview.py) can compare them with run.h5. Uses only paraview.simple (no
ibsolver, no numpy: pvpython runs the system Python)."""
import json
import sys
from pathlib import Path

from paraview import servermanager
from paraview import simple

READERS = {".xdmf": ("XDMFReader", "Xdmf3ReaderS", "Xdmf3ReaderT"), ".pvd": ("PVDReader",)}
FILE_PROPERTY = {"XDMFReader": "FileNames", "Xdmf3ReaderS": "FileName",
                 "Xdmf3ReaderT": "FileName", "PVDReader": "FileName"}


def blocks(data):
    """The leaf datasets of what a reader produced (a multiblock or one dataset)."""
    if data.IsA("vtkMultiBlockDataSet"):
        out = []
        for i in range(data.GetNumberOfBlocks()):
            b = data.GetBlock(i)
            if b is not None:
                out.extend(blocks(b))
        return out
    return [data]


def describe(data) -> dict:
    leaves = blocks(data)
    d = leaves[0]
    pts = d.GetPoints()
    return {"n_blocks": len(leaves), "n_points": d.GetNumberOfPoints(),
            "n_cells": d.GetNumberOfCells(),
            "cell_types": sorted({d.GetCellType(i) for i in range(d.GetNumberOfCells())}),
            "point_arrays": sorted(d.GetPointData().GetArrayName(i)
                                   for i in range(d.GetPointData().GetNumberOfArrays())),
            "points": [list(pts.GetPoint(i)) for i in range(pts.GetNumberOfPoints())]
            if pts is not None else []}


def read(path: Path, kind: str) -> dict:
    reader = getattr(simple, kind)(**{FILE_PROPERTY[kind]: [str(path)] if kind == "XDMFReader"
                                      else str(path)})
    times = list(reader.TimestepValues) if reader.TimestepValues else []
    out = {"times": times, "steps": {}}
    for t in ([times[0], times[-1]] if times else [None]):
        reader.UpdatePipeline(t) if t is not None else reader.UpdatePipeline()
        out["steps"][repr(t)] = describe(servermanager.Fetch(reader))
    simple.Delete(reader)
    return out


def main(run_dir: str) -> int:
    run = Path(run_dir)
    report = {"paraview": simple.GetParaViewVersion().GetVersion()
              if hasattr(simple.GetParaViewVersion(), "GetVersion")
              else str(simple.GetParaViewVersion()), "files": {}}
    paths = sorted(run.glob("*.xdmf")) + sorted((run / "vtk").glob("*.pvd"))
    for path in paths:
        for kind in READERS[path.suffix]:
            key = f"{path.relative_to(run)}|{kind}"
            try:
                report["files"][key] = read(path, kind)
            except Exception as e:          # a reader that refuses the file: say so, go on
                report["files"][key] = {"error": f"{type(e).__name__}: {e}"}
    json.dump(report, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
