"""Regularized Stokeslet/rotlet solver: symmetry, limits, curl, re-derivation (docs/model.md §1)."""
import numpy as np
import pytest

from ibsolver.fluids import make_solver
from ibsolver.fluids.stokeslet import mobility_matrix, velocities, velocities_at

MU = 1.0e-6
rng = np.random.default_rng(20261213)


def kernel_matrix(X, eps, mu):
    """The (6N, 6N) mobility assembled column by column from the numba kernel itself."""
    n = len(X)
    A = np.empty((6 * n, 6 * n))
    for c in range(6 * n):
        v = np.zeros(6 * n)
        v[c] = 1.0
        U, W = velocities(X, v[:3 * n].reshape(n, 3), v[3 * n:].reshape(n, 3), eps, mu)
        A[:, c] = np.concatenate([U.ravel(), W.ravel()])
    return A


def configs():
    X_rand = rng.uniform(-1, 1, (25, 3))
    s = np.linspace(0, 2.0, 25)
    X_line = np.stack([s, 0 * s, 0 * s], axis=1)          # markers on a line, ds = eps
    return {"random": (X_rand, rng.uniform(0.05, 0.3, 25)), "line": (X_line, 2.0 / 24)}


@pytest.mark.parametrize("name", ["random", "line"])
def test_mobility_symmetric_positive_definite(name):
    X, eps = configs()[name]
    A = kernel_matrix(X, eps, MU)
    asym = np.abs(A - A.T).max() / np.abs(A).max()
    assert asym < 1e-13, f"{name}: mobility asymmetry {asym:.2e}"
    lam = np.linalg.eigvalsh(0.5 * (A + A.T))
    assert lam.min() > 1e-8 * lam.max(), f"{name}: smallest eigenvalue {lam.min():.3e} of {lam.max():.3e}"
    # the numpy assembly agrees with the kernel
    B = mobility_matrix(X, eps, MU)
    assert np.abs(A - B).max() / np.abs(A).max() < 1e-13


def test_self_terms():
    eps = 0.07
    U, W = velocities(np.zeros((1, 3)), [[1.0, -2.0, 0.5]], [[0.3, 0.0, -1.0]], eps, MU)
    np.testing.assert_allclose(U[0], np.array([1.0, -2.0, 0.5]) / (4 * np.pi * MU * eps), rtol=1e-14)
    np.testing.assert_allclose(W[0], 5 * np.array([0.3, 0.0, -1.0]) / (16 * np.pi * MU * eps ** 3),
                               rtol=1e-14)


def singular(x, X, g, m, mu):
    """Singular Stokeslet + rotlet velocity and their ½curl (rotlet and rotlet-curl)."""
    r = x - X
    d = np.linalg.norm(r)
    u = (g / d + (g @ r) * r / d ** 3 + np.cross(m, r) / d ** 3) / (8 * np.pi * mu)
    w = (np.cross(g, r) / d ** 3 + 0.5 * (3 * (m @ r) * r / d ** 5 - m / d ** 3)) / (8 * np.pi * mu)
    return u, w


def test_eps_to_zero_matches_singular_solutions():
    X = np.array([[0.1, -0.2, 0.3]])
    g = np.array([[0.4, 1.0, -0.7]])
    m = np.array([[-0.2, 0.5, 0.9]])
    x = np.array([[1.3, 0.4, -0.8]])
    u0, w0 = singular(x[0], X[0], g[0], m[0], MU)
    errs = []
    for eps in [1e-2, 1e-3, 1e-4]:
        U, W = velocities_at(x, X, g, m, eps, MU)
        errs.append(max(np.abs(U[0] - u0).max() / np.abs(u0).max(), np.abs(W[0] - w0).max() / np.abs(w0).max()))
    # regularization error is O(eps^2) far from the source
    assert errs[-1] < 1e-7, errs
    rate = np.log(errs[0] / errs[1]) / np.log(10)
    assert 1.8 < rate < 2.2, f"eps->0 observed order {rate:.2f}, errors {errs}"


