"""The one run loop (ibsolver.simulation.advance): observers at their own cadences, in order,
the end-of-steps hook before the final evaluation, and run() taking a user's observer."""
import numpy as np

from ibsolver.params import BodyParams, FlagellumParams, IntegratorParams, SimulationParams, SwimmerParams
from ibsolver.simulation import Observer, Simulation, advance, run

DT = 2e-6


def _params():
    sp = SwimmerParams(body=BodyParams(length=1.6, radius=0.35, spacing=0.25, eps=0.2),
                       flagellum=FlagellumParams(ds=0.1, eps=0.2, filament_length=1.0))
    return SimulationParams(swimmer=sp, integrator=IntegratorParams(method="rkc", dt=DT))


class Log(Observer):
    def __init__(self, name, seen, **kw):
        super().__init__(**kw)
        self.name, self.seen = name, seen

    def observe(self, ev):
        self.seen.append((self.name, ev.step, round(ev.t / DT), ev.final))

    def end_of_steps(self, sim):
        self.seen.append((self.name, "end", sim.n_steps, sim.n_evals))


def test_cadences_order_and_final_state():
    sim = Simulation(_params())
    seen = []
    obs = [Log("time", seen, every=3 * DT), Log("steps", seen, every_steps=4), Log("each", seen)]
    ev = advance(sim, 9, obs)
    time_ = [s for s in seen if s[0] == "time"]
    # every 3 dt from t = 0 (the state at each step's start), then the end state
    assert [s[2] for s in time_ if s[1] != "end"] == [0, 3, 6, 9]
    assert time_[-2][1] == "end" and time_[-1][3] is True and time_[-1][1] == 9
    assert [s[1] for s in seen if s[0] == "steps" and s[1] != "end"] == [3, 7]   # after steps 4, 8
    assert [s[1] for s in seen if s[0] == "each" and s[1] != "end"] == list(range(9))
    # within one step the observers are called in the order given
    assert [s[0] for s in seen if s[1] == 3] == ["time", "steps", "each"]
    first_step = [s[0] for s in seen if s[1] == 0]
    assert first_step == ["time", "each"]
    # end_of_steps before the final evaluation: the evaluation count then grows by one
    ends = [s for s in seen if s[1] == "end"]
    assert len(ends) == 3 and all(e[2] == 9 for e in ends)
    assert sim.n_evals == ends[0][3] + 1 and ev.final and np.isfinite(ev.G).all()


def test_run_takes_a_users_observer():
    seen = []
    h = run(_params(), 6 * DT, record_every=2 * DT, observers=(Log("user", seen, every=2 * DT),))
    assert [s[2] for s in seen if s[1] != "end"] == [0, 2, 4, 6]
    assert np.allclose(np.asarray(h.t) / DT, [0, 2, 4, 6])
    assert len(h.snapshots) == 2                    # first and last (no duplicate of t = 0)


def test_stop_flag_ends_the_loop_between_steps():
    """ibsolver.simulation.STOP (set by the command line's SIGINT handler) stops the loop
    before the next step with KeyboardInterrupt, after the observers of the last step ran."""
    import pytest

    from ibsolver.simulation import STOP

    class StopAt(Observer):
        def observe(self, ev):
            if ev.step == 2:
                STOP.set()

    sim = Simulation(_params())
    try:
        with pytest.raises(KeyboardInterrupt):
            advance(sim, 10, [StopAt()])
    finally:
        STOP.clear()
    assert sim.n_steps == 3


def test_a_recorder_in_ones_own_loop_records_what_run_records():
    """The public Recorder (the one run() uses) fills a History from a loop of one's own: the
    same samples, bit for bit, at its cadence and at the final state."""
    from ibsolver.simulation import History, Recorder
    h_run = run(_params(), 6 * DT, record_every=2 * DT)
    sim = Simulation(_params())
    h = History(E_ref=sim.model.E_ref.copy(), params=sim.params)
    advance(sim, 6, [Recorder(h, 2 * DT)])
    a, b = h.arrays(), h_run.arrays()
    assert np.allclose(a["t"] / DT, [0, 2, 4, 6])
    assert all(np.array_equal(a[k], b[k]) for k in a)
