"""Steric contact of the swimmer with the fluid's no-slip walls (contact.wall_forces,
docs/wall.md "Steric wall contact"): the law against a hand formula, nothing without a wall
(bit for bit), the imex stiffness entry against a central difference, the balance diagnostics,
and a small swimmer driven into the wall plane that crosses it without the force and stays
above it with it."""
import dataclasses
import json

import numpy as np
import pytest

from ibsolver.fluids import make_solver
from ibsolver.fluids.base import Domain
from ibsolver.params import (BodyParams, FlagellumParams, FluidParams, IntegratorParams,
                             RepulsionConfig, SimulationParams, SwimmerParams)
from ibsolver.simulation import Simulation
from ibsolver.structures import contact
from ibsolver.structures.motor import TorqueSchedule
from ibsolver.structures.swimmer import forces_on_fluid, net_force_torque, with_walls

C, D = 5.0e-3, 0.12
MU = 1.0e-6


def _rep(walls):
    return contact.RepulsionParams(C, D, 3, 5, walls=walls)


def test_wall_force_law_against_the_hand_formula():
    """C (1 − d/D) along the normal into the fluid for d < D, zero beyond; floor and ceiling."""
    z0, z1 = 0.3, 2.0
    z = np.array([z0 + 0.001, z0 + 0.05, z0 + D - 1e-9, z0 + D, z0 + 0.5, z1 - 0.03, z1 - D])
    P = np.column_stack([np.linspace(-1, 1, z.size), np.linspace(2, 3, z.size), z])
    for walls in ((z0,), (z0, z1)):
        G = contact.wall_forces(P, _rep(walls))
        d0, d1 = z - z0, z1 - z
        want = np.where(d0 < D, C * (1 - d0 / D), 0.0)
        if len(walls) == 2:
            want -= np.where(d1 < D, C * (1 - d1 / D), 0.0)      # the ceiling pushes down
        assert np.all(G[:, :2] == 0.0)
        np.testing.assert_allclose(G[:, 2], want, rtol=1e-14, atol=1e-18)
    assert G[1, 2] > 0 and G[5, 2] < 0                          # away from each wall
    assert G[3, 2] == 0.0 and G[6, 2] == 0.0 and G[4, 2] == 0.0  # zero from d = D on
    assert G[2, 2] == pytest.approx(C * 1e-9 / D, rel=1e-5)     # continuous at d = D: C δ/D
    for bad in ((1.0, 0.0), (0.0, 1.0, 2.0), (float("nan"),), (0.5, 0.5)):
        with pytest.raises(ValueError, match="walls"):
            _rep(bad)
    assert not contact.wall_forces(P, _rep(())).any()          # no wall, no force
    assert not contact.wall_forces(P, dataclasses.replace(_rep((z0,)), strength=0.0)).any()


def test_wall_stiffness_is_minus_the_derivative_of_the_force():
    """k e_z e_zᵀ = −∂G/∂P, by central differences (the normal is fixed: nothing off it)."""
    rp, h = _rep((0.0, 1.0)), 1e-6
    P = np.array([[0.1, 0.2, 0.02], [0.0, 0.0, 0.09], [0.0, 0.0, 0.5], [0.3, 0.0, 0.95],
                  [0.0, 0.0, 0.2]])
    k = contact.wall_stiffness(P, rp)
    for c in range(3):
        e = np.zeros(3)
        e[c] = h
        dG = (contact.wall_forces(P + e, rp) - contact.wall_forces(P - e, rp)) / (2 * h)
        want = np.zeros((len(P), 3))
        want[:, 2] = k if c == 2 else 0.0
        np.testing.assert_allclose(-dG, want, rtol=1e-6, atol=1e-12)
    np.testing.assert_allclose(k, [C / D, C / D, 0, C / D, 0], rtol=1e-14)


def _small(motors=(0.0025, 0.0025), method="imex", dt=5e-5, wall=None, orientation=(0, 0, 1),
           position=(0, 0, 0)):
    """The small swimmer of tests/test_implicit.py, body axis along ``orientation``."""
    sp = SwimmerParams(body=BodyParams(length=1.6, radius=0.35, spacing=0.25, eps=0.2),
                       flagellum=FlagellumParams(ds=0.1, eps=0.2, filament_length=2.0),
                       n_flagella=len(motors),
                       motors=tuple(TorqueSchedule.constant(m) for m in motors),
                       repulsion=RepulsionConfig(range=D), position=position,
                       orientation=orientation)
    integ = (IntegratorParams(method=method, dt=dt, stages=10) if method == "rkc"
             else IntegratorParams(method=method, dt=dt))
    return SimulationParams(swimmer=sp, integrator=integ, fluid=FluidParams(wall=wall))


