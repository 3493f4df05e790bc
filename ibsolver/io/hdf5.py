"""Trajectory and flow-field output: one self-describing HDF5 file per run.

File layout (format ``ibsolver-run`` version 1; see docs/output-format.md)::

    /                      attrs: format, format_version, layout (n_body, n_flagella, n_points,
                           n_tracers), units, provenance (config, case_text, versions, ...)
    /scales/time           (T,)  float64 [s]    simulated time      } dimension scales
    /scales/step           (T,)  int64          step number         } attached to axis 0 of
    /scales/wall_time      (T,)  float64 [s]    wall clock of run   } every series
    /static/Z, faces, ZF, E_ref, eps            fixed arrays (body reference markers, ...)
    /frames/<key>          (T, ...)             per-frame arrays (schema.FRAME_SERIES)
    /diagnostics/<name>    (T,)  float64        per-frame scalars
    /fields/<name>/values  (T_f, nz, ny, nx[, c])  grid field, XDMF (z, y, x) order
    /fields/<name>/time, step, wall_time        its own dimension scales

Crash safety: datasets grow along axis 0 in chunks; float datasets are filled with NaN and
``step`` with -1, so a frame cut by a kill shows up as NaN/-1 and :class:`RunReader` drops it;
the file is flushed after every frame (``fsync=True`` also forces it to disk). Non-finite
values are refused on input, so NaN in the file always means "not written". A full disk: the
free space is checked before every write, and HDF5's own failures for want of space are caught
(:class:`~ibsolver.io.space.DiskFull`; ibsolver/io/space.py).
"""
from __future__ import annotations

import contextlib
import datetime as _dt
import errno
import json
import os
import sys
import time as _time
from pathlib import Path
from typing import Any, Mapping

import h5py
import numpy as np

from ibsolver.io.fields import SCALE_ROWS, append_snapshot, field_truncate, field_valid
from ibsolver.io import space
from ibsolver.io.mesh import surface_triangles
from ibsolver.io.schema import (DIAGNOSTICS, FORMAT_NAME, FORMAT_VERSION, FRAME_SERIES,
                                KNOWN_SERIES, SCALES, STATIC_ARRAYS, SeriesSpec, as_array,
                                check_name, encode_attrs, normalize_layout, resolve_shape,
                                valid_length)
from ibsolver.io.space import DiskFull, ensure_space, is_disk_full

__all__ = ["TrajectoryWriter", "frame_from_state", "valid_length"]

#: bytes of HDF5 metadata (chunk index nodes, object headers) one append may add, on top of
#: the chunks it allocates
_METADATA_BYTES = 64 * 1024


@contextlib.contextmanager
def _disk_errors_into(found: list | None):
    """Inside the block, HDF5's write failures for want of space that h5py reports only while
    releasing an object (a traceback and "Exception ignored", through ``sys.excepthook`` and
    ``sys.unraisablehook``) go into ``found`` instead; ``None``: leave them to the hooks."""
    if found is None:
        yield
        return
    previous, printer = sys.unraisablehook, sys.excepthook

    def hook(u: Any) -> None:
        if u.exc_value is not None and is_disk_full(u.exc_value):
            found.append(u.exc_value)
        else:
            previous(u)

    def quiet(kind: Any, value: Any, tb: Any) -> None:   # Cython prints the traceback first
        if value is not None and is_disk_full(value):
            found.append(value)
        else:
            printer(kind, value, tb)
    sys.unraisablehook, sys.excepthook = hook, quiet
    try:
        yield
    finally:
        sys.unraisablehook, sys.excepthook = previous, printer


