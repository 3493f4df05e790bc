"""IB delta kernels and the blob transform (docs/grid.md; docs/verification.md 'Grid solvers').

Reference values: moment conditions from Peskin (2002) and Bao, Kaye & Peskin (2016); the blob
transform against a direct radial quadrature of ψ_ε; hydrodynamic radii from docs/grid.md
(spectral solver: 4-point 1.313h, 6-point 1.5196h, Gaussian √π σ).
"""
import math

import numpy as np
import pytest
from scipy import integrate
from scipy.optimize import brentq

from ibsolver.fluids import kernels as K
from ibsolver.fluids import make_solver, spreading

HASIMOTO = 2.837297


@pytest.mark.parametrize("kernel", ["peskin4", "bkp6"])
def test_partition_and_moments(kernel):
    s = np.random.default_rng(3).random(200) * 7.0
    i0, w = K.stencil(kernel, s)
    d = s[:, None] - (i0[:, None] + np.arange(w.shape[1]))
    j = i0[:, None] + np.arange(w.shape[1])
    even = (w * (j % 2 == 0)).sum(1)
    err = {"sum": np.abs(w.sum(1) - 1).max(), "even": np.abs(even - 0.5).max(),
           "m1": np.abs((d * w).sum(1)).max()}
    if kernel == "peskin4":
        err["sq"] = np.abs((w**2).sum(1) - 3.0 / 8.0).max()
    else:
        err["m2"] = np.abs((d**2 * w).sum(1) - K.BKP6_K).max()
        err["m3"] = np.abs((d**3 * w).sum(1)).max()
        err["sq"] = np.abs((w**2).sum(1) - K.BKP6_SUM_SQUARES).max()
    assert max(err.values()) < 1e-13, err


def test_bkp6_is_smooth_and_matches_phi():
    # C³: the 4th divided difference stays bounded (a jump in a derivative of order ≤ 3 would
    # make the finite-difference third derivative jump at the integers)
    r = np.linspace(-3.2, 3.2, 6401)
    f = K.phi("bkp6", r)
    assert abs(f[np.argmin(np.abs(r))] - (0.5 - 2 * (K.BKP6_K - 0.5) / 8)) < 1e-14
    dr = r[1] - r[0]
    d3 = np.diff(f, 3) / dr**3
    assert np.abs(np.diff(d3)).max() < 0.1, np.abs(np.diff(d3)).max()
    assert np.abs(f[np.abs(r) >= 3.0]).max() == 0.0
    assert np.abs(f - f[::-1]).max() < 1e-14          # even
    # the stencil weights are the same function
    s = np.array([0.3, 5.77])
    i0, w = K.stencil("bkp6", s)
    d = s[:, None] - (i0[:, None] + np.arange(6))
    assert np.abs(K.phi("bkp6", d) - w).max() < 1e-15


def test_gaussian_partition():
    s = np.random.default_rng(0).random(50) * 3
    i0, w = K.stencil("gaussian", s, sigma=1.0)
    # Poisson summation: Σφ − 1 = 2 Σ_m exp(−2π²m²σ²) cos(2πm s) ~ 5.4e−9
    assert np.abs(w.sum(1) - 1).max() < 2 * 2 * math.exp(-2 * math.pi**2)


@pytest.mark.filterwarnings("ignore::scipy.integrate.IntegrationWarning")
@pytest.mark.parametrize("z", [0.0, 0.3, 1.0, 5.0, 25.0, 39.0])
def test_blob_transform_against_quadrature(z):
    # ψ̂(k) = ∫ ψ_ε(r) sin(kr)/(kr) 4π r² dr with ε = 1
    psi = lambda r: 15.0 / (8.0 * math.pi * (r * r + 1.0) ** 3.5)
    f = (lambda r: psi(r) * 4 * math.pi * r * r * (math.sin(z * r) / (z * r) if z > 0 else 1.0))
    ref, _ = integrate.quad(f, 0, np.inf, limit=2000, epsabs=1e-15, epsrel=1e-13) if z < 1 else \
        integrate.quad(lambda r: psi(r) * 4 * math.pi * r / z, 0, np.inf, weight="sin", wvar=z,
                       epsabs=1e-15, limlst=200)
    got = K.blob_hat(np.array([z]), 1.0)[0]
    assert abs(got - ref) < 1e-11 + 1e-9 * abs(ref), (got, ref)
    assert K.blob_hat(np.array([40.0]), 1.0)[0] < 1e-15


def test_spread_interpolate_adjoint():
    rng = np.random.default_rng(1)
    X = rng.random((7, 3)) * [3.0, 2.0, 2.5]
    F = rng.standard_normal((7, 2))
    h, n = (3.0 / 12, 2.0 / 10, 2.5 / 11), (12, 10, 11)
    for kernel in K.IB_KERNELS:
        for folds in [(None, None, None), (None, None, ("cell", -1.0)),
                      (None, None, ("node", -1.0))]:
            f = spreading.spread(X, F, h=h, n=n, kernel=kernel, shift=(0.5, 0, 0), folds=folds)
            g = rng.standard_normal(f.shape)
            J = spreading.interpolate(g, X, h=h, kernel=kernel, shift=(0.5, 0, 0), folds=folds)
            lhs = np.prod(h) * np.sum(f * g)
            rhs = np.sum(F * J)
            assert abs(lhs - rhs) < 1e-12 * (abs(lhs) + 1), (kernel, folds, lhs, rhs)
        # periodic spreading conserves the total force
        f = spreading.spread(X, F, h=h, n=n, kernel=kernel)
        tot = f.sum(axis=(1, 2, 3)) * np.prod(h)
        tol = 1e-12 if kernel != "gaussian" else 1e-7
        assert np.abs(tot - F.sum(0)).max() < tol


@pytest.mark.parametrize("kernel, RH, var_max", [("peskin4", 1.313, 2e-2), ("bkp6", 1.5196, 1e-3),
                                                 ("gaussian", math.sqrt(math.pi), 1e-4)])
def test_hydrodynamic_radius_spectral(kernel, RH, var_max):
    """R_H from the periodic self-mobility with Hasimoto's correction removed:
    M = (1 − 2.837297 a/L + 4.19 (a/L)³)/(6πμa), L = 32h; 12 random positions in a cell."""
    n, mu = 32, 1.0
    s = make_solver("fft", mu=mu, box=float(n), n=n, kernel=kernel)
    Xs = np.random.default_rng(0).random((12, 3)) + 5.0
    a = []
    for X in Xs:
        U, _ = s.velocities(X[None], np.array([[1.0, 0, 0]]))
        a.append(brentq(lambda r: (1 - HASIMOTO * r / n + 4.19 * (r / n) ** 3)
                        / (6 * math.pi * mu * r) - U[0, 0], 0.1, 10))
    a = np.array(a)
    assert abs(a.mean() - RH) < 1e-3 * RH, a.mean()
    assert np.ptp(a) / a.mean() < var_max, np.ptp(a) / a.mean()
