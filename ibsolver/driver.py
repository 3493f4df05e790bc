"""The run loop: a :class:`~ibsolver.simulation.Simulation` stepped to t_end, with observers.

Observers run at their own cadences and are the only code that writes files:

* trajectory: one HDF5 frame (:class:`ibsolver.io.TrajectoryWriter`) every ``trajectory_every``
  seconds of simulated time, at the step whose start is closest to each target time, plus the
  final state; XDMF sidecars for ParaView and meshio rewritten at every checkpoint and at the end;
* tracers: passive points advected with the fluid velocity of each step's first evaluation
  (forward Euler, for flow pictures);
* flow field: (U, W) of the current forces on a box or plane of points (following the body or
  fixed in the lab), every ``field.every`` seconds;
* checkpoint: the whole state every ``checkpoint_every`` steps, replaced atomically, the one
  before kept as ``checkpoint.prev.h5``; the metadata holds the case text's SHA-256;
* health: a non-finite state, a flagellar segment stretched or compressed past ``max_stretch``,
  a marker crossing a wall, or a swimmer grown larger than its periodic box (the solver's
  ``domain`` says which) stops the run with :class:`RunAborted` saying what, where and when;
  the last good checkpoint is kept. The initial state is checked before any run file.

Resuming (``resume=True``) reloads the checkpoint (the previous one when the newest fails its
checksums; refused when it was made with another case text), cuts the trajectory back to the
frames it had then, and continues: the same steps in the same order on one process, so the trajectory is
bit-identical to an uninterrupted run (tests/test_driver.py).
"""
from __future__ import annotations

import hashlib
import math
import sys
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ibsolver import geometry, io
from ibsolver.io.checkpoint import load_latest_checkpoint
from ibsolver.io.fields import grid_points
from ibsolver.params import FieldSpec, OutputParams, SimulationParams, TracerSpec  # noqa: F401 (re-exported)
from ibsolver.kinematics import SUMMARY_TURNS, base_angles
from ibsolver.simulation import (BodyGuess, History, Observer, Simulation, StepEvent, advance, summary,
                                 wall_residual)
from ibsolver.structures import rod
from ibsolver.structures.swimmer import net_force_torque, total_energy

# per-frame series beyond the standard trajectory keys (shapes use the layout's symbols)
# (units, descriptions and shapes: ibsolver/io/schema.py KNOWN_SERIES)
EXTRA_SERIES = {k: io.schema.KNOWN_SERIES[k].units for k in
                ("energy", "torsion", "curvature", "twist", "flagellar_force", "flagellar_torque")}

__all__ = ["OutputParams", "FieldSpec", "TracerSpec", "RunAborted", "drive", "summary_from_run"]


class RunAborted(RuntimeError):
    """The run stopped because its state went bad; the message says what, where and when."""


_BLOWUP_HINT = ("the step is likely above the integrator's stability limit: lower [integrator] dt, "
                "or set [run] check_stability = true to have the limit estimated before the run "
                "(docs/stability.md)")


def _health(sim: Simulation, max_stretch: float, step: int) -> None:
    """Raise RunAborted naming the first sign of a blow-up in the current state."""
    X, lay = sim.X, sim.model.layout
    if not np.all(np.isfinite(X)):
        i = int(np.argwhere(~np.isfinite(X))[0, 0])
        raise RunAborted(f"non-finite position at marker {i} at step {step}, t = {sim.t:.6e} s; "
                         f"{_BLOWUP_HINT}")
    ds = sim.model.rod.ds
    for n in range(lay.n_flagella):
        P = X[lay.flagellum(n)]
        strain = np.linalg.norm(np.diff(P, axis=0), axis=1) / ds - 1.0
        j = int(np.argmax(np.abs(strain)))
        if abs(strain[j]) > max_stretch:
            raise RunAborted(f"runaway stretch: flagellum {n} segment {j} (s = {j * ds:.3f} µm) "
                             f"strained {strain[j]:+.1%} at step {step}, t = {sim.t:.6e} s "
                             f"(limit ±{max_stretch:.0%}; dt too large or moduli too soft?)")
    why = sim.solver.domain.misfit(X)   # a wall crossed, or wider than the periodic box
    if why is not None:
        raise RunAborted(f"{why} at step {step}, t = {sim.t:.6e} s")


