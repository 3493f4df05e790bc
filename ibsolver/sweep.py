"""Parameter sweeps over MPI ranks: ``mpirun -n K ibsolver sweep SWEEP.toml``.

A sweep file names a base case and a parameter grid::

    [sweep]
    base = "../push"                 # base case directory, relative to the sweep file
    out = "push_sweep"               # run directories go here (below the sweep file)
    symmetric = ["swimmer.motors[0]", "swimmer.motors[1]"]   # optional: keep value(a) <= value(b)

    [grid]                           # dotted paths into the case tables; Cartesian product
    "swimmer.motors[0]" = [-0.004, -0.002]
    "swimmer.motors[1]" = [-0.004, -0.002]

``out`` must lie below the sweep file's directory and ``base`` in that directory's tree or its
parent's (paths resolved, symlinks followed; ``ibsolver sweep --allow-outside`` lifts this), and
an existing ``out`` must be a sweep's (hold ``sweep.json``). Every case is validated before
anything runs (a bad one stops the sweep with exit code 2 and no output). Ranks take cases dynamically from a shared counter (an MPI one-sided
fetch-and-add), so long and short cases balance. Each case runs in ``out/case_NNNN`` exactly as
``ibsolver run`` would; a case whose ``summary.json`` exists is skipped on a rerun, an
unfinished one resumes from its checkpoint (case types with checkpoints) or runs again. At the end rank 0 writes ``out/summary.csv`` (one row per case:
its parameters, status and the scalar results of its summary). One line per case goes to the
``ibsolver.sweep`` logger (INFO; a failed case WARNING): the command line sends it to stderr
(``--quiet``: failures only) and prints the sweep's result line on stdout.
"""
from __future__ import annotations

import copy
import csv
import io
import itertools
import json
import logging
import math
import os
import re
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ibsolver.casefile import CaseError, Field, check_table, read_case, read_toml
from ibsolver.runner import CaseRun, OutputError, check_work, load_case_data, to_json

__all__ = ["SweepCase", "plan_sweep", "run_sweep", "set_path"]

log = logging.getLogger("ibsolver.sweep")   # progress lines (the CLI sends them to stderr)

SWEEP_FIELDS = {
    "base": Field(None, (str,), lambda v: None if v else "must name the base case directory"),
    "out": Field("", (str,)),
    "name": Field("", (str,)),
    "symmetric": Field([], (list,), lambda v: None if len(v) in (0, 2) and all(isinstance(x, str) for x in v)
                       else "must be a list of two grid paths"),
}
_PATH = re.compile(r"^[A-Za-z_][\w-]*(\[\d+\])?(\.[A-Za-z_][\w-]*(\[\d+\])?)*$")


@dataclass(frozen=True)
class SweepCase:
    """One point of the grid: its index, parameter values (path -> value) and run directory."""

    index: int
    values: dict[str, Any]
    data: dict[str, Any]
    text: str
    out: Path


def set_path(data: dict[str, Any], path: str, value: Any) -> None:
    """Set ``data[a][b][i]…`` for the dotted path ``a.b[i]``; CaseError naming what is missing."""
    if not _PATH.match(path):
        raise CaseError(f"[grid] {path!r}: not a dotted path like 'swimmer.motors[0]'")
    parts = path.split(".")
    node: Any = data
    for depth, part in enumerate(parts):
        key, idx = (part.split("[")[0], int(part.split("[")[1][:-1])) if "[" in part else (part, None)
        last = depth == len(parts) - 1
        where = ".".join(parts[:depth + 1])
        if not isinstance(node, dict):
            raise CaseError(f"[grid] {path}: {'.'.join(parts[:depth])} is not a table")
        if idx is None:
            if last:
                node[key] = value
                return
            node = node.setdefault(key, {})
            continue
        seq = node.get(key)
        if not isinstance(seq, list):
            raise CaseError(f"[grid] {path}: the base case's {where.split('[')[0]} is not a list "
                            "(write it as a list, one entry per item, to vary one entry)")
        if idx >= len(seq):
            raise CaseError(f"[grid] {path}: index {idx} out of range (the list has {len(seq)} entries)")
        if last:
            seq[idx] = value
            return
        node = seq[idx]


