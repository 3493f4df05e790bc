"""Per-frame VTK files via meshio: body surface and flagella, plus a .pvd time index.

:func:`write_vtk_frame` writes ``body_<step>.vtu`` (triangles on the body markers) and
``flagella_<step>.vtu`` (line segments along each flagellum, point vectors D1, D2, D3 and the
point scalar ``flagellum``), and ``tracers_<step>.vtu`` (vertices) when the frame has tracers.
:func:`write_pvd` writes a ParaView collection over such files.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Mapping, Sequence
from xml.sax.saxutils import quoteattr

import meshio
import numpy as np

__all__ = ["write_vtk_frame", "write_pvd"]


def _check(name: str, a: Any, ndim_tail: tuple) -> np.ndarray:
    a = np.asarray(a, dtype=np.float64)
    if a.shape[a.ndim - len(ndim_tail):] != ndim_tail or not np.all(np.isfinite(a)):
        raise ValueError(f"frame {name!r}: expected finite (..., {', '.join(map(str, ndim_tail))})"
                         f" array, got shape {a.shape}")
    return a


def write_vtk_frame(directory: str | os.PathLike, frame: Mapping[str, Any], *, step: int,
                    faces: np.ndarray | None = None, binary: bool = True) -> list[Path]:
    """Write one frame as .vtu files in ``directory`` (created if missing); returns the paths.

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
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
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
        pdata = {"flagellum": np.repeat(np.arange(nf), m).astype(np.int32)}
        if "D_flagella" in frame:
            D = _check("D_flagella", frame["D_flagella"], (3, 3))
            if D.shape != (nf, m, 3, 3):
                raise ValueError(f"frame 'D_flagella': expected {(nf, m, 3, 3)}, got {D.shape}")
            for i in range(3):
                pdata[f"D{i + 1}"] = D[:, :, i, :].reshape(-1, 3)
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
    return written


def write_pvd(path: str | os.PathLike, entries: Sequence[tuple[float, str | os.PathLike]]) -> Path:
    """ParaView collection ``path`` (.pvd) over (time [s], file) pairs; files are stored
    relative to the .pvd's directory. Files of one kind (e.g. all flagella_*.vtu) per .pvd."""
    path = Path(path)
    rows = []
    for t, fp in entries:
        rel = os.path.relpath(Path(fp).resolve(), path.resolve().parent)
        rows.append(f'  <DataSet timestep="{float(t)!r}" part="0" file={quoteattr(rel)}/>\n')
    path.write_text('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n'
                    ' <Collection>\n' + "".join(rows) + ' </Collection>\n</VTKFile>\n')
    return path
