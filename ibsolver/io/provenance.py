"""Provenance of a run: package versions, git commit, command line, host, time.

:func:`provenance` returns a JSON-serialisable dict meant for the ``attrs`` argument of
:class:`ibsolver.io.TrajectoryWriter` (stored as root attributes of the HDF5 file) and for
checkpoint metadata. Nothing here raises: a component that cannot be queried is reported as
``"unavailable: <reason>"``.

MPI and PETSc are queried only when ``mpi4py.MPI`` / ``petsc4py.PETSc`` are already imported
(importing them here would initialise MPI or PETSc as a side effect of writing a file);
otherwise the installed package version is reported from its distribution metadata.
"""
from __future__ import annotations

import datetime as _dt
import importlib.metadata
import os
import platform
import socket
import subprocess
import sys
from pathlib import Path
from typing import Any

__all__ = ["provenance", "package_versions", "git_commit"]

UNITS = {"length": "um", "time": "s", "mass": "g", "force": "g um s^-2",
         "torque": "g um^2 s^-2", "angle": "rad"}


def _dist_version(name: str) -> str:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "not installed"
    except Exception as exc:  # noqa: BLE001 - provenance must never fail
        return f"unavailable: {exc}"


def package_versions() -> dict[str, str]:
    """Versions of ibsolver's dependencies: {component: version string}."""
    out: dict[str, str] = {"python": platform.python_version()}
    try:
        import ibsolver
        out["ibsolver"] = ibsolver.__version__
    except Exception as exc:  # noqa: BLE001
        out["ibsolver"] = f"unavailable: {exc}"
    for mod in ("numpy", "scipy", "numba", "meshio"):
        m = sys.modules.get(mod)
        out[mod] = getattr(m, "__version__", None) or _dist_version(mod)
    try:
        import h5py
        out["h5py"] = h5py.__version__
        out["HDF5"] = h5py.version.hdf5_version
    except Exception as exc:  # noqa: BLE001
        out["h5py"] = out["HDF5"] = f"unavailable: {exc}"
    petsc = sys.modules.get("petsc4py.PETSc")
    out["petsc4py"] = _dist_version("petsc4py")
    if petsc is not None:
        try:
            out["PETSc"] = ".".join(str(v) for v in petsc.Sys.getVersion())
        except Exception as exc:  # noqa: BLE001
            out["PETSc"] = f"unavailable: {exc}"
    else:
        out["PETSc"] = "not initialised in this process"
    mpi = sys.modules.get("mpi4py.MPI")
    out["mpi4py"] = _dist_version("mpi4py")
    if mpi is not None:
        try:
            out["MPI"] = mpi.Get_library_version().strip().splitlines()[0]
            out["MPI_size"] = str(mpi.COMM_WORLD.Get_size())
        except Exception as exc:  # noqa: BLE001
            out["MPI"] = f"unavailable: {exc}"
    else:
        out["MPI"] = "not initialised in this process"
    return out


def git_commit(path: str | os.PathLike | None = None) -> str:
    """``git describe``-like string of the checkout holding ``path`` (default: this package):
    the commit hash, with ``-dirty`` when tracked files differ from it; ``"unknown"`` when not
    in a git checkout or git is missing."""
    where = Path(path) if path is not None else Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=where, capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=where, capture_output=True, text=True, timeout=10)
        return head.stdout.strip() + ("-dirty" if dirty.stdout.strip() else "")
    except Exception:  # noqa: BLE001
        return "unknown"


def provenance(*, case_text: str | None = None, config: Any = None,
               argv: list[str] | None = None) -> dict[str, Any]:
    """Provenance dict for a new run.

    Parameters
    ----------
    case_text : str, optional
        The case file exactly as read (stored verbatim under ``case_text``).
    config : dict, optional
        The fully resolved configuration (stored under ``config``; JSON-serialisable).
    argv : list of str, optional
        The command line; default ``sys.argv``.

    Returns
    -------
    dict
        Keys ``versions`` (dict), ``git_commit``, ``command_line`` (list), ``host``,
        ``created_utc`` (ISO 8601), ``units`` (dict), plus ``case_text``/``config`` if given.
    """
    out: dict[str, Any] = {
        "versions": package_versions(),
        "git_commit": git_commit(),
        "command_line": list(sys.argv if argv is None else argv),
        "host": socket.gethostname(),
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "units": dict(UNITS),
    }
    if case_text is not None:
        out["case_text"] = str(case_text)
    if config is not None:
        out["config"] = config
    return out