def frame_from_state(X: np.ndarray, D: np.ndarray, C: np.ndarray, R: np.ndarray,
                     layout: Any, **extra: np.ndarray) -> dict[str, np.ndarray]:
    """Split the simulation state into a frame dict for :meth:`TrajectoryWriter.append`.

    X (N, 3) [um] all markers in layout order; D (n_F, M, 3, 3) triads (rows = directors);
    C (3,) [um]; R (3, 3). ``extra``: further frame keys (motor_angle, tracers, ...).
    """
    lay = normalize_layout(layout)
    nb, nf, m = lay["n_body"], lay["n_flagella"], lay["n_points"]
    X = np.asarray(X, dtype=np.float64)
    if X.shape != (nb + nf * m, 3):
        raise ValueError(f"X: expected shape ({nb + nf * m}, 3) for layout {lay}, got {X.shape}")
    frame = {"C": C, "R": R, "X_body": X[:nb], "X_flagella": X[nb:].reshape(nf, m, 3),
             "D_flagella": D}
    frame.update(extra)
    return frame


class TrajectoryWriter:
    """Append frames of a run to an HDF5 file (layout in the module docstring).

    Parameters
    ----------
    path : str or Path
        The .h5 file.
    layout : mapping or object
        n_body, n_flagella, n_points and optionally n_tracers (e.g. ``swimmer.Layout``).
    attrs : mapping, optional
        Provenance stored as root attributes (see :func:`ibsolver.io.provenance`); values that
        are not str/number become JSON (``config`` -> ``config.json``).
    static : mapping, optional
        Fixed arrays: ``Z`` (n_B, 3) [um] body reference markers (``faces`` is computed from it
        unless given), ``ZF``, ``E_ref`` (n_F, 3), ``eps`` (N,).
    mode : {'w-', 'w', 'a'}
        'w-' create, refuse an existing file (default); 'w' overwrite; 'a' append to an
        existing run (trailing incomplete frames are dropped; use :meth:`open_for_resume` to
        cut back to a checkpoint).
    extra_series : mapping name -> (shape, units), optional
        More per-frame arrays beyond schema.FRAME_SERIES; shape may use layout symbols.
    diagnostic_units : mapping name -> units, optional
        Units of the scalar diagnostics (default "1").
    chunk_bytes : int
        Target chunk size along time (default 64 KiB).
    fsync : bool
        os.fsync after every frame (survives power loss, not only a killed process).
    locking : bool
        HDF5 file locking. Off by default so ParaView or a :class:`RunReader` can read the file
        while the run writes it (reads only frames already flushed).
    """

    def __init__(self, path: str | os.PathLike, layout: Any, attrs: Mapping[str, Any] | None = None,
                 *, static: Mapping[str, Any] | None = None, mode: str = "w-",
                 extra_series: Mapping[str, tuple] | None = None,
                 diagnostic_units: Mapping[str, str] | None = None,
                 chunk_bytes: int = 65536, fsync: bool = False, locking: bool = False) -> None:
        if mode not in ("w-", "w", "a"):
            raise ValueError(f"mode {mode!r}: use 'w-' (new file), 'w' (overwrite) or 'a' (append)")
        self.path = Path(path)
        self.layout = normalize_layout(layout)
        self._chunk_bytes = int(chunk_bytes)
        self._fsync = fsync
        self._broken: DiskFull | None = None    # set by a write that failed for want of space
        self._diag_units = dict(diagnostic_units or {})
        for name, units in self._diag_units.items():     # checked here: append writes at once
            known = DIAGNOSTICS.get(name)
            if known is not None and units != known.units:
                raise ValueError(f"diagnostic_units {name!r}: {units!r}, but the schema "
                                 f"(ibsolver.io.schema.DIAGNOSTICS) says {known.units!r}")
        self._specs: dict[str, SeriesSpec] = dict(FRAME_SERIES)
        for name, (shape, units) in (extra_series or {}).items():
            check_name("series", name)
            if name in self._specs:
                raise ValueError(f"extra_series {name!r}: already a standard frame key")
            known = KNOWN_SERIES.get(name)
            if known is not None and str(units) != known.units:
                raise ValueError(f"extra_series {name!r}: units {units!r}, but the schema "
                                 f"(ibsolver.io.schema.KNOWN_SERIES) says {known.units!r}")
            self._specs[name] = SeriesSpec(tuple(shape), str(units),
                                           known.description if known else "user series",
                                           known.components if known else ())
        if mode == "w-" and self.path.exists():
            raise FileExistsError(f"{self.path} exists; pass mode='w' to overwrite it or resume "
                                  f"with TrajectoryWriter.open_for_resume")
        if mode == "a" and not self.path.exists():
            raise FileNotFoundError(f"{self.path}: no run file to append to")
        if mode != "a":
            enc, st = self._validated(attrs or {}, static or {})
        # creating writes the static arrays; reopening (resume) cuts back and logs the resume
        ensure_space(self.path, _METADATA_BYTES
                     + (0 if mode == "a" else sum(a.nbytes for a in st.values())))
        self._f = h5py.File(self.path, mode, locking=locking)
        try:
            if mode == "a":
                self._open_existing()
            else:
                self._create(enc, st)
        except BaseException:
            self._f.close()
            if mode != "a":
                self.path.unlink(missing_ok=True)
            raise

    # ------------------------------------------------------------------ creation / reopening
    def _validated(self, attrs: Mapping[str, Any], static: Mapping[str, Any]
                   ) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """Encoded attrs and checked static arrays, before any file is touched."""
        reserved = {"format", "format_version", "layout.json", "n_body", "n_flagella",
                    "n_points", "n_tracers", "resume_log.json"}
        enc = encode_attrs(attrs)
        clash = reserved & set(enc)
        if clash:
            raise ValueError(f"attrs: reserved name(s) {sorted(clash)}")
        unknown = set(static) - set(STATIC_ARRAYS)
        if unknown:
            raise ValueError(f"static: unknown key(s) {sorted(unknown)}; "
                             f"expected some of {sorted(STATIC_ARRAYS)}")
        out: dict[str, np.ndarray] = {}
        for name, value in static.items():
            if name == "faces":
                a = np.asarray(value)
                if a.ndim != 2 or a.shape[1] != 3 or a.dtype.kind not in "iu" or \
                        (a.size and (a.min() < 0 or a.max() >= self.layout["n_body"])):
                    raise ValueError(f"static 'faces': expected (n_T, 3) integer indices in "
                                     f"[0, {self.layout['n_body']}), got {a.shape} {a.dtype}")
                out[name] = a.astype(np.int32)
            else:
                out[name] = as_array("static", name, value,
                                      resolve_shape(STATIC_ARRAYS[name].shape, self.layout))
        if "Z" in out and "faces" not in out:
            out["faces"] = surface_triangles(out["Z"])
        return enc, out

    def _create(self, enc: Mapping[str, Any], static: Mapping[str, np.ndarray]) -> None:
        f = self._f
        f.attrs["format"] = FORMAT_NAME
        f.attrs["format_version"] = FORMAT_VERSION
        f.attrs["layout.json"] = json.dumps(self.layout)
        for k, v in self.layout.items():
            f.attrs[k] = v
        for k, v in enc.items():
            f.attrs[k] = v
        st = f.create_group("static")
        for name, a in static.items():
            spec = STATIC_ARRAYS[name]
            d = st.create_dataset(name, data=a)
            d.attrs["units"] = spec.units
            d.attrs["description"] = spec.description
        sc = f.create_group("scales")
        for k, (dt, fill, units, desc) in SCALES.items():
            d = sc.create_dataset(k, shape=(0,), maxshape=(None,), dtype=dt, chunks=(1024,),
                                  fillvalue=fill)
            d.attrs["units"], d.attrs["description"] = units, desc
            d.make_scale(k)
        f.create_group("frames")
        f.create_group("diagnostics")
        f.create_group("fields")
        self._n = 0
        self._wall0 = _time.perf_counter()
        self._wall_offset = 0.0
        f.flush()

    def _open_existing(self) -> None:
        f = self._f
        if f.attrs.get("format") != FORMAT_NAME:
            raise ValueError(f"{self.path}: not an {FORMAT_NAME} file")
        if int(f.attrs["format_version"]) != FORMAT_VERSION:
            raise ValueError(f"{self.path}: format_version {int(f.attrs['format_version'])}, "
                             f"this ibsolver writes {FORMAT_VERSION}")
        stored = json.loads(f.attrs["layout.json"])
        if stored != self.layout:
            raise ValueError(f"{self.path}: layout {stored} differs from the given {self.layout}")
        for name in f["frames"]:
            if name not in self._specs:
                raise ValueError(f"{self.path}: frame series {name!r} is not known; pass it in "
                                 f"extra_series to append")
        self._n = valid_length(f)
        self._truncate(self._n)
        w = f["scales/wall_time"]
        self._wall_offset = float(w[self._n - 1]) if self._n else 0.0
        self._wall0 = _time.perf_counter()

    def _truncate(self, n: int) -> None:
        f = self._f
        for k in SCALES:
            f["scales"][k].resize((n,))
        for g in ("frames", "diagnostics"):
            for d in f[g].values():
                d.resize((n,) + d.shape[1:])
        self._n = n
        f.flush()

    @classmethod
    def open_for_resume(cls, path: str | os.PathLike, n_frames: int,
                        field_frames: Mapping[str, int] | None = None, *,
                        layout: Any = None, extra_series: Mapping[str, tuple] | None = None,
                        diagnostic_units: Mapping[str, str] | None = None,
                        **kwargs: Any) -> "TrajectoryWriter":
        """Reopen a run for appending after a restart, keeping its first ``n_frames`` frames.

        ``n_frames`` (and ``field_frames``, {field name: count}) come from
        :meth:`counts` stored in the checkpoint the run resumes from. Without ``field_frames``
        each field keeps the frames with time <= the time of the last kept trajectory frame.
        ``layout`` defaults to the stored one. A record {utc, n_frames, field_frames} is added
        to the ``resume_log`` attribute. Raises ValueError if the file holds fewer complete
        frames than ``n_frames``.
        """
        if isinstance(n_frames, (bool, np.bool_)) or not isinstance(n_frames, (int, np.integer)) \
                or n_frames < 0:
            raise ValueError(f"n_frames = {n_frames!r} must be a non-negative integer")
        if layout is None:
            with h5py.File(path, "r", locking=False) as f:
                layout = json.loads(f.attrs["layout.json"])
        w = cls(path, layout, mode="a", extra_series=extra_series,
                diagnostic_units=diagnostic_units, **kwargs)
        try:
            if n_frames > w._n:
                raise ValueError(f"{path}: resume needs {n_frames} frames, the file has only "
                                 f"{w._n} complete frames")
            w._truncate(int(n_frames))
            t_last = float(w._f["scales/time"][n_frames - 1]) if n_frames else -np.inf
            kept = {}
            for name, g in w._f["fields"].items():
                nv = field_valid(g)
                if field_frames is not None and name in field_frames:
                    k = int(field_frames[name])
                    if k > nv:
                        raise ValueError(f"{path}: field {name!r} has {nv} complete frames, "
                                         f"resume needs {k}")
                else:
                    k = int(np.searchsorted(g["time"][:nv], t_last, side="right"))
                field_truncate(g, k)
                kept[name] = k
            w._wall_offset = float(w._f["scales/wall_time"][n_frames - 1]) if n_frames else 0.0
            log = json.loads(w._f.attrs.get("resume_log.json", "[]"))
            log.append({"utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                        "n_frames": int(n_frames), "field_frames": kept})
            w._f.attrs["resume_log.json"] = json.dumps(log)
            w._f.flush()
        except BaseException:
            w.close()
            raise
        return w

    # ------------------------------------------------------------------ appending
    @property
    def n_frames(self) -> int:
        """Number of frames written so far."""
        return self._n

    @property
    def frame_keys(self) -> tuple[str, ...]:
        """The frame keys the file holds (fixed by its first frame; () before it)."""
        return tuple(self._f["frames"])

    @property
    def diagnostic_keys(self) -> tuple[str, ...]:
        """The diagnostics the file holds (fixed by its first frame; () before it)."""
        return tuple(self._f["diagnostics"])

    def counts(self) -> dict[str, Any]:
        """{'n_frames': int, 'field_frames': {name: int}}: store it in a checkpoint's meta and
        pass it back as ``open_for_resume(path, **counts)``."""
        return {"n_frames": self._n,
                "field_frames": {k: int(g["time"].shape[0]) for k, g in self._f["fields"].items()}}

    def _last(self, name: str) -> float | int | None:
        d = self._f["scales"][name]
        return d[self._n - 1].item() if self._n else None

    def append(self, t: float, step: int, frame: Mapping[str, Any],
               diagnostics: Mapping[str, float] | None = None, *,
               wall_time: float | None = None) -> int:
        """Append one frame; returns its index.

        Parameters
        ----------
        t : float
            Simulated time [s], strictly after the previous frame's.
        step : int
            Step number (>= 0), strictly after the previous frame's.
        frame : mapping
            Arrays keyed as in schema.FRAME_SERIES (plus extra_series): C (3,) [um],
            R (3, 3), X_body (n_B, 3) [um], X_flagella (n_F, M, 3) [um],
            D_flagella (n_F, M, 3, 3), motor_angle / motor_rate / motor_torque (n_F,)
            [rad, Hz, g um^2 s^-2], tracers (K, 3) [um]. The first frame fixes the set of
            keys; later frames must give the same keys.
        diagnostics : mapping name -> float, optional
            Scalar diagnostics; same names in every frame. May instead be given as
            ``frame["diagnostics"]``.
        wall_time : float, optional
            Override the wall-clock stamp [s] (default: seconds since the run started,
            continued across resumes).

        Raises ValueError (file untouched) on unknown/missing keys, wrong shapes, non-finite
        values, or t/step not after the previous frame.
        """
        if "diagnostics" in frame:
            if diagnostics is not None:
                raise ValueError("diagnostics given twice: as an argument and as frame['diagnostics']")
            frame = dict(frame)
            diagnostics = frame.pop("diagnostics")
        if isinstance(step, (bool, np.bool_)) or not isinstance(step, (int, np.integer)) or step < 0:
            raise ValueError(f"step = {step!r} must be a non-negative integer")
        t = float(t)
        if not np.isfinite(t):
            raise ValueError(f"time t = {t}: not finite")
        t_prev, s_prev = self._last("time"), self._last("step")
        if t_prev is not None and not t > t_prev:
            raise ValueError(f"time t = {t!r} s is not after the previous frame's t = {t_prev!r} s "
                             f"(frame {self._n - 1})")
        if s_prev is not None and not step > s_prev:
            raise ValueError(f"step = {step} is not after the previous frame's step = {s_prev}")
        unknown = set(frame) - set(self._specs)
        if unknown:
            raise ValueError(f"frame: unknown key(s) {sorted(unknown)}; known keys are "
                             f"{sorted(self._specs)} (add more with extra_series)")
        fr, dg = self._f["frames"], self._f["diagnostics"]
        if self._n or len(fr):
            missing = set(fr) - set(frame)
            new = set(frame) - set(fr)
            if missing or new:
                raise ValueError(f"frame keys differ from the first frame's: missing "
                                 f"{sorted(missing)}, new {sorted(new)}")
        data = {k: as_array("frame", k, v, resolve_shape(self._specs[k].shape, self.layout))
                for k, v in frame.items()}
        empty = sorted(k for k, a in data.items() if a.size == 0)
        if empty:
            raise ValueError(f"frame key(s) {empty}: no entries for layout {self.layout}; "
                             f"leave them out")
        diagnostics = dict(diagnostics or {})
        clash = sorted(set(diagnostics) & (set(self._specs) | {"t", "time", "step", "wall_time"}))
        if clash:
            raise ValueError(f"diagnostic name(s) {clash} clash with frame keys or scales")
        if self._n or len(dg):
            missing, new = set(dg) - set(diagnostics), set(diagnostics) - set(dg)
            if missing or new:
                raise ValueError(f"diagnostics differ from the first frame's: missing "
                                 f"{sorted(missing)}, new {sorted(new)}")
        diag = {check_name("diagnostic", k): as_array("diagnostic", k, v, ()) for k, v
                in diagnostics.items()}
        if wall_time is None:
            wall_time = self._wall_now()
        # all checks passed: check the space, then write (values first, scales last)
        n = self._n
        self._ensure_space(self._append_bytes(n, data, diag))
        with self._writing():
            self._write_frame(n, data, diag, wall_time, step, t)
        return n

    def _write_frame(self, n: int, data: dict, diag: dict, wall_time: float, step: int,
                     t: float) -> None:
        fr, dg = self._f["frames"], self._f["diagnostics"]
        for k, a in data.items():
            d = fr[k] if k in fr else self._new_series(fr, k, a.shape, self._specs[k])
            d.resize((n + 1,) + a.shape)
            d[n] = a
        for k, v in diag.items():
            d = dg[k] if k in dg else self._new_series(dg, k, (), self._diag_spec(k))
            d.resize((n + 1,))
            d[n] = v
        for k, v in (("wall_time", wall_time), ("step", step), ("time", t)):
            d = self._f["scales"][k]
            d.resize((n + 1,))
            d[n] = v
        self._n = n + 1
        self._flush()

    def _append_bytes(self, n: int, data: Mapping[str, np.ndarray],
                      diag: Mapping[str, np.ndarray]) -> int:
        """Bytes frame ``n`` adds to the file: a whole chunk for every dataset whose row n
        starts one (chunks are allocated whole, filled with the fill value), plus metadata."""
        need = _METADATA_BYTES
        rows_of = []
        for group, items in (("frames", data), ("diagnostics", diag)):
            g = self._f[group]
            for k, a in items.items():
                if k in g:
                    d = g[k]
                    rows_of.append((d.chunks[0], int(np.prod(d.chunks[1:], dtype=np.int64)) * 8))
                else:
                    rows_of.append((self._chunk_rows(np.shape(a)),
                                    max(8 * int(np.prod(np.shape(a), dtype=np.int64)), 8)))
        rows_of += [(self._f["scales"][k].chunks[0], 8) for k in SCALES]
        return need + sum(rows * row for rows, row in rows_of if n % rows == 0)

    def _chunk_rows(self, shape: tuple) -> int:
        row = max(8 * int(np.prod(shape, dtype=np.int64)), 8)
        return int(min(max(self._chunk_bytes // row, 1), 4096))

    def _ensure_space(self, need: int) -> None:
        if self._broken:
            raise DiskFull(self._broken.errno, self._broken.strerror, str(self.path))
        ensure_space(self.path, need)

    @contextlib.contextmanager
    def _writing(self):
        """Writes of one frame or snapshot. A failure for want of space that got past
        :meth:`_ensure_space` (another process filled the disk) becomes :class:`DiskFull`,
        whether h5py raises it or only prints it while releasing an object
        (:func:`_disk_errors_into`); the writer then refuses further writes and marks the
        process (:func:`ibsolver.io.space.hdf5_failed`)."""
        ignored: list[BaseException] = []
        try:
            with _disk_errors_into(ignored):
                yield
        except (OSError, RuntimeError) as exc:
            if not is_disk_full(exc):
                raise
            ignored.append(exc)
        if ignored:
            space.mark_hdf5_failed()
            self._broken = DiskFull(errno.ENOSPC, "No space left on device (HDF5 failed to "
                                    "write the run file; its last frames may be lost)",
                                    str(self.path))
            raise DiskFull(self._broken.errno, self._broken.strerror, str(self.path)) from None

    def _diag_spec(self, name: str) -> SeriesSpec:
        known = DIAGNOSTICS.get(name)
        units = self._diag_units.get(name, known.units if known else "1")
        return SeriesSpec((), units, known.description if known else "user diagnostic")

    def _new_series(self, g: h5py.Group, name: str, shape: tuple, spec: SeriesSpec) -> h5py.Dataset:
        rows = self._chunk_rows(shape)
        d = g.create_dataset(name, shape=(0,) + shape, maxshape=(None,) + shape,
                             dtype=np.float64, chunks=(rows,) + shape, fillvalue=np.nan)
        d.attrs["units"] = spec.units
        d.attrs["description"] = spec.description
        if spec.components:
            d.attrs["components"] = " ".join(spec.components)
        for k in ("time", "step", "wall_time"):
            d.dims[0].attach_scale(self._f["scales"][k])
        d.dims[0].label = "time"
        return d

    def append_field(self, t: float, name: str, grid_origin: Any, spacing: Any, shape: Any,
                     values: Any, *, step: int = -1, units: str | None = None,
                     wall_time: float | None = None, basis: Any = None) -> int:
        """Append one snapshot of a grid field (a box or a plane: some shape entry 1).

        Parameters
        ----------
        t : float
            Simulated time [s], strictly after this field's previous snapshot.
        name : str
            Field name (e.g. "velocity"); each name has its own time axis.
        grid_origin : (3,) [um]
            Position of grid point (0, 0, 0).
        spacing : (3,) [um]
            Grid spacings (dx, dy, dz), positive.
        shape : (3,) int
            (nx, ny, nz), each >= 1. Point (i, j, k) is at origin + (i dx, j dy, k dz).
        values : (nx, ny, nz, c) or (nx, ny, nz)
            Field values, c components (3 for a velocity [um s^-1]).
        step : int
            Step number of the snapshot (-1: not given; the driver always gives it).
        units : str, optional
            Units of the values (fixed by the first snapshot). Default: the schema's for the
            known fields (``velocity`` um s^-1, ``angular_velocity`` s^-1,
            :data:`ibsolver.io.schema.FIELDS`); other names must give them.
        basis : (3, 3), optional
            A grid that moves (e.g. with the body): rows the lab directions of the grid's x,
            y, z axes (orthonormal), point (i, j, k) at origin + i dx basis[0] + j dy basis[1]
            + k dz basis[2]; origin and basis are then stored per snapshot. Given or not by
            every snapshot of ``name`` alike.

        Returns the snapshot index. The spacing, shape, component count, placement (and for a
        fixed grid its origin) are fixed by the first snapshot of ``name``; a different one
        raises ValueError.
        """
        g = self._f["fields"].get(name)
        k = g["time"].shape[0] if g is not None else 0
        scale_rows = g["time"].chunks[0] if g is not None else SCALE_ROWS
        need = _METADATA_BYTES + np.asarray(values).size * 8 \
            + ((3 + (12 if basis is not None else 0)) * scale_rows * 8
               if k % scale_rows == 0 else 0)    # one values chunk per snapshot
        self._ensure_space(need)
        with self._writing():
            n = append_snapshot(self._f, t, name, grid_origin, spacing, shape, values, step=step,
                                units=units, wall_time=self._wall_now() if wall_time is None
                                else wall_time, basis=basis)
            self._flush()
        return n

    def _wall_now(self) -> float:
        return self._wall_offset + _time.perf_counter() - self._wall0

    # ------------------------------------------------------------------ housekeeping
    def _flush(self) -> None:
        self._f.flush()
        if self._fsync:
            os.fsync(self._f.id.get_vfd_handle())

    def close(self) -> None:
        """Flush and close the file (idempotent). After a write that failed for want of
        space the close is best effort: its error would hide the one that stopped the run."""
        if self._f.id.valid:
            try:
                with _disk_errors_into([] if self._broken else None):
                    self._f.close()
            except (OSError, RuntimeError):
                if self._broken is None:
                    raise

    def __enter__(self) -> "TrajectoryWriter":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

