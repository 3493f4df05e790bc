"""Per-frame VTK files via meshio: body surface and flagella, plus .pvd time indices.

:func:`write_vtk_frame` writes ``body_<step>.vtu`` (triangles on the body markers) and
``flagella_<step>.vtu`` (line segments along each flagellum with the point data of
:func:`flagella_point_data`: D1, D2, D3, torsion, curvature, twist, force, torque, flagellum),
and ``tracers_<step>.vtu`` (vertices) when the frame has tracers. Given the frame's time ``t``
it also keeps ``body.pvd``, ``flagella.pvd`` and ``tracers.pvd`` in the same directory up to
date: ParaView collections that give each file its physical time [s].
:func:`write_pvd` writes such a collection from a list.

The .vtu flagella are 2-point line cells (meshio's VTU writer has no polyline cell); in
ParaView/pyvista ``extract_geometry().strip()`` joins them into one polyline per flagellum
(for ``tube()``). The XDMF sidecars (ibsolver/io/xdmf.py) carry true polylines.
"""
from __future__ import annotations

import os
import re
from pathlib import Path
from typing import Any, Mapping, Sequence
from xml.sax.saxutils import quoteattr

import meshio
import numpy as np

from ibsolver.io.schema import FRAME_SERIES, KNOWN_SERIES
from ibsolver.io.space import atomic_write_text, ensure_space

__all__ = ["write_vtk_frame", "write_pvd", "flagella_point_data", "flagella_point_units",
           "half_to_points"]

# frame key -> point-data name on the flagella; half-point keys are averaged onto the points
_HALF_POINT = {"torsion": "torsion", "curvature": "curvature", "twist": "twist"}
_POINT = {"flagellar_force": "force", "flagellar_torque": "torque"}


def half_to_points(h: np.ndarray) -> np.ndarray:
    """Values at the half points (n_F, M-1, ...) onto the points (n_F, M, ...): the mean of
    the two neighbouring half points inside, the nearest half point at either end."""
    h = np.asarray(h, dtype=np.float64)
    out = np.empty((h.shape[0], h.shape[1] + 1) + h.shape[2:])
    out[:, 0], out[:, -1] = h[:, 0], h[:, -1]
    out[:, 1:-1] = 0.5 * (h[:, :-1] + h[:, 1:])
    return out


