"""Command line: ``ibsolver info`` and ``ibsolver run CASE_DIR``.

Exit codes: 0 success, 1 runtime failure or missing dependency, 2 bad input (case file or
arguments; nothing is written).
"""
from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import platform
import shutil
import sys
import time
from pathlib import Path
from typing import Any, Callable

import ibsolver
from ibsolver.casefile import CaseError, Field, check_table, read_case

# case type -> module implementing load(data) -> cfg and run(cfg, out, log) -> summary
CASE_TYPES = {"rigid-helix": "ibsolver.cases.rigid_helix", "swimmer": "ibsolver.cases.swimmer"}


# ----------------------------------------------------------------------------------------- info
def _version(modname: str, attr: str = "__version__") -> str:
    mod = importlib.import_module(modname)
    return str(getattr(mod, attr))


def environment_report() -> tuple[list[tuple[str, str]], list[str]]:
    """Return ([(component, version/detail)], [problems]) for the packages ibsolver needs."""
    rows: list[tuple[str, str]] = [("ibsolver", ibsolver.__version__),
                                   ("python", f"{platform.python_version()} ({sys.executable})")]
    problems: list[str] = []

    def probe(name: str, fn: Callable[[], str]) -> None:
        try:
            rows.append((name, fn()))
        except Exception as exc:  # report every missing piece, not just the first
            rows.append((name, "MISSING"))
            problems.append(f"{name}: {type(exc).__name__}: {exc}")

    probe("numpy", lambda: _version("numpy"))
    probe("scipy", lambda: _version("scipy"))

    def numba_info() -> str:
        import numba
        return f"{numba.__version__} ({numba.config.NUMBA_NUM_THREADS} threads)"
    probe("numba", numba_info)

    def petsc_info() -> str:
        import petsc4py
        petsc4py.init([])
        from petsc4py import PETSc
        v = ".".join(map(str, PETSc.Sys.getVersion()))
        hypre = PETSc.Sys.hasExternalPackage("hypre")
        if not hypre:
            problems.append("PETSc: built without hypre (the MAC solver's default preconditioner)")
        return f"{v} (petsc4py {petsc4py.__version__}, hypre {'yes' if hypre else 'NO'})"
    probe("PETSc", petsc_info)

    def mpi_info() -> str:
        from mpi4py import MPI
        lib = MPI.Get_library_version().strip().splitlines()[0]
        return f"mpi4py {_version('mpi4py')}, {lib}"
    probe("MPI", mpi_info)

    def h5_info() -> str:
        import h5py
        return f"h5py {h5py.__version__}, HDF5 {h5py.version.hdf5_version}"
    probe("HDF5", h5_info)
    probe("meshio", lambda: _version("meshio"))

    def vtk_info() -> str:
        import pyvista
        import vtk
        return f"pyvista {pyvista.__version__}, VTK {vtk.vtkVersion.GetVTKVersion()}"
    probe("VTK", vtk_info)
    probe("matplotlib", lambda: _version("matplotlib"))

    def fluids_info() -> str:
        from ibsolver.fluids import available, registered
        have = available()
        return ", ".join(f"{n}{'' if n in have else ' (unavailable)'}" for n in registered())
    probe("fluid solvers", fluids_info)
    return rows, problems


def cmd_info(args: argparse.Namespace) -> int:
    rows, problems = environment_report()
    if args.json:
        print(json.dumps({"components": dict(rows), "problems": problems}, indent=2))
    else:
        width = max(len(k) for k, _ in rows)
        for k, v in rows:
            print(f"{k:<{width}}  {v}")
    if problems:
        print("\nibsolver info: required components are missing or incomplete:", file=sys.stderr)
        for p in problems:
            print(f"  - {p}", file=sys.stderr)
        print("Run `make setup` (scripts/setup.sh) to build the environment.", file=sys.stderr)
        return 1
    return 0


