"""Kirchhoff rod (ibsolver.structures.rod): exact gradient, balance, helix relaxation, twist."""
import numpy as np
import pytest

from ibsolver import integrators
from ibsolver.fluids import make_solver
from ibsolver.geometry import flagellum_shape, helix_strains
from ibsolver.rotations import rotate_frames
from ibsolver.structures import motor, rod

RNG = np.random.default_rng(7)
MU = 1.0e-6


def _perturbed_helix(M=30, ds=0.05):
    X, D = flagellum_shape(np.zeros(3), np.array([0.0, 0.0, 1.0]), hook_length=0.2,
                           filament_length=(M - 1) * ds - 0.2, radius=0.25, pitch=2.0, ramp_c=2.0,
                           handedness=-1, ds=ds)
    X = X + 0.01 * RNG.normal(size=X.shape)
    D = rotate_frames(D, 0.05 * RNG.normal(size=(X.shape[0], 3)))
    a = RNG.uniform(1e-3, 4e-3, size=(M - 1, 3))
    b = RNG.uniform(0.3, 1.0, size=(M - 1, 3))
    k = RNG.normal(size=(M - 1, 3))
    return X, D, rod.RodParams(ds, a, b, k)


def test_kernel_matches_numpy_stresses():
    X, D, p = _perturbed_helix()
    g, m = rod.forces_and_torques(X, D, p)
    F, N = rod.internal_stresses(X, D, p)
    g2 = np.zeros_like(X)
    m2 = np.zeros_like(X)
    g2[:-1] += F
    g2[1:] -= F
    m2[:-1] += N
    m2[1:] -= N
    tq = 0.5 * np.cross(X[1:] - X[:-1], F)
    m2[:-1] += tq
    m2[1:] += tq
    eg = np.abs(g - g2).max() / np.abs(g).max()
    em = np.abs(m - m2).max() / np.abs(m).max()
    assert eg < 1e-13 and em < 1e-13, f"numba vs numpy: g {eg:.2e}, m {em:.2e}"


def test_force_is_minus_energy_gradient():
    """g = -dE/dX exactly (Dh does not depend on X): central differences, h = 1e-6 um."""
    X, D, p = _perturbed_helix()
    g, _ = rod.forces_and_torques(X, D, p)
    h = 1e-6
    fd = np.zeros_like(X)
    for j in range(X.shape[0]):
        for c in range(3):
            Xp, Xm = X.copy(), X.copy()
            Xp[j, c] += h
            Xm[j, c] -= h
            fd[j, c] = -(rod.elastic_energy(Xp, D, p).total - rod.elastic_energy(Xm, D, p).total) / (2 * h)
    err = np.abs(fd - g).max() / np.abs(g).max()
    assert err < 1e-7, f"g vs -dE/dX: relative error {err:.2e}"


def test_internal_forces_are_force_and_torque_free():
    X, D, p = _perturbed_helix()
    g, m = rod.forces_and_torques(X, D, p)
    scale = np.abs(g).max() * np.abs(X).max() + np.abs(m).max()
    assert np.abs(g.sum(0)).max() < 1e-14 * np.abs(g).sum()
    tq = np.abs((np.cross(X, g) + m).sum(0)).max()
    assert tq < 1e-13 * scale * len(X), f"net internal torque {tq:.2e}"
    # a motor at the base is the only external torque
    tau, E = 2e-3, np.array([0.6, 0.0, 0.8])
    g, m = rod.forces_and_torques(X, D, p)
    m[0] += motor.motor_torque_on_rod(tau, E)
    tq = (np.cross(X, g) + m).sum(0)
    assert np.abs(tq + tau * E).max() < 1e-13 * scale * len(X)


def test_straight_rod_at_rest_is_force_free():
    M, ds = 20, 0.05
    p = rod.RodParams.uniform(M, ds, (3.5e-3,) * 3, (0.8,) * 3)
    X = np.zeros((M, 3))
    X[:, 2] = ds * np.arange(M)
    D = np.tile(np.eye(3), (M, 1, 1))
    g, m = rod.forces_and_torques(X, D, p)
    # round-off only: b * (relative error of X differences ~1e-15)
    assert np.abs(g).max() < 1e-13 and np.abs(m).max() < 1e-13
    assert rod.elastic_energy(X, D, p).total < 1e-28


@pytest.mark.parametrize("handedness", [1, -1])
def test_equilibrium_helix_formula(handedness):
    k = helix_strains(0.25, 2.0, handedness)
    r, lam, h = rod.equilibrium_helix(k)
    assert abs(r - 0.25) < 1e-14 and abs(lam - 2.0) < 1e-13 and h == handedness


def _relax(kappa, eps, dt, stages, n_steps, M=41, ds=0.05):
    """Straight rod with constant intrinsic strains relaxing in free-space Stokes flow (RKC1)."""
    p = rod.RodParams.uniform(M, ds, (3.5e-3,) * 3, (0.8,) * 3, kappa)
    X = np.zeros((M, 3))
    X[:, 2] = ds * np.arange(M)
    D = np.tile(np.eye(3), (1, M, 1, 1))
    solver = make_solver("stokeslet", mu=MU, eps=eps)

    def rhs(X, D, t):
        g, m = rod.forces_and_torques(X, D[0], p)
        U, W = solver.velocities(X, g, m)
        return U, W, None

    energies = [rod.elastic_energy(X, D[0], p).total]
    for _ in range(n_steps):
        X, D, _ = integrators.rkc_step(rhs, X, D, 0.0, dt, frame_rows=slice(0, M), stages=stages)
        energies.append(rod.elastic_energy(X, D[0], p).total)
    return X, D[0], p, np.array(energies)


