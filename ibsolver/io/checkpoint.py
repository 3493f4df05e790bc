"""Checkpoints: the full simulation state in one HDF5 file, replaced atomically.

``save_checkpoint`` writes a temporary file in the target's directory, fsyncs it, and
``os.replace``-s it over the target (then fsyncs the directory), so at every moment the target
is either the previous complete checkpoint or the new complete one, even under kill -9.
Arrays round-trip bit for bit (dtype, shape, every byte incl. NaN payloads); a SHA-256 of each
array's bytes, of each string and of the metadata is stored and checked on load, so everything a
resume trusts is checksummed. The file gets the mode a plain ``open`` would give it (0666 less
the umask), not the 0600 of temporary files.

``keep_previous=True`` (the run loop's checkpoints) keeps the checkpoint being replaced as
``NAME.prev.h5`` (a hard link taken before the replace, so NAME always exists);
:func:`load_latest_checkpoint` falls back to it when the newest is missing or corrupt.
:func:`remove_stale_temporaries` deletes the temporary files a killed writer left behind.

File layout: root attrs ``format = "ibsolver-checkpoint"``, ``format_version``, ``meta.json``
(the meta dict as JSON), ``meta.sha256`` (of that text; files written before it existed load
without it), ``created_utc``; one dataset per state entry (nested dicts become groups), each
with attrs ``kind`` (array | npscalar | float | int | bool | str | none) and ``sha256`` (of the
bytes; of the UTF-8 text for str).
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
from ibsolver.io.space import ensure_space

__all__ = ["save_checkpoint", "load_checkpoint", "load_latest_checkpoint", "read_checkpoint_meta",
           "previous_path", "remove_stale_temporaries", "CHECKPOINT_FORMAT"]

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
        if kind == "str":
            d.attrs["sha256"] = _text_digest(v)
        else:
            d.attrs["sha256"] = _digest(np.asarray(d[()]) if kind == "none" else np.asarray(v))


def _stored_bytes(state: Mapping[str, Any]) -> int:
    """About the bytes ``state`` takes in a checkpoint: its data plus ~1 KiB of object header
    and attributes per entry."""
    total = 0
    for v in state.values():
        if isinstance(v, Mapping):
            total += 1024 + _stored_bytes(v)
        elif isinstance(v, str):
            total += 1024 + len(v.encode("utf-8"))
        else:
            total += 1024 + (np.asarray(v).nbytes if v is not None else 0)
    return total


def _text_digest(text: str) -> str:
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _umask() -> int:
    try:   # Linux: read it without changing it
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def previous_path(path: str | os.PathLike) -> Path:
    """Where ``save_checkpoint(path, keep_previous=True)`` keeps the replaced checkpoint."""
    path = Path(path)
    return path.with_name(f"{path.stem}.prev{path.suffix}")


def _temp_prefix(path: Path) -> str:
    return f".{path.name}."


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Delete the temporary files of checkpoint ``path`` that a killed writer left in its
    directory (``.NAME.*.tmp``, ``.NAME.*.tmp.prev``); returns them. Call it only while no
    writer of ``path`` runs (the run directory's lock, ibsolver/rundir.py)."""
    path = Path(path)
    gone = []
    for p in sorted(path.parent.glob(_temp_prefix(path) + "*.tmp*")):
        if p.name.endswith((".tmp", ".tmp.prev")) and p.is_file() and not p.is_symlink():
            p.unlink()
            gone.append(p)
    return gone


