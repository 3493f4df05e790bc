"""Periodic FFT Stokes solver (docs/grid.md; docs/verification.md 'Grid solvers').

References are written out here in plain numpy, independently of the solver:
- a direct Fourier sum of periodic regularized Stokeslets/rotlets over all modes with
  ε|k| ≤ 40 (ψ̂ < 1e−15 beyond), which is exact to round-off;
- the free-space regularized Stokeslet/rotlet formulas of docs/model.md §1;
- Hasimoto's periodic self-mobility M = 1/(4πμε) − 2.837297/(6πμL) + ε²/(6μL³).
"""
import math

import numpy as np
import pytest

from ibsolver.fluids import make_solver, spreading
from ibsolver.fluids.kernels import blob_hat

HASIMOTO = 2.837297


def direct_fourier_sum(X, G, M, eps, L, mu, cut=40.0):
    """(U, W) at the markers: Σ over modes k ≠ 0, ε|k| ≤ cut, of the periodic blob solution."""
    mmax = int(cut / eps * L / (2 * np.pi))
    m = np.arange(-mmax, mmax + 1)
    K = np.stack(np.meshgrid(m, m, m, indexing="ij"), -1).reshape(-1, 3) * 2 * np.pi / L
    k2 = (K**2).sum(1)
    keep = (k2 > 0) & (np.sqrt(k2) * eps <= cut)
    K, k2 = K[keep], k2[keep]
    c = blob_hat(np.sqrt(k2), eps) / (mu * k2 * L**3)
    U, W = np.zeros_like(X), np.zeros_like(X)
    for i in range(len(X)):
        ph = (X[i] - X) @ K.T
        co, si = np.cos(ph) * c, np.sin(ph) * c
        Pg = G[:, None, :] - K[None] * ((G @ K.T) / k2)[:, :, None]
        U[i] = (co[:, :, None] * Pg).sum((0, 1)) \
            - 0.5 * (si[:, :, None] * np.cross(K[None], M[:, None, :])).sum((0, 1))
        W[i] = -0.5 * (si[:, :, None] * np.cross(K[None], G[:, None, :])).sum((0, 1)) \
            + 0.25 * (co[:, :, None] * (k2[None, :, None] * M[:, None, :]
                                        - K[None] * (M @ K.T)[:, :, None])).sum((0, 1))
    return U, W


def free_space(T, X, G, M, eps, mu):
    """docs/model.md §1, plain numpy."""
    U, W = np.zeros_like(T), np.zeros_like(T)
    for i, x in enumerate(T):
        r = x - X
        r2 = (r**2).sum(1)
        R = np.sqrt(r2 + eps**2)
        H1, H2 = (r2 + 2 * eps**2) / (8 * np.pi * R**3), 1 / (8 * np.pi * R**3)
        Q = (2 * r2 + 5 * eps**2) / (8 * np.pi * R**5)
        D1 = (10 * eps**4 - 7 * eps**2 * r2 - 2 * r2**2) / (8 * np.pi * R**7)
        D2 = (21 * eps**2 + 6 * r2) / (8 * np.pi * R**7)
        U[i] = (H1[:, None] * G + H2[:, None] * (G * r).sum(1)[:, None] * r
                + 0.5 * Q[:, None] * np.cross(M, r)).sum(0) / mu
        W[i] = (0.5 * Q[:, None] * np.cross(G, r) + 0.25 * D1[:, None] * M
                + 0.25 * D2[:, None] * (M * r).sum(1)[:, None] * r).sum(0) / mu
    return U, W


def rel(a, b):
    return np.abs(a - b).max() / np.abs(b).max()


@pytest.fixture(scope="module")
def config():
    rng = np.random.default_rng(1)
    X = rng.random((6, 3))
    G = rng.standard_normal((6, 3))
    M = 0.1 * rng.standard_normal((6, 3))
    return X, G, M


METHODS = ["direct"] + (["finufft"] if spreading.have_finufft() else [])


@pytest.mark.parametrize("method", METHODS)
def test_blob_matches_direct_fourier_sum(config, method):
    """ε/h = 13: truncation below round-off, so agreement to 1e−12 (measured 1.1e−13)."""
    X, G, M = config
    L, eps, mu, n = 1.0, 0.25, 1.3, 52
    Ur, Wr = direct_fourier_sum(X, G, M, eps, L, mu)
    s = make_solver("fft", mu=mu, eps=eps, box=L, n=n, nufft=method, nufft_tol=1e-14)
    U, W = s.velocities(X, G, M)
    assert rel(U, Ur) < 1e-12 and rel(W, Wr) < 1e-12, (rel(U, Ur), rel(W, Wr))
    # the same at passive targets (velocities_at) and with M = None
    T = np.random.default_rng(5).random((3, 3)) * 2 - 0.5
    Ut, Wt = s.velocities_at(T, X, G, None)
    Ur2, Wr2 = direct_fourier_sum(np.vstack([T, X]), np.vstack([0 * T, G]),
                                  np.zeros((len(T) + len(X), 3)), eps, L, mu)
    assert rel(Ut, Ur2[:3]) < 1e-12 and rel(Wt, Wr2[:3]) < 1e-12


def test_blob_truncation_error_at_eps_over_h_4():
    """docs/grid.md: self-mobility truncation error 1.4e−5 at ε/h = 4 (relative to 1/(4πμε))."""
    X, G = np.array([[0.3, 0.2, 0.7]]), np.array([[1.0, 0.0, 0.0]])
    L, eps, mu = 1.0, 0.125, 1.0
    exact = make_solver("fft", mu=mu, eps=eps, box=L, n=108, nufft="direct").velocities(X, G)[0]
    coarse = make_solver("fft", mu=mu, eps=eps, box=L, n=32, nufft="direct").velocities(X, G)[0]
    err = (exact[0, 0] - coarse[0, 0]) * 4 * math.pi * mu * eps
    assert 0.9e-5 < err < 2.0e-5, err


