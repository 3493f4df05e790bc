"""The time loop: a Simulation holds the state and takes steps; :func:`advance` steps it with
observers at their own cadences (the one loop: :func:`run` and ibsolver.driver.drive use it);
run() and summary() are the in-memory wrappers.

One step (see :meth:`Simulation.step` and :meth:`Simulation.velocities`):
  1. structure forces into the marker arrays (rods, repulsion)       swimmer.forces_on_fluid
  2. body force and torque balance, solved for (C, R); attachment    (same call)
     and motor terms at the solved pose
  3. fluid velocities U, W at all markers                            solver.velocities
  4. move markers and rotate frames (forward Euler or RKC stages)    integrators
  5. advance time

Units g, um, s. State arrays as in :mod:`ibsolver.structures.swimmer`.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ibsolver import integrators, kinematics
from ibsolver.fluids import make_solver
from ibsolver.implicit import RosenbrockW
from ibsolver.params import SimulationParams
from ibsolver.structures.swimmer import (ForceReport, build_model, forces_on_fluid, initial_pose,
                                         initial_state, net_force_torque, with_walls)

Array = NDArray[np.float64]

__all__ = ["BodyGuess", "Simulation", "StepEvent", "Observer", "advance", "History", "Recorder",
           "run", "summary"]


class BodyGuess(NamedTuple):
    """Where a force evaluation starts the rigid body solve (structures/body.solve_rigid) and
    places the body for the steric repulsion: a body pose C (3,) [um], R (3, 3) body -> lab,
    normally the pose solved by the evaluation before. Explicit state: the right-hand side
    takes it and returns the next one (the ForceReport's C, R) and never keeps it."""

    C: Array
    R: Array


class Simulation:
    """State (X, D, C, R, t) of one swimmer and the means to advance it.

    Parameters
    ----------
    params : SimulationParams
    solver : a FluidSolver; default ``make_solver(params.fluid.solver, mu=..., eps=<per marker>,
        **params.fluid.solver_settings())`` (the backend's table, the kernel and the wall).

    Attributes
    ----------
    X (N, 3), D (n_F, M, 3, 3), t : the state (layout: ibsolver.structures.swimmer).
    guess : BodyGuess, the body pose of the last evaluation of the last step (where the next
        step's first rigid solve starts); changed only by :meth:`step` (and by assignment, as
        a resume does). The pose *at* a step's start time is in the ForceReport step() returns.
    keep_first_solve : whether each step's first fluid solve is kept by the solver, so that
        targets at its sources cost an interpolation on a grid backend (:func:`advance` sets
        it when an observer evaluates the flow at points; else no grid is held).
    timers : accumulated wall seconds in "forces", "fluid" and "update".
    """

    def __init__(self, params: SimulationParams, solver: Any = None) -> None:
        self.params = params
        self.model = build_model(params.swimmer)
        if solver is None:
            fp = params.fluid
            solver = make_solver(fp.solver, mu=fp.mu, eps=self.model.eps, **fp.solver_settings())
        self.solver = solver
        # the steric wall contact: the walls of the solver's domain (none in free space)
        self.model = with_walls(self.model, solver.domain.walls)
        self.X, self.D, C, R = initial_state(self.model, *initial_pose(params.swimmer))
        self.guess = BodyGuess(C, R)
        self.t = 0.0
        self.n_steps = 0
        self.n_evals = 0
        self.keep_first_solve = False
        self.timers = {"forces": 0.0, "fluid": 0.0, "update": 0.0}
        ip = params.integrator
        rows = self.model.layout.flagella
        self.implicit = None
        if ip.method == "euler":
            self._step = lambda rhs, X, D, t, dt: integrators.euler_step(rhs, X, D, t, dt, frame_rows=rows)
        elif ip.method == "imex":
            self.implicit = RosenbrockW(self.model, params.fluid.mu, order=ip.order,
                                        max_displacement=ip.max_displacement,
                                        max_rotation=ip.max_rotation,
                                        max_strain_change=ip.max_strain_change, jacobian=ip.jacobian,
                                        near_xi=ip.near_xi, body_coupling=ip.body_coupling,
                                        coupling_interval=ip.coupling_interval)
            self._step = self.implicit.step
        else:
            self._step = lambda rhs, X, D, t, dt: integrators.rkc_step(
                rhs, X, D, t, dt, frame_rows=rows, stages=ip.stages, damping=ip.damping)

    def velocities(self, X: Array, D: Array, t: float, guess: BodyGuess, *, keep: bool = False
                   ) -> tuple[Array, Array, tuple]:
        """Right-hand side at (X, D, t) with the rigid solve started from ``guess``: (U, W)
        (N, 3) at all markers and aux = (G, T, ForceReport); the report's (C, R) is the next
        guess. Changes no state of the simulation (only its counters n_evals and timers), so
        it may be evaluated at trial states (ibsolver.stability). ``keep``: the fluid solver
        keeps this solve for targets at the same sources (flow fields, tracers)."""
        t0 = time.perf_counter()
        G, T, rep = forces_on_fluid(self.model, X, D, t, guess.C, guess.R)
        t1 = time.perf_counter()
        U, W = self.solver.velocities(X, G, T, keep=keep)
        self.timers["forces"] += t1 - t0
        self.timers["fluid"] += time.perf_counter() - t1
        self.n_evals += 1
        return U, W, (G, T, rep)

    def step(self, dt: float | None = None) -> tuple[Array, Array, ForceReport]:
        """Advance by dt (default params.integrator.dt). Returns (G, T, report) of the state at
        the start of the step (forces on the fluid, solved body pose at that time)."""
        dt = self.params.integrator.dt if dt is None else dt
        t0 = time.perf_counter()
        ev = dict(self.timers)
        guess, first = self.guess, self.keep_first_solve

        def rhs(X: Array, D: Array, t: float) -> tuple[Array, Array, tuple]:
            # the integrators evaluate in sequence: each rigid solve starts from the pose the
            # evaluation before solved (the step's trial states included, as they come); the
            # first is at the step's start, whose forces the observers see: its solve is kept
            # when they ask for it
            nonlocal guess, first
            U, W, aux = self.velocities(X, D, t, guess, keep=first)
            guess, first = BodyGuess(aux[2].C, aux[2].R), False
            return U, W, aux

        X, D, first = self._step(rhs, self.X, self.D, self.t, dt)
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(D))):
            raise FloatingPointError(f"step {self.n_steps} at t = {self.t:.6e} s: non-finite state "
                                     f"(dt = {dt:.3e} s is probably above the stability limit)")
        self.X, self.D, self.guess = X, D, guess
        self.t += dt
        self.n_steps += 1
        spent = sum(self.timers[k] - ev[k] for k in ("forces", "fluid"))
        self.timers["update"] += time.perf_counter() - t0 - spent
        return first


