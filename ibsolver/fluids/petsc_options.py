"""Which PETSc options a case file may set (``[fluid.mac.petsc]`` or the older
``[fluid.options] petsc = {...}``, and ``prefix``), in every table a case gives, used or not.

Case files are data: they must never choose where the program writes. PETSc options can open
viewers and monitors on any path (``ksp_view_pre = "ascii:/any/file"``, ``-log_view``,
``-pc_mg_dump``, MUMPS output streams, ...), so a case file may only set options of the
families that choose a solver, a preconditioner and its tolerances (:data:`FAMILIES`), with
plain values (a name such as ``gmres``, a number, a comma-separated list of numbers, a
boolean). Names are lower-case letters, digits and ``_`` only (PETSc matches names without
regard to case, so ``KSP_VIEW`` would be ``ksp_view``); any name containing one of
:data:`DENIED_WORDS` is refused even inside an allowed family. Viewers, monitors and logging
remain available on the command line (``ibsolver run CASE -mac_ksp_monitor``), where the user
types them.

Nothing here imports PETSc: the check runs while the case file is read, before any solver is
built (ibsolver/params.py, :class:`~ibsolver.params.FluidParams`). :func:`options_left` asks
an already loaded PETSc which options of its database nothing has read (its own
``PetscOptionsLeftGet``, the check behind ``-options_left``); :func:`unread_options` adds the
case file's unread ones, which a solver takes out of the database once built
(:func:`keep_unread`), for the warning at the end of a run (ibsolver/runner.py).
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import math
import re
import sys
from typing import Any, Mapping

__all__ = ["check_case_petsc_options", "check_case_prefix", "options_left", "keep_unread",
           "unread_options", "output_withheld", "FAMILIES", "DENIED_WORDS", "OUTPUT_WORDS"]

#: a name containing any of these is refused, whatever its family
DENIED_WORDS = ("view", "monitor", "log", "dump", "print", "draw", "save", "history", "info",
                "output", "file", "viewer", "reason", "test", "stat", "debug", "python",
                "dir", "path", "open", "load", "write", "read")

# option prefixes of inner solvers: fieldsplit_u_, sub_, mg_levels_, mg_levels_2_, mg_coarse_,
# redundant_ (any number of them in a row, e.g. fieldsplit_u_mg_levels_)
_INNER = r"(?:fieldsplit_[a-z0-9]+_|sub_|mg_levels_(?:[0-9]+_)?|mg_coarse_|redundant_)"
_BASE = (
    r"ksp_type|ksp_rtol|ksp_atol|ksp_divtol|ksp_max_it|ksp_min_it|ksp_norm_type|ksp_pc_side"
    r"|ksp_initial_guess_nonzero|ksp_error_if_not_converged|ksp_gmres_[a-z_]+"
    r"|ksp_lgmres_[a-z_]+|ksp_bcgsl_[a-z_]+|ksp_chebyshev_[a-z_]+|ksp_richardson_[a-z_]+"
    r"|pc_type|pc_factor_[a-z_]+|pc_fieldsplit_[a-z0-9_]+|pc_hypre_[a-z0-9_]+"
    r"|pc_gamg_[a-z0-9_]+|pc_mg_[a-z_]+|pc_asm_[a-z_]+|pc_bjacobi_blocks|pc_jacobi_[a-z_]+"
    r"|pc_sor_[a-z_]+|pc_redundant_number|mat_superlu_dist_[a-z_]+"
    r"|mat_mumps_icntl_(?:7|8|13|14|23|24|28|29)|mat_mumps_cntl_[1-7]"
)
#: the whole rule for an option name (after the prefix and any leading '-')
FAMILIES = re.compile(rf"^{_INNER}{{0,4}}(?:{_BASE})$")

_NAME = re.compile(r"^[a-z][a-z0-9_]{0,79}$")
_WORD = re.compile(r"^[A-Za-z][A-Za-z0-9_]{0,63}$")             # gmres, hypre, boomeramg, true
_NUMBERS = re.compile(r"^[0-9eE.+\-]{1,32}(?:,[0-9eE.+\-]{1,32}){0,15}$")
_PREFIX = re.compile(r"^[a-z][a-z0-9]{0,15}_$")


def _denied(name: str) -> str | None:
    return next((w for w in DENIED_WORDS if w in name), None)


def _check_value(where: str, value: Any) -> None:
    if value is None or isinstance(value, bool):
        return
    if isinstance(value, (int, float)):
        if not math.isfinite(value):
            raise ValueError(f"{where} = {value!r}: must be finite")
        return
    if not isinstance(value, str):
        raise ValueError(f"{where}: expected a name, a number or a boolean, got "
                         f"{type(value).__name__}")
    if value == "" or _WORD.match(value):
        return
    if _NUMBERS.match(value):
        try:
            if all(math.isfinite(float(x)) for x in value.split(",")):
                return
        except ValueError:
            pass
    raise ValueError(f"{where} = {value!r}: not allowed in a case file (a value is a name such "
                     "as 'gmres', a number, numbers separated by commas, or a boolean; no "
                     "paths, ':' viewer specifications, spaces or control characters)")


def check_case_prefix(prefix: Any, where: str = "[fluid.options] prefix") -> None:
    """Raise ValueError unless ``prefix`` is a plain option prefix such as ``mac_``."""
    if not isinstance(prefix, str) or not _PREFIX.match(prefix) or _denied(prefix):
        raise ValueError(f"{where} = {prefix!r}: expected lower-case letters and digits ending "
                         "in '_' (at most 16 characters, e.g. 'mac_')")


def check_case_petsc_options(petsc: Any, where: str = "[fluid.options.petsc]") -> None:
    """Raise ValueError naming the first option of ``petsc`` a case file may not set.

    ``petsc`` maps option names (without the prefix; a leading '-' is allowed) to values.
    """
    if not isinstance(petsc, Mapping):
        raise ValueError(f"{where}: expected a table of PETSc options, got "
                         f"{type(petsc).__name__}")
    for key, value in petsc.items():
        name = key[1:] if isinstance(key, str) and key.startswith("-") else key
        if not isinstance(name, str) or not _NAME.match(name):
            raise ValueError(f"{where} {key!r}: not an option name (lower-case letters, digits "
                             "and '_' only)")
        word = _denied(name)
        if word is not None or not FAMILIES.match(name):
            why = (f"contains '{word}' (viewers, monitors, logs and files are never set from "
                   "a case file)" if word else "not one of the solver, preconditioner and "
                   "tolerance options a case file may set")
            raise ValueError(f"{where} {key}: {why}; give it on the command line instead "
                             f"(ibsolver run CASE -mac_{name} ...)")
        _check_value(f"{where} {key}", value)


def _libpetsc() -> ctypes.CDLL | None:
    """The PETSc library petsc4py loaded into this process (the one whose database it uses)."""
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            paths = sorted({ln.split()[-1] for ln in fh if "/libpetsc" in ln and ".so" in ln})
    except OSError:
        paths = []
    found = ctypes.util.find_library("petsc")
    for path in paths + ([found] if found else []):
        try:
            return ctypes.CDLL(path)
        except OSError:
            continue
    return None


def options_left() -> list[tuple[str, str]] | None:
    """(name without '-', value) of every option in PETSc's database that nothing has read
    so far (PETSc's ``PetscOptionsLeftGet``); [] when PETSc is not loaded (then nothing can
    have been set), None when its library cannot be asked."""
    if "petsc4py.PETSc" not in sys.modules:
        return []
    import numpy as np
    from petsc4py import PETSc
    lib = _libpetsc()
    if lib is None or not hasattr(lib, "PetscOptionsLeftGet"):
        return None
    n = (ctypes.c_int64 if np.dtype(PETSc.IntType).itemsize == 8 else ctypes.c_int32)()
    names, values = ctypes.POINTER(ctypes.c_char_p)(), ctypes.POINTER(ctypes.c_char_p)()
    args = (None, ctypes.byref(n), ctypes.byref(names), ctypes.byref(values))
    if lib.PetscOptionsLeftGet(*args):
        return None
    try:
        return [(names[i].decode(), (values[i] or b"").decode()) for i in range(n.value)]
    finally:
        lib.PetscOptionsLeftRestore(*args)


# the case file's options PETSc did not read, kept by the solvers that built with them (one
# list per process, as PETSc's options database is)
_UNREAD: dict[str, str] = {}


def keep_unread(options: Mapping[str, str]) -> None:
    """Note options (name without '-' -> value) that a solver put into PETSc's database for its
    build, that PETSc did not read, and that it takes out again."""
    _UNREAD.update(options)


def unread_options(clear: bool = True) -> list[tuple[str, str]] | None:
    """(name, value) of every option of this run PETSc never read: the case file's
    (:func:`keep_unread`) and those still in the database (command line, PETSC_OPTIONS);
    None when PETSc cannot be asked. ``clear`` forgets the case file's for the next run."""
    left = options_left()
    found = dict(_UNREAD)
    if clear:
        _UNREAD.clear()
    if left is None:
        return None
    found.update(left)
    return sorted(found.items())


#: options whose name holds one of these print while a solver is built or solves (monitors,
#: views, convergence reasons, statistics): withheld while the stability preflight builds and
#: solves, so that their output is the run's only
OUTPUT_WORDS = ("monitor", "view", "reason", "print", "draw", "history", "statistics")


@contextlib.contextmanager
def output_withheld():
    """PETSc's database without its output options (:data:`OUTPUT_WORDS`) inside the block,
    with them (unread again) after it. Nothing to do while PETSc is not loaded."""
    if "petsc4py.PETSc" not in sys.modules:
        yield
        return
    from petsc4py import PETSc
    db = PETSc.Options()
    held = {k: v for k, v in db.getAll().items() if any(w in k.lower() for w in OUTPUT_WORDS)}
    for k in held:
        db.delValue(k)
    try:
        yield
    finally:
        for k, v in held.items():
            db.setValue(k, v)