def save_checkpoint(path: str | os.PathLike, state: Mapping[str, Any],
                    meta: Mapping[str, Any] | None = None, *, keep_previous: bool = False) -> Path:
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
    keep_previous : bool
        Keep the checkpoint being replaced as :func:`previous_path` (replacing the one before).
    """
    path = Path(path)
    if not path.parent.is_dir():
        raise ValueError(f"checkpoint {path}: directory {path.parent} does not exist")
    try:
        meta_json = json.dumps(dict(meta or {}), sort_keys=True)
    except TypeError as exc:
        raise ValueError(f"checkpoint meta: not JSON-serialisable ({exc})") from None
    # the new file is complete before the old one goes: room for a whole second copy
    ensure_space(path, _stored_bytes(state) + len(meta_json) + 64 * 1024)
    fd, tmp = tempfile.mkstemp(prefix=_temp_prefix(path), suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_umask())
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = CHECKPOINT_FORMAT
            f.attrs["format_version"] = CHECKPOINT_VERSION
            f.attrs["meta.json"] = meta_json
            f.attrs["meta.sha256"] = _text_digest(meta_json)
            f.attrs["created_utc"] = _dt.datetime.now(_dt.timezone.utc).isoformat(
                timespec="seconds")
            _write(f, state, "")
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        if keep_previous and path.is_file():
            # path keeps existing throughout: link the old file to a temporary name, move that
            # over NAME.prev.h5, then the new file over NAME
            old = f"{tmp}.prev"
            os.link(path, old)
            os.replace(old, previous_path(path))
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(f"{tmp}.prev"):
            os.unlink(f"{tmp}.prev")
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
            text = raw.decode("utf-8") if isinstance(raw, bytes) else str(raw)
            digest = obj.attrs.get("sha256")
            if digest is not None and digest != _text_digest(text):
                raise ValueError(f"checkpoint entry {path!r}: checksum mismatch (file corrupted)")
            out[key] = text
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


def _open(path: Path) -> h5py.File:
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path}: no such file")
    try:
        f = h5py.File(path, "r", locking=False)
    except OSError as exc:
        raise ValueError(f"checkpoint {path}: not a readable HDF5 file ({exc})") from None
    return f


def _meta(f: h5py.File, path: Path) -> dict[str, Any]:
    if f.attrs.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"checkpoint {path}: not an {CHECKPOINT_FORMAT} file")
    if int(f.attrs["format_version"]) != CHECKPOINT_VERSION:
        raise ValueError(f"checkpoint {path}: format_version {int(f.attrs['format_version'])}"
                         f", this ibsolver reads {CHECKPOINT_VERSION}")
    text = f.attrs.get("meta.json")
    if not isinstance(text, str):
        raise ValueError(f"checkpoint {path}: no metadata (file corrupted)")
    digest = f.attrs.get("meta.sha256")
    if digest is not None and digest != _text_digest(text):
        raise ValueError(f"checkpoint {path}: metadata checksum mismatch (file corrupted or "
                         "edited)")
    try:
        meta = json.loads(text)
    except ValueError:
        raise ValueError(f"checkpoint {path}: metadata is not JSON (file corrupted)") from None
    if not isinstance(meta, dict):
        raise ValueError(f"checkpoint {path}: metadata is not a JSON object (file corrupted)")
    return meta


def read_checkpoint_meta(path: str | os.PathLike) -> dict[str, Any]:
    """The (checksum-verified) metadata of a checkpoint, without reading its arrays."""
    path = Path(path)
    try:
        with _open(path) as f:
            return _meta(f, path)
    except (KeyError, TypeError) as exc:
        raise ValueError(f"checkpoint {path}: damaged ({exc})") from None


def load_checkpoint(path: str | os.PathLike) -> tuple[dict[str, Any], dict[str, Any]]:
    """Read a checkpoint written by :func:`save_checkpoint`: returns (state, meta).

    Raises FileNotFoundError if missing, ValueError if the file is not a checkpoint, has
    another format version, or its metadata, a string or an array fails its checksum.
    """
    path = Path(path)
    try:
        with _open(path) as f:
            meta = _meta(f, path)
            state = _read(f, "")
    except (KeyError, TypeError, OSError) as exc:
        if isinstance(exc, FileNotFoundError):
            raise
        raise ValueError(f"checkpoint {path}: damaged ({exc})") from None
    return state, meta


def load_latest_checkpoint(path: str | os.PathLike
                           ) -> tuple[dict[str, Any], dict[str, Any], Path, str | None]:
    """The newest good checkpoint: ``path``, else :func:`previous_path` when ``path`` is
    missing or fails a check. Returns (state, meta, the file used, why ``path`` was not used
    or None); raises ValueError (FileNotFoundError when neither exists) naming both problems.
    """
    path = Path(path)
    try:
        state, meta = load_checkpoint(path)
        return state, meta, path, None
    except (FileNotFoundError, ValueError) as exc:
        first = exc
    prev = previous_path(path)
    try:
        state, meta = load_checkpoint(prev)
    except FileNotFoundError:
        raise first from None
    except ValueError as exc:
        raise ValueError(f"{first}; the previous one is bad too: {exc}") from None
    return state, meta, prev, str(first)
