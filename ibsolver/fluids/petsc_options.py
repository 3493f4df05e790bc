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
built (ibsolver/params.py, :class:`~ibsolver.params.FluidParams`).
"""
from __future__ import annotations

import math
import re
from typing import Any, Mapping

__all__ = ["check_case_petsc_options", "check_case_prefix", "FAMILIES", "DENIED_WORDS"]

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
