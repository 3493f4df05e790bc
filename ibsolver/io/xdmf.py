"""XDMF 3 sidecars that let ParaView / VTK and meshio open a run as a time series.

:func:`write_xdmf` writes, next to ``run.h5``,

* ``run_body.xdmf``, ``run_flagella.xdmf``, ``run_tracers.xdmf``: one temporal collection each
  (read by VTK's ``vtkXdmfReader``, ParaView's "XDMF Reader", and ``meshio.xdmf.TimeSeriesReader``)
    - body: triangle surface (static/faces) on the moving body markers (frames/X_body);
    - flagella: one polyline per flagellum (meshio: "line" cells of M points, base first) with
      the point data of :func:`ibsolver.io.vtk.flagella_point_data`: D1-D3, torsion,
      curvature, twist, force, torque, flagellum;
    - tracers: points (polyvertex) on frames/tracers;
  every step also carries its points as the point vector ``X``: meshio's TimeSeriesReader
  reads the geometry of the first step only, so that is how a meshio user sees them move;
* ``run_xdmf.h5``: the per-frame arrays those files point at, one plain dataset per frame and
  quantity. meshio reads whole HDF5 datasets only (no hyperslabs), and the per-point torsion
  etc. are derived (half points averaged onto the points), so they are written out here. It is
  brought up to date incrementally: frames already there (same time) are kept;
* ``run_field_<name>.xdmf`` for each grid field: a temporal collection of unstructured grids
  (hexahedra for a box, quadrilaterals for a plane, a polyline for a line, a vertex for a
  point) with the values as a node attribute, copied per snapshot into ``run_xdmf.h5`` (group
  ``fields/<name>``; meshio reads no hyperslabs of run.h5), so that both VTK and meshio's
  TimeSeriesReader read it (meshio has no reader for structured XDMF grids such as a
  3DCoRectMesh). A lab-fixed grid's points and cells are written once and every snapshot
  refers to them; a grid that moves with the body (``placement = "moving"``) has each
  snapshot's own lab points, also as the point vector ``X``; every snapshot's ``origin`` and
  ``basis`` are Information elements. One file per
  field because vtkXdmfReader reports the union of several collections' times unsorted (seen
  with VTK 9.7: (0.5, 0.25, 0.75)), which a viewer's animation does not expect.

Every file holds exactly one temporal collection, because that is what meshio's
TimeSeriesReader reads (the last ``Collection`` grid of the Domain): the combined ``run.xdmf``
of earlier versions (three collections, a multiblock in VTK) gave meshio its last part only, so
it is no longer written, and :func:`write_xdmf` removes one that it wrote before. Each file's
Domain carries ``<Information Name="units">``: JSON {array name: units} with ``time`` (s) and
every point array (at Domain level: meshio takes each child of a collection for a time step).

The XML is written atomically (a viewer never reads half a file) and refers to
``run_xdmf.h5`` by relative path, so the run directory can be moved. It can be rewritten at
any time, e.g. after every frame, while the writer keeps the .h5 open. Files get the mode a
plain ``open`` gives (0666 less the umask). Why XDMF 3 and not VTKHDF, and why no combined
file: docs/output-format.md.

run.h5 stores field values in XDMF's (z, y, x) order, so a snapshot flattened as it is
numbers the grid's points x fastest, the order of the unstructured grids' points.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import h5py
import numpy as np

from ibsolver.io.fields import field_valid, grid_points, is_moving
from ibsolver.io.schema import FRAME_SERIES, SCALES, valid_length
from ibsolver.io.space import atomic_write_text, ensure_space
from ibsolver.io.vtk import flagella_point_data, flagella_point_units

__all__ = ["write_xdmf", "atomic_write_text"]

_HEAD = '<?xml version="1.0" ?>\n<!DOCTYPE Xdmf SYSTEM "Xdmf.dtd" []>\n<Xdmf Version="3.0">\n <Domain>\n'
_TAIL = " </Domain>\n</Xdmf>\n"
_VIS_FORMAT = "ibsolver-xdmf-data"
_PARTS = ("body", "flagella", "tracers")
_PART_POINTS = {"body": "X_body", "flagella": "X_flagella", "tracers": "tracers"}


def _units_info(units: dict[str, str]) -> str:
    """The Domain-level Information element naming the units of the file's arrays."""
    return (f'  <Information Name="units" '
            f'Value={quoteattr(json.dumps({"time": SCALES["time"][2], **units}, sort_keys=True))}/>\n')