@dataclass
class StepEvent:
    """What an observer sees after each step: the state at the start of the step (t, step, X, D)
    with its evaluation (G, T forces and torques on the fluid, rep the ForceReport with the
    solved body pose), dt the step taken; ``final``: the end state, evaluated but not stepped."""

    sim: "Simulation"
    t: float
    step: int
    X: Array
    D: Array
    G: Array
    T: Array
    rep: ForceReport
    dt: float
    final: bool = False


class Observer:
    """Work done during a run at its own cadence (trajectory frames, fields, checkpoints, ...).

    Cadence: ``every`` [s] of simulated time (at the first step starting at or after each
    target time, within half a step), or ``every_steps`` (after each step whose count is a
    multiple), or every step (neither given). Subclasses implement :meth:`observe`; the loop
    also calls :meth:`end_of_steps` after the last step (before the final evaluation) and
    :meth:`finish` with the final state. ``next`` (the next target time) is what a checkpoint
    keeps of the cadence. ``flow_at_points``: the observer evaluates the flow of the step's
    forces at points (``ev.sim.solver.velocities_at(P, ev.X, ev.G, ev.T)``), so the loop has
    the solver keep that solve (an interpolation, not a second solve, on a grid backend)."""

    flow_at_points = False

    def __init__(self, every: float | None = None, every_steps: int | None = None) -> None:
        self.every, self.every_steps, self.next = every, every_steps, 0.0

    def notify(self, ev: StepEvent) -> None:
        if self.every is not None:
            if ev.t < self.next - 0.5 * ev.dt:
                return
            self.next += self.every
        elif self.every_steps is not None and ev.sim.n_steps % self.every_steps:
            return
        self.observe(ev)

    def observe(self, ev: StepEvent) -> None:
        raise NotImplementedError

    def end_of_steps(self, sim: "Simulation") -> None:
        """After the last step, before the final evaluation (whose fluid solve is then not
        yet counted in sim.n_evals: what a checkpoint keeps)."""

    def finish(self, ev: StepEvent) -> None:
        """At the final state (ev.final): time-cadence observers record it too."""
        if self.every is not None:
            self.observe(ev)


#: set (e.g. by a SIGINT handler) to stop a running loop between two steps with KeyboardInterrupt:
#: a signal noticed inside C code (HDF5, numba) can otherwise be swallowed there
STOP = threading.Event()