def _toml_text(data: dict[str, Any], header: str) -> str:
    """A TOML rendering of the case tables for the run directory (provenance, re-runnable)."""
    def val(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v, ensure_ascii=False)
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        if isinstance(v, dict):
            return "{" + ", ".join(f"{json.dumps(k)} = {val(x)}" for k, x in v.items()) + "}"
        raise CaseError(f"cannot write value {v!r} to TOML")

    lines = [header]

    def table(prefix: str, t: dict[str, Any]) -> None:
        scalars = {k: v for k, v in t.items() if not isinstance(v, dict)}
        subs = {k: v for k, v in t.items() if isinstance(v, dict)}
        if prefix and (scalars or not subs):
            lines.append(f"\n[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{json.dumps(k)} = {val(v)}")
        for k, v in subs.items():
            table(f"{prefix}.{json.dumps(k)}" if prefix else json.dumps(k), v)

    table("", data)
    text = "\n".join(lines) + "\n"
    tomllib.loads(text)  # must round-trip
    return text


def _confine(root: Path, base: Path, out: Path, allow_outside: bool,
             out_given: bool = False) -> None:
    """Where a sweep file may point (paths resolved, symlinks followed): ``out`` strictly below
    the sweep file's directory, ``base`` in that directory's tree or its parent's (a sibling
    case directory such as cases/coarse beside cases/sweeps; it is only read); anything else
    only with ``allow_outside`` (``ibsolver sweep --allow-outside``). Never: ``out`` holding the
    base case, or an existing non-empty ``out`` that is not a sweep's (no sweep.json).
    ``out_given``: ``out`` came from the command line (the user's choice, not the file's), so it
    may lie anywhere; the "never" rules still hold."""
    if not allow_outside:
        if not out_given and (out == root or not out.is_relative_to(root)):
            raise CaseError(f"[sweep] out: {out} is not below the sweep file's directory {root}; "
                            "pass --allow-outside to write there")
        if not base.is_relative_to(root.parent):
            raise CaseError(f"[sweep] base: {base} is outside the sweep file's directory tree "
                            f"({root.parent}); pass --allow-outside to read it")
    if out == base or out in base.parents:
        raise CaseError(f"[sweep] out: {out} is or contains the base case {base}")
    if out.is_dir() and any(out.iterdir()) and not (out / "sweep.json").is_file():
        raise CaseError(f"[sweep] out: {out} is not empty and holds no sweep (no sweep.json); "
                        "choose another out (nothing was changed)")
    if out.exists() and not out.is_dir():
        raise CaseError(f"[sweep] out: {out} exists and is not a directory")