def _dims(shape) -> str:
    return " ".join(str(int(s)) for s in shape)


def _item(h5name: str, dset: str, shape, number: str = "Float", precision: int = 8) -> str:
    return (f'<DataItem Dimensions="{_dims(shape)}" NumberType="{number}" '
            f'Precision="{precision}" Format="HDF">{escape(h5name)}:{dset}</DataItem>')


def _parts_present(f: h5py.File) -> dict[str, bool]:
    lay = {k: int(f.attrs[k]) for k in ("n_body", "n_flagella", "n_points", "n_tracers")}
    fr = f["frames"]
    return {"body": "X_body" in fr and "faces" in f["static"] and lay["n_body"] > 0,
            "flagella": "X_flagella" in fr and lay["n_flagella"] > 0,
            "tracers": "tracers" in fr and lay["n_tracers"] > 0}


def _open_vis(path: Path, key: str) -> h5py.File:
    """The per-frame data file, opened for appending; recreated when it is unreadable (a
    kill during an update) or belongs to another run layout."""
    if path.exists():
        try:
            g = h5py.File(path, "a", locking=False)
            if g.attrs.get("format") == _VIS_FORMAT and g.attrs.get("key") == key \
                    and "time" in g:
                return g
            g.close()
        except OSError:
            pass
        path.unlink()
    g = h5py.File(path, "w", locking=False)
    g.attrs["format"], g.attrs["key"] = _VIS_FORMAT, key
    g.attrs["description"] = ("per-frame copies and derived point data of a run file, for "
                              "the XDMF sidecars; rebuilt from the run file at any time")
    g.create_dataset("time", shape=(0,), maxshape=(None,), dtype=np.float64, chunks=(1024,))
    return g


def _vis_key(f: h5py.File) -> str:
    """What the per-frame data file must match to be reused: the run's layout and series."""
    key = " ".join(f"{k}={int(f.attrs[k])}" for k in ("n_body", "n_flagella", "n_points",
                                                      "n_tracers"))
    return key + " series=" + ",".join(sorted(f["frames"]))


def _sync_vis(f: h5py.File, vis: Path, n: int, present: dict[str, bool]) -> list[list[str]]:
    """Bring ``vis`` up to the first n frames of the run file ``f``; return, per frame, the
    names of its flagella point-data datasets."""

    fr = f["frames"]
    times = f["scales/time"][:n]
    g = _open_vis(vis, _vis_key(f))
    try:
        if "static" not in g:
            st = g.create_group("static")
            lay = {k: int(f.attrs[k]) for k in ("n_flagella", "n_points", "n_tracers")}
            if present["body"]:
                st["faces"] = f["static/faces"][()].astype(np.int32)
            if present["flagella"]:
                nf, m = lay["n_flagella"], lay["n_points"]
                st["polylines"] = np.arange(nf * m, dtype=np.int32).reshape(nf, m)
            if present["tracers"]:
                st["vertices"] = np.arange(lay["n_tracers"], dtype=np.int32)[:, None]
        gt = g["time"]
        old = gt[:min(gt.shape[0], n)]
        keep = int(np.argmin(np.append(old == times[:len(old)], False)))
        if n > keep:   # the frames' copies and point data (about twice a frame) and headers
            row = sum(fr[name].dtype.itemsize * int(np.prod(fr[name].shape[1:])) for name in fr)
            ensure_space(vis, (n - keep) * (2 * row + 8192) + 64 * 1024)
        gt.resize((keep,))              # first: a kill below leaves no stale frame counted
        for name in list(g):
            if name.isdigit() and int(name) >= keep:
                del g[name]
        for k in range(keep, n):
            grp = g.create_group(f"{k:06d}")
            if present["body"]:
                grp["body"] = fr["X_body"][k]
            if present["flagella"]:
                row = {name: fr[name][k] for name in fr}
                grp["flagella"] = row["X_flagella"].reshape(-1, 3)
                for name, a in flagella_point_data(row).items():
                    if name != "flagellum":
                        grp[f"flagella_{name}"] = a
            if present["tracers"]:
                grp["tracers"] = fr["tracers"][k]
            gt.resize((k + 1,))
            gt[k] = times[k]            # last: a frame with its time is complete
        g.flush()
        return [sorted(d[len("flagella_"):] for d in g[f"{k:06d}"] if d.startswith("flagella_"))
                for k in range(n)]
    finally:
        g.close()


