"""Running a validated case into an output directory (used by ``ibsolver run`` and sweeps).

Library code: raises exceptions, never exits. The CLI maps :class:`CaseError` and
:class:`OutputError` (ibsolver/rundir.py) to exit code 2.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import importlib
import json
import logging
import math
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import ibsolver
from ibsolver import rundir as _rundir
from ibsolver.casefile import CaseError, Field, check_table, read_case
from ibsolver.rundir import OutputError, OutputExists, OutputLock

__all__ = ["CASE_TYPES", "OutputError", "OutputExists", "load_case", "load_case_data", "preflight",
           "prepare_output", "check_resumable", "check_work", "lock_for_resume", "case_sha256",
           "execute", "CaseRun", "OPTION_NAMES", "run_case", "set_duration", "to_json",
           "whole_number"]

# case type -> module implementing load(data) -> cfg and run(cfg, out, log) -> summary
CASE_TYPES = {"rigid-helix": "ibsolver.cases.rigid_helix", "swimmer": "ibsolver.cases.swimmer"}

CASE_FIELDS = {
    "type": Field(None, (str,), lambda v: None if v in CASE_TYPES else
                  f"unknown case type; known: {', '.join(CASE_TYPES)}"),
    "name": Field("", (str,)),
    "description": Field("", (str,)),
}


def _jsonable(obj: Any) -> Any:
    """json.dumps default: dataclasses as dicts, arrays and tuples as lists."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    return str(obj)


def to_json(obj: Any) -> str:
    """JSON text of a resolved configuration or summary (dataclasses and arrays included)."""
    return json.dumps(obj, indent=2, default=_jsonable, allow_nan=False) + "\n"