def advance(sim: "Simulation", n_total: int, observers: list[Observer], *,
            on_step_error: Callable[[Exception, "Simulation"], Exception] | None = None) -> StepEvent:
    """Step ``sim`` until it has taken ``n_total`` steps, notifying the observers (in order)
    after every step, then evaluate the end state and hand it to their ``finish``. An exception
    of a step (FloatingPointError, RuntimeError) is passed through ``on_step_error``, whose
    result is raised instead. Returns the final event."""
    dt = sim.params.integrator.dt
    sim.keep_first_solve = any(ob.flow_at_points for ob in observers)
    while sim.n_steps < n_total:
        if STOP.is_set():
            raise KeyboardInterrupt(f"stopped before step {sim.n_steps}")
        t, X, D, step = sim.t, sim.X, sim.D, sim.n_steps
        try:
            G, T, rep = sim.step(dt)
        except (FloatingPointError, RuntimeError) as exc:   # non-finite step, rigid solve
            if on_step_error is None:
                raise
            raise on_step_error(exc, sim) from None
        ev = StepEvent(sim, t, step, X, D, G, T, rep, dt)
        for ob in observers:
            ob.notify(ev)
    for ob in observers:
        ob.end_of_steps(sim)
    U, W, (G, T, rep) = sim.velocities(sim.X, sim.D, sim.t, sim.guess,
                                       keep=sim.keep_first_solve)
    ev = StepEvent(sim, sim.t, sim.n_steps, sim.X, sim.D, G, T, rep, dt, final=True)
    for ob in observers:
        ob.finish(ev)
    return ev


@dataclass
class History:
    """Samples of a run at the recording cadence (the state at the start of a step).

    t (K,) [s]; C (K, 3) [um]; R (K, 3, 3); base_frames (K, n_F, 3, 3) triads of each
    flagellum's first point; tau (K, n_F); net_force (K,), net_torque (K,): max-norm of the total
    force/torque on the fluid; wall_force, force_residual (K,) only when the fluid has a wall:
    max-norm of the wall contact's total force on the fluid, and of the net force and torque
    besides it (the round-off check of the balance); E_ref (n_F, 3) body-frame attachment
    normals; snapshots: list of (t, X, D) at the snapshot cadence; wall (float) seconds;
    params the SimulationParams."""

    E_ref: Array
    params: SimulationParams
    t: list = field(default_factory=list)
    C: list = field(default_factory=list)
    R: list = field(default_factory=list)
    base_frames: list = field(default_factory=list)
    tau: list = field(default_factory=list)
    net_force: list = field(default_factory=list)
    net_torque: list = field(default_factory=list)
    wall_force: list = field(default_factory=list)
    force_residual: list = field(default_factory=list)
    snapshots: list = field(default_factory=list)
    wall: float = 0.0
    n_steps: int = 0
    n_evals: int = 0
    timers: dict = field(default_factory=dict)

    def record(self, t: float, X: Array, D: Array, G: Array, T: Array, rep: ForceReport) -> None:
        f, q = net_force_torque(X, G, T)
        self.t.append(t)
        self.C.append(rep.C.copy())
        self.R.append(rep.R.copy())
        self.base_frames.append(D[:, 0].copy())
        self.tau.append(rep.tau.copy())
        self.net_force.append(float(np.abs(f).max()))
        self.net_torque.append(float(np.abs(q).max()))
        if rep.f_wall is not None:
            self.wall_force.append(float(np.abs(rep.f_wall).max()))
            self.force_residual.append(wall_residual(f, q, rep))

    def arrays(self) -> dict[str, Array]:
        return {k: np.asarray(getattr(self, k)) for k in
                ("t", "C", "R", "base_frames", "tau", "net_force", "net_torque", "wall_force",
                 "force_residual")}


def wall_residual(f: Array, q: Array, rep: ForceReport) -> float:
    """Max-norm of the net force f and torque q on the fluid less the wall contact's share
    (rep.f_wall, rep.q_wall): what is left is round-off, the rest of the swimmer's forces being
    internal."""
    return float(max(np.abs(f - rep.f_wall).max(), np.abs(q - rep.q_wall).max()))


class Recorder(Observer):
    """Fills ``hist`` (a :class:`History`) with one sample every ``every`` [s] of simulated time
    and one of the final state: what :func:`summary` averages. :func:`run` records with it;
    add one to :func:`advance` to record a loop of your own (benchmarks/integrator_accuracy.py)."""

    def __init__(self, hist: History, every: float) -> None:
        super().__init__(every=every)
        self.hist = hist

    def observe(self, ev: StepEvent) -> None:
        self.hist.record(ev.t, ev.X, ev.D, ev.G, ev.T, ev.rep)


