"""A swimmer run in memory with an observer of your own (no files).

    python examples/observe_in_memory.py [T_END]

Parameters are built in Python (ibsolver.params: every default of the case-file tables is
there), the loop is ibsolver.simulation.run with an Observer that samples the flagella's
elastic energy every 2e-5 s of simulated time.
"""
import sys

from ibsolver.params import (BodyParams, FlagellumParams, IntegratorParams, SimulationParams,
                             SwimmerParams)
from ibsolver.simulation import Observer, run, summary
from ibsolver.structures.swimmer import total_energy


class Energy(Observer):
    """Total elastic energy of each flagellum [g um^2 s^-2] at its own cadence."""

    def __init__(self, every):
        super().__init__(every=every)
        self.samples = []

    def observe(self, ev):
        E = total_energy(ev.sim.model, ev.X, ev.D)
        self.samples.append((ev.t, [e.bending + e.twist + e.shear + e.stretch for e in E]))


t_end = float(sys.argv[1]) if len(sys.argv) > 1 else 2e-4
# a small swimmer (coarse body and short filaments) so that this runs in seconds
params = SimulationParams(
    swimmer=SwimmerParams(body=BodyParams(length=1.6, radius=0.35, spacing=0.25, eps=0.2),
                          flagellum=FlagellumParams(ds=0.1, eps=0.2, filament_length=2.0)),
    integrator=IntegratorParams(method="rkc", dt=2e-6))
energy = Energy(every=2e-5)
hist = run(params, t_end, record_every=1e-5, observers=(energy,))
for t, e in energy.samples[::max(1, len(energy.samples) // 5)]:
    print(f"t = {t:.2e} s  elastic energy per flagellum {e}")
s = summary(hist)
print(f"{hist.n_steps} steps, {hist.n_evals} fluid solves; speed {s['speed_um_per_s']:+.2f} um/s"
      + ("" if s["steady_state"] else " (not a steady state: too few motor turns)"))