class _Plane:
    """The free-space Stokeslet solver reporting a wall z0 in its Domain: the contact force
    without the images' no-slip (whose normal velocity vanishes at the wall, so that only a
    large step can carry a point through it): a swimmer heading into the plane crosses it
    unless the contact stops it, as on a grid whose interpolated velocity is not zero there."""

    def __init__(self, params, z0):
        from ibsolver.structures.swimmer import build_model
        self.inner = make_solver("stokeslet", mu=params.fluid.mu,
                                 eps=build_model(params.swimmer).eps)
        self.domain = Domain("wall", walls=(float(z0),))

    def velocities(self, X, G, T, keep=False):
        return self.inner.velocities(X, G, T, keep=keep)


def _lowest_tip(params):
    from ibsolver.structures.swimmer import build_model, initial_pose, initial_state
    X = initial_state(build_model(params.swimmer), *initial_pose(params.swimmer))[0]
    return X[:, 2].min()


def test_no_wall_no_change_bit_for_bit():
    """Without a wall the swimmer is what it was: no wall in the model, no f_wall, no summary
    keys; and a wall too far to touch changes no bit of an imex trajectory (the contact only
    adds where a marker is within D)."""
    p = _small()
    free = Simulation(p)
    assert free.model.repulsion.walls == () and with_walls(free.model, ()) is free.model
    far = Simulation(p, solver=_Plane(p, -100.0))
    assert far.model.repulsion.walls == (-100.0,)
    for _ in range(3):
        Gf, Tf, rf = free.step()
        Gw, Tw, rw = far.step()
        assert rf.f_wall is None and np.all(rw.f_wall == 0.0)
        assert np.array_equal(Gf, Gw) and np.array_equal(Tf, Tw)
    assert np.array_equal(free.X, far.X) and np.array_equal(free.D, far.D)
    from ibsolver.simulation import run, summary
    s = summary(run(p, 3 * p.integrator.dt, record_every=p.integrator.dt))
    assert "max_wall_force" not in s and s["max_net_force"] < 1e-12


def test_imex_stiffness_holds_the_wall_entry():
    """imex's K_F gains C/D e_z e_zᵀ at the flagellar points within D of the wall, which is
    −∂G_z/∂z of the wall's part of the assembled forces (central difference through
    forces_on_fluid, with the wall minus without), and nothing else changes."""
    p = _small()
    z0 = _lowest_tip(p) - 0.04
    sim = Simulation(p, solver=_Plane(p, z0))
    imp, walled = sim.implicit, sim.model
    bare = with_walls(walled, ())
    rep = forces_on_fluid(walled, sim.X, sim.D, 0.0, sim.guess.C, sim.guess.R)[2]
    K = imp._stiffness(sim.X, sim.D, rep)
    imp.model = bare
    K0 = imp._stiffness(sim.X, sim.D, rep)
    imp.model = walled
    dK = (K - K0).tocoo()
    nb = sim.model.layout.n_body
    on = np.flatnonzero(sim.X[nb:, 2] - z0 < D)
    assert on.size >= 1
    assert set(zip(dK.row.tolist(), dK.col.tolist())) == {(3 * i + 2, 3 * i + 2) for i in on}
    dK = dK.tocsr()

    def Gz(model, i, s):
        X = sim.X.copy()
        X[nb + i, 2] += s
        return forces_on_fluid(model, X, sim.D, 0.0, rep.C, rep.R)[0][nb + i, 2]

    h = 1e-6
    for i in on:
        k_fd = -((Gz(walled, i, h) - Gz(walled, i, -h)) - (Gz(bare, i, h) - Gz(bare, i, -h))) / (2 * h)
        assert dK[3 * i + 2, 3 * i + 2] == pytest.approx(k_fd, rel=1e-6)
        assert k_fd == pytest.approx(C / D, rel=1e-6)