def load_case_data(data: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """Validate parsed case tables; return (case module, resolved config)."""
    if "case" not in data or not isinstance(data["case"], dict) or "type" not in data["case"]:
        raise CaseError(f"[case] type: missing; known types: {', '.join(CASE_TYPES)}")
    head = check_table("case", data["case"], CASE_FIELDS)
    mod = importlib.import_module(CASE_TYPES[head["type"]])
    cfg = mod.load(data)
    cfg["case"] = head
    return mod, cfg


def preflight(mod: Any, cfg: dict[str, Any]) -> None:
    """Checks a case type makes on the built model before anything is written (CaseError);
    what they find is kept in ``cfg["preflight"]`` for the run's provenance."""
    from ibsolver.fluids.petsc_options import output_withheld
    check = getattr(mod, "preflight", None)
    with output_withheld():       # Krylov monitors and views: printed by the run, not twice
        cfg["preflight"] = check(cfg) if check is not None else {}
        run = cfg.get("run")
        if "params" in cfg and isinstance(run, dict) and run.get("check_stability") is False:
            _build_check(mod, cfg["params"])


def _build_check(mod: Any, params: Any) -> None:
    """Build the swimmer and its fluid solver once (as the stability check does), so that
    settings only the build can judge (grid sizes, kernels, solver options) are refused before
    anything is written even when ``[run] check_stability = false``."""
    from ibsolver.simulation import Simulation
    from ibsolver.params import ParamError
    try:
        sim = Simulation(params)
    except (ValueError, TypeError) as exc:
        why = exc.in_table() if isinstance(exc, ParamError) else str(exc)
        raise CaseError(f"[{params.fluid.settings_table}] of the {params.fluid.solver!r} solver, or the swimmer "
                        f"it is built for: {why}") from None
    close = getattr(sim.solver, "close", None)
    if close is not None:
        close()


#: the run's log lines (also in run.log); ibsolver.cli attaches a stderr handler
LOG = logging.getLogger("ibsolver.run")

#: sane bounds on the work of one run, checked before anything is built (``--no-limits``)
MAX_STEPS = 10_000_000
MAX_MARKERS = 100_000


def check_work(cfg: dict[str, Any]) -> dict[str, int]:
    """Estimate the time steps and markers of a swimmer case from its parameters alone and
    raise CaseError (the estimate in the message) above MAX_STEPS or MAX_MARKERS; returns the
    estimate ({} for case types without these parameters)."""
    params, run = cfg.get("params"), cfg.get("run")
    if params is None or not isinstance(run, dict) or "t_end" not in run:
        return {}
    steps = run["t_end"] / params.integrator.dt
    sw = params.swimmer
    b, f = sw.body, sw.flagellum
    area = 2 * math.pi * b.radius * (b.length - 2 * b.radius) + 4 * math.pi * b.radius ** 2
    points = (f.hook_length + f.filament_length) / f.ds + 1
    markers = area / b.spacing ** 2 + sw.n_flagella * points
    if steps > MAX_STEPS:
        raise CaseError(f"[run] t_end / [integrator] dt = {steps:.3g} time steps, more than "
                        f"{MAX_STEPS:.0e}: it would not finish; shorten the run, raise dt, or "
                        "pass --no-limits to run anyway")
    if markers > MAX_MARKERS:
        raise CaseError(f"[swimmer.body] spacing / [swimmer.flagellum] ds: about "
                        f"{markers:.3g} markers, more than {MAX_MARKERS:.0e}; coarsen them or "
                        "pass --no-limits to run anyway")
    need, what = memory_estimate(params, area / b.spacing ** 2, sw.n_flagella * points)
    have = physical_memory()
    if have and need > MAX_MEMORY_FRACTION * have:
        raise CaseError(f"{what}: about {need / 2**30:.3g} GiB of memory, more than "
                        f"{MAX_MEMORY_FRACTION:.0%} of this machine's {have / 2**30:.3g} GiB; "
                        "make it smaller or pass --no-limits to run anyway")
    return {"steps": int(math.ceil(steps - 1e-9)), "markers": int(markers),
            "memory_bytes": int(need)}


#: refuse a run whose estimated memory exceeds this share of the machine's (``--no-limits``)
MAX_MEMORY_FRACTION = 0.75


def physical_memory() -> int:
    """Bytes of physical memory of this machine (0 if unknown)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 0


def memory_estimate(params: Any, n_body: float, n_flag_points: float) -> tuple[float, str]:
    """(bytes, what dominates) of the largest arrays a run holds, an upper estimate from the
    parameters alone: the imex dense blocks — the flagella's mobility (float64) and W (float32)
    of 6 n_F M unknowns, the body's mobility and up to 4 cached inverses with their companions
    (3 n_B)² each (ibsolver/implicit.py), with ``body_coupling = "full"`` the cross blocks —
    and a grid backend's ~40 doubles per grid point
    (fields, Krylov work vectors); the Stokeslet sum itself is O(N)."""
    parts = {"the markers' state and forces": 400.0 * (n_body + n_flag_points)}
    if params.integrator.method == "imex":
        m6 = 6.0 * n_flag_points
        parts["[integrator] method = 'imex': its dense flagella block"] = 16.0 * m6 ** 2
        parts["[integrator] method = 'imex': its body blocks"] = 9 * 8.0 * (3.0 * n_body) ** 2
        if params.integrator.body_coupling == "full":   # G (float64 + float32 copies), the
            n3 = 3.0 * n_body                           # eigenvectors, L and the product C
            parts["[integrator] body_coupling = 'full': its cross blocks"] = (
                12.0 * m6 * n3 + 20.0 * n3 ** 2 + 12.0 * m6 ** 2)
    n = params.fluid.backend_settings().get("n")
    if n is not None and params.fluid.solver in ("fft", "mac"):
        try:
            cells = float(n) ** 3 if not isinstance(n, (list, tuple)) else math.prod(float(x) for x in n)
        except (TypeError, ValueError):
            cells = 0.0
        parts[f"[{params.fluid.settings_table}] n of the {params.fluid.solver!r} grid"] = 40 * 8.0 * cells
    what = max(parts, key=parts.get)
    return sum(parts.values()), what


def load_case(case_dir: Path) -> tuple[Any, dict[str, Any], str]:
    """Read and validate a case directory; return (case module, resolved config, case text)."""
    data, text = read_case(case_dir)
    mod, cfg = load_case_data(data)
    return mod, cfg, text


def prepare_output(out: Path, overwrite: bool, case_dir: Path | None = None) -> OutputLock:
    """Create ``out`` (marked and locked; see ibsolver/rundir.py); an existing non-empty one is
    an error unless ``overwrite`` and it holds an ibsolver run. Returns the held lock."""
    return _rundir.prepare_output(Path(out), overwrite, case_dir)


def case_sha256(text: str) -> str:
    """The hash of a case text stored in every checkpoint's metadata (``case_sha256``)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def check_resumable(mod: Any, text: str, out: Path) -> None:
    """Raise CaseError unless ``out`` holds a resumable run of this very case text: its
    checkpoint, its stored ``case.toml`` equal to ``text``, and the checkpoint made with that
    case (the ``case_sha256`` of its metadata; checkpoints written before it existed are
    trusted on the stored case alone)."""
    from ibsolver.io.checkpoint import load_latest_checkpoint
    if not getattr(mod, "SUPPORTS_RESUME", False):
        raise CaseError("--resume: this case type runs in one go and has no checkpoints")
    if not (out / "checkpoint.h5").is_file():
        raise CaseError(f"--resume: {out} holds no checkpoint.h5 to resume from")
    stored = out / "case.toml"
    if not stored.is_file():
        raise CaseError(f"--resume: {stored} is missing, so it cannot be checked that the "
                        "checkpoint belongs to this case; start a new run (--overwrite)")
    try:
        same = stored.read_text(encoding="utf-8") == text
    except (OSError, UnicodeDecodeError) as exc:
        raise CaseError(f"--resume: cannot read {stored} ({exc})") from None
    if not same:
        raise CaseError(f"--resume: the case file differs from the one {out} was started with "
                        f"({stored}); resume with that file or start a new run")
    try:
        _, meta, used, _why = load_latest_checkpoint(out / "checkpoint.h5")
    except (OSError, ValueError) as exc:
        raise CaseError(f"--resume: {exc}") from None
    if "case_sha256" in meta and meta["case_sha256"] != case_sha256(text):
        raise CaseError(f"--resume: {used} was made with another case file "
                        f"than {stored}; start a new run (--overwrite)")


def lock_for_resume(out: Path) -> OutputLock:
    """Lock ``out`` for a resume (refused while another run holds it), mark it and delete the
    temporary checkpoint files a killed run left there."""
    from ibsolver.io.checkpoint import remove_stale_temporaries
    lock = OutputLock(Path(out)).acquire()
    try:
        _rundir.mark_run_dir(Path(out))
        remove_stale_temporaries(Path(out) / "checkpoint.h5")   # left by a killed writer
    except OSError as exc:
        lock.release()
        raise OutputError(f"{out}: cannot write here ({exc.strerror or exc})") from None
    return lock


def execute(mod: Any, cfg: dict[str, Any], text: str, out: Path, *, echo: bool = True,
            source: str = "", resume: bool = False) -> dict[str, Any]:
    """Run a validated case into the prepared directory ``out``; return its summary.

    Writes ``case.toml`` (the text as given), ``resolved.json`` (every setting with defaults
    filled in, version, command line), ``run.log`` and whatever the case type writes
    (``summary.json`` at least). With ``resume`` (see :func:`check_resumable`) the stored case
    and settings are kept and the run continues from its checkpoint. Exceptions from the run
    are logged, then re-raised.
    """
    from ibsolver.fluids.petsc_options import unread_options
    from ibsolver.io import provenance

    # unbuffered: a line that cannot be written (full disk) fails at once and is not retried
    # by the close, and the run goes on to stop at the next write of its data (ibsolver/io/space.py)
    with open(out / "run.log", "ab", buffering=0) as logf:
        lost: list[str] = []

        def log(msg: str) -> None:
            line = f"[{time.strftime('%H:%M:%S')}] {msg}"
            if echo:    # through logging: the command line sends it to stderr (-q / -v)
                LOG.log(logging.WARNING if msg.startswith("warning") else logging.INFO, line)
            if lost:
                return
            try:
                logf.write((line + "\n").encode("utf-8"))
            except OSError as exc:
                lost.append(str(exc))
                LOG.warning(f"warning: {out / 'run.log'}: cannot write ({exc.strerror or exc}); "
                            "its lines from here on are on stderr only")

        resolved = json.loads(to_json({"config": cfg, "ibsolver": ibsolver.__version__,
                                       "argv": sys.argv}))
        if not resume:
            (out / "case.toml").write_text(text, encoding="utf-8")
            (out / "resolved.json").write_text(json.dumps(resolved, indent=2) + "\n")
        log(f"case {source or cfg['case'].get('name', '')} (type {cfg['case']['type']}) -> {out}"
            + (" [resume]" if resume else ""))
        t0 = time.perf_counter()
        unread_options()      # forget what an earlier run in this process left unread
        try:
            summary = mod.run(cfg, out, log, resume=resume,
                              provenance=provenance(case_text=text, config=resolved["config"]))
        except Exception as exc:
            log(f"run failed: {type(exc).__name__}: {exc}")
            raise
        _warn_unread_petsc_options(cfg, log)
        log(f"done in {time.perf_counter() - t0:.1f} s; summary in {out / 'summary.json'}")
    return summary


def _warn_unread_petsc_options(cfg: dict[str, Any], log) -> None:
    """One warning line naming the PETSc options of the run (command line, case file,
    PETSC_OPTIONS) that PETSc never read: misspelt, or not used by this solver."""
    from ibsolver.fluids.petsc_options import unread_options
    unread = unread_options()
    if unread:
        solver = getattr(getattr(cfg.get("params"), "fluid", None), "solver", None)
        by = f"the {solver!r} solver" if solver else f"case type {cfg['case']['type']!r}"
        log(f"warning: PETSc options never used (misspelt, or not read by {by}): "
            + ", ".join(f"-{k} {v}".rstrip() for k, v in unread))


def set_duration(cfg: dict[str, Any], t_end: Any, name: str = "t_end") -> None:
    """Override ``[run] t_end`` [s] of a loaded case (``name``: what the caller calls it, for
    the message); CaseError for a case type without a duration or a value that is not positive
    and finite."""
    if "run" not in cfg or "t_end" not in cfg["run"]:
        raise CaseError(f"{name}: case type {cfg['case']['type']!r} has no duration")
    if isinstance(t_end, bool) or not (isinstance(t_end, (int, float)) and 0 < t_end < float("inf")):
        raise CaseError(f"{name} {t_end}: must be positive and finite")
    cfg["run"]["t_end"] = float(t_end)


#: how a caller names the options in its messages: run_case's keywords (the command line
#: passes its flags, ibsolver.cli.FLAG_NAMES)
OPTION_NAMES = {"t_end": "t_end", "steps": "steps", "resume": "resume", "overwrite": "overwrite"}


def whole_number(v: Any) -> int | None:
    """An integer given as 1000, 1e3, 1000.0 or their text; None if it is not one."""
    if isinstance(v, bool):
        return None
    if isinstance(v, int):
        return v
    try:
        return int(v)
    except (TypeError, ValueError):
        pass
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return int(f) if math.isfinite(f) and f.is_integer() else None


class CaseRun:
    """One case directory run into one output directory, with the checks of ``ibsolver run``
    in its order: :meth:`prepare` (validate the case: CaseError; set the duration; estimate
    the work; preflight; then claim the output directory: CaseError or OutputError), then
    :meth:`execute`. :func:`run_case` and the command line are both this.

    ``stage`` is how far it got ("case", "output", "run", "done"), so a caller can tell an
    invalid case from a refused output directory; ``mod``, ``cfg``, ``text`` are the case once
    read, ``out`` the directory the run writes (a rank's scratch copy on MPI ranks > 0).
    :meth:`from_data` runs a case given as parsed tables and text instead (a sweep's case)."""

    def __init__(self, case_dir: str | os.PathLike, out: str | os.PathLike | None = None) -> None:
        self.case_dir: Path | None = Path(case_dir)
        self.out = Path(out) if out is not None else self.case_dir / "output"
        self.source = str(self.case_dir)
        self.stage = "case"
        self.mod: Any = None
        self.cfg: dict[str, Any] = {}
        self.text = ""
        self.resume = False
        self._data: dict[str, Any] | None = None
        self._lock: OutputLock | None = None

    @classmethod
    def from_data(cls, data: dict[str, Any], text: str, out: str | os.PathLike,
                  source: str) -> "CaseRun":
        """A case given as its parsed tables ``data`` (not changed) and its text, run into
        ``out``; ``source`` names it in the log ("sweep case 3")."""
        job = cls(out, out)
        job.case_dir, job.source, job._data, job.text = None, source, data, text
        return job

    def _load(self) -> None:
        if self._data is None:
            self.mod, self.cfg, self.text = load_case(self.case_dir)
        else:
            self.mod, self.cfg = load_case_data(copy.deepcopy(self._data))

    def prepare(self, *, t_end: float | None = None, steps: int | str | None = None,
                overwrite: bool = False, resume: bool | str = False, limits: bool = True,
                comm: Any = None, scratch: Path | None = None,
                names: dict[str, str] = OPTION_NAMES) -> "CaseRun":
        """Validate the case and claim its output directory (locked until :meth:`execute`
        ends). ``t_end`` [s] or ``steps`` (t_end = steps × dt) override ``[run] t_end``;
        ``limits``: refuse runs above MAX_STEPS, MAX_MARKERS or the memory bound;
        ``resume = "auto"`` (a sweep): continue the run in ``out`` when it is resumable, else
        start it again (replacing only an ibsolver run). With ``comm`` (one case on several
        ranks) the rank with ``scratch = None`` claims the output and tells the others (ranks
        with a ``scratch`` directory) whether to go on."""
        self.stage = "case"
        self._load()
        if steps is not None:
            n = whole_number(steps)      # "1e20" too: the work limit then says why not
            if n is None or n < 1:
                raise CaseError(f"{names['steps']} {steps}: must be a whole number of at least 1")
            ip = getattr(self.cfg.get("params"), "integrator", None)   # None: no duration either
            set_duration(self.cfg, n * ip.dt if ip is not None else None,
                         f"{names['t_end']}/{names['steps']}")
        elif t_end is not None:
            set_duration(self.cfg, t_end, names["t_end"])
        if limits:
            check_work(self.cfg)         # before the preflight builds anything
        preflight(self.mod, self.cfg)
        if resume == "auto":
            resume = self._resumable()
            overwrite = not resume
        self.stage, self.resume = "output", resume
        refused: Exception | None = None
        if scratch is None:
            try:
                self._lock = self._claim(overwrite, resume, names)
            except (CaseError, OutputError) as exc:
                refused = exc
        if comm is not None and not comm.bcast(refused is None, root=0):
            raise refused or OutputError(f"{self.out}: refused on rank 0")
        if refused is not None:
            raise refused
        if scratch is not None:
            if resume:                   # the run to continue is rank 0's (checked there)
                shutil.copytree(self.out, scratch, dirs_exist_ok=True)
            self.out = Path(scratch)
        if comm is not None:
            self.cfg["mpi"] = {"ranks": comm.Get_size(), "shared": "fluid solver"}  # provenance
        return self

    def _resumable(self) -> bool:
        try:
            check_resumable(self.mod, self.text, self.out)
        except CaseError:
            return False
        return True

    def _claim(self, overwrite: bool, resume: bool, names: dict[str, str]) -> OutputLock:
        if not resume:
            return prepare_output(self.out, overwrite, case_dir=self.case_dir)
        if overwrite:
            raise CaseError(f"{names['resume']} and {names['overwrite']} exclude each other")
        check_resumable(self.mod, self.text, self.out)
        return lock_for_resume(self.out)

    def execute(self, *, echo: bool = True) -> dict[str, Any]:
        """Run the prepared case (:func:`execute`) and release the output directory; returns
        the summary."""
        if self.stage != "output":
            raise RuntimeError(f"CaseRun.execute: the case is at stage {self.stage!r}, "
                               "not prepared")
        self.stage = "run"
        try:
            summary = execute(self.mod, self.cfg, self.text, self.out, echo=echo,
                              source=self.source, resume=self.resume)
        finally:
            self.release()
        self.stage = "done"
        return summary

    def release(self) -> None:
        """Release the output directory's lock (idempotent)."""
        if self._lock is not None:
            self._lock.release()
            self._lock = None


def run_case(case_dir: str | os.PathLike, out: str | os.PathLike | None = None, *,
             t_end: float | None = None, steps: int | None = None, overwrite: bool = False,
             resume: bool = False, limits: bool = True) -> dict[str, Any]:
    """Run a case directory from Python as ``ibsolver run`` does (:class:`CaseRun`, the same
    code), and return its summary.

    The same checks in the same order: the case is validated (CaseError), its work and memory
    estimated (``limits``), the stability preflight made, the output directory prepared and
    locked (``out``, default CASE_DIR/output; ``overwrite`` replaces a finished run there,
    ``resume`` continues one from its checkpoint), then the run. ``t_end`` [s] or ``steps``
    (t_end = steps × dt) override ``[run] t_end``. Log lines go to the ``ibsolver.run`` logger
    and to run.log."""
    job = CaseRun(case_dir, out)
    try:
        job.prepare(t_end=t_end, steps=steps, overwrite=overwrite, resume=resume, limits=limits)
        return job.execute()
    finally:
        job.release()
