"""XDMF (version 2) sidecars that let ParaView / VTK open a run's HDF5 file as a time series.

:func:`write_xdmf` writes, next to ``run.h5``,

* ``run.xdmf``: three temporal collections over the complete trajectory frames
    - ``body``: triangle surface (static/faces) on the moving body markers frames/X_body;
    - ``flagella``: one polyline per flagellum on frames/X_flagella, point vectors D1, D2, D3
      (the triad rows, hyperslabs of frames/D_flagella) and the point scalar ``flagellum``;
    - ``tracers``: points (polyvertex) on frames/tracers;
* ``run_field_<name>.xdmf`` for each grid field: a temporal collection of 3DCoRectMesh
  (ORIGIN_DXDYDZ) grids with the values as a node attribute. One file per field because
  vtkXdmfReader reports the union of several collections' times unsorted (seen with VTK 9.7:
  (0.5, 0.25, 0.75)), which a viewer's animation does not expect.

Only XML is written (atomically, so a viewer never reads half a file); all numbers stay in
the .h5, referenced by relative path so the run directory can be moved. It can be rewritten
at any time, e.g. after every frame, while the writer keeps the .h5 open.

XDMF orders structured dimensions slowest first (z, y, x); the writer stores field values in
that order and gives Origin and DxDyDz as (z, y, x) accordingly.
"""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import h5py
import numpy as np

from ibsolver.io.fields import field_valid
from ibsolver.io.schema import valid_length

__all__ = ["write_xdmf"]

_HEAD = '<?xml version="1.0" ?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n<Xdmf Version="2.0">\n <Domain>\n'
_TAIL = " </Domain>\n</Xdmf>\n"


def _dims(shape) -> str:
    return " ".join(str(int(s)) for s in shape)


def _h5item(h5name: str, dset: str, shape, precision: int = 8, number: str = "Float") -> str:
    return (f'<DataItem Dimensions="{_dims(shape)}" NumberType="{number}" '
            f'Precision="{precision}" Format="HDF">{escape(h5name)}:{dset}</DataItem>')


def _slab(h5name: str, dset: str, full, start, count, out_shape) -> str:
    """Hyperslab of an HDF5 dataset: rows start/count (stride 1), reshaped to out_shape."""
    r = len(full)
    sel = f"{_dims(start)} {_dims([1] * r)} {_dims(count)}"
    # The comment is the element's first child on purpose: vtkXdmfReader caches a grid's
    # points keyed on the text of the geometry's first DataItem child; a comment unique to the
    # slab keeps that cache correct (a bare nested element makes it log an error each step).
    return (f'<DataItem ItemType="HyperSlab" Dimensions="{_dims(out_shape)}" Type="HyperSlab">'
            f'<!--{escape(dset)}[{_dims(start)}]-->'
            f'<DataItem Dimensions="3 {r}" Format="XML">{sel}</DataItem>'
            f'{_h5item(h5name, dset, full)}</DataItem>')


def _atomic_write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _trajectory(f: h5py.File, h5name: str) -> str:
    n = valid_length(f)
    if n == 0:
        return ""
    lay = {k: int(f.attrs[k]) for k in ("n_body", "n_flagella", "n_points", "n_tracers")}
    times = f["scales/time"][:n]
    steps = f["scales/step"][:n]
    fr = f["frames"]
    out = []
    if "X_body" in fr and "faces" in f["static"] and lay["n_body"]:
        nb, nt = lay["n_body"], f["static/faces"].shape[0]
        full = (fr["X_body"].shape[0], nb, 3)
        out.append('  <Grid Name="body" GridType="Collection" CollectionType="Temporal">\n')
        for k in range(n):
            out.append(
                f'   <Grid Name="body_{k}" GridType="Uniform"><Time Value="{float(times[k])!r}"/>'
                f'<Information Name="step" Value="{int(steps[k])}"/>'
                f'<Topology TopologyType="Triangle" NumberOfElements="{nt}">'
                f'{_h5item(h5name, "/static/faces", (nt, 3), 4, "Int")}</Topology>'
                f'<Geometry GeometryType="XYZ">'
                f'{_slab(h5name, "/frames/X_body", full, (k, 0, 0), (1, nb, 3), (nb, 3))}'
                f'</Geometry></Grid>\n')
        out.append("  </Grid>\n")
    if "X_flagella" in fr and lay["n_flagella"]:
        nf, m = lay["n_flagella"], lay["n_points"]
        T = fr["X_flagella"].shape[0]
        conn = " ".join(str(i) for i in range(nf * m))
        ids = " ".join(str(i) for i in np.repeat(np.arange(nf), m))
        out.append('  <Grid Name="flagella" GridType="Collection" CollectionType="Temporal">\n')
        for k in range(n):
            attrs = [f'<Attribute Name="flagellum" AttributeType="Scalar" Center="Node">'
                     f'<DataItem Dimensions="{nf * m}" NumberType="Int" Precision="4" '
                     f'Format="XML">{ids}</DataItem></Attribute>']
            if "D_flagella" in fr:
                for i in range(3):
                    attrs.append(
                        f'<Attribute Name="D{i + 1}" AttributeType="Vector" Center="Node">'
                        + _slab(h5name, "/frames/D_flagella", (T, nf, m, 3, 3), (k, 0, 0, i, 0),
                                (1, nf, m, 1, 3), (nf * m, 3)) + "</Attribute>")
            out.append(
                f'   <Grid Name="flagella_{k}" GridType="Uniform"><Time Value="{float(times[k])!r}"/>'
                f'<Information Name="step" Value="{int(steps[k])}"/>'
                f'<Topology TopologyType="Polyline" NumberOfElements="{nf}" '
                f'NodesPerElement="{m}"><DataItem Dimensions="{nf} {m}" NumberType="Int" '
                f'Precision="4" Format="XML">{conn}</DataItem></Topology>'
                f'<Geometry GeometryType="XYZ">'
                + _slab(h5name, "/frames/X_flagella", (T, nf, m, 3), (k, 0, 0, 0),
                        (1, nf, m, 3), (nf * m, 3))
                + "</Geometry>" + "".join(attrs) + "</Grid>\n")
        out.append("  </Grid>\n")
    if "tracers" in fr and lay["n_tracers"]:
        nk = lay["n_tracers"]
        full = (fr["tracers"].shape[0], nk, 3)
        out.append('  <Grid Name="tracers" GridType="Collection" CollectionType="Temporal">\n')
        for k in range(n):
            out.append(
                f'   <Grid Name="tracers_{k}" GridType="Uniform"><Time Value="{float(times[k])!r}"/>'
                f'<Topology TopologyType="Polyvertex" NumberOfElements="{nk}" '
                f'NodesPerElement="1"/><Geometry GeometryType="XYZ">'
                f'{_slab(h5name, "/frames/tracers", full, (k, 0, 0), (1, nk, 3), (nk, 3))}'
                f'</Geometry></Grid>\n')
        out.append("  </Grid>\n")
    return "".join(out)