@pytest.mark.parametrize("k3", [1.5, -1.5])
def test_free_rod_relaxes_to_predicted_helix(k3):
    """Radius, pitch and handedness measured from the positions alone (curvature and torsion of
    the polyline) against equilibrium_helix; energy decreasing monotonically until round-off.

    eps = 3 ds, dt = 3e-6 s = 10x forward Euler's limit for this rod (docs/stability.md), so the
    test also exercises RKC1 (20 stages) far beyond the explicit limit."""
    kappa = (0.0, 1.3, k3)
    ds = 0.05
    X, D, p, E = _relax(kappa, eps=3 * ds, dt=3e-6, stages=20, n_steps=200)
    curv, tors = rod.curvature_torsion(X, ds)
    mid = slice(5, -5)
    kc, tc = curv[mid].mean(), tors[mid].mean()
    r_pred, lam_pred, h_pred = rod.equilibrium_helix(kappa)
    r_meas = kc / (kc ** 2 + tc ** 2)
    lam_meas = 2 * np.pi * abs(tc) / (kc ** 2 + tc ** 2)
    assert np.sign(tc) == h_pred, f"handedness: torsion {tc:.4f}, expected sign {h_pred}"
    assert abs(r_meas / r_pred - 1) < 0.01, f"radius {r_meas:.5f} vs {r_pred:.5f}"
    assert abs(lam_meas / lam_pred - 1) < 0.01, f"pitch {lam_meas:.5f} vs {lam_pred:.5f}"
    live = E > 1e-12 * E[0]
    dE = np.diff(E[live])
    assert np.all(dE <= 0), f"energy increased: max step {dE.max():.3e}"
    assert E[-1] < 1e-4 * E[0], f"not relaxed: E {E[-1]:.3e} of {E[0]:.3e}"


def test_twist_transmission_uniform_under_end_couple():
    """A straight rod loaded by opposite torques at its ends (+tau e3 applied at the base by a
    motor of torque -tau about e3, -tau e3 at the tip): the internal moment is N = -tau e3
    all along, so the steady twist is Omega3 = -tau / a3 (and the rod stays straight)."""
    M, ds, a3, tau = 31, 0.05, 3.5e-3, 2.0e-4
    p = rod.RodParams.uniform(M, ds, (3.5e-3, 3.5e-3, a3), (0.8,) * 3)
    X = np.zeros((M, 3))
    X[:, 2] = ds * np.arange(M)
    D = np.tile(np.eye(3), (1, M, 1, 1))
    solver = make_solver("stokeslet", mu=MU, eps=3 * ds)
    e3 = np.array([0.0, 0.0, 1.0])

    def rhs(X, D, t):
        g, m = rod.forces_and_torques(X, D[0], p)
        m[0] += motor.motor_torque_on_rod(-tau, e3)    # +tau e3 on the base: a CCW motor, -tau
        m[-1] -= tau * e3
        U, W = solver.velocities(X, g, m)
        return U, W, None

    for _ in range(300):
        X, D, _ = integrators.rkc_step(rhs, X, D, 0.0, 2e-6, frame_rows=slice(0, M), stages=10)
    _, Omega = rod.strains(X, D[0], ds)
    err = np.abs(Omega[:, 2] / (-tau / a3) - 1).max()
    assert err < 1e-3, f"twist / (tau/a3) - 1 = {err:.2e}"
    assert np.abs(X[:, :2]).max() < 1e-9, "rod left its axis"


def test_twist_transmission_motor_driven_free_end():
    """Motor at the base only (+tau e3 on the base point), free distal end: steady rotation; the base
    carries the torque (Omega3 ~ -tau/a3 at the base, less the drag on the first point) and the
    twist falls monotonically towards the free end, where it vanishes."""
    M, ds, a3, tau = 31, 0.05, 3.5e-3, 2.0e-4
    p = rod.RodParams.uniform(M, ds, (3.5e-3, 3.5e-3, a3), (0.8,) * 3)
    X = np.zeros((M, 3))
    X[:, 2] = ds * np.arange(M)
    D = np.tile(np.eye(3), (1, M, 1, 1))
    solver = make_solver("stokeslet", mu=MU, eps=3 * ds)
    e3 = np.array([0.0, 0.0, 1.0])

    def rhs(X, D, t):
        g, m = rod.forces_and_torques(X, D[0], p)
        m[0] += motor.motor_torque_on_rod(-tau, e3)    # +tau e3 on the base: a CCW motor, -tau
        U, W = solver.velocities(X, g, m)
        return U, W, None

    for _ in range(300):
        X, D, _ = integrators.rkc_step(rhs, X, D, 0.0, 2e-6, frame_rows=slice(0, M), stages=10)
    _, Omega = rod.strains(X, D[0], ds)
    tw = Omega[:, 2] / (-tau / a3)
    assert 0.8 < tw[0] <= 1.0, f"base twist / (tau/a3) = {tw[0]:.4f}"
    # uniform rotational drag per length -> N(s) = tau (1 - s/L); the regularized rotlets make
    # a small zig-zag near the ends, hence the 0.15 band
    s_half = (np.arange(M - 1) + 0.5) * ds
    lin = 1 - s_half / ((M - 1) * ds)
    dev = np.abs(tw - lin).max()
    assert dev < 0.15, f"twist profile deviates from tau (1 - s/L)/a3 by {dev:.3f}"
