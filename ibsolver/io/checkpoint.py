"""Checkpoints: the full simulation state in one HDF5 file, replaced atomically.

``save_checkpoint`` writes a temporary file in the target's directory, fsyncs it, and
``os.replace``-s it over the target (then fsyncs the directory), so at every moment the target
is either the previous complete checkpoint or the new complete one, even under kill -9.
Arrays round-trip bit for bit (dtype, shape, every byte incl. NaN payloads); a SHA-256 of each
array's bytes is stored and checked on load.

File layout: root attrs ``format = "ibsolver-checkpoint"``, ``format_version``, ``meta.json``
(the meta dict as JSON), ``created_utc``; one dataset per state entry (nested dicts become
groups), each with attrs ``kind`` (array | npscalar | float | int | bool | str | none) and
``sha256``.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any, Mapping

import h5py
import numpy as np

from ibsolver.io.schema import check_name

__all__ = ["save_checkpoint", "load_checkpoint", "CHECKPOINT_FORMAT"]

CHECKPOINT_FORMAT = "ibsolver-checkpoint"
CHECKPOINT_VERSION = 1


def _digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).view(np.uint8).tobytes()).hexdigest()


def _write(g: h5py.Group, state: Mapping[str, Any], where: str) -> None:
    for key, v in state.items():
        check_name("checkpoint entry", key)
        path = f"{where}{key}"
        if isinstance(v, Mapping):
            sub = g.create_group(key)
            sub.attrs["kind"] = "dict"
            _write(sub, v, path + "/")
            continue
        if v is None:
            d = g.create_dataset(key, data=np.zeros(0, dtype=np.int8))
            kind = "none"
        elif isinstance(v, bool):
            d, kind = g.create_dataset(key, data=np.bool_(v)), "bool"
        elif isinstance(v, (np.ndarray, np.generic)) and not isinstance(v, np.str_):
            a = np.asarray(v)
            if a.dtype.kind not in "biufc":
                raise ValueError(f"checkpoint entry {path!r}: dtype {a.dtype} not supported "
                                 f"(numeric arrays only)")
            d = g.create_dataset(key, data=a)
            kind = "array" if isinstance(v, np.ndarray) else "npscalar"
        elif isinstance(v, str):
            d, kind = g.create_dataset(key, data=v, dtype=h5py.string_dtype()), "str"
        elif isinstance(v, int) and not isinstance(v, bool):
            if not -2**63 <= v < 2**63:
                raise ValueError(f"checkpoint entry {path!r}: int {v} does not fit in int64")
            d, kind = g.create_dataset(key, data=np.int64(v)), "int"
        elif isinstance(v, float):
            d, kind = g.create_dataset(key, data=np.float64(v)), "float"
        else:
            raise ValueError(f"checkpoint entry {path!r}: type {type(v).__name__} not supported "
                             f"(numpy arrays/scalars, int, float, bool, str, None, dict)")
        d.attrs["kind"] = kind
        if kind != "str":
            d.attrs["sha256"] = _digest(np.asarray(d[()]) if kind == "none" else np.asarray(v))


def save_checkpoint(path: str | os.PathLike, state: Mapping[str, Any],
                    meta: Mapping[str, Any] | None = None) -> Path:
    """Write ``state`` and ``meta`` to ``path`` atomically; returns the path.

    Parameters
    ----------
    path : str or Path
        Target file (its directory must exist). An existing checkpoint there is replaced
        only once the new one is complete and on disk.
    state : mapping
        Entry name -> numpy array or scalar, int, float, bool, str, None, or a nested mapping.
        e.g. {"X": (N, 3) [um], "D": (n_F, M, 3, 3), "C": (3,), "R": (3, 3), "t": float [s],
        "step": int}.
    meta : mapping, optional
        JSON-serialisable metadata (writer counts, config hash, versions...).
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise ValueError(f"checkpoint {path}: directory {path.parent} does not exist")
    try:
        meta_json = json.dumps(dict(meta or {}), sort_keys=True)
    except TypeError as exc:
        raise ValueError(f"checkpoint meta: not JSON-serialisable ({exc})") from None
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = CHECKPOINT_FORMAT
            f.attrs["format_version"] = CHECKPOINT_VERSION
            f.attrs["meta.json"] = meta_json
            f.attrs["created_utc"] = _dt.datetime.now(_dt.timezone.utc).isoformat(
                timespec="seconds")
            _write(f, state, "")
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    dfd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dfd)
    finally:
        os.close(dfd)
    return path


def _read(g: h5py.Group, where: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, obj in g.items():
        path = f"{where}{key}"
        kind = obj.attrs.get("kind")
        if isinstance(obj, h5py.Group):
            out[key] = _read(obj, path + "/")
            continue
        raw = obj[()]
        if kind == "str":
            out[key] = raw.decode("utf-8") if isinstance(raw, bytes) else str(raw)
            continue
        a = np.asarray(raw)
        if obj.attrs.get("sha256") != _digest(a):
            raise ValueError(f"checkpoint entry {path!r}: checksum mismatch (file corrupted)")
        if kind == "none":
            out[key] = None
        elif kind == "bool":
            out[key] = bool(a)
        elif kind == "int":
            out[key] = int(a)
        elif kind == "float":
            out[key] = float(a)
        elif kind == "npscalar":
            out[key] = a[()]
        elif kind == "array":
            out[key] = a
        else:
            raise ValueError(f"checkpoint entry {path!r}: unknown kind {kind!r}")
    return out


def load_checkpoint(path: str | os.PathLike) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read a checkpoint written by :func:`save_checkpoint`: returns (state, meta).

    Raises FileNotFoundError if missing, ValueError if the file is not a checkpoint, has
    another format version, or an array fails its checksum.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path}: no such file")
    try:
        f = h5py.File(path, "r", locking=False)
    except OSError as exc:
        raise ValueError(f"checkpoint {path}: not a readable HDF5 file ({exc})") from None
    with f:
        if f.attrs.get("format") != CHECKPOINT_FORMAT:
            raise ValueError(f"checkpoint {path}: not an {CHECKPOINT_FORMAT} file")
        if int(f.attrs["format_version"]) != CHECKPOINT_VERSION:
            raise ValueError(f"checkpoint {path}: format_version {int(f.attrs['format_version'])}"
                             f", this ibsolver reads {CHECKPOINT_VERSION}")
        meta = json.loads(f.attrs["meta.json"])
        state = _read(f, "")
    return state, meta
