"""RunReader: the one way postprocess/ and users load an ibsolver run file.

    with RunReader("cases/push/output/run.h5") as run:
        run.times                      # (T,) [s]
        run.series("C")                # (T, 3) [um]
        run.frame(-1)["X_flagella"]    # (n_F, M, 3) [um]
        run.field("velocity", 0).values  # (nx, ny, nz, 3) [um s^-1]

Frames cut by a kill are not visible: every per-frame dataset is read to the common complete
length (see :func:`ibsolver.io.hdf5.valid_length`). The file is opened without HDF5 file locking,
so a run that is still being written can be read; call :meth:`RunReader.reload` to see frames
flushed since opening.
"""
from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ibsolver.io.fields import field_valid, grid_points, is_moving
from ibsolver.io.schema import FORMAT_NAME, decode_attrs, valid_length

__all__ = ["RunReader", "FieldFrame"]


@dataclass(frozen=True)
class FieldFrame:
    """One snapshot of a grid field.

    t [s]; step (-1 if not given); origin (3,) [um]: lab position of grid point (0, 0, 0);
    spacing (3,) [um]; values (nx, ny, nz[, c]), components along the lab axes; units of the
    values; basis (3, 3): rows the lab directions of the grid's x, y, z axes (the identity for a
    grid fixed in the lab; the body axes at the snapshot's time for one that follows the body);
    moving: whether the grid has a placement per snapshot.
    """

    t: float
    step: int
    origin: np.ndarray
    spacing: np.ndarray
    values: np.ndarray
    units: str
    basis: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    moving: bool = False

    @property
    def shape(self) -> tuple[int, int, int]:
        """(nx, ny, nz)."""
        return tuple(self.values.shape[:3])

    def axes(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Grid coordinates x (nx,), y (ny,), z (nz,) [um] of a lab-aligned grid (ValueError for
        a rotated one: use :meth:`points`)."""
        if not np.array_equal(self.basis, np.eye(3)):
            raise ValueError("field snapshot: the grid is rotated (basis is not the identity); "
                             "use points()")
        return tuple(self.origin[i] + self.spacing[i] * np.arange(self.shape[i]) for i in range(3))

    def points(self) -> np.ndarray:
        """Lab positions (nx, ny, nz, 3) [um] of the grid points."""
        return grid_points(self.origin, self.spacing, self.shape, self.basis)

    def centre(self) -> np.ndarray:
        """Lab position (3,) [um] of the middle of the grid."""
        ext = self.spacing * (np.asarray(self.shape) - 1)
        return self.origin + (0.5 * ext) @ self.basis


class RunReader:
    """Read-only view of a run file written by :class:`ibsolver.io.TrajectoryWriter`.

    Attributes
    ----------
    path : Path
    layout : dict
        n_body, n_flagella, n_points, n_tracers.
    attrs : dict
        Root attributes, JSON ones decoded (config, versions, command_line, ...).
    n_frames : int
        Complete frames.
    times, steps, wall_times : (n_frames,) arrays [s], int64, [s]
    keys : tuple of str
        Per-frame array names (frames group).
    diagnostics : tuple of str
        Scalar diagnostic names.
    """

    def __init__(self, path: str | os.PathLike, *, retries: int = 5) -> None:
        self.path = Path(path)
        if not self.path.is_file():
            raise FileNotFoundError(f"{self.path}: no such run file")
        self._f: h5py.File | None = None
        self.reload(retries)

    def reload(self, retries: int = 5) -> None:
        """(Re)open the file, picking up frames flushed since the last open.

        Opening a run while its writer flushes can fail transiently (HDF5 without SWMR: the
        superblock may briefly point past the end of the file), so an OSError is retried
        ``retries`` times, 50 ms apart, before it is reported as ValueError.
        """
        self.close()
        for attempt in range(retries + 1):
            try:
                f = h5py.File(self.path, "r", locking=False)
                break
            except OSError as exc:
                if attempt == retries:
                    raise ValueError(f"{self.path}: not a readable HDF5 file ({exc})") from None
                time.sleep(0.05)
        if f.attrs.get("format") != FORMAT_NAME:
            f.close()
            raise ValueError(f"{self.path}: not an {FORMAT_NAME} file "
                             f"(format attribute {f.attrs.get('format')!r})")
        self._f = f
        self.attrs: dict[str, Any] = decode_attrs(dict(f.attrs))
        self.layout: dict[str, int] = dict(self.attrs["layout"])
        self.format_version = int(self.attrs["format_version"])
        self.n_frames = valid_length(f)
        n = self.n_frames
        self.times = f["scales/time"][:n]
        self.steps = f["scales/step"][:n]
        self.wall_times = f["scales/wall_time"][:n]
        self.keys = tuple(f["frames"])
        self.diagnostics = tuple(f["diagnostics"])

    # ------------------------------------------------------------------ metadata
    @property
    def config(self) -> Any:
        """The resolved configuration stored at creation (None if absent)."""
        return self.attrs.get("config")

    @property
    def case_text(self) -> str | None:
        """The case file as read (None if absent)."""
        return self.attrs.get("case_text")

    def units(self, name: str) -> str:
        """Units of a series, diagnostic, static array or scale."""
        return str(self._dataset(name).attrs["units"])

    def description(self, name: str) -> str:
        """What a series, diagnostic, static array or scale holds (its ``description``
        attribute; "" in files written before descriptions were stored)."""
        return str(self._dataset(name).attrs.get("description", ""))

    def components(self, name: str) -> tuple[str, ...]:
        """Names of the entries of a series' last axis (e.g. energy: bending, twist, shear,
        stretch); () when the series has none."""
        return tuple(str(self._dataset(name).attrs.get("components", "")).split())

    def static(self, name: str) -> np.ndarray:
        """A static array: Z (n_B, 3) [um], faces (n_T, 3), ZF, E_ref (n_F, 3), eps (N,)."""
        st = self._file["static"]
        if name not in st:
            raise KeyError(f"static {name!r}: not in {self.path} (has {sorted(st)})")
        return st[name][()]

    @property
    def static_names(self) -> tuple[str, ...]:
        """Names of the static arrays in this file."""
        return tuple(self._file["static"])

    # ------------------------------------------------------------------ frames
    def _dataset(self, name: str) -> h5py.Dataset:
        f = self._file
        for g in ("frames", "diagnostics", "scales", "static"):
            if name in f[g]:
                return f[g][name]
        raise KeyError(f"{name!r}: not a series of {self.path}; frames: {list(self.keys)}, "
                       f"diagnostics: {list(self.diagnostics)}, scales: time, step, wall_time")

    def _index(self, k: int) -> int:
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)):
            raise TypeError(f"frame index must be an int, got {type(k).__name__}")
        n = self.n_frames
        if not -n <= k < n:
            raise IndexError(f"frame {k} out of range: {self.path} has {n} complete frames")
        return int(k) % n

    def series(self, name: str) -> np.ndarray:
        """All complete frames of one series: (n_frames, ...) array.

        name: a frame key (C, R, X_body, X_flagella, D_flagella, motor_angle, tracers, ...),
        a diagnostic name, or 'time' / 'step' / 'wall_time'.
        """
        d = self._dataset(name)
        if d.parent.name == "/static":
            raise KeyError(f"{name!r} is static; use RunReader.static({name!r})")
        return d[:self.n_frames]

    def frame(self, k: int) -> dict[str, Any]:
        """Frame k (negative counts from the end) as a dict: every frame key's array, every
        diagnostic (float), and 't' [s], 'step', 'wall_time' [s]."""
        i = self._index(k)
        f = self._file
        out: dict[str, Any] = {name: f["frames"][name][i] for name in self.keys}
        out.update({name: float(f["diagnostics"][name][i]) for name in self.diagnostics})
        out["t"] = float(self.times[i])
        out["step"] = int(self.steps[i])
        out["wall_time"] = float(self.wall_times[i])
        return out

    def __len__(self) -> int:
        return self.n_frames

    def markers(self, k: int) -> np.ndarray:
        """All markers X (N, 3) [um] of frame k in layout order (body, then flagella)."""
        fr = self.frame(k)
        parts = [fr["X_body"]] if "X_body" in fr else []
        if "X_flagella" in fr:
            parts.append(fr["X_flagella"].reshape(-1, 3))
        return np.concatenate(parts) if parts else np.empty((0, 3))

    # ------------------------------------------------------------------ fields
    @property
    def field_names(self) -> tuple[str, ...]:
        """Names of the grid fields in this file."""
        return tuple(self._file["fields"])

    def _field_group(self, name: str) -> h5py.Group:
        fg = self._file["fields"]
        if name not in fg:
            raise KeyError(f"field {name!r}: not in {self.path} (has {sorted(fg)})")
        return fg[name]

    def field_times(self, name: str) -> np.ndarray:
        """Times [s] of the complete snapshots of field ``name``."""
        g = self._field_group(name)
        return g["time"][:field_valid(g)]

    def field(self, name: str, k: int) -> FieldFrame:
        """Snapshot k of field ``name``, values in (nx, ny, nz[, c]) order."""
        g = self._field_group(name)
        n = field_valid(g)
        if not -n <= k < n:
            raise IndexError(f"field {name!r}: snapshot {k} out of range ({n} complete)")
        k %= n
        v = g["values"][k]
        v = np.ascontiguousarray(np.moveaxis(v, (0, 1, 2), (2, 1, 0)))
        moving = is_moving(g)
        origin, basis = (g["origin"][k], g["basis"][k]) if moving else (g.attrs["origin"][()],
                                                                          np.eye(3))
        return FieldFrame(float(g["time"][k]), int(g["step"][k]), origin,
                          g.attrs["spacing"][()], v, str(g.attrs["units"]), basis, moving)

    # ------------------------------------------------------------------ lifecycle
    @property
    def _file(self) -> h5py.File:
        if self._f is None or not self._f.id.valid:
            raise ValueError(f"{self.path}: reader is closed")
        return self._f

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._f is not None and self._f.id.valid:
            self._f.close()
        self._f = None

    def __enter__(self) -> "RunReader":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __repr__(self) -> str:
        return (f"RunReader({str(self.path)!r}: {self.n_frames} frames, layout {self.layout}, "
                f"fields {list(self.field_names) if self._f is not None else '?'})")