def _write_text(path: Path, text: str) -> None:
    """Write ``path`` by replacing it (a symlink there is replaced, never followed)."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.unlink(missing_ok=True)
    with open(tmp, "x", newline="", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, path)


#: the most cases a sweep may have without ``no_limits``
MAX_CASES = 10_000


def plan_sweep(sweep_file: Path, allow_outside: bool = False, no_limits: bool = False,
               out: Path | None = None) -> tuple[dict[str, Any], list[SweepCase]]:
    """Read a sweep file and build (and validate) every case; nothing is written. ``out`` and
    ``base`` must lie in the sweep file's tree unless ``allow_outside`` (see :func:`_confine`);
    ``out`` (``ibsolver sweep --out``) replaces the file's ``[sweep] out``."""
    sweep_file = Path(sweep_file)
    if not sweep_file.is_file():
        raise CaseError(f"{sweep_file}: no such sweep file")
    doc, _ = read_toml(sweep_file)
    extra = sorted(set(doc) - {"sweep", "grid"})
    if extra:
        raise CaseError(f"{sweep_file}: unknown table(s) {', '.join(extra)}; valid: sweep, grid")
    head = check_table("sweep", doc.get("sweep"), SWEEP_FIELDS)
    grid = doc.get("grid")
    if not isinstance(grid, dict) or not grid:
        raise CaseError("[grid]: missing or empty; give at least one 'path' = [values]")
    for path, values in grid.items():
        if not isinstance(values, list) or not values:
            raise CaseError(f"[grid] {path}: expected a non-empty list of values")
    for p in head["symmetric"]:
        if p not in grid:
            raise CaseError(f"[sweep] symmetric: {p!r} is not a [grid] path")
    root = sweep_file.parent.resolve()
    base_dir = (root / head["base"]).resolve()
    given = out is not None
    out = Path(out).resolve() if given else (root / (head["out"] or f"{sweep_file.stem}_runs")).resolve()
    _confine(root, base_dir, out, allow_outside, out_given=given)
    base, _ = read_case(base_dir)
    paths = list(grid)
    n_grid = math.prod(len(grid[p]) for p in paths)
    if n_grid > MAX_CASES and not no_limits:
        raise CaseError(f"[grid]: {n_grid} combinations, more than {MAX_CASES}; split the sweep or "
                        "pass --no-limits")
    cases = []
    for combo in itertools.product(*(grid[p] for p in paths)):
        values = dict(zip(paths, combo))
        if head["symmetric"]:
            a, b = head["symmetric"]
            if values[a] > values[b]:
                continue
        data = copy.deepcopy(base)
        for p, v in values.items():
            set_path(data, p, v)
        i = len(cases)
        try:
            _, cfg = load_case_data(copy.deepcopy(data))
            if not no_limits:
                check_work(cfg)
        except CaseError as exc:
            raise CaseError(f"sweep case {i} ({values}): {exc}") from None
        header = (f"# case {i} of sweep {sweep_file.name}: base {base_dir}\n"
                  f"# {', '.join(f'{k} = {v!r}' for k, v in values.items())}")
        cases.append(SweepCase(i, values, data, _toml_text(data, header), out / f"case_{i:04d}"))
    return {**head, "file": str(sweep_file), "base": str(base_dir), "out": out}, cases


class _Counter:
    """A shared task counter: MPI one-sided fetch-and-add on rank 0 (or a plain int)."""

    def __init__(self, comm: Any) -> None:
        self.comm = comm
        self.n = 0
        if comm is not None and comm.Get_size() > 1:
            from mpi4py import MPI
            self.MPI = MPI
            self.win = MPI.Win.Allocate(8 if comm.Get_rank() == 0 else 0, 8, comm=comm)
            if comm.Get_rank() == 0:
                self.win.Lock(0)
                np.frombuffer(self.win, dtype=np.int64)[0] = 0
                self.win.Unlock(0)
            comm.Barrier()
        else:
            self.win = None

    def next(self) -> int:
        if self.win is None:
            self.n += 1
            return self.n - 1
        one = np.ones(1, dtype=np.int64)
        got = np.zeros(1, dtype=np.int64)
        self.win.Lock(0)
        self.win.Fetch_and_op(one, got, 0, 0, self.MPI.SUM)
        self.win.Unlock(0)
        return int(got[0])

    def free(self) -> None:
        if self.win is not None:
            self.win.Free()


def _flatten(prefix: str, v: Any, row: dict[str, Any]) -> None:
    if isinstance(v, dict):
        for k, x in v.items():
            _flatten(f"{prefix}.{k}" if prefix else k, x, row)
    elif isinstance(v, list):
        if all(isinstance(x, (int, float, str, bool)) or x is None for x in v):
            for i, x in enumerate(v):
                row[f"{prefix}[{i}]"] = x
    elif isinstance(v, (int, float, str, bool)) or v is None:
        row[prefix] = v


