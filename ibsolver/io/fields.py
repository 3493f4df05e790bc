"""Grid fields (flow velocity, pressure...) on a box or plane, inside a run file.

Group ``/fields/<name>``: ``values`` (T_f, nz, ny, nx[, c]) float64 in XDMF (z, y, x) order,
its own dimension scales ``time``, ``step``, ``wall_time``, and attrs ``origin``, ``spacing``
(3,) [um], ``shape`` (nx, ny, nz), ``n_components``, ``units``, ``axes``, ``placement``. Users
pass and get (nx, ny, nz[, c]) arrays; :class:`ibsolver.io.TrajectoryWriter.append_field` and
:meth:`ibsolver.io.RunReader.field` do the transposition.

``placement = "fixed"``: grid point (i, j, k) is at origin + (i dx, j dy, k dz) for every
snapshot. ``placement = "moving"`` (a box that follows the body): each snapshot has its own
``origin`` (T_f, 3) [um] and ``basis`` (T_f, 3, 3) datasets, rows of the basis the lab
directions of the grid's x, y, z axes, and point (i, j, k) is at
origin + i dx basis[0] + j dy basis[1] + k dz basis[2]; the group has no ``origin`` attribute.
"""
from __future__ import annotations

from typing import Any

import h5py
import numpy as np

from ibsolver.io.schema import FIELD_PLACEMENT, FIELDS, SCALES, as_array, check_finite, check_name

__all__ = ["append_snapshot", "field_valid", "field_truncate", "grid_points", "is_moving"]

#: rows per chunk of a field's time, step and wall_time scales
SCALE_ROWS = 256
#: tolerance on |B B^T - I| of a moving grid's basis
ORTHONORMAL_TOL = 1e-9


def grid_points(origin: Any, spacing: Any, shape: Any, basis: Any = None) -> np.ndarray:
    """Lab positions (nx, ny, nz, 3) [um] of a grid's points: origin + i dx b_0 + j dy b_1
    + k dz b_2, b_d the rows of ``basis`` (default: the lab axes)."""
    B = np.eye(3) if basis is None else np.asarray(basis, dtype=float)
    idx = np.stack(np.meshgrid(*(np.arange(int(n)) for n in shape), indexing="ij"), axis=-1)
    return np.asarray(origin, dtype=float) + (idx * np.asarray(spacing, dtype=float)) @ B


def is_moving(g: h5py.Group) -> bool:
    """Whether a field group has a placement per snapshot (a box that follows the body)."""
    return g.attrs.get("placement", "fixed") == "moving"