def test_angular_velocity_is_half_curl_of_velocity():
    X = rng.uniform(-1, 1, (12, 3))
    G = rng.normal(size=(12, 3))
    M = rng.normal(size=(12, 3))
    eps = rng.uniform(0.1, 0.3, 12)
    x = rng.uniform(-1, 1, (6, 3))
    _, W = velocities_at(x, X, G, M, eps, MU)
    h = 1e-5
    curl = np.zeros_like(W)
    J = np.zeros((len(x), 3, 3))                         # J[:, a, b] = du_a/dx_b
    for b in range(3):
        dx = np.zeros(3)
        dx[b] = h
        up, _ = velocities_at(x + dx, X, G, M, eps, MU)
        um, _ = velocities_at(x - dx, X, G, M, eps, MU)
        J[:, :, b] = (up - um) / (2 * h)
    curl[:, 0] = J[:, 2, 1] - J[:, 1, 2]
    curl[:, 1] = J[:, 0, 2] - J[:, 2, 0]
    curl[:, 2] = J[:, 1, 0] - J[:, 0, 1]
    err = np.abs(0.5 * curl - W).max() / np.abs(W).max()
    assert err < 1e-8, f"|W - curl(u)/2| / |W| = {err:.2e}"
    div = np.abs(J[:, 0, 0] + J[:, 1, 1] + J[:, 2, 2]).max() / np.abs(J).max()
    assert div < 1e-8, f"div u = {div:.2e}"


def test_linear_and_superposable():
    X = rng.uniform(-1, 1, (40, 3))
    G1, G2, M1, M2 = (rng.normal(size=(40, 3)) for _ in range(4))
    a, b = 0.7, -1.9
    U, W = velocities(X, a * G1 + b * G2, a * M1 + b * M2, 0.1, MU)
    U1, W1 = velocities(X, G1, M1, 0.1, MU)
    U2, W2 = velocities(X, G2, M2, 0.1, MU)
    assert np.abs(U - (a * U1 + b * U2)).max() < 1e-12 * np.abs(U).max()
    assert np.abs(W - (a * W1 + b * W2)).max() < 1e-12 * np.abs(W).max()
    U0, W0 = velocities(X, G1, None, 0.1, MU)
    Uz, Wz = velocities(X, G1, np.zeros_like(G1), 0.1, MU)
    assert np.array_equal(U0, Uz) and np.array_equal(W0, Wz)


def test_make_solver_interface_and_errors():
    s = make_solver("stokeslet", mu=MU, eps=0.1)
    X = rng.uniform(-1, 1, (10, 3))
    G = rng.normal(size=(10, 3))
    U, W = s.velocities(X, G, None)
    U2, W2 = velocities(X, G, None, 0.1, MU)
    assert np.array_equal(U, U2) and np.array_equal(W, W2)
    assert s.info().name == "stokeslet" and s.info().domain == "free"
    s.close()
    with pytest.raises(ValueError, match="unknown fluid solver 'nope'"):
        make_solver("nope", mu=MU, eps=0.1)
    with pytest.raises(ValueError, match="stokeslet"):
        make_solver("stokeslet", mu=MU, eps=0.1, box=3.0)
    with pytest.raises(ValueError, match="mu"):
        make_solver("stokeslet", mu=-1.0, eps=0.1)
    with pytest.raises(ValueError, match="eps"):
        velocities(X, G, None, np.full(9, 0.1), MU)
    with pytest.raises(ValueError, match="eps"):
        velocities(X, G, None, 0.0, MU)
    with pytest.raises(ValueError, match=r"G: expected 10 rows"):
        velocities(X, G[:5], None, 0.1, MU)
    bad = G.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="non-finite value at row 3"):
        velocities(X, bad, None, 0.1, MU)


def test_per_marker_eps_pair_rule():
    """ε_ik² = (ε_i² + ε_k²)/2 for a pair; equal widths reduce to the scalar case."""
    X = rng.uniform(-1, 1, (2, 3))
    e = np.array([0.1, 0.3])
    A = mobility_matrix(X, e, MU)
    e12 = np.sqrt(0.5 * (e[0] ** 2 + e[1] ** 2))
    B = mobility_matrix(X, e12, MU)
    # off-diagonal (0,1) translational block uses e12
    np.testing.assert_allclose(A[0:3, 3:6], B[0:3, 3:6], rtol=1e-14)
    assert np.allclose(A[0, 0], 1 / (4 * np.pi * MU * 0.1), rtol=1e-14)
