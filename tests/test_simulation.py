"""The right-hand side has no side effects: the body-solve warm start (Simulation.guess) is
explicit state that only a step changes, so evaluations at trial states (the stability
estimate, a user's probe) leave the trajectory bit-identical."""
import dataclasses

import numpy as np
import pytest

from ibsolver import integrators
from ibsolver.params import BodyParams, FlagellumParams, IntegratorParams, SimulationParams, SwimmerParams
from ibsolver.simulation import BodyGuess, Simulation
from ibsolver.stability import spectral_radius

STEPS = {"rkc": 2e-6, "euler": 2e-8, "imex": 2e-5}


def _params(method):
    sp = SwimmerParams(body=BodyParams(length=1.6, radius=0.35, spacing=0.25, eps=0.2),
                       flagellum=FlagellumParams(ds=0.1, eps=0.2, filament_length=1.0))
    return SimulationParams(swimmer=sp, integrator=IntegratorParams(method=method, dt=STEPS[method]))


def _state(sim):
    return (sim.X.copy(), sim.D.copy(), sim.t, sim.guess.C.copy(), sim.guess.R.copy())


def _same(a, b):
    return all(np.array_equal(x, y) for x, y in zip(a, b))


@pytest.mark.parametrize("method", sorted(STEPS))
def test_evaluations_at_trial_states_change_nothing(method):
    plain, probed = Simulation(_params(method)), Simulation(_params(method))
    for _ in range(3):
        plain.step()
        probed.step()
    before = _state(probed)
    rng = np.random.default_rng(1)
    far = probed.X + 0.05 * rng.normal(size=probed.X.shape)      # a state the run never visits
    U, W, (G, T, rep) = probed.velocities(far, probed.D, probed.t + 1e-4, probed.guess)
    assert not np.array_equal(rep.C, probed.guess.C)             # it solved for another pose
    spectral_radius(probed, iterations=3)                        # the stability check's probes
    assert _same(_state(probed), before)
    for _ in range(3):
        plain.step()
        probed.step()
    assert _same(_state(probed), _state(plain))


def test_the_guess_is_state_that_matters():
    """Started from another body pose the same step differs (repulsion and the rigid solve
    start there), so the test above could fail; and a step threads the guess: forward Euler's
    one evaluation is the step, and its solved pose becomes the next guess."""
    a, b = Simulation(_params("euler")), Simulation(_params("euler"))
    for sim in (a, b):
        sim.step()
    b.guess = BodyGuess(b.guess.C + 1e-3, b.guess.R)
    a.step()
    b.step()
    assert not np.array_equal(a.X, b.X)
    sim = Simulation(_params("euler"))
    sim.step()
    X, D, t, guess, dt = sim.X, sim.D, sim.t, sim.guess, sim.params.integrator.dt
    U, W, (G, T, rep) = sim.velocities(X, D, t, guess)
    X1, D1, _ = integrators.euler_step(lambda *_: (U, W, None), X, D, t, dt,
                                       frame_rows=sim.model.layout.flagella)
    G2, T2, rep2 = sim.step()
    assert np.array_equal(sim.X, X1) and np.array_equal(sim.D, D1) and np.array_equal(G, G2)
    assert np.array_equal(sim.guess.C, rep.C) and np.array_equal(sim.guess.R, rep.R)


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")
def test_a_failed_step_keeps_the_state():
    """A step that blows up raises and leaves X, D, t and the guess as they were."""
    p = _params("euler")
    sim = Simulation(dataclasses.replace(p, integrator=dataclasses.replace(p.integrator, dt=1.0)))
    before = _state(sim)
    with pytest.raises(FloatingPointError):
        for _ in range(50):
            sim.step()
            before = _state(sim)
    assert _same(_state(sim), before)