_VECTOR = {"D1", "D2", "D3", "force", "torque"}


def _trajectory(f: h5py.File, vis: Path, visname: str) -> dict[str, str]:
    """{part: XML of its temporal collection} for the parts the run has (none without a
    complete frame)."""
    n = valid_length(f)
    if n == 0:
        return {}
    lay = {k: int(f.attrs[k]) for k in ("n_body", "n_flagella", "n_points", "n_tracers")}
    present = _parts_present(f)
    names = _sync_vis(f, vis, n, present)
    times = f["scales/time"][:n]
    steps = f["scales/step"][:n]
    out: dict[str, str] = {}

    def head(part: str, k: int) -> str:
        return (f'   <Grid Name="{part}_{k}" GridType="Uniform"><Time Value="{float(times[k])!r}"/>'
                f'<Information Name="step" Value="{int(steps[k])}"/>')

    def points(part: str, k: int, npts: int) -> str:
        ds = f"/{k:06d}/{part}"
        return (f'<Geometry GeometryType="XYZ">{_item(visname, ds, (npts, 3))}</Geometry>'
                f'<Attribute Name="X" AttributeType="Vector" Center="Node">'
                f'{_item(visname, ds, (npts, 3))}</Attribute>')

    if present["body"]:
        nb, nt = lay["n_body"], f["static/faces"].shape[0]
        rows = [head("body", k) + f'<Topology TopologyType="Triangle" NumberOfElements="{nt}">'
                f'{_item(visname, "/static/faces", (nt, 3), "Int", 4)}</Topology>'
                + points("body", k, nb) + "</Grid>\n" for k in range(n)]
        out["body"] = rows
    if present["flagella"]:
        nf, m = lay["n_flagella"], lay["n_points"]
        ids = " ".join(str(i) for i in np.repeat(np.arange(nf), m))
        rows = []
        for k in range(n):
            attrs = [f'<Attribute Name="flagellum" AttributeType="Scalar" Center="Node">'
                     f'<DataItem Dimensions="{nf * m}" NumberType="Int" Precision="4" '
                     f'Format="XML">{ids}</DataItem></Attribute>']
            for name in names[k]:
                vec = name in _VECTOR
                attrs.append(f'<Attribute Name="{name}" AttributeType='
                             f'"{"Vector" if vec else "Scalar"}" Center="Node">'
                             + _item(visname, f"/{k:06d}/flagella_{name}",
                                     (nf * m, 3) if vec else (nf * m,)) + "</Attribute>")
            rows.append(head("flagella", k)
                        + f'<Topology TopologyType="Polyline" NumberOfElements="{nf}" '
                        f'NodesPerElement="{m}">{_item(visname, "/static/polylines", (nf, m), "Int", 4)}'
                        f'</Topology>' + points("flagella", k, nf * m) + "".join(attrs) + "</Grid>\n")
        out["flagella"] = rows
    if present["tracers"]:
        nk = lay["n_tracers"]
        out["tracers"] = [
            head("tracers", k) + f'<Topology TopologyType="Polyvertex" NumberOfElements="{nk}" '
            f'NodesPerElement="1">{_item(visname, "/static/vertices", (nk, 1), "Int", 4)}'
            f'</Topology>' + points("tracers", k, nk) + "</Grid>\n" for k in range(n)]
    units = {part: {"X": FRAME_SERIES[_PART_POINTS[part]].units} for part in out}
    if "flagella" in units:
        units["flagella"].update(flagella_point_units({"flagellum"}.union(*names)))
    return {part: (_units_info(units[part])
                   + f'  <Grid Name="{part}" GridType="Collection" CollectionType="Temporal">\n'
                   + "".join(rows) + "  </Grid>\n") for part, rows in out.items()}


def _fields(f: h5py.File, vis: Path, visname: str) -> dict[str, str]:
    """{field name: XML of its temporal collection, "" if it has no complete snapshot}."""
    return {name: _grid_field(f, name, n, vis, visname) if n else ""
            for name, n in ((name, field_valid(g)) for name, g in f["fields"].items())}