def _layout_dict(sim: Simulation, n_tracers: int) -> dict[str, int]:
    lay = sim.model.layout
    return {"n_body": lay.n_body, "n_flagella": lay.n_flagella, "n_points": lay.n_points,
            "n_tracers": n_tracers}


class _Trajectory(Observer):
    """One HDF5 frame (and .vtu set) every ``every`` seconds and at the end; keeps the speed and
    motor rates between the last two frames for the progress line."""

    def __init__(self, sim: Simulation, writer: Any, output: OutputParams, out: Path,
                 tracers: "_Tracers | None", old_keys: set | None,
                 old_diag: set | None = None) -> None:
        super().__init__(every=output.trajectory_every)
        self.sim, self.writer, self.out, self.vtk = sim, writer, out, output.vtk
        self.tracers, self.old_keys, self.old_diag = tracers, old_keys, old_diag
        self.faces = io.surface_triangles(sim.model.Z) if output.vtk else None
        self.speed, self.rates = 0.0, np.zeros(sim.model.layout.n_flagella)
        self._last: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None

    def observe(self, ev: StepEvent) -> None:
        sim, writer, rep, D = self.sim, self.writer, ev.rep, ev.D
        angle = base_angles(rep.R[None], D[None, :, 0], sim.model.E_ref)[0]
        extra = {"motor_torque": np.asarray(rep.tau, dtype=float), "motor_angle": angle,
                 **_rod_observables(sim, ev.X, D)}
        if self.tracers is not None:
            extra["tracers"] = self.tracers.P
        nb, (nf, m) = writer.layout["n_body"], (writer.layout["n_flagella"], writer.layout["n_points"])
        extra["flagellar_force"] = np.asarray(ev.G)[nb:].reshape(nf, m, 3)
        extra["flagellar_torque"] = np.asarray(ev.T)[nb:].reshape(nf, m, 3)
        f, q = net_force_torque(ev.X, ev.G, ev.T)
        frame = io.frame_from_state(ev.X, D, rep.C, rep.R, writer.layout, **extra)
        if self.old_keys is not None:
            frame = {k: v for k, v in frame.items() if k in self.old_keys}
        diag = {"net_force": float(np.abs(f).max()), "net_torque": float(np.abs(q).max()),
                "rigid_iterations": float(rep.rigid_iterations)}
        if rep.f_wall is not None:          # a wall's contact: an external force (not net zero)
            diag["wall_force"] = float(np.abs(rep.f_wall).max())
            diag["force_residual"] = wall_residual(f, q, rep)
        if self.old_diag:                   # a file from before some diagnostics: keep its own
            diag = {k: v for k, v in diag.items() if k in self.old_diag}
        writer.append(ev.t, ev.step, frame, diagnostics=diag)
        if self.vtk:
            io.write_vtk_frame(self.out / "vtk", frame, step=ev.step, faces=self.faces, t=ev.t)
        if self._last is not None and ev.t > self._last[0]:
            t0, C0, R0, D0 = self._last
            self.speed = float((rep.C - C0) @ rep.R[:, 2] / (ev.t - t0))
            ang = base_angles(np.stack([R0, rep.R]), np.stack([D0, D[:, 0]]), sim.model.E_ref)
            self.rates = -(ang[1] - ang[0]) / (2 * np.pi * (ev.t - t0))  # sign as in summary()
        self._last = (ev.t, rep.C.copy(), rep.R.copy(), D[:, 0].copy())

    def finish(self, ev: StepEvent) -> None:
        self.observe(ev)
        io.write_xdmf(self.writer.path)


class _Field(Observer):
    """(U, W) of the step's forces on the field's points every ``field.every`` seconds; the
    grid placed by :meth:`FieldSpec.placement` (fixed in the lab or following the body at
    the step's pose), values in the lab frame."""

    flow_at_points = True

    def __init__(self, spec: FieldSpec, writer: Any, C0: np.ndarray) -> None:
        super().__init__(every=spec.every)
        self.spec, self.writer, self.C0 = spec, writer, C0

    def observe(self, ev: StepEvent) -> None:
        spec = self.spec
        origin, basis = spec.placement(self.C0, ev.rep.C, ev.rep.R)
        h = spec.spacing()
        pts = grid_points(origin, h, spec.shape, basis)
        U, W = ev.sim.solver.velocities_at(pts.reshape(-1, 3), ev.X, ev.G, ev.T)
        for name, V in (("velocity", U), ("angular_velocity", W)):
            self.writer.append_field(ev.t, name, origin, h, spec.shape,
                                     np.asarray(V).reshape(*spec.shape, 3), step=ev.step,
                                     basis=basis if spec.follow_body else None)

    def finish(self, ev: StepEvent) -> None:
        """Fields are sampled during the steps only."""