# ------------------------------------------------------------------------------------------ run
def _jsonable(obj: Any) -> Any:
    """json.dumps default: dataclasses as dicts, arrays and tuples as lists."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    return str(obj)


CASE_FIELDS = {
    "type": Field(None, (str,), lambda v: None if v in CASE_TYPES else
                  f"unknown case type; known: {', '.join(CASE_TYPES)}"),
    "name": Field("", (str,)),
    "description": Field("", (str,)),
}


def load_case(case_dir: Path) -> tuple[Any, dict[str, Any], str]:
    """Read and validate a case directory; return (case module, resolved config, case text)."""
    data, text = read_case(case_dir)
    if "case" not in data or "type" not in data.get("case", {}):
        raise CaseError(f"[case] type: missing; known types: {', '.join(CASE_TYPES)}")
    head = check_table("case", data["case"], CASE_FIELDS)
    mod = importlib.import_module(CASE_TYPES[head["type"]])
    cfg = mod.load(data)
    cfg["case"] = head
    return mod, cfg, text


def cmd_run(args: argparse.Namespace) -> int:
    case_dir = Path(args.case_dir)
    try:
        mod, cfg, text = load_case(case_dir)
    except CaseError as exc:
        print(f"ibsolver run: invalid case: {exc}", file=sys.stderr)
        return 2
    if args.t_end is not None:
        if "run" not in cfg or "t_end" not in cfg["run"]:
            print(f"ibsolver run: --t-end: case type {cfg['case']['type']!r} has no duration",
                  file=sys.stderr)
            return 2
        if not (args.t_end > 0 and args.t_end < float("inf")):
            print(f"ibsolver run: --t-end {args.t_end}: must be positive and finite", file=sys.stderr)
            return 2
        cfg["run"]["t_end"] = args.t_end
    out = Path(args.out) if args.out else case_dir / "output"
    if out.exists() and any(out.iterdir()):
        if not args.overwrite:
            print(f"ibsolver run: {out} already holds a run; pass --overwrite to replace it "
                  "(nothing was changed)", file=sys.stderr)
            return 2
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    logf = open(out / "run.log", "w", encoding="utf-8")

    def log(msg: str) -> None:
        line = f"[{time.strftime('%H:%M:%S')}] {msg}"
        print(line, flush=True)
        logf.write(line + "\n")
        logf.flush()

    (out / "case.toml").write_text(text, encoding="utf-8")
    (out / "resolved.json").write_text(json.dumps(
        {"config": cfg, "ibsolver": ibsolver.__version__, "argv": sys.argv}, indent=2,
        default=_jsonable) + "\n")
    log(f"case {case_dir} (type {cfg['case']['type']}) -> {out}")
    t0 = time.perf_counter()
    try:
        summary = mod.run(cfg, out, log)
    except Exception as exc:
        log(f"run failed: {type(exc).__name__}: {exc}")
        logf.close()
        print(f"ibsolver run: failed: {exc}", file=sys.stderr)
        return 1
    log(f"done in {time.perf_counter() - t0:.1f} s; summary in {out / 'summary.json'}")
    logf.close()
    print(json.dumps(summary, indent=2))
    return 0


# ----------------------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ibsolver", description="Micro-swimmers in Stokes flow.")
    p.add_argument("--version", action="version", version=f"ibsolver {ibsolver.__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    pi = sub.add_parser("info", help="versions of ibsolver and its dependencies")
    pi.add_argument("--json", action="store_true", help="machine-readable output")
    pi.set_defaults(func=cmd_info)
    pr = sub.add_parser("run", help="run a case directory")
    pr.add_argument("case_dir", help="directory holding case.toml")
    pr.add_argument("--out", help="output directory (default CASE_DIR/output)")
    pr.add_argument("--t-end", type=float, help="simulated time [s] (overrides [run] t_end)")
    pr.add_argument("--overwrite", action="store_true", help="replace an existing run in the output directory")
    pr.set_defaults(func=cmd_run)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