def _cells(shape) -> tuple[str, np.ndarray]:
    """(XDMF topology type, connectivity (n_cells, nodes)) of a grid of ``shape`` (nx, ny, nz)
    whose points are numbered x fastest: hexahedra, quadrilaterals, one polyline or a vertex
    after dropping the axes with one point."""
    nx, ny, nz = (int(s) for s in shape)
    idx = np.arange(nx * ny * nz, dtype=np.int32).reshape(nz, ny, nx)
    I = idx.reshape([m for m in (nz, ny, nx) if m > 1] or [1])     # slowest axis first
    lo, hi = slice(None, -1), slice(1, None)
    if I.ndim == 3:     # VTK's hexahedron: the face at the lower slow index, then the upper
        corners = [I[lo, lo, lo], I[lo, lo, hi], I[lo, hi, hi], I[lo, hi, lo],
                   I[hi, lo, lo], I[hi, lo, hi], I[hi, hi, hi], I[hi, hi, lo]]
        return "Hexahedron", np.stack([q.ravel() for q in corners], axis=1)
    if I.ndim == 2:
        corners = [I[lo, lo], I[lo, hi], I[hi, hi], I[hi, lo]]
        return "Quadrilateral", np.stack([q.ravel() for q in corners], axis=1)
    if I.size > 1:
        return "Polyline", I[None, :]
    return "Polyvertex", I.reshape(1, 1)


def _field_key(g: h5py.Group) -> str:
    """What a field's copies in the per-frame data file must match to be reused."""
    key = (f"placement={g.attrs.get('placement', 'fixed')} shape={g.attrs['shape'].tolist()} "
           f"components={int(g.attrs['n_components'])} spacing={g.attrs['spacing'].tolist()}")
    return key if is_moving(g) else key + f" origin={g.attrs['origin'].tolist()}"


def _grid_field(f: h5py.File, name: str, n: int, vis: Path, visname: str) -> str:
    """XML of the temporal collection of a grid field: an unstructured grid (cells of
    :func:`_cells`) per snapshot, its values copied into ``vis`` (group ``fields/<name>``,
    keeping the snapshots already there with the same time and grid). A fixed grid's points
    are one dataset that every snapshot references (meshio: the mesh; VTK: read once); a
    moving grid's are copied per snapshot and also given as the point vector ``X``."""
    g = f["fields"][name]
    moving = is_moving(g)
    shape = tuple(int(s) for s in g.attrs["shape"])
    h = g.attrs["spacing"]
    nc = int(g.attrs["n_components"])
    npts = int(np.prod(shape))
    times, steps = g["time"][:n], g["step"][:n]
    ttype, cells = _cells(shape)

    def lab_points(k: int) -> np.ndarray:        # (npts, 3), x fastest
        X = (grid_points(g["origin"][k], h, shape, g["basis"][k]) if moving
             else grid_points(g.attrs["origin"], h, shape))
        return np.ascontiguousarray(X.transpose(2, 1, 0, 3).reshape(npts, 3))

    vf = _open_vis(vis, _vis_key(f))
    try:
        fg = vf.require_group("fields")
        if name in fg and fg[name].attrs.get("key") != _field_key(g):
            del fg[name]
        if name not in fg:
            v = fg.create_group(name)
            v.attrs["key"] = _field_key(g)
            v["cells"] = cells
            if not moving:
                v["points"] = lab_points(0)
            v.create_dataset("time", shape=(0,), maxshape=(None,), dtype=np.float64,
                             chunks=(1024,))
        v = fg[name]
        old = v["time"][:min(v["time"].shape[0], n)]
        keep = int(np.argmin(np.append(old == times[:len(old)], False)))
        if n > keep:
            ensure_space(vis, (n - keep) * (npts * (3 * moving + nc) * 8 + 8192) + 64 * 1024)
        v["time"].resize((keep,))       # first: a kill below leaves no stale snapshot counted
        for k in list(v):
            if k.isdigit() and int(k) >= keep:
                del v[k]
        for k in range(keep, n):
            s = v.create_group(f"{k:06d}")
            if moving:
                s["points"] = lab_points(k)
            s["values"] = g["values"][k].reshape((npts,) + ((nc,) if nc > 1 else ()))
            v["time"].resize((k + 1,))
            v["time"][k] = times[k]     # last: a snapshot with its time is complete
        vf.flush()
    finally:
        vf.close()
    atype = {1: "Scalar", 3: "Vector", 9: "Tensor", 6: "Tensor6"}.get(nc, "Matrix")
    vshape = (npts,) + ((nc,) if nc > 1 else ())
    base = f"/fields/{name}"
    topo = (f'<Topology TopologyType="{ttype}" NumberOfElements="{len(cells)}"'
            + (f' NodesPerElement="{cells.shape[1]}"' if ttype in ("Polyline", "Polyvertex") else "")
            + f'>{_item(visname, f"{base}/cells", cells.shape, "Int", 4)}</Topology>')
    units = {name: str(g.attrs["units"])} | ({"X": FRAME_SERIES["X_body"].units} if moving else {})
    out = [_units_info(units),
           f'  <Grid Name={quoteattr(name)} GridType="Collection" CollectionType="Temporal">\n']
    for k in range(n):
        o, B = (g["origin"][k], g["basis"][k]) if moving else (g.attrs["origin"], np.eye(3))
        pts = f"{base}/{k:06d}/points" if moving else f"{base}/points"
        out.append(
            f'   <Grid Name={quoteattr(f"{name}_{k}")} GridType="Uniform">'
            f'<Time Value="{float(times[k])!r}"/><Information Name="step" Value="{int(steps[k])}"/>'
            f'<Information Name="origin" Value="{" ".join(repr(float(x)) for x in o)}"/>'
            f'<Information Name="basis" Value="{" ".join(repr(float(x)) for x in B.ravel())}"/>'
            + topo + f'<Geometry GeometryType="XYZ">{_item(visname, pts, (npts, 3))}</Geometry>'
            + (f'<Attribute Name="X" AttributeType="Vector" Center="Node">'
               f'{_item(visname, pts, (npts, 3))}</Attribute>' if moving else "")
            + f'<Attribute Name={quoteattr(name)} AttributeType="{atype}" Center="Node">'
            f'{_item(visname, f"{base}/{k:06d}/values", vshape)}</Attribute></Grid>\n')
    out.append("  </Grid>\n")
    return "".join(out)


