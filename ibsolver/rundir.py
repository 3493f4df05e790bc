"""Run directories: the marker that says "an ibsolver run lives here", the lock held while a run
writes, and the rules of ``--overwrite``.

* **Marker** ``.ibsolver-run`` (JSON: creator version, UTC time) is written when a run directory
  is created. ``--overwrite`` replaces only a directory with the marker, or a run written before
  the marker existed: one holding ``case.toml``, ``run.log`` and a ``resolved.json`` that is
  ibsolver's (a JSON object with ``ibsolver`` and ``config`` keys; :func:`is_run_dir`). Any other
  non-empty directory is refused, as are the case directory itself and every directory that
  contains it, with or without ``--overwrite``.
* **Lock** ``.ibsolver-lock`` (JSON: pid, host, process start time) is created atomically
  (a complete temporary file hard-linked into place) while a run writes into the directory.
  A second run into it, a resume or an overwrite is refused while the holder lives; the lock of
  a process that is gone (same host, pid not running, or running with another start time) is
  removed. A lock from another host is never taken over: the message says how to remove it.
  Under MPI only rank 0 locks (ibsolver/cli.py).

Library code: raises :class:`OutputError` (the CLI maps it to exit code 2), never exits.
"""
from __future__ import annotations

import datetime as _dt
import json
import os
import shutil
import socket
from pathlib import Path
from typing import Any

import ibsolver

__all__ = ["MARKER", "LOCK", "OutputError", "OutputExists", "OutputLock", "is_run_dir",
           "prepare_output", "mark_run_dir", "process_alive"]

MARKER = ".ibsolver-run"
LOCK = ".ibsolver-lock"
_LEGACY = ("case.toml", "run.log", "resolved.json")
_HELD: set[str] = set()          # lock files this process holds


class OutputError(RuntimeError):
    """The output directory cannot be used (the message says why and what to do)."""


