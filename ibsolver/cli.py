"""Command line: ``ibsolver info`` and ``ibsolver run CASE_DIR``.

Exit codes: 0 success, 1 runtime failure or missing dependency, 2 bad input (case file or
arguments; nothing is written).
"""
from __future__ import annotations

import argparse
import difflib
import importlib
import json
import os
import platform
import re
import shutil
import sys
import threading
from pathlib import Path
from typing import Callable

import ibsolver
from ibsolver.casefile import CaseError
from ibsolver.runner import MAX_MARKERS, MAX_STEPS, CaseRun, OutputError, load_case, to_json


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
_MPI_ENV = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "MPI_LOCALNRANKS")


def _mpi_world():
    """COMM_WORLD when launched by mpirun on several ranks, else None (mpi4py is not imported
    for a plain launch)."""
    import os
    if not any(v in os.environ for v in _MPI_ENV):
        return None
    try:
        from mpi4py import MPI
    except ImportError:
        return None
    return MPI.COMM_WORLD if MPI.COMM_WORLD.Get_size() > 1 else None


def one_line(msg: object) -> str:
    """A message as one printable line: control characters that came from a case or sweep file
    (a newline in a key, a terminal escape) are shown escaped, never acted on."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(msg).strip())


def cmd_run(args: argparse.Namespace) -> int:
    comm = _mpi_world()
    if comm is None:
        return _run_one(args)
    return _run_ranks(args, comm)


def _run_ranks(args: argparse.Namespace, comm) -> int:
    """One case on several ranks: every rank steps the same simulation (the fluid solver is
    distributed over the ranks and returns the same velocities on each); rank 0 writes the
    output, the others a scratch copy that is deleted (scratch folders of killed runs are
    removed on the next start). Only solvers that take a communicator
    ('mac', 'stokeslet') can be shared; anything else is refused before anything is written."""
    import tempfile

    from ibsolver.fluids.base import accepts_comm, set_default_comm
    rank, size = comm.Get_rank(), comm.Get_size()
    try:
        _, cfg, _ = load_case(Path(args.case_dir))
        params = cfg.get("params")
        solver = getattr(getattr(params, "fluid", None), "solver", None)
        if solver is None or not accepts_comm(solver):
            what = f"the {solver!r} solver" if solver else f"case type {cfg['case']['type']!r}"
            raise CaseError(f"launched on {size} MPI ranks, but {what} runs on one process; run it "
                            "without mpirun (mpirun serves `ibsolver sweep` and cases on the "
                            "'mac' or 'stokeslet' solvers)")
    except CaseError as exc:
        if rank == 0:
            print(f"ibsolver run: invalid case: {one_line(exc)}", file=sys.stderr)
        return 2
    set_default_comm(comm)
    if rank == 0:
        return _run_one(args, comm=comm)
    remove_stale_scratch(Path(tempfile.gettempdir()))
    scratch = Path(tempfile.mkdtemp(prefix=f"ibsolver-rank{rank}-pid{os.getpid()}-"))
    try:
        return _run_one(args, comm=comm, scratch=scratch)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


_SCRATCH = re.compile(r"^ibsolver-rank[0-9]+-pid([0-9]+)-")


def remove_stale_scratch(tmpdir: Path) -> list[Path]:
    """Delete the scratch folders (``ibsolver-rankR-pidP-*``) that secondary MPI ranks of
    killed runs left in ``tmpdir``: those whose process P is gone; returns them."""
    from ibsolver.rundir import process_alive
    gone = []
    for p in tmpdir.glob("ibsolver-rank*-pid*-*"):
        m = _SCRATCH.match(p.name)
        if m and p.is_dir() and not p.is_symlink() and not process_alive(int(m.group(1))):
            shutil.rmtree(p, ignore_errors=True)
            gone.append(p)
    return gone


#: the options of ``ibsolver run`` as its messages name them (ibsolver.runner.OPTION_NAMES)
FLAG_NAMES = {"t_end": "--t-end", "steps": "--steps", "resume": "--resume",
              "overwrite": "--overwrite"}


def _run_one(args: argparse.Namespace, comm=None, scratch: Path | None = None) -> int:
    """``ibsolver run`` on this process: :class:`ibsolver.runner.CaseRun`, its refusals and
    failures turned into messages and exit codes. With ``comm`` (several ranks) rank 0
    validates and prepares the output and tells the others whether to go on; ``scratch``
    (ranks > 0) is where their copy of the output goes (a copy of the real one when
    resuming)."""
    quiet = scratch is not None
    job = CaseRun(args.case_dir, args.out or None)
    try:
        job.prepare(t_end=args.t_end, steps=args.steps, overwrite=args.overwrite,
                    resume=args.resume, limits=not args.no_limits, comm=comm, scratch=scratch,
                    names=FLAG_NAMES)
    except (CaseError, OutputError) as exc:
        if not quiet:
            what = "invalid case: " if job.stage == "case" else ""
            print(f"ibsolver run: {what}{one_line(exc)}", file=sys.stderr)
        return 2
    rank = f" on rank {comm.Get_rank()}" if quiet else ""
    restore = _stop_between_steps()
    try:
        summary = job.execute(echo=not quiet)
    except KeyboardInterrupt:
        if not quiet:
            print(f"ibsolver run: interrupted; {_where_to_resume(job.mod, args, job.out)}",
                  file=sys.stderr)
        return 130
    except Exception as exc:
        from ibsolver.io.space import is_disk_full
        if is_disk_full(exc):      # OSError, or HDF5's RuntimeError carrying the errno
            what = getattr(exc, "strerror", None) or "No space left on device"
            where = getattr(exc, "filename", None) or job.out
            print(f"ibsolver run: stopped{rank}: {one_line(what)} while writing {where}; free "
                  f"space, then {_where_to_resume(job.mod, args, job.out)}", file=sys.stderr)
        else:
            print(f"ibsolver run: failed{rank}: {type(exc).__name__}: {one_line(exc)}", file=sys.stderr)
        return 1
    finally:
        restore()
        job.release()
    if not quiet:
        if getattr(args, "json", False):
            print(to_json(summary), end="")
        else:
            print(_summary_line(summary, job.out))
    return 0


def _stop_between_steps() -> Callable[[], None]:
    """While a run goes, the first SIGINT (Ctrl-C) asks the loop to stop before its next step
    (ibsolver.simulation.STOP: a KeyboardInterrupt raised inside HDF5 or numba code can be
    swallowed there, and the state between steps is the consistent one); a second one
    interrupts at once. Returns the function that restores the previous handlers."""
    import signal

    from ibsolver.simulation import STOP
    STOP.clear()
    if threading.current_thread() is not threading.main_thread():
        return lambda: None
    old = {signal.SIGINT: signal.getsignal(signal.SIGINT)}   # SIGTERM keeps its default

    def handler(signum, frame):
        if STOP.is_set():
            raise KeyboardInterrupt
        STOP.set()

    for sig in old:
        signal.signal(sig, handler)

    def restore() -> None:
        for sig, h in old.items():
            signal.signal(sig, h)
        STOP.clear()
    return restore


def _summary_line(s: dict, out: Path) -> str:
    """One line for stdout: the steady-state kinematics, or why there are none (a run too
    short for a steady state gets no speed here; summary.json keeps its window's means)."""
    if s.get("speed_um_per_s") is None or not s.get("steady_state", True):
        return f"{s.get('note', 'no summary')}; {out / 'summary.json'}"
    rates = ", ".join(f"{x:+.1f}" for x in s.get("motor_rate_hz", []))
    return (f"speed {s['speed_um_per_s']:+.3f} µm/s, " + (f"motors {rates} Hz, " if rates else "")
            + f"body {s.get('body_rate_hz', float('nan')):+.1f} Hz; {out / 'summary.json'}")


def _setup_logging(args: argparse.Namespace) -> None:
    """Log lines of runs to stderr: INFO by default, WARNING with -q, DEBUG with -v."""
    import logging
    level = logging.WARNING if getattr(args, "quiet", False) else \
        logging.DEBUG if getattr(args, "verbose", False) else logging.INFO
    logger = logging.getLogger("ibsolver")
    for h in list(logger.handlers):
        if getattr(h, "_ibsolver_cli", False):
            logger.removeHandler(h)
    h = logging.StreamHandler(sys.stderr)
    h.setFormatter(logging.Formatter("%(message)s"))
    h._ibsolver_cli = True
    logger.addHandler(h)
    logger.setLevel(level)
    logger.propagate = False


def _where_to_resume(mod, args: argparse.Namespace, out: Path) -> str:
    """Where the run can continue from (its last good checkpoint) and the command to do it."""
    if not getattr(mod, "SUPPORTS_RESUME", False):
        return "this case type has no checkpoints: run it again with --overwrite"
    from ibsolver.io.checkpoint import load_latest_checkpoint
    try:
        _, meta, used, _why = load_latest_checkpoint(out / "checkpoint.h5")
    except (OSError, ValueError):
        return f"no usable checkpoint in {out}: run it again with --overwrite"
    cmd = (f"ibsolver run {args.case_dir}" + (f" --out {args.out}" if args.out else "")
           + (f" --t-end {args.t_end}" if args.t_end is not None else "")
           + (f" --steps {args.steps}" if args.steps is not None else ""))
    return (f"the last checkpoint ({used.name}) is at step {meta.get('step')}, "
            f"t = {meta.get('t', float('nan')):.6e} s; continue with: {cmd} --resume")


def cmd_sweep(args: argparse.Namespace) -> int:
    from ibsolver.sweep import run_sweep
    try:
        from mpi4py import MPI
        comm = MPI.COMM_WORLD
    except ImportError:
        comm = None
    rank = 0 if comm is None else comm.Get_rank()
    try:
        res = run_sweep(Path(args.sweep_file), comm, allow_outside=args.allow_outside,
                        no_limits=args.no_limits,
                        out=Path(args.out) if args.out else None)
    except CaseError as exc:
        if rank == 0:
            print(f"ibsolver sweep: invalid sweep: {one_line(exc)}", file=sys.stderr)
        return 2
    if rank == 0:
        print(f"sweep: {res['cases']} cases, {res['counts']}; table {res['out']}/summary.csv")
        if res["failed"]:
            print(f"ibsolver sweep: cases failed: {res['failed']} (see their run.log)", file=sys.stderr)
    return 1 if res["failed"] else 0


# ----------------------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="ibsolver", description="Micro-swimmers in Stokes flow.")
    p.add_argument("--version", action="version", version=f"ibsolver {ibsolver.__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    pi = sub.add_parser("info", help="versions of ibsolver and its dependencies")
    pi.add_argument("--json", action="store_true", help="machine-readable output")
    pi.set_defaults(func=cmd_info)
    pr = sub.add_parser("run", help="run a case directory",
                        epilog="PETSc options for the mac solver may follow the case directory, "
                               "e.g. -mac_ksp_type gmres -mac_ksp_monitor (prefix mac_).")
    pr.add_argument("case_dir", help="directory holding case.toml")
    pr.add_argument("--out", help="output directory (default CASE_DIR/output)")
    dur = pr.add_mutually_exclusive_group()
    dur.add_argument("--t-end", type=float, help="simulated time [s] (overrides [run] t_end)")
    dur.add_argument("--steps", help="number of time steps (t_end = steps × dt)")
    pr.add_argument("--overwrite", action="store_true", help="replace an existing run in the output directory")
    pr.add_argument("--resume", action="store_true", help="continue the run in the output directory from its last checkpoint")
    pr.add_argument("--json", action="store_true",
                    help="print only the summary JSON on stdout (default: one summary line)")
    pr.add_argument("--no-limits", action="store_true",
                    help=f"run even above {MAX_STEPS:.0e} time steps or {MAX_MARKERS:.0e} markers")
    pr.set_defaults(func=cmd_run)
    ps = sub.add_parser("sweep", help="run a parameter sweep (mpirun -n K ibsolver sweep FILE)")
    ps.add_argument("sweep_file", help="sweep TOML file: [sweep] base/out, [grid] path = [values]")
    ps.add_argument("--out", help="output directory of the sweep (instead of its [sweep] out)")
    ps.add_argument("--allow-outside", action="store_true",
                    help="let [sweep] out/base point outside the sweep file's directory tree")
    ps.add_argument("--no-limits", action="store_true",
                    help="allow more than 10000 cases and cases above the run limits")
    ps.set_defaults(func=cmd_sweep)
    # long forms only: single-dash words after the case go to PETSc (-vec_type would read as -v)
    for sp in (pr, ps):
        loud = sp.add_mutually_exclusive_group()
        loud.add_argument("--quiet", action="store_true", help="log warnings only (stderr)")
        loud.add_argument("--verbose", action="store_true", help="log debug messages too (stderr)")
    return p


def pass_petsc_options(options: list[str]) -> None:
    """Put command-line PETSc options (``-mac_ksp_type gmres ...``) into PETSc's database.

    Options already set there (from the environment's PETSC_OPTIONS) are overridden: the
    command line wins over defaults and the case file (see ibsolver.fluids.mac)."""
    import petsc4py
    if "petsc4py.PETSc" not in sys.modules:
        petsc4py.init([sys.argv[0] if sys.argv else "ibsolver", *options])
    else:
        from petsc4py import PETSc
        PETSc.Options().insertString(" ".join(options))


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    extra = [a for a in extra if a != "--"]
    if extra:
        typo = _long_option_typo(parser, args.command, extra)
        if typo:
            parser.error(typo)
        if args.command not in ("run", "sweep") or not extra[0].startswith("-") or extra[0].startswith("--"):
            parser.error(f"unrecognized arguments: {' '.join(extra)} (PETSc options such as "
                         "-mac_ksp_type go after the case directory of run/sweep)")
        typo = _own_option_typo(parser, args.command, extra)
        if typo:
            print(f"ibsolver {args.command}: {typo}", file=sys.stderr)
            return 2
        pass_petsc_options(extra)
    _setup_logging(args)
    try:
        code = int(args.func(args))
    except KeyboardInterrupt:     # before or after a run's own handling (cmd_run)
        print(f"ibsolver {args.command}: interrupted", file=sys.stderr)
        code = 130
    if "ibsolver.io.space" in sys.modules and sys.modules["ibsolver.io.space"].hdf5_failed():
        # HDF5 failed a write for want of space and would crash in its exit handlers; the
        # lock, the log and the message are done: end here (ibsolver/io/space.py)
        import logging
        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)
    return code


def _own_long_options(parser: argparse.ArgumentParser, command: str) -> list[str]:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return sorted({o[2:] for a in sub.choices[command]._actions for o in a.option_strings
                   if o.startswith("--")} - {"help"})


def _long_option_typo(parser: argparse.ArgumentParser, command: str, extra: list[str]) -> str | None:
    """The message for the first ``--word`` that is not an option of ``command``, with the
    nearest one (``--overwite``: did you mean --overwrite?); PETSc options take one dash."""
    own = _own_long_options(parser, command)
    for a in extra:
        if not a.startswith("--") or a == "--":
            continue
        name = a[2:].split("=", 1)[0]
        near = difflib.get_close_matches(name.replace("_", "-"), own, n=1, cutoff=0.6)
        hint = f"did you mean --{near[0]}?" if near else \
            f"the options of ibsolver {command} are " + ", ".join(f"--{o}" for o in own)
        return f"unrecognized argument {a}: {hint}"
    return None


def _own_option_typo(parser: argparse.ArgumentParser, command: str, extra: list[str]) -> str | None:
    """A single-dash word that is (nearly) one of ibsolver's own options, e.g. ``-out DIR``
    for ``--out DIR``: it would go to PETSc silently. Returns the message, or None."""
    own = _own_long_options(parser, command)
    for a in extra:
        if a.startswith("-") and not a.startswith("--") and len(a) == 2:
            first = [o for o in own if o[0] == a[1]]   # -q for --quiet (single dashes are PETSc's)
            if len(first) == 1:
                return (f"{a}: not an option of ibsolver {command}; did you mean --{first[0]}? "
                        "(single-dash options go to PETSc; nothing was run)")
        if not a.startswith("-") or a.startswith("--") or len(a) < 3:
            continue
        name = a[1:].split("=", 1)[0].replace("_", "-")
        near = difflib.get_close_matches(name, own, n=1, cutoff=0.8)
        if near:
            return (f"{a}: not an option of ibsolver {command}; did you mean --{near[0]}? "
                    "(single-dash options go to PETSc; nothing was run)")
    return None


if __name__ == "__main__":
    sys.exit(main())