def append_snapshot(f: h5py.File, t: float, name: str, grid_origin: Any, spacing: Any,
                    shape: Any, values: Any, *, step: int, units: str | None,
                    wall_time: float, basis: Any = None) -> int:
    """Append one snapshot of field ``name`` to the open run file ``f``; returns its index.
    Arguments as for :meth:`ibsolver.io.TrajectoryWriter.append_field`; nothing is written
    when a check fails (ValueError)."""
    check_name("field", name)
    if isinstance(step, (bool, np.bool_)) or not isinstance(step, (int, np.integer)) or step < -1:
        raise ValueError(f"field {name!r}: step = {step!r} must be an integer >= 0 (or -1)")
    t = float(t)
    if not np.isfinite(t):
        raise ValueError(f"field {name!r}: time t = {t} not finite")
    origin = as_array("field grid_origin", name, grid_origin, (3,))
    h = as_array("field spacing", name, spacing, (3,))
    if np.any(h <= 0):
        raise ValueError(f"field {name!r}: spacing {h.tolist()} must be positive")
    shp = tuple(int(s) for s in np.asarray(shape).ravel())
    if len(shp) != 3 or min(shp) < 1 or not np.array_equal(np.asarray(shape).ravel(), shp):
        raise ValueError(f"field {name!r}: shape {shape!r} must be 3 positive integers")
    v = np.asarray(values, dtype=np.float64)
    if v.shape[:3] != shp or v.ndim not in (3, 4):
        raise ValueError(f"field {name!r}: values shape {v.shape}, expected {shp} or "
                         f"{shp + (3,)}")
    check_finite("field", name, v)
    moving = basis is not None
    if moving:
        B = as_array("field basis", name, basis, (3, 3))
        if not np.allclose(B @ B.T, np.eye(3), rtol=0, atol=ORTHONORMAL_TOL):
            raise ValueError(f"field {name!r}: basis {B.tolist()} must be orthonormal (rows: "
                             "the lab directions of the grid's x, y, z axes)")
    known = FIELDS.get(name)
    if units is None:
        if known is None:
            raise ValueError(f"field {name!r}: give its units (known fields: {sorted(FIELDS)})")
        units = known.units
    elif known is not None and units != known.units:
        raise ValueError(f"field {name!r}: units {units!r}, but the schema "
                         f"(ibsolver.io.schema.FIELDS) says {known.units!r}")
    vx = np.ascontiguousarray(np.moveaxis(v, (0, 1, 2), (2, 1, 0)))   # (nz, ny, nx[, c])
    fg = f["fields"]
    if name not in fg:
        g = fg.create_group(name)
        g.attrs["placement"] = "moving" if moving else "fixed"
        if not moving:
            g.attrs["origin"] = origin
        g.attrs["spacing"] = h
        g.attrs["shape"] = np.asarray(shp, dtype=np.int64)
        g.attrs["n_components"] = 1 if v.ndim == 3 else v.shape[3]
        g.attrs["units"] = units
        g.attrs["axes"] = "time z y x" + ("" if v.ndim == 3 else " component")
        for k, (dt, fill, u, desc) in SCALES.items():
            d = g.create_dataset(k, shape=(0,), maxshape=(None,), dtype=dt, chunks=(SCALE_ROWS,),
                                 fillvalue=fill)
            d.attrs["units"], d.attrs["description"] = u, desc
            d.make_scale(k)
        d = g.create_dataset("values", shape=(0,) + vx.shape, maxshape=(None,) + vx.shape,
                             dtype=np.float64, chunks=(1,) + vx.shape, fillvalue=np.nan)
        d.attrs["units"] = units
        d.attrs["description"] = known.description if known else "user field"
        for k in SCALES:
            d.dims[0].attach_scale(g[k])
        if moving:
            for k, spec in FIELD_PLACEMENT.items():
                d = g.create_dataset(k, shape=(0,) + spec.shape, maxshape=(None,) + spec.shape,
                                     dtype=np.float64, chunks=(SCALE_ROWS,) + spec.shape,
                                     fillvalue=np.nan)
                d.attrs["units"], d.attrs["description"] = spec.units, spec.description
                for sc in SCALES:
                    d.dims[0].attach_scale(g[sc])
    g = fg[name]
    if is_moving(g) != moving:
        raise ValueError(f"field {name!r}: its first snapshot was "
                         f"{'moving (a basis given)' if is_moving(g) else 'fixed (no basis)'}; "
                         "every snapshot must be the same")
    if not ((moving or np.array_equal(g.attrs["origin"], origin))
            and np.array_equal(g.attrs["spacing"], h)
            and tuple(g.attrs["shape"]) == shp and g["values"].shape[1:] == vx.shape):
        raise ValueError(f"field {name!r}: grid (origin, spacing, shape, components) differs "
                         f"from its first snapshot's "
                         f"({g.attrs['origin'].tolist() if not moving else 'moving'}, "
                         f"{g.attrs['spacing'].tolist()}, {tuple(g.attrs['shape'])})")
    n = field_valid(g)
    if n and not t > float(g["time"][n - 1]):
        raise ValueError(f"field {name!r}: time t = {t!r} s is not after its previous "
                         f"snapshot's t = {float(g['time'][n - 1])!r} s")
    d = g["values"]
    d.resize((n + 1,) + d.shape[1:])
    d[n] = vx
    if moving:
        for k, val in (("origin", origin), ("basis", B)):
            g[k].resize((n + 1,) + g[k].shape[1:])
            g[k][n] = val
    for k, val in (("wall_time", wall_time), ("step", int(step)), ("time", t)):
        g[k].resize((n + 1,))
        g[k][n] = val
    return n


def field_valid(g: h5py.Group) -> int:
    """Complete snapshots of one field group (common length, no trailing NaN/-1 rows)."""
    d = g["values"]
    place = [g[k] for k in FIELD_PLACEMENT] if is_moving(g) else []
    n = min(d.shape[0], g["time"].shape[0], g["wall_time"].shape[0], g["step"].shape[0],
            *(p.shape[0] for p in place))
    while n > 0 and not (np.isfinite(g["time"][n - 1]) and np.isfinite(g["wall_time"][n - 1])
                         and np.all(np.isfinite(d[n - 1]))
                         and all(np.all(np.isfinite(p[n - 1])) for p in place)):
        n -= 1
    return n


def field_truncate(g: h5py.Group, n: int) -> None:
    """Keep the first n snapshots of one field group."""
    for k in ("time", "step", "wall_time"):
        g[k].resize((n,))
    for k in ("values", *(FIELD_PLACEMENT if is_moving(g) else ())):
        g[k].resize((n,) + g[k].shape[1:])
