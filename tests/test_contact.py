"""Attachment penalties and steric repulsion (ibsolver.structures.contact)."""
import numpy as np

from ibsolver import integrators
from ibsolver.fluids import make_solver
from ibsolver.structures import contact, rod

MU = 1.0e-6


def _two_rods(gap, M=21, ds=0.05):
    X = np.zeros((2 * M, 3))
    X[:M, 2] = X[M:, 2] = ds * np.arange(M)
    X[:M, 0] = -gap / 2
    X[M:, 0] = gap / 2
    return X


def _rep(strength=5e-3, D=0.12, n_ex=4, skip=5):
    return contact.RepulsionParams(strength, D, n_ex, skip)


def test_pair_forces_push_apart_equal_and_opposite():
    M, D = 21, 0.12
    X = _two_rods(0.7 * D, M)
    GF, GB = contact.repulsion_forces(X, M, np.zeros((0, 3)), _rep(D=D), body_center=np.array([0, 0, -100.0]),
                                      body_axis=np.array([0, 0, 1.0]), body_half_length=1.0, body_radius=0.5)
    assert np.all(GF[:M, 0] < 0) and np.all(GF[M:, 0] > 0), "rods are not pushed apart"
    tol = 1e-13 * np.abs(GF).sum()  # round-off of the sum
    assert np.abs(GF.sum(0)).max() < tol
    assert np.abs(np.cross(X, GF).sum(0)).max() < tol
    # the magnitude is the linear law C (1 - d/D) summed over the neighbours within D
    d = np.hypot(0.7 * D, 0.05 * np.arange(-3, 4))
    expect = sum(5e-3 * (1 - di / D) * (0.7 * D / di) for di in d if di < D)
    assert abs(abs(GF[M // 2, 0]) - expect) < 1e-15


def test_no_self_repulsion_of_a_straight_rod_and_none_beyond_range():
    M = 21
    X = _two_rods(0.2, M)  # 0.2 > D
    GF, _ = contact.repulsion_forces(X, M, np.zeros((0, 3)), _rep(), body_center=np.array([0, 0, -100.0]),
                                     body_axis=np.array([0, 0, 1.0]), body_half_length=1.0, body_radius=0.5)
    assert np.abs(GF).max() == 0.0


def test_body_repulsion_skips_the_first_points():
    M, skip = 21, 5
    XF = np.zeros((M, 3))
    XF[:, 2] = 0.05 * np.arange(M)
    XB = np.array([[0.05, 0.0, 0.05 * k] for k in range(M)])  # one body marker beside each point
    GF, GB = contact.repulsion_forces(XF, M, XB, _rep(skip=skip), body_center=np.zeros(3),
                                      body_axis=np.array([0, 0, 1.0]), body_half_length=1.0, body_radius=0.1)
    assert np.abs(GF[:skip + 1]).max() == 0.0
    assert np.all(GF[skip + 1:, 0] < 0)
    assert np.abs(GF.sum(0) + GB.sum(0)).max() < 1e-13 * np.abs(GF).sum()


def test_repulsion_separates_two_rods_closer_than_range():
    """Two straight parallel rods at 0.5 D in Stokes flow move apart until the gap reaches D."""
    M, ds, D = 21, 0.05, 0.12
    p = rod.RodParams.uniform(M, ds, (3.5e-3,) * 3, (0.8,) * 3)
    X = _two_rods(0.5 * D, M, ds)
    Dfr = np.tile(np.eye(3), (2, M, 1, 1))
    solver = make_solver("stokeslet", mu=MU, eps=0.1)
    rep = _rep(strength=5e-3, D=D)

    def rhs(X, Dfr, t):
        G = np.zeros_like(X)
        T = np.zeros_like(X)
        for n in range(2):
            G[n * M:(n + 1) * M], T[n * M:(n + 1) * M] = rod.forces_and_torques(X[n * M:(n + 1) * M], Dfr[n], p)
        GF, _ = contact.repulsion_forces(X, M, np.zeros((0, 3)), rep, body_center=np.array([0, 0, -100.0]),
                                         body_axis=np.array([0, 0, 1.0]), body_half_length=1.0, body_radius=0.5)
        U, W = solver.velocities(X, G + GF, T)
        return U, W, None

    for _ in range(400):
        X, Dfr, _ = integrators.rkc_step(rhs, X, Dfr, 0.0, 2e-6, frame_rows=slice(0, 2 * M), stages=8)
    gap = X[M:, 0].mean() - X[:M, 0].mean()
    assert 0.97 * D < gap <= D * (1 + 1e-9), f"gap {gap:.4f} um, range {D}"


def test_attachment_restores_position_and_orientation():
    X0 = np.array([[0.0, 0.0, 0.01]])
    YF = np.zeros((1, 3))
    E = np.array([[0.0, 0.0, 1.0]])
    th = 0.1
    D3 = np.array([[np.sin(th), 0.0, np.cos(th)]])
    f, n = contact.attachment(X0, D3, YF, E, beta=1.0, gamma=0.05)
    assert np.allclose(f, [[0, 0, -0.01]], rtol=0, atol=1e-16)
    # rotating D3 about n (right-hand) turns it towards E
    assert n[0, 1] < 0 and abs(n[0, 1] + 0.05 * np.sin(th)) < 1e-16
    D3_new = D3[0] + 1e-3 * np.cross(n[0] / np.linalg.norm(n[0]), D3[0])
    assert D3_new @ E[0] / np.linalg.norm(D3_new) > D3[0] @ E[0]