def flagella_point_data(frame: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Point data of the flagella, points in (flagellum, base first) order: ``flagellum`` (id),
    ``D1``-``D3`` (triad rows, from D_flagella), ``torsion``, ``curvature``, ``twist``
    [um^-1] (half-point series averaged onto the points, see :func:`half_to_points`),
    ``force`` [g um s^-2] and ``torque`` [g um^2 s^-2] (on the fluid), each where the frame
    has the series (ibsolver/io/schema.py KNOWN_SERIES)."""
    XF = np.asarray(frame["X_flagella"])
    nf, m = XF.shape[:2]
    out: dict[str, np.ndarray] = {"flagellum": np.repeat(np.arange(nf), m).astype(np.int32)}
    if "D_flagella" in frame:
        D = _check("D_flagella", frame["D_flagella"], (3, 3))
        if D.shape != (nf, m, 3, 3):
            raise ValueError(f"frame 'D_flagella': expected {(nf, m, 3, 3)}, got {D.shape}")
        for i in range(3):
            out[f"D{i + 1}"] = D[:, :, i, :].reshape(-1, 3)
    for key, name in _HALF_POINT.items():
        if key in frame:
            h = np.asarray(frame[key], dtype=np.float64)
            if h.shape != (nf, m - 1):
                raise ValueError(f"frame {key!r}: expected {(nf, m - 1)}, got {h.shape}")
            out[name] = half_to_points(h).reshape(-1)
    for key, name in _POINT.items():
        if key in frame:
            v = np.asarray(frame[key], dtype=np.float64)
            if v.shape != (nf, m, 3):
                raise ValueError(f"frame {key!r}: expected {(nf, m, 3)}, got {v.shape}")
            out[name] = v.reshape(-1, 3)
    return out


def flagella_point_units(names) -> dict[str, str]:
    """{point-data name: units} for the names of :func:`flagella_point_data`, from the schema
    entries of the series they come from (ibsolver/io/schema.py)."""
    source = {**{v: k for k, v in _HALF_POINT.items()}, **{v: k for k, v in _POINT.items()},
              "D1": "D_flagella", "D2": "D_flagella", "D3": "D_flagella"}
    table = {**FRAME_SERIES, **KNOWN_SERIES}
    return {name: "1" if name == "flagellum" else table[source[name]].units for name in names}


def _check(name: str, a: Any, ndim_tail: tuple) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape[a.ndim - len(ndim_tail):] != ndim_tail or not np.all(np.isfinite(a)):
        raise ValueError(f"frame {name!r}: expected finite (..., {', '.join(map(str, ndim_tail))})"
                         f" array, got shape {a.shape}")
    return a


def write_vtk_frame(directory: str | os.PathLike, frame: Mapping[str, Any], *, step: int,
                    faces: np.ndarray | None = None, binary: bool = True,
                    t: float | None = None) -> list[Path]:
    """Write one frame as .vtu files in ``directory`` (created if missing); returns the paths
    of the .vtu files.

    Parameters
    ----------
    frame : mapping
        As for :meth:`TrajectoryWriter.append` or :meth:`RunReader.frame`: ``X_body``
        (n_B, 3) [um] (needs ``faces``), ``X_flagella`` (n_F, M, 3) [um] with optional
        ``D_flagella`` (n_F, M, 3, 3), optional ``tracers`` (K, 3) [um].
    step : int
        Used in the file names (``body_000123.vtu``).
    faces : (n_T, 3) int, optional
        Body triangles (RunReader.static('faces') or surface_triangles(Z)); without it no
        body file is written.
    t : float, optional
        The frame's simulated time [s]. Given, each file is entered in ``<kind>.pvd`` beside
        it (body.pvd, flagella.pvd, tracers.pvd), replacing entries at times >= t: a resumed
        run that replays frames after its checkpoint leaves one entry per time.
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    # binary .vtu: the arrays (point data about as large again) and the XML around them
    ensure_space(out, 2 * sum(np.asarray(frame[k]).nbytes for k in
                              ("X_body", "X_flagella", "D_flagella", "tracers") if k in frame)
                 + 64 * 1024)
    written = []
    tag = f"{int(step):06d}"
    if "X_body" in frame and faces is not None:
        XB = _check("X_body", frame["X_body"], (3,))
        tri = np.asarray(faces, dtype=np.int64)
        if tri.ndim != 2 or tri.shape[1] != 3 or tri.min() < 0 or tri.max() >= len(XB):
            raise ValueError(f"faces: expected (n_T, 3) indices into {len(XB)} body markers")
        p = out / f"body_{tag}.vtu"
        meshio.write(p, meshio.Mesh(XB, [("triangle", tri)]), binary=binary)
        written.append(p)
    if "X_flagella" in frame:
        XF = _check("X_flagella", frame["X_flagella"], (3,))
        if XF.ndim != 3:
            raise ValueError(f"frame 'X_flagella': expected (n_F, M, 3), got {XF.shape}")
        nf, m = XF.shape[:2]
        idx = np.arange(nf * m).reshape(nf, m)
        seg = np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], axis=1)
        pdata = flagella_point_data(frame)
        p = out / f"flagella_{tag}.vtu"
        meshio.write(p, meshio.Mesh(XF.reshape(-1, 3), [("line", seg)], point_data=pdata),
                     binary=binary)
        written.append(p)
    if "tracers" in frame:
        XT = _check("tracers", frame["tracers"], (3,))
        p = out / f"tracers_{tag}.vtu"
        meshio.write(p, meshio.Mesh(XT, [("vertex", np.arange(len(XT))[:, None])]),
                     binary=binary)
        written.append(p)
    if t is not None:
        for p in written:
            _pvd_add(out / (p.name.rsplit("_", 1)[0] + ".pvd"), float(t), p)
    return written


_ENTRY = re.compile(r'<DataSet timestep="([^"]+)" part="0" file=("[^"]*"|\'[^\']*\')/>')


def _pvd_add(pvd: Path, t: float, file: Path) -> None:
    """Add (t, file) to the collection ``pvd``, dropping its entries at times >= t."""
    rows: list[tuple[float, str]] = []
    if pvd.is_file():
        for ts, q in _ENTRY.findall(pvd.read_text(encoding="utf-8")):
            if float(ts) < t:
                rows.append((float(ts), q[1:-1]))
    rows.append((t, os.path.relpath(file.resolve(), pvd.resolve().parent)))
    atomic_write_text(pvd, _pvd_text(rows))


def _pvd_text(rows: Sequence[tuple[float, str]]) -> str:
    body = "".join(f'  <DataSet timestep="{t!r}" part="0" file={quoteattr(rel)}/>\n'
                   for t, rel in rows)
    return ('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n'
            ' <Collection>\n' + body + ' </Collection>\n</VTKFile>\n')


def write_pvd(path: str | os.PathLike, entries: Sequence[tuple[float, str | os.PathLike]]) -> Path:
    """ParaView collection ``path`` (.pvd) over (time [s], file) pairs; files are stored
    relative to the .pvd's directory. Files of one kind (e.g. all flagella_*.vtu) per .pvd."""
    path = Path(path)
    rows = [(float(t), os.path.relpath(Path(fp).resolve(), path.resolve().parent))
            for t, fp in entries]
    atomic_write_text(path, _pvd_text(rows))
    return path
