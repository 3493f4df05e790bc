"""What an ibsolver run file holds: layout, per-frame series, static arrays, units.

Shapes are written with layout symbols that :func:`resolve_shape` replaces by numbers:
``n_body`` (n_B), ``n_flagella`` (n_F), ``n_points`` (M), ``n_tracers`` (K). Frames (rows of
the triads) follow :mod:`ibsolver.structures.swimmer`: ``D[n, j, i]`` is director D^(i+1) of
point j of flagellum n. Units g, um, s.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass
from typing import Any, Mapping

import h5py
import numpy as np

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "SeriesSpec", "FRAME_SERIES", "STATIC_ARRAYS", "SCALES",
           "KNOWN_SERIES", "DIAGNOSTICS", "FIELDS", "FIELD_PLACEMENT", "dataset_spec", "normalize_layout", "resolve_shape", "check_name", "encode_attrs", "decode_attrs",
           "as_array", "check_finite", "valid_length"]

FORMAT_NAME = "ibsolver-run"
FORMAT_VERSION = 1

# the dimension scales of every time axis: dtype, fill value (= "not written"), units, meaning
SCALES = {"time": (np.float64, np.nan, "s", "simulated time"),
           "step": (np.int64, -1, "1", "time-step number"),
           "wall_time": (np.float64, np.nan, "s", "wall-clock seconds since the run started")}


@dataclass(frozen=True)
class SeriesSpec:
    """One per-frame (or static) array: shape with layout symbols, units, description, and
    optionally the names of the entries of its last axis (stored as attribute ``components``)."""

    shape: tuple
    units: str
    description: str
    components: tuple = ()


FRAME_SERIES: dict[str, SeriesSpec] = {
    "C": SeriesSpec((3,), "um", "body centroid (rigid copy), lab frame"),
    "R": SeriesSpec((3, 3), "1", "body rotation matrix, body -> lab (acts on column vectors)"),
    "X_body": SeriesSpec(("n_body", 3), "um", "body markers (fluid copy X^B), lab frame"),
    "X_flagella": SeriesSpec(("n_flagella", "n_points", 3), "um",
                             "flagellar points, base (motor) first, lab frame"),
    "D_flagella": SeriesSpec(("n_flagella", "n_points", 3, 3), "1",
                             "flagellar triads; [n, j, i, :] is director D^(i+1) (rows)"),
    "motor_angle": SeriesSpec(("n_flagella",), "rad",
                              "rotation angle of each base triad relative to the body"),
    "motor_rate": SeriesSpec(("n_flagella",), "Hz", "motor rotation rate"),
    "motor_torque": SeriesSpec(("n_flagella",), "g um^2 s^-2", "motor torque tau"),
    "tracers": SeriesSpec(("n_tracers", 3), "um", "passive tracer positions, lab frame"),
}

STATIC_ARRAYS: dict[str, SeriesSpec] = {
    "Z": SeriesSpec(("n_body", 3), "um", "body reference markers, body frame (sum 0)"),
    "faces": SeriesSpec((None, 3), "1", "body surface triangles (indices into the body "
                                          "markers), outward oriented"),
    "ZF": SeriesSpec(("n_flagella", 3), "um", "attachment points, body frame"),
    "E_ref": SeriesSpec(("n_flagella", 3), "1", "outward attachment normals, body frame"),
    "eps": SeriesSpec(("n_markers",), "um", "blob width per marker (layout order)"),
}

# Per-frame series that the driver adds through ``extra_series`` (ibsolver/driver.py): the writer
# takes their description and component labels from here. Half points: between points j, j+1.
KNOWN_SERIES: dict[str, SeriesSpec] = {
    "energy": SeriesSpec(("n_flagella", 4), "g um^2 s^-2",
                         "elastic energy of each flagellum split by strain (paper eq. 7)",
                         ("bending", "twist", "shear", "stretch")),
    "torsion": SeriesSpec(("n_flagella", "n_points-1"), "um^-1",
                          "Omega_3, the bend-twist strain about the tangent, at the half points"),
    "curvature": SeriesSpec(("n_flagella", "n_points-1"), "um^-1",
                            "material curvature |(Omega_1, Omega_2)| at the half points"),
    "twist": SeriesSpec(("n_flagella", "n_points-1"), "um^-1",
                        "excess twist Omega_3 - Omega_3^0 (strain minus the intrinsic one) at the "
                        "half points"),
    "flagellar_force": SeriesSpec(("n_flagella", "n_points", 3), "g um s^-2",
                                  "force each flagellar point exerts on the fluid, lab frame"),
    "flagellar_torque": SeriesSpec(("n_flagella", "n_points", 3), "g um^2 s^-2",
                                   "torque each flagellar point exerts on the fluid, lab frame"),
}

# Scalar per-frame diagnostics written by the driver (others default to units "1").
DIAGNOSTICS: dict[str, SeriesSpec] = {
    "net_force": SeriesSpec((), "g um s^-2",
                            "max-norm of the net force all markers exert on the fluid"),
    "net_torque": SeriesSpec((), "g um^2 s^-2",
                             "max-norm of the net torque (about the origin) on the fluid"),
    "rigid_iterations": SeriesSpec((), "1", "iterations of the rigid-body solve of the frame"),
    "wall_force": SeriesSpec((), "g um s^-2",
                             "max-norm of the total force of the steric wall contact on the "
                             "fluid (only when the fluid has a wall)"),
    "force_residual": SeriesSpec((), "g um s^-2",
                                 "max-norm of the net force and torque on the fluid less the "
                                 "wall contact's (only when the fluid has a wall; round-off)"),
}

# Grid fields written by the driver: values (T_f, nz, ny, nx, 3).
FIELDS: dict[str, SeriesSpec] = {
    "velocity": SeriesSpec((3,), "um s^-1", "fluid velocity u on the grid points, lab frame"),
    "angular_velocity": SeriesSpec((3,), "s^-1", "local fluid angular velocity (1/2) curl u on "
                                                 "the grid points, lab frame"),
}

# Per-snapshot placement of a field whose grid moves with the body (ibsolver/io/fields.py).
FIELD_PLACEMENT: dict[str, SeriesSpec] = {
    "origin": SeriesSpec((3,), "um", "lab position of grid point (0, 0, 0) at each snapshot"),
    "basis": SeriesSpec((3, 3), "1", "rows: lab directions of the grid's x, y, z axes at each "
                                     "snapshot (the body axes R e_x, R e_y, R e_z)"),
}


def dataset_spec(path: str) -> SeriesSpec:
    """The schema entry of a dataset of a run file, by its HDF5 path (``/frames/C``,
    ``/fields/velocity/values``, ``/scales/time``, ...). Raises KeyError for a path the schema
    does not describe (user series and diagnostics carry what the writer was given)."""
    parts = path.strip("/").split("/")
    if len(parts) == 2 and parts[0] == "scales" and parts[1] in SCALES:
        _, _, units, desc = SCALES[parts[1]]
        return SeriesSpec((None,), units, desc)
    if len(parts) == 3 and parts[0] == "fields" and parts[2] in SCALES:
        _, _, units, desc = SCALES[parts[2]]
        return SeriesSpec((None,), units, desc)
    tables = {"frames": {**FRAME_SERIES, **KNOWN_SERIES}, "static": STATIC_ARRAYS,
              "diagnostics": DIAGNOSTICS}
    if len(parts) == 2 and parts[0] in tables and parts[1] in tables[parts[0]]:
        return tables[parts[0]][parts[1]]
    if len(parts) == 3 and parts[0] == "fields" and parts[2] == "values" and parts[1] in FIELDS:
        return FIELDS[parts[1]]
    if len(parts) == 3 and parts[0] == "fields" and parts[2] in FIELD_PLACEMENT:
        return FIELD_PLACEMENT[parts[2]]
    raise KeyError(f"{path!r}: not described by ibsolver.io.schema")


_LAYOUT_KEYS = ("n_body", "n_flagella", "n_points", "n_tracers")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_.\-]*$")


def normalize_layout(layout: Any) -> dict[str, int]:
    """Layout as a dict {n_body, n_flagella, n_points, n_tracers} of non-negative ints.

    Accepts a mapping or any object with those attributes (e.g. swimmer.Layout);
    ``n_tracers`` defaults to 0. Unknown mapping keys or bad values raise ValueError.
    """
    if isinstance(layout, Mapping):
        unknown = set(layout) - set(_LAYOUT_KEYS)
        if unknown:
            raise ValueError(f"layout: unknown key(s) {sorted(unknown)}; "
                             f"expected {list(_LAYOUT_KEYS)}")
        get = layout.get
    else:
        def get(k, default=None):
            return getattr(layout, k, default)
    out = {}
    for k in _LAYOUT_KEYS:
        v = get(k, 0 if k == "n_tracers" else None)
        if v is None:
            raise ValueError(f"layout: missing {k}")
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < 0:
            raise ValueError(f"layout: {k} = {v!r} must be a non-negative integer")
        out[k] = int(v)
    if out["n_flagella"] > 0 and out["n_points"] < 2:
        raise ValueError(f"layout: n_points = {out['n_points']} must be >= 2 with flagella")
    return out


def resolve_shape(shape: tuple, layout: Mapping[str, int]) -> tuple:
    """Replace layout symbols in ``shape`` by numbers (None stays None: any length)."""
    n_markers = layout["n_body"] + layout["n_flagella"] * layout["n_points"]
    sym = dict(layout, n_markers=n_markers, **{"n_points-1": max(layout["n_points"] - 1, 0)})
    return tuple(sym[s] if isinstance(s, str) else s for s in shape)


def check_name(kind: str, name: str) -> str:
    """Return ``name`` if it is a usable dataset name, else raise ValueError."""
    if not isinstance(name, str) or not _NAME.match(name):
        raise ValueError(f"{kind} name {name!r}: use letters, digits, '_', '.', '-' "
                         f"(starting with a letter or '_')")
    return name


def encode_attrs(attrs: Mapping[str, Any]) -> dict[str, Any]:
    """HDF5-storable attribute values: str, int, float, bool stay; everything else
    (dict, list, None, tuples) becomes a JSON string under the key ``<name>.json``."""
    out: dict[str, Any] = {}
    for k, v in attrs.items():
        check_name("attribute", k)
        if isinstance(v, (str, bool, int, float, np.integer, np.floating, np.bool_)):
            out[k] = v
        elif isinstance(v, np.ndarray) and v.dtype.kind in "biuf":
            out[k] = v
        else:
            try:
                out[k + ".json"] = json.dumps(v, sort_keys=True, default=_json_default)
            except TypeError as exc:
                raise ValueError(f"attribute {k!r}: not JSON-serialisable ({exc})") from None
    return out


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.integer, np.floating, np.bool_)):
        return o.item()
    raise TypeError(f"{type(o).__name__} is not JSON-serialisable")


def decode_attrs(raw: Mapping[str, Any]) -> dict[str, Any]:
    """Inverse of :func:`encode_attrs` (bytes -> str, ``<name>.json`` -> decoded value)."""
    out: dict[str, Any] = {}
    for k, v in raw.items():
        if isinstance(v, bytes):
            v = v.decode("utf-8")
        if isinstance(v, np.generic):
            v = v.item()
        if k.endswith(".json") and isinstance(v, str):
            out[k[:-5]] = json.loads(v)
        else:
            out[k] = v
    return out


def valid_length(f: h5py.File) -> int:
    """Number of complete frames in an open run file: the common length of all per-frame
    datasets, less trailing frames with a NaN (float) or -1 (step): those were cut by a kill."""
    dsets = [f["scales"][k] for k in SCALES if k in f.get("scales", {})]
    for g in ("frames", "diagnostics"):
        if g in f:
            dsets += list(f[g].values())
    if not dsets:
        return 0
    n = min(d.shape[0] for d in dsets)
    while n > 0:
        row_ok = all(np.all(d[n - 1] >= 0) if d.dtype.kind == "i" else np.all(np.isfinite(d[n - 1]))
                     for d in dsets)
        if row_ok:
            break
        n -= 1
    return n


def check_finite(kind: str, name: str, a: np.ndarray) -> None:
    """Raise ValueError naming the first non-finite entry of ``a``."""
    bad = ~np.isfinite(a)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0]) if a.ndim else ()
        raise ValueError(f"{kind} {name!r}: non-finite value {a[idx] if idx else a} at index "
                         f"{idx} ({int(bad.sum())} of {a.size} entries)")


def as_array(kind: str, name: str, value: Any, shape: tuple) -> np.ndarray:
    """``value`` as a finite float64 array of exactly ``shape``, else ValueError."""
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{kind} {name!r}: not a real array ({exc})") from None
    if a.shape != shape:
        raise ValueError(f"{kind} {name!r}: expected shape {shape}, got {a.shape}")
    check_finite(kind, name, a)
    return a