def _limit_threads(comm: Any) -> None:
    """Share the node's cores among the ranks on it (numba's thread pool)."""
    if comm is None or comm.Get_size() == 1:
        return
    from mpi4py import MPI
    local = comm.Split_type(MPI.COMM_TYPE_SHARED).Get_size()
    try:
        import numba
        numba.set_num_threads(max(1, min(numba.config.NUMBA_NUM_THREADS, (os.cpu_count() or 1) // local)))
    except (ImportError, ValueError):
        pass


def run_sweep(sweep_file: Path, comm: Any = None, *, echo: bool = True,
              allow_outside: bool = False, no_limits: bool = False,
              out: Path | None = None) -> dict[str, Any]:
    """Run (or continue) a sweep on ``comm``'s ranks; return {status: counts, ...} on every rank.

    Raises CaseError (on every rank, before anything is written) for a bad sweep file or case,
    or one whose ``out``/``base`` leave its tree without ``allow_outside``.
    """
    rank = 0 if comm is None else comm.Get_rank()
    size = 1 if comm is None else comm.Get_size()
    info, cases = plan_sweep(sweep_file, allow_outside, no_limits, out)
    out = info["out"]
    _limit_threads(comm)
    if rank == 0:
        out.mkdir(parents=True, exist_ok=True)
        _write_text(out / "sweep.json", to_json({
            "sweep": {k: v for k, v in info.items() if k != "out"}, "out": str(out),
            "cases": [{"index": c.index, "dir": c.out.name, "values": c.values} for c in cases]}))
    if comm is not None:
        comm.Barrier()
    counter = _Counter(comm)
    mine: list[tuple[int, str, float]] = []
    while True:
        i = counter.next()
        if i >= len(cases):
            break
        case = cases[i]
        t0 = time.perf_counter()
        if (case.out / "summary.json").is_file():
            status = "skipped (finished before)"
        else:
            job = CaseRun.from_data(case.data, case.text, case.out, f"sweep case {i}")
            try:
                if case.out.resolve() != out / case.out.name:
                    raise OutputError(f"{case.out} leads out of {out} (a link); not used")
                # an unfinished run continues from its checkpoint when it can, else it starts
                # again (only ever replacing an ibsolver run); limits were checked when planned
                job.prepare(resume="auto", limits=False)
                job.execute(echo=False)
                status = "resumed" if job.resume else "done"
            except Exception as exc:  # one failed case must not stop the others
                status = f"failed: {type(exc).__name__}: {exc}"
            finally:
                job.release()
        mine.append((i, status, time.perf_counter() - t0))
        if echo:    # progress is a log line (stderr from the CLI); a failure a warning
            log.log(logging.WARNING if status.startswith("failed") else logging.INFO,
                    "[rank %d/%d] case %4d %s (%.1f s) %s", rank, size, i, status, mine[-1][2],
                    ", ".join(f"{k}={v}" for k, v in case.values.items()))
    counter.free()
    results = mine if comm is None else [r for part in comm.allgather(mine) for r in part]
    status = {i: s for i, s, _ in results}
    if rank == 0:
        rows = []
        for c in cases:
            row: dict[str, Any] = {"case": c.index, "dir": c.out.name, **c.values,
                                   "status": status.get(c.index, "not run")}
            sfile = c.out / "summary.json"
            if sfile.is_file():
                _flatten("", json.loads(sfile.read_text()), row)
            rows.append(row)
        cols: list[str] = []
        for r in rows:
            cols += [k for k in r if k not in cols]
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
        _write_text(out / "summary.csv", buf.getvalue())
    counts: dict[str, int] = {}
    for s in status.values():
        key = s.split(":")[0].split(" (")[0]
        counts[key] = counts.get(key, 0) + 1
    return {"cases": len(cases), "counts": counts, "out": str(out),
            "failed": sorted(i for i, s in status.items() if s.startswith("failed"))}