class _Tracers(Observer):
    """Passive points P advected every step by the fluid velocity of its first evaluation."""

    flow_at_points = True

    def __init__(self, P: np.ndarray) -> None:
        super().__init__()
        self.P = P

    def observe(self, ev: StepEvent) -> None:
        Ut, _ = ev.sim.solver.velocities_at(self.P, ev.X, ev.G, ev.T)
        self.P = self.P + ev.dt * Ut

    def finish(self, ev: StepEvent) -> None:
        """Nothing to add at the end: the final frame records P."""


class _Health(Observer):
    def __init__(self, max_stretch: float) -> None:
        super().__init__()
        self.max_stretch = max_stretch

    def observe(self, ev: StepEvent) -> None:
        _health(ev.sim, self.max_stretch, ev.sim.n_steps)


class _Checkpoint(Observer):
    """The whole state every ``checkpoint_every`` steps and after the last step (before the
    final evaluation, so a resume with a longer t_end continues as an uninterrupted run)."""

    def __init__(self, sim: Simulation, path: Path, writer: Any, every: int,
                 cadences: dict[str, Observer | None], tracers: "_Tracers | None",
                 case_hash: str | None) -> None:
        super().__init__(every_steps=every)
        self.sim, self.path, self.writer = sim, path, writer
        self.cadences, self.tracers, self.case_hash = cadences, tracers, case_hash

    def observe(self, ev: StepEvent | None = None) -> None:
        sim = self.sim
        state = {"X": sim.X, "D": sim.D, "C": sim.guess.C, "R": sim.guess.R, "t": sim.t,
                 "n_steps": sim.n_steps, "n_evals": sim.n_evals,
                 **{k: (ob.next if ob is not None else 0.0) for k, ob in self.cadences.items()}}
        if self.tracers is not None:
            state["tracers"] = self.tracers.P
        io.save_checkpoint(self.path, state,
                           {"writer": self.writer.counts(), "step": sim.n_steps, "t": sim.t,
                            **({"case_sha256": self.case_hash} if self.case_hash else {})},
                           keep_previous=True)
        io.write_xdmf(self.writer.path)

    def end_of_steps(self, sim: Simulation) -> None:
        self.observe()

    def finish(self, ev: StepEvent) -> None:
        """Saved at end_of_steps."""