class _Snapshots(Observer):
    """(t, X, D) every ``every`` seconds, or only the first and last with ``every = None``."""

    def __init__(self, hist: History, every: float | None) -> None:
        super().__init__(every=every)
        self.hist, self.on = hist, every is not None

    def notify(self, ev: StepEvent) -> None:
        if self.on:
            super().notify(ev)

    def observe(self, ev: StepEvent) -> None:
        self.hist.snapshots.append((ev.t, ev.X.copy(), ev.D.copy()))

    def finish(self, ev: StepEvent) -> None:
        self.observe(ev)


class _Callback(Observer):
    def __init__(self, fn: Callable[[Simulation], None]) -> None:
        super().__init__()
        self.fn = fn

    def observe(self, ev: StepEvent) -> None:
        self.fn(ev.sim)


def run(params: SimulationParams, t_end: float, *, record_every: float = 1e-4,
        snapshot_every: float | None = None, solver: Any = None,
        callback: Callable[[Simulation], None] | None = None,
        observers: tuple[Observer, ...] = ()) -> History:
    """Run a case from t = 0 to t_end [s] in memory and return its History.

    record_every [s]: cadence of the samples used by :func:`summary` (keep it well below a motor
    period); snapshot_every [s]: cadence of full (X, D) snapshots (None: first and last only);
    callback(sim): called after every step; observers: more :class:`Observer` s, after these.
    """
    sim = Simulation(params, solver)
    hist = History(E_ref=sim.model.E_ref.copy(), params=params)
    n_total = int(np.ceil(t_end / params.integrator.dt - 1e-9))
    w0 = time.perf_counter()
    hist.snapshots.append((0.0, sim.X.copy(), sim.D.copy()))
    obs: list[Observer] = [Recorder(hist, record_every), _Snapshots(hist, snapshot_every)]
    if snapshot_every is not None:
        obs[1].next = snapshot_every          # t = 0 is already in
    if callback is not None:
        obs.append(_Callback(callback))
    advance(sim, n_total, obs + list(observers))
    hist.wall = time.perf_counter() - w0
    hist.n_steps, hist.n_evals, hist.timers = sim.n_steps, sim.n_evals, dict(sim.timers)
    return hist


def summary(hist: History, turns: float = kinematics.SUMMARY_TURNS) -> dict[str, Any]:
    """Kinematics averaged over the last ``turns`` motor turns (at most the last half of the run;
    :mod:`ibsolver.kinematics`, the definitions postprocess uses too).

    Returns a dict with
      t               final time [s]
      speed_um_per_s  body-centroid velocity along the body axis R e_z, + = body-first [um/s]
      motor_rate_hz   per flagellum, rotation of the base triad relative to the body about the
                      attachment normal E, signed like tau: > 0 clockwise seen from the distal end
                      (rotation about -E), < 0 counter-clockwise [Hz]
      body_rate_hz    body rotation rate about its axis R e_z (+ = right-handed about the
                      body-first direction) [Hz]
      steady_state    whether the run's second half holds ``turns`` motor turns; when not, a
                      ``note`` says so (the speed and rates are then means of a transient)
      window_s        the averaging window [s]
      max_net_force, max_net_torque   over all samples (round-off; with a wall, its reaction)
      max_wall_force, max_force_residual   only when the fluid has a wall: the largest total
                      force of the wall contact on the fluid (then the net force) and the
                      largest net force/torque besides it (round-off check)
      n_steps, n_evals, wall_s
    """
    a = hist.arrays()
    t, C, R = a["t"], a["C"], a["R"]
    if len(t) < 3:
        raise ValueError("summary: need at least 3 samples")
    ang = kinematics.base_angles(R, a["base_frames"], hist.E_ref)
    w = kinematics.window_means(t, C, R, ang, kinematics.steady_window(t, ang, turns))
    ok, half = kinematics.reached_steady_state(t, ang, turns)
    steady = {"steady_state": bool(ok)}
    if not steady["steady_state"]:
        steady["note"] = (f"run too short for a steady state: its second half holds "
                          f"{half:.3g} motor turns, fewer than the {turns:g} the summary "
                          f"averages ([run] summary_turns); run at least {2 * turns:g} turns "
                          f"(the window's means are kept, marked not steady)")
    return {
        **steady,
        "t": float(t[-1]),
        "speed_um_per_s": w["speed_um_per_s"],
        "motor_rate_hz": w["motor_rate_hz"],
        "body_rate_hz": w["body_rate_hz"],
        "window_s": w["duration_s"],
        "max_net_force": float(np.max(a["net_force"])),
        "max_net_torque": float(np.max(a["net_torque"])),
        **({"max_wall_force": float(np.max(a["wall_force"])),
            "max_force_residual": float(np.max(a["force_residual"]))}
           if len(a["wall_force"]) else {}),
        "n_steps": hist.n_steps,
        "n_evals": hist.n_evals,
        "wall_s": hist.wall,
    }