@pytest.mark.parametrize("method,dt,t_end,gap", [("imex", 5e-5, 4e-3, 0.02),
                                                 ("rkc", 2e-6, 1.2e-3, 0.01)])
def test_swimmer_driven_into_the_wall_stays_above_it_only_with_the_contact(method, dt, t_end, gap):
    """A pull swimmer heading flagella-first at the plane, its lowest point ``gap`` µm above
    it: without the contact it crosses within the run (at its ≈ 14 µm/s), with it the lowest
    point is pushed up and stays above the plane."""
    p = _small(method=method, dt=dt)
    z0 = _lowest_tip(p) - gap
    lowest = {}
    for contact_on in (False, True):
        sim = Simulation(p, solver=_Plane(p, z0))
        if not contact_on:                           # the same run with the wall's force off
            sim.model = with_walls(sim.model, ())
            if sim.implicit is not None:
                sim.implicit.model = sim.model
        low, fw = np.inf, []
        while sim.t < t_end - 1e-12:
            G, T, rep = sim.step()
            low = min(low, sim.X[:, 2].min() - z0)
            if contact_on:
                fw.append(rep.f_wall[2])
            if low < 0:
                break
        lowest[contact_on] = low
        if contact_on:
            assert max(fw) > 0.2 * C                 # it was pressed, and pushed back
    assert lowest[False] < 0.0, lowest
    assert lowest[True] > gap, lowest                # pushed up from the first step on


def test_net_force_is_the_walls_reaction_at_the_real_wall(tmp_path):
    """At the image system's wall (cases' [fluid] wall) the contact is on: the summary and the
    run file report its force, and the net force and torque besides it are round-off."""
    p = _small()
    z0 = _lowest_tip(p) - 0.03
    p = dataclasses.replace(p, fluid=FluidParams(wall=z0))
    from ibsolver.simulation import run, summary
    with pytest.warns(RuntimeWarning, match="within 0.5"):   # the tip at 0.15 ε
        h = run(p, 10 * p.integrator.dt, record_every=p.integrator.dt)
    s = summary(h)
    assert s["max_wall_force"] > 0.5 * C                  # one point pressed, ~0.8 C
    assert s["max_net_force"] == pytest.approx(s["max_wall_force"], rel=1e-9)
    assert s["max_force_residual"] < 1e-12


@pytest.mark.filterwarnings("ignore:.*within 0.5:RuntimeWarning")
def test_run_file_and_summary_carry_the_wall_force(tmp_path):
    """A case with [fluid] wall: run.h5 has the diagnostics wall_force and force_residual, and
    summary.json max_wall_force (the net force's source) and max_force_residual (round-off)."""
    from test_driver import TINY

    from ibsolver import io
    from ibsolver.cli import main
    d = tmp_path / "case"
    d.mkdir()
    # the tiny swimmer's flagella point along -z from the body's pole: its lowest point is at
    # z = -2.227 µm, so a wall at -2.25 presses it from the first step
    text = TINY.format(t_end=2e-5, ckpt=5, extra="").replace(
        "[integrator]", "[fluid]\nwall = -2.25\n\n[integrator]")
    (d / "case.toml").write_text(text)
    assert main(["run", str(d)]) == 0
    with io.RunReader(d / "output" / "run.h5") as r:
        assert {"wall_force", "force_residual"} <= set(r.diagnostics)
        fw, fn = r.series("wall_force"), r.series("net_force")
        assert fw.min() > 0.1 * C and np.allclose(fn, fw, rtol=1e-9)
        assert r.series("force_residual").max() < 1e-12
    s = json.loads((d / "output" / "summary.json").read_text())
    assert s["max_wall_force"] == pytest.approx(fw.max()) and s["max_force_residual"] < 1e-12


def test_grid_walls_get_the_contact_through_the_domain():
    """The MAC grid with walls z = 0, L₃: the Simulation takes both walls from its Domain."""
    pytest.importorskip("petsc4py")
    p = dataclasses.replace(_small(position=(0, 0, 4.0)), fluid=FluidParams.from_dict(
        {"solver": "mac", "kernel": "peskin4", "mac": {"box": 8.0, "n": 16, "walls": "z"}}))
    sim = Simulation(p)
    assert sim.solver.domain.walls == (0.0, 8.0) and sim.model.repulsion.walls == (0.0, 8.0)
    sim.solver.close()
