"""Free space checked before every write of a run, so that a full disk stops the run before
HDF5 meets it.

HDF5 does not survive a write that fails for want of space: the errors surface only while h5py
releases its objects (printed, not raised), later frames are lost without a word, and the
process may crash on exit (issue 13: a segfault; seen again on a 1.2 MB tmpfs with HDF5 1.10).
So every writer of the run (trajectory frames, field snapshots, checkpoints, XDMF sidecars,
VTK frames, summary.json) estimates the bytes it is about to add and calls :func:`ensure_space`
first; when the file system has less than that plus :data:`MARGIN` free, :class:`DiskFull` is
raised before any file is touched, the files keep their last flushed, consistent state, and the
run stops with a message. The margin is the room left for the last log lines, the lock's
removal and a disk that another process keeps filling a little. When HDF5 meets a full disk
all the same, the run writer catches its failures (ibsolver/io/hdf5.py) and marks the process
(:func:`hdf5_failed`). docs/reliability.md has what was measured.
"""
from __future__ import annotations

import errno
import os
import tempfile
from pathlib import Path

__all__ = ["DiskFull", "MARGIN", "atomic_write_text", "ensure_space", "free_bytes", "is_disk_full", "hdf5_failed",
           "mark_hdf5_failed"]

#: bytes kept free below every write of a run (see the module docstring)
MARGIN = 1 << 20


class DiskFull(OSError):
    """Not enough free space for the next write (errno ENOSPC); nothing was written."""


def free_bytes(path: str | os.PathLike) -> int | None:
    """Bytes free to this user on the file system holding ``path`` (its nearest existing
    parent); None when the file system does not say."""
    p = Path(path)
    while not p.exists() and p != p.parent:
        p = p.parent
    try:
        st = os.statvfs(p)
    except OSError:
        return None
    return int(st.f_bavail) * int(st.f_frsize)


def _size(n: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} TiB"


def ensure_space(path: str | os.PathLike, need: float) -> None:
    """Raise :class:`DiskFull` naming ``path`` unless its file system has ``need`` bytes plus
    :data:`MARGIN` free."""
    free = free_bytes(path)
    if free is not None and free < need + MARGIN:
        raise DiskFull(errno.ENOSPC,
                       f"No space left on device ({_size(free)} free, the next write needs "
                       f"about {_size(need)} and {_size(MARGIN)} is kept free)", str(path))


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` says a write failed for want of space: an OSError with ENOSPC, EDQUOT
    or EFBIG, or an HDF5 error whose text carries that errno (h5py raises RuntimeError)."""
    if isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG):
        return True
    text = str(exc)
    return any(f"errno = {e}," in text for e in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)) \
        or "No space left on device" in text or "Disk quota exceeded" in text


_HDF5_FAILED = False


def mark_hdf5_failed() -> None:
    """Note that HDF5 failed a write of this process for want of space (the run writer does)."""
    global _HDF5_FAILED
    _HDF5_FAILED = True


def hdf5_failed() -> bool:
    """Whether HDF5 failed a write of this process for want of space. HDF5 cannot then shut
    down cleanly: its exit handlers crashed the process (SIGSEGV, measured on tmpfs), so the
    command line ends such a process with ``os._exit`` once its own cleanup is done."""
    return _HDF5_FAILED


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_text(path: Path, text: str) -> None:
    """Write ``path`` via a temporary file in the same directory and ``os.replace``, so a
    reader sees the old or the new text, never half of it. The file gets the mode a plain
    ``open(path, "w")`` would give (0666 less the umask), not mkstemp's 0600."""
    path = Path(path)
    data = text.encode("utf-8")
    ensure_space(path, len(data))     # the old file stays until the new one is complete
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and exc.filename is None:   # a failed write names no file
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from None
        raise