def test_hasimoto_coefficient():
    """Single blob, ε/L = 1/16, ε/h = 8: the 1/L coefficient is 2.837297 to three digits."""
    mu, eps, L = 1.0, 1.0, 16.0
    s = make_solver("fft", mu=mu, eps=eps, box=L, n=128, nufft="direct")
    U, W = s.velocities(np.array([[1.0, 2.0, 3.0]]), np.array([[1.0, 0.0, 0.0]]),
                        np.array([[0.0, 0.0, 1.0]]))
    c = (1 / (4 * math.pi * mu * eps) + eps**2 / (6 * mu * L**3) - U[0, 0]) * 6 * math.pi * mu * L
    assert abs(c - HASIMOTO) < 5e-4, c
    # rotational: w_per = 5m/(16πμε³) − m/(6μL³), no 1/L term
    w_exp = 5 / (16 * math.pi * mu * eps**3) - 1 / (6 * mu * L**3)
    assert abs(W[0, 2] - w_exp) < 1e-6 * w_exp, (W[0, 2], w_exp)
    assert np.abs(U[0, 1:]).max() < 1e-15 and np.abs(W[0, :2]).max() < 1e-15


def test_force_and_torque_free_cluster_matches_free_space():
    """D/L = 0.1, ε/L = 0.05 force- and torque-free: the design notes measured 7.8e−4 (u), 3e−6 (w)
    for its configuration; the remainder is O(D²ε/L³)."""
    rng = np.random.default_rng(0)
    mu, eps, L, n = 1.0, 1.0, 20.0, 80      # ε/h = 4: truncation 1.4e−5
    X = rng.random((8, 3)) * 2.0 + 5.0
    G = rng.standard_normal((8, 3))
    G -= G.mean(0)
    M = rng.standard_normal((8, 3))
    M -= M.mean(0) + np.cross(X, G).sum(0) / len(X)        # zero total torque about 0
    s = make_solver("fft", mu=mu, eps=eps, box=L, n=n)
    U, W = s.velocities(X, G, M)
    Uf, Wf = free_space(X, X, G, M, eps, mu)
    eu, ew = rel(U, Uf), rel(W, Wf)
    assert 1e-5 < eu < 5e-3 and ew < 1e-3, (eu, ew)


@pytest.mark.parametrize("kernel", ["blob", "peskin4", "bkp6", "gaussian"])
def test_mobility_symmetric_and_linear(kernel):
    rng = np.random.default_rng(2)
    X = rng.random((4, 3)) * 6.0
    s = make_solver("fft", mu=0.7, eps=1.0, box=8.0, n=(16, 16, 20), kernel=kernel)
    N = len(X)
    Mob = np.zeros((6 * N, 6 * N))
    for c in range(6 * N):
        e = np.zeros(6 * N)
        e[c] = 1.0
        GM = e.reshape(2, N, 3)
        U, W = s.velocities(X, GM[0], GM[1])
        Mob[:, c] = np.concatenate([U.ravel(), W.ravel()])
    asym = np.abs(Mob - Mob.T).max() / np.abs(Mob).max()
    assert asym < 1e-12, asym
    ev = np.linalg.eigvalsh(0.5 * (Mob + Mob.T))
    assert ev.min() > -1e-12 * ev.max(), ev.min()


def test_bad_settings():
    with pytest.raises(ValueError):
        make_solver("fft", mu=1.0, eps=1.0, box=1.0, n=8, kernel="cosine")
    with pytest.raises(ValueError):
        make_solver("fft", mu=1.0, box=1.0, n=8)                 # blob without eps
    with pytest.raises(ValueError):
        make_solver("fft", mu=1.0, eps=0.1, box=1.0, n=8, wall="z")
    with pytest.raises(ValueError):
        make_solver("fft", mu=1.0, eps=[0.1, 0.2], box=1.0, n=8)   # blob: one width only
    # IB kernels ignore ε and accept per-marker values (recorded as (min, max))
    s = make_solver("fft", mu=1.0, eps=[0.1, 0.2], box=1.0, n=8, kernel="peskin4")
    assert s.info().options["eps"] == (0.1, 0.2)
    with pytest.raises(ValueError):
        make_solver("fft", mu=1.0, eps=0.1, box=(1.0, 2.0), n=8)


@pytest.mark.slow
def test_cross_check_box_rate():
    """Force/torque-free capsule + helix (tests/convergence/cross_check.py): the U difference
    to free space falls as L⁻³ (measured slope −3.12 over L = 2 … 4 at ε/h = 4)."""
    import os
    import sys
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "convergence"))
    import cross_check as cc
    from ibsolver.fluids.stokeslet import velocities as free_velocities
    X, G, M, nb, D, eps = cc.configuration()
    Uf, _ = free_velocities(X, G, M, eps, 1.0)
    errs = []
    Ls = (2.0, 2.5, 3.0)
    for L in Ls:
        U, _, _ = cc.grid_uw(X, G, M, eps, L, int(round(L / eps * 4 / 2)) * 2)
        errs.append(rel(U, Uf))
    slope = np.polyfit(np.log(Ls), np.log(errs), 1)[0]
    assert -3.6 < slope < -2.6, (errs, slope)