def _fields(f: h5py.File, h5name: str) -> dict[str, str]:
    """{field name: XML of its temporal collection, "" if it has no complete snapshot}."""
    res = {}
    for name, g in f["fields"].items():
        n = field_valid(g)
        out = []
        if n == 0:
            res[name] = ""
            continue
        nx, ny, nz = (int(s) for s in g.attrs["shape"])
        o, h = g.attrs["origin"], g.attrs["spacing"]
        full = g["values"].shape
        nc = int(g.attrs["n_components"])
        atype = {1: "Scalar", 3: "Vector", 9: "Tensor", 6: "Tensor6"}.get(nc, "Matrix")
        times, steps = g["time"][:n], g["step"][:n]
        dset = f"/fields/{name}/values"
        out.append(f'  <Grid Name={quoteattr(name)} GridType="Collection" '
                   f'CollectionType="Temporal">\n')
        for k in range(n):
            cnt = (1, nz, ny, nx) + ((nc,) if len(full) == 5 else ())
            outs = (nz, ny, nx) + ((nc,) if len(full) == 5 else ())
            out.append(
                f'   <Grid Name={quoteattr(f"{name}_{k}")} GridType="Uniform">'
                f'<Time Value="{float(times[k])!r}"/><Information Name="step" Value="{int(steps[k])}"/>'
                f'<Topology TopologyType="3DCoRectMesh" Dimensions="{nz} {ny} {nx}"/>'
                f'<Geometry GeometryType="ORIGIN_DXDYDZ">'
                f'<DataItem Dimensions="3" NumberType="Float" Precision="8" Format="XML">'
                f'{float(o[2])!r} {float(o[1])!r} {float(o[0])!r}</DataItem>'
                f'<DataItem Dimensions="3" NumberType="Float" Precision="8" Format="XML">'
                f'{float(h[2])!r} {float(h[1])!r} {float(h[0])!r}</DataItem></Geometry>'
                f'<Attribute Name={quoteattr(name)} AttributeType="{atype}" Center="Node">'
                + _slab(h5name, dset, full, (k,) + (0,) * (len(full) - 1), cnt, outs)
                + "</Attribute></Grid>\n")
        out.append("  </Grid>\n")
        res[name] = "".join(out)
    return res


def write_xdmf(h5_path: str | os.PathLike, xdmf_path: str | os.PathLike | None = None
               ) -> list[Path]:
    """Write the XDMF sidecar(s) of a run file; returns the paths written (none while the run
    has no complete frame: VTK's reader crashes on an XDMF file without grids).

    Parameters
    ----------
    h5_path : str or Path
        The run file (may be open in a :class:`TrajectoryWriter`; only complete, flushed frames
        are referenced).
    xdmf_path : str or Path, optional
        Trajectory sidecar; default ``h5_path`` with suffix ``.xdmf``. Each grid field goes to
        ``<stem>_field_<name>.xdmf`` beside it.
    """
    h5_path = Path(h5_path)
    xdmf_path = h5_path.with_suffix(".xdmf") if xdmf_path is None else Path(xdmf_path)
    rel = os.path.relpath(h5_path.resolve(), xdmf_path.resolve().parent)
    with h5py.File(h5_path, "r", locking=False) as f:
        traj = _trajectory(f, rel)
        fields = _fields(f, rel)
    # A Domain without grids crashes vtkXdmfReader (segfault seen with VTK 9.7), so a sidecar
    # with nothing to show is not written, and a stale one (run cut back to 0 frames) removed.
    written = []
    targets = [(xdmf_path, traj)] + [
        (xdmf_path.with_name(f"{xdmf_path.stem}_field_{name}.xdmf"), xml)
        for name, xml in fields.items()]
    for path, xml in targets:
        if xml:
            _atomic_write(path, _HEAD + xml + _TAIL)
            written.append(path)
        elif path.exists():
            path.unlink()
    return written
