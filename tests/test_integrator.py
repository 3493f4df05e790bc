"""Time integrators (ibsolver.integrators): RKC1 coefficients, order, stability beyond forward Euler."""
import numpy as np
import pytest

from ibsolver import integrators
from ibsolver.fluids import make_solver
from ibsolver.geometry import helix_strains
from ibsolver.structures import motor, rod

MU = 1.0e-6
NO_FRAMES = np.zeros((0, 0, 3, 3))


def _linear(lam):
    return lambda X, D, t: (lam * X, np.zeros_like(X), None)


@pytest.mark.parametrize("s, eta", [(1, 0.0), (5, 0.05), (10, 0.05), (10, 0.3), (20, 0.05)])
def test_rkc_coefficients_and_real_stability_interval(s, eta):
    k = integrators.rkc_coefficients(s, eta)
    assert abs(k["c"][s] - 1) < 1e-12
    assert np.allclose(k["mu"][2:] + k["nu"][2:], 1.0, rtol=0, atol=1e-12)
    beta = float(k["beta"])
    if eta == 0.05 and s > 1:
        assert abs(beta / s ** 2 - (2 - 4 * eta / 3)) < 0.01, beta / s ** 2
    # amplification factor on y' = lambda y: |R(z)| <= 1 on [-beta, 0], > 1 just beyond
    X = np.ones((1, 3))
    for z in np.linspace(-beta, 0, 400)[:-1]:
        Y, _, _ = integrators.rkc_step(_linear(z), X, NO_FRAMES, 0.0, 1.0, frame_rows=slice(0, 0),
                                       stages=s, damping=eta)
        assert abs(Y[0, 0]) <= 1 + 1e-9, f"|R({z:.2f})| = {abs(Y[0, 0]):.6f} > 1"
    Y, _, _ = integrators.rkc_step(_linear(-1.05 * beta), X, NO_FRAMES, 0.0, 1.0,
                                   frame_rows=slice(0, 0), stages=s, damping=eta)
    assert abs(Y[0, 0]) > 1


def test_rkc_is_first_order():
    errs = []
    for n in (20, 40, 80):
        X = np.ones((1, 3))
        for _ in range(n):
            X, _, _ = integrators.rkc_step(_linear(-1.0), X, NO_FRAMES, 0.0, 1.0 / n,
                                           frame_rows=slice(0, 0), stages=5, damping=0.3)
        errs.append(abs(X[0, 0] - np.exp(-1.0)))
    order = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(np.abs(order - 1) < 0.1), f"observed order {order}"


def _rod_rhs(M=60, ds=0.05, eps=0.1, base_tau=None):
    p = rod.RodParams.uniform(M, ds, (3.5e-3,) * 3, (0.8,) * 3,
                              helix_strains(0.25, 2.0, -1) if base_tau is None else (0, 0, 0))
    solver = make_solver("stokeslet", mu=MU, eps=eps)
    e3 = np.array([0.0, 0.0, 1.0])

    def rhs(X, D, t):
        g, m = rod.forces_and_torques(X, D[0], p)
        if base_tau is not None:
            m[0] += motor.motor_torque_on_rod(-base_tau, e3)     # +base_tau e3 on the base
        U, W = solver.velocities(X, g, m)
        return U, W, None

    X = np.zeros((M, 3))
    X[:, 2] = ds * np.arange(M)
    D = np.tile(np.eye(3), (1, M, 1, 1))
    return rhs, X, D, p


def test_rkc_stable_far_beyond_forward_euler_limit():
    """Rod with eps = 2 ds: forward Euler's limit is ~1.1e-7 s (docs/stability.md). At 26x that
    (3e-6 s) forward Euler blows up, RKC1 (s = 10, eta = 0.3) relaxes the rod with the energy
    decreasing."""
    rhs, X0, D0, p = _rod_rhs()
    dt = 3e-6
    X, D = X0, D0
    blew = False
    with np.errstate(all="ignore"):
        for _ in range(100):
            try:
                X, D, _ = integrators.euler_step(rhs, X, D, 0.0, dt, frame_rows=slice(0, 60))
            except ValueError:  # the solver refuses non-finite forces
                blew = True
                break
            if not np.all(np.isfinite(X)) or rod.elastic_energy(X, D[0], p).total > 1e3:
                blew = True
                break
    assert blew, "forward Euler unexpectedly stable at 3e-6 s"
    X, D = X0, D0
    E = [rod.elastic_energy(X, D[0], p).total]
    for _ in range(100):
        X, D, _ = integrators.rkc_step(rhs, X, D, 0.0, dt, frame_rows=slice(0, 60), stages=10, damping=0.3)
        E.append(rod.elastic_energy(X, D[0], p).total)
    E = np.array(E)
    assert np.all(np.isfinite(E)) and np.all(np.diff(E) <= 0), "RKC1 energy not decreasing"
    assert E[-1] < 0.05 * E[0]


def test_rkc_matches_forward_euler_on_a_motor_driven_rod():
    """Straight rod turned by a base torque: the steady rotation rate of its tip with RKC1 at
    dt = 5e-6 s (44x forward Euler's limit) equals forward Euler's at 1e-7 s within 1 %."""
    M = 30

    def tip_rate(method, dt, t_end=4e-4):
        rhs, X, D, p = _rod_rhs(M=M, base_tau=2e-4)
        n = int(round(t_end / dt))
        angs = []
        for k in range(n):
            if method == "euler":
                X, D, _ = integrators.euler_step(rhs, X, D, 0.0, dt, frame_rows=slice(0, M))
            else:
                X, D, _ = integrators.rkc_step(rhs, X, D, 0.0, dt, frame_rows=slice(0, M), stages=10, damping=0.3)
            angs.append(np.arctan2(D[0, -1, 0, 1], D[0, -1, 0, 0]))
        a = np.unwrap(np.array(angs))
        half = n // 2
        return (a[-1] - a[half]) / ((n - 1 - half) * dt)

    w_fe = tip_rate("euler", 1e-7)
    w_rkc = tip_rate("rkc", 5e-6)
    assert w_fe > 0
    assert abs(w_rkc / w_fe - 1) < 0.01, f"tip rate RKC {w_rkc:.2f} vs FE {w_fe:.2f} rad/s"