class OutputExists(OutputError):
    """The output directory already holds a run and overwriting was not asked for."""


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def is_run_dir(out: Path) -> bool:
    """True when ``out`` holds an ibsolver run: the marker, or (runs written before the marker
    existed) case.toml, run.log and ibsolver's resolved.json."""
    out = Path(out)
    if (out / MARKER).is_file():
        return True
    if not all((out / name).is_file() and not (out / name).is_symlink() for name in _LEGACY):
        return False
    try:
        resolved = json.loads((out / "resolved.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(resolved, dict) and "ibsolver" in resolved and "config" in resolved


def mark_run_dir(out: Path) -> None:
    """Write the marker (keeps an existing one)."""
    m = Path(out) / MARKER
    if not m.is_file():
        m.write_text(json.dumps({"created_by": f"ibsolver {ibsolver.__version__}",
                                 "created_utc": _now()}) + "\n", encoding="utf-8")


def _start_time(pid: int) -> str | None:
    """The process's start time in clock ticks since boot (Linux /proc), None if unknown."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    return stat.rsplit(")", 1)[-1].split()[19]   # field 22 of proc(5)


def process_alive(pid: int, start: str | None = None) -> bool:
    """Whether process ``pid`` of this host runs (with start time ``start`` when given)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass
    return start is None or _start_time(pid) in (None, start)


def _holder_alive(info: dict[str, Any], lock: Path) -> bool:
    if info.get("host") != socket.gethostname():
        return True                      # cannot tell: never take another host's lock
    pid = info.get("pid")
    if not isinstance(pid, int) or pid <= 0:
        return False
    if pid == os.getpid():
        return str(lock) in _HELD
    return process_alive(pid, info.get("start"))


class OutputLock:
    """The lock of one run directory (``with OutputLock(out): ...`` or acquire/release)."""

    def __init__(self, out: Path) -> None:
        self.out = Path(out)
        self.path = self.out / LOCK
        self.held = False

    def acquire(self) -> "OutputLock":
        info = {"pid": os.getpid(), "host": socket.gethostname(),
                "start": _start_time(os.getpid()), "since_utc": _now()}
        tmp = self.out / f"{LOCK}.{os.getpid()}.tmp"
        try:
            tmp.write_text(json.dumps(info) + "\n", encoding="utf-8")
            for _ in range(3):
                try:
                    os.link(tmp, self.path)
                    break
                except FileExistsError:
                    self._check_holder()         # raises while a live run holds it
            else:
                raise OutputError(f"{self.out}: could not take the lock {self.path}")
        except OSError as exc:
            raise OutputError(f"{self.out}: cannot write here ({exc.strerror or exc})") from None
        finally:
            try:
                tmp.unlink()
            except OSError:
                pass
        self.held = True
        _HELD.add(str(self.path))
        for p in self.out.glob(f"{LOCK}.*.tmp"):   # of lockers killed mid-way
            pid = p.name[len(LOCK) + 1:-4]
            if pid.isdigit() and not _holder_alive({"pid": int(pid), "host": info["host"]}, p):
                try:
                    p.unlink()
                except OSError:
                    pass
        return self

    def _check_holder(self) -> None:
        try:
            raw = self.path.read_bytes()
        except FileNotFoundError:
            return
        try:
            info = json.loads(raw)
        except ValueError:
            info = None
        if not isinstance(info, dict):           # written whole by link(): someone else's file
            raise OutputError(f"{self.out}: its lock {self.path} is unreadable; if no run "
                              "writes there, delete it")
        if _holder_alive(info, self.path):
            raise OutputError(
                f"{self.out} is in use by a running ibsolver (pid {info.get('pid')} on "
                f"{info.get('host')}, since {info.get('since_utc')}); wait for it to finish or "
                f"stop it (if no such run exists any more, delete {self.path})")
        try:                                     # stale: its process is gone
            if self.path.read_bytes() == raw:    # (not a lock taken meanwhile; a small window
                self.path.unlink()               # remains between this read and the unlink)
        except FileNotFoundError:
            pass

    def release(self) -> None:
        if not self.held:
            return
        self.held = False
        _HELD.discard(str(self.path))
        try:
            info = json.loads(self.path.read_text(encoding="utf-8"))
            if info.get("pid") == os.getpid():
                self.path.unlink()
        except (OSError, ValueError):
            pass

    def __enter__(self) -> "OutputLock":
        return self.acquire()

    def __exit__(self, *exc: Any) -> None:
        self.release()


def _clear(out: Path, keep: str) -> None:
    """Delete everything in ``out`` but ``keep`` (links are removed, never followed)."""
    for p in out.iterdir():
        if p.name == keep:
            continue
        if p.is_dir() and not p.is_symlink():
            shutil.rmtree(p)
        else:
            p.unlink()


def prepare_output(out: Path, overwrite: bool, case_dir: Path | None = None) -> OutputLock:
    """Create (or, with ``overwrite``, empty) the run directory ``out``, mark it and lock it;
    return the held lock (release it when the run ends).

    Refused (OutputError, nothing changed): ``out`` is the case directory or contains it; ``out``
    is a file or cannot be created; ``out`` is not empty and ``overwrite`` is false
    (OutputExists); ``out`` is not empty and holds no ibsolver run (:func:`is_run_dir`);
    a live run holds its lock.
    """
    out = Path(out)
    if case_dir is not None:
        where, case = out.resolve(), Path(case_dir).resolve()
        if where == case or where in case.parents:
            raise OutputError(f"--out {out}: is the case directory {case_dir} or contains it; "
                              "a run never writes there (nothing was changed)")
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out} exists and is not a directory (nothing was changed)")
    try:
        nonempty = out.is_dir() and any(out.iterdir())
    except OSError as exc:
        raise OutputError(f"{out}: cannot read it ({exc.strerror or exc})") from None
    if nonempty:
        if not is_run_dir(out):
            raise OutputError(f"{out} is not empty and holds no ibsolver run (no {MARKER}); "
                              "--overwrite replaces only run directories: choose another --out "
                              "or empty it yourself (nothing was changed)")
        if not overwrite:
            raise OutputExists(f"{out} already holds a run; pass --overwrite to replace it "
                               "(nothing was changed)")
    else:
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputError(f"--out {out}: cannot create it ({exc.strerror or exc})") from None
    lock = OutputLock(out).acquire()
    try:
        if nonempty:
            _clear(out, keep=LOCK)
        mark_run_dir(out)
    except OSError as exc:
        lock.release()
        raise OutputError(f"{out}: cannot write here ({exc.strerror or exc})") from None
    return lock