class _Progress(Observer):
    """A live bar on stderr, or a log line every 5 % of the run."""

    def __init__(self, n_total: int, step0: int, traj: _Trajectory, log: Callable[[str], None],
                 bar: bool) -> None:
        super().__init__()
        self.n_total, self.step0, self.traj, self.log = n_total, step0, traj, log
        self.every_line = max(1, n_total // 20)
        self.w0 = time.perf_counter()
        self.bar = None
        if bar:
            from tqdm import tqdm
            self.bar = tqdm(total=n_total, initial=step0, unit="step", file=sys.stderr,
                            dynamic_ncols=True, smoothing=0.05)

    def observe(self, ev: StepEvent) -> None:
        n, speed, rates = ev.sim.n_steps, self.traj.speed, self.traj.rates
        if self.bar is not None:
            self.bar.update(1)
            if n % 50 == 0:
                self.bar.set_postfix_str(f"t={ev.sim.t:.3e}s v={speed:+.2f}um/s motors="
                                         + ",".join(f"{r:+.0f}" for r in rates) + "Hz")
        elif n % self.every_line == 0:
            el = time.perf_counter() - self.w0
            eta = el * (self.n_total - n) / max(1, n - self.step0)
            self.log(f"  {n / self.n_total:6.1%}  step {n}/{self.n_total}  t = {ev.sim.t:.4e} s  "
                     f"speed {speed:+.2f} µm/s  motors {', '.join(f'{r:+.0f}' for r in rates)} Hz  "
                     f"wall {el:.0f} s  ETA {eta:.0f} s")

    def finish(self, ev: StepEvent) -> None:
        self.close()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def drive(params: SimulationParams, out: Path, t_end: float, output: OutputParams, *,
          resume: bool = False, log: Callable[[str], None] = print, progress: bool | None = None,
          provenance: dict[str, Any] | None = None, solver: Any = None,
          summary_turns: float = SUMMARY_TURNS) -> dict[str, Any]:
    """Run (or resume) a swimmer to ``t_end`` [s] writing into ``out``; return the summary
    (kinematics averaged over the last ``summary_turns`` motor turns).

    Files: ``run.h5`` (+ XDMF), ``checkpoint.h5``; ``summary.json`` is written by the caller.
    ``progress``: a live progress bar on stderr (default: when stderr is a terminal), else a
    log line every 5 % of the run. The loop is :func:`ibsolver.simulation.advance`, the
    observers (in this order) trajectory, field, tracers, health, checkpoint, progress.
    """
    out = Path(out)
    sim = Simulation(params, solver)
    if not resume:   # a swimmer placed outside the fluid stops before any file of the run
        _health(sim, output.max_stretch, 0)
    dt = params.integrator.dt
    n_total = int(math.ceil(t_end / dt - 1e-9))
    h5, ckpt = out / "run.h5", out / "checkpoint.h5"
    C0, R0 = sim.guess.C.copy(), sim.guess.R   # initial pose: C0 the origin of tracer and field boxes
    P = _tracer_seeds(params, output, C0, R0, log)
    clock = {"next_traj": 0.0, "next_field": 0.0}
    text = (provenance or {}).get("case_text")
    case_hash = hashlib.sha256(text.encode("utf-8")).hexdigest() if text is not None else None
    old_keys = old_diag = None
    if resume:
        writer, state = _resume(sim, h5, ckpt, case_hash, log)
        P = state.get("tracers") if P is not None else None
        clock = {k: float(state[k]) for k in clock}
        old_keys = set(writer.frame_keys) or None   # a file from before some series: keep its keys
        old_diag = set(writer.diagnostic_keys) or None
    else:
        static = {"Z": sim.model.Z, "ZF": sim.model.ZF, "E_ref": sim.model.E_ref,
                  "eps": np.asarray(sim.model.eps, dtype=float)}
        writer = io.TrajectoryWriter(h5, _layout_dict(sim, 0 if P is None else len(P)),
                                     provenance or io.provenance(), static=static,
                                     extra_series=_extra_series(sim))
    tracers = _Tracers(P) if P is not None else None
    traj = _Trajectory(sim, writer, output, out, tracers, old_keys, old_diag)
    field = _Field(output.field, writer, C0) if output.field is not None else None
    traj.next, field_next = clock["next_traj"], clock["next_field"]
    if field is not None:
        field.next = field_next
    check = _Checkpoint(sim, ckpt, writer, output.checkpoint_every,
                        {"next_traj": traj, "next_field": field}, tracers, case_hash)
    bar = sys.stderr.isatty() if progress is None else progress
    prog = _Progress(n_total, sim.n_steps, traj, log, bar)
    observers = [ob for ob in (traj, field, tracers, _Health(output.max_stretch), check, prog)
                 if ob is not None]

    def blew_up(exc: Exception, s: Simulation) -> RunAborted:
        return RunAborted(f"blew up in step {s.n_steps} (t = {s.t:.6e} s, dt = {dt:.3e} s, "
                          f"{params.integrator.method}): {exc}; {_BLOWUP_HINT}")

    try:
        if not resume:
            check.observe()  # the initial state: there is always a last good checkpoint
        advance(sim, n_total, observers, on_step_error=blew_up)
    finally:
        prog.close()
        writer.close()
    return _run_summary(h5, params, sim, summary_turns)


def _tracer_seeds(params: SimulationParams, output: OutputParams, C0: np.ndarray,
                  R0: np.ndarray, log: Callable[[str], None]) -> np.ndarray | None:
    """The tracer seeds about the initial pose (C0, R0) outside the body (those inside are
    left out, and said so); None without [output.tracers]."""
    if output.tracers is None:
        return None
    bp = params.swimmer.body
    P, inside = geometry.outside_capsule(output.tracers.seeds(C0), C0, R0[:, 2], bp.length,
                                         bp.radius)
    if inside:
        log(f"[output.tracers]: {inside} of {inside + len(P)} seeds lie inside the body "
            "and are left out")
    if not len(P):
        raise ValueError("[output.tracers]: every seed lies inside the body; move the plane")
    return P


def _resume(sim: Simulation, h5: Path, ckpt: Path, case_hash: str | None,
            log: Callable[[str], None]) -> tuple[Any, dict[str, Any]]:
    """Put the last good checkpoint's state into ``sim``; return the trajectory writer cut
    back to that checkpoint's frames and the checkpoint state (tracers, cadences)."""
    state, meta, used, why = load_latest_checkpoint(ckpt)
    if why is not None:
        log(f"warning: {why}; resuming from the previous checkpoint {used.name}")
    if case_hash is not None and meta.get("case_sha256", case_hash) != case_hash:
        raise ValueError(f"{used}: made with another case file; cannot resume this one")
    sim.X, sim.D, sim.guess = state["X"], state["D"], BodyGuess(state["C"], state["R"])
    sim.t, sim.n_steps = float(state["t"]), int(state["n_steps"])
    sim.n_evals = int(state.get("n_evals", 0))
    writer = io.TrajectoryWriter.open_for_resume(h5, int(meta["writer"]["n_frames"]),
                                                 meta["writer"].get("field_frames"),
                                                 extra_series=_extra_series(sim))
    log(f"resumed from {used} at step {sim.n_steps}, t = {sim.t:.6e} s")
    return writer, state


def _run_summary(h5: Path, params: SimulationParams, sim: Simulation,
                 turns: float) -> dict[str, Any]:
    """The run's summary from its trajectory file, with the solve counts of the run."""
    s = summary_from_run(h5, params, turns=turns)
    s["n_evals"] = sim.n_evals          # fluid solves of the whole run (kept across resumes)
    s["evals_per_simulated_s"] = sim.n_evals / sim.t if sim.t > 0 else None
    if sim.implicit is not None:
        st = sim.implicit.stats         # this process's part of the run
        s["imex"] = {"steps": st.steps, "linear_solves": st.solves,
                     "factorizations": st.factorizations, "halvings": st.halvings,
                     "body_couplings": st.couplings}
    return s


def _extra_series(sim: Simulation) -> dict[str, tuple]:
    return {k: (io.schema.KNOWN_SERIES[k].shape, u) for k, u in EXTRA_SERIES.items()}


def _rod_observables(sim: Simulation, X: np.ndarray, D: np.ndarray) -> dict[str, np.ndarray]:
    """Elastic energy split (paper eq. 7, per flagellum) and torsion Ω3(s) of each flagellum."""
    lay, ds = sim.model.layout, sim.model.rod.ds
    E = total_energy(sim.model, X, D)
    energy = np.array([[e.bending, e.twist, e.shear, e.stretch] for e in E]).reshape(lay.n_flagella, 4)
    Om = np.array([rod.strains(X[lay.flagellum(n)], D[n], ds)[1]
                   for n in range(lay.n_flagella)]).reshape(lay.n_flagella, lay.n_points - 1, 3)
    return {"energy": energy, "torsion": Om[..., 2], "curvature": np.hypot(Om[..., 0], Om[..., 1]),
            "twist": Om[..., 2] - sim.model.rod.intrinsic[:, 2]}


def summary_from_run(h5: Path, params: SimulationParams, turns: float = SUMMARY_TURNS) -> dict[str, Any]:
    """Steady-state kinematics of a run read back from its trajectory file.

    Uses :func:`ibsolver.simulation.summary` on the recorded frames, so a resumed run and an
    uninterrupted one summarise the same samples.
    """
    with io.RunReader(h5) as r:
        if r.n_frames < 3:
            t = float(r.times[-1]) if r.n_frames else 0.0
            return {"steady_state": False, "t": t, "speed_um_per_s": None, "motor_rate_hz": None, "body_rate_hz": None,
                    "note": f"run too short for a summary: {r.n_frames} trajectory frames "
                            "(need 3; lower output.trajectory_every or run longer)"}
        hist = History(E_ref=r.static("E_ref"), params=params)
        hist.t = r.times
        hist.C = r.series("C")
        hist.R = r.series("R")
        hist.base_frames = r.series("D_flagella")[:, :, 0]
        hist.tau = r.series("motor_torque")
        hist.net_force = r.series("net_force")
        hist.net_torque = r.series("net_torque")
        if "wall_force" in r.diagnostics:
            hist.wall_force = r.series("wall_force")
            hist.force_residual = r.series("force_residual")
        hist.n_steps = int(r.steps[-1]) if r.n_frames else 0
        hist.wall = float(r.wall_times[-1]) if r.n_frames else 0.0
    s = summary(hist, turns=turns)
    s.pop("n_evals", None)  # not recorded in the file (a resumed run restarts the count)
    return s