def write_xdmf(h5_path: str | os.PathLike, xdmf_path: str | os.PathLike | None = None
               ) -> list[Path]:
    """Write the XDMF sidecars of a run file; returns the XML paths written: ``run_<part>.xdmf``
    per part the run has (body, flagella, tracers), then ``run_field_<name>.xdmf`` per grid
    field (none while the run has no complete frame: VTK's reader crashes on an XDMF file
    without grids). ``run_xdmf.h5`` is written beside them; a combined ``run.xdmf`` written by
    an earlier version (it pointed into ``run_xdmf.h5``) is removed.

    Parameters
    ----------
    h5_path : str or Path
        The run file (may be open in a :class:`TrajectoryWriter`; only complete, flushed frames
        are referenced).
    xdmf_path : str or Path, optional
        Names the sidecars: they go beside it as ``<stem>_<part>.xdmf``,
        ``<stem>_field_<name>.xdmf`` and ``<stem>_xdmf.h5``; default ``h5_path`` with suffix
        ``.xdmf`` (``run_body.xdmf``, ...). No file of this name is written.
    """
    h5_path = Path(h5_path)
    xdmf_path = h5_path.with_suffix(".xdmf") if xdmf_path is None else Path(xdmf_path)
    vis = xdmf_path.with_name(f"{xdmf_path.stem}_xdmf.h5")
    with h5py.File(h5_path, "r", locking=False) as f:
        traj = _trajectory(f, vis, vis.name)
        fields = _fields(f, vis, vis.name)
    _remove_old_combined(xdmf_path, vis.name)
    # A Domain without grids crashes vtkXdmfReader (segfault seen with VTK 9.7), so a sidecar
    # with nothing to show is not written, and a stale one (run cut back to 0 frames) removed.
    written = []
    targets = [(xdmf_path.with_name(f"{xdmf_path.stem}_{part}.xdmf"), traj.get(part, ""))
               for part in _PARTS]
    targets += [(xdmf_path.with_name(f"{xdmf_path.stem}_field_{name}.xdmf"), xml)
                for name, xml in fields.items()]
    for path, xml in targets:
        if xml:
            atomic_write_text(path, _HEAD + xml + _TAIL)
            written.append(path)
        elif path.exists():
            path.unlink()
    if not traj and not any(fields.values()) and vis.exists():
        vis.unlink()
    return written


def _remove_old_combined(path: Path, visname: str) -> None:
    """Remove the combined sidecar of earlier versions at ``path`` if it is one (an XDMF file
    referring to ``visname``): it would list the frames of its last update only."""
    try:
        head = path.read_text(errors="replace")[:4096]
    except OSError:
        return
    if head.lstrip().startswith("<?xml") and "<Xdmf" in head and f"{visname}:" in head:
        path.unlink()
