"""Staggered (MAC) Stokes solver with PETSc (docs/grid.md; docs/verification.md 'Grid solvers').

Exact references: the closed-form discrete solution of a single Fourier mode (modified
wavenumbers d = (2/h) sin(kh/2) at each component's staggered location), the FFT-diagonalised
MAC system, plane Poiseuille flow (discrete error exactly g h²/(8μ) with the ghost u_g = −u₀),
and manufactured smooth solutions for the observed order.
"""
import math

import numpy as np
import pytest
from scipy.optimize import brentq

pytest.importorskip("petsc4py")
from petsc4py import PETSc  # noqa: E402

from ibsolver.fluids import make_solver  # noqa: E402
from ibsolver.fluids.mac import (FACE_SHIFT, edge_curl, face_curl_T,  # noqa: E402
                                 mac_fft_solve)

HASIMOTO = 2.837297


def face_coords(c, n, h):
    return np.meshgrid(*[(np.arange(n[d]) + FACE_SHIFT[c][d]) * h[d] for d in range(3)],
                       indexing="ij")


def single_mode(n, L, mu, m=(1, 2, -1), a=(0.3, -1.0, 0.7), phase=0.4):
    """Forcing g_c = Re[a_c e^{i(k·x + φ)}] at the faces and its closed-form discrete solution
    u_c = Re[ũ_c e^{i(k·x_c + φ)}], ũ = (I − d dᵀ/|d|²) a/(μ|d|²) (docs/grid.md)."""
    h = tuple(L[d] / n[d] for d in range(3))
    k = np.array([2 * np.pi * m[d] / L[d] for d in range(3)])
    dd = np.array([2 / h[d] * np.sin(k[d] * h[d] / 2) for d in range(3)])
    a = np.asarray(a, float)
    ut = (a - dd * (dd @ a) / (dd @ dd)) / (mu * (dd @ dd))
    uc = (a - k * (k @ a) / (k @ k)) / (mu * (k @ k))              # continuous solution
    g, ud, ucont = (np.zeros((3,) + tuple(n)) for _ in range(3))
    for c in range(3):
        x = face_coords(c, n, h)
        ph = k[0] * x[0] + k[1] * x[1] + k[2] * x[2] + phase
        g[c] = a[c] * np.cos(ph)
        ud[c] = ut[c] * np.cos(ph)
        ucont[c] = uc[c] * np.cos(ph)
    return h, g, ud, ucont


def test_manufactured_single_mode_exact_and_krylov():
    n, L, mu = (12, 10, 14), (1.0, 0.8, 1.3), 0.9
    h, g, ud, _ = single_mode(n, L, mu)
    u_fft, _ = mac_fft_solve(g, h, mu)
    err_fft = np.abs(u_fft - ud).max() / np.abs(ud).max()
    assert err_fft < 1e-13, err_fft
    s = make_solver("mac", kernel="peskin4", mu=mu, box=L, n=n, petsc={"ksp_rtol": 1e-13})
    u = s.solve_grid(g)
    err = np.abs(u - ud).max() / np.abs(ud).max()
    assert err < 1e-12, err
    assert s.last_iterations <= 15, s.last_iterations


def test_second_order_periodic():
    mu, L = 1.0, (1.0, 1.0, 1.0)
    errs = []
    Ns = (8, 16, 32)
    for N in Ns:
        h, g, _, uc = single_mode((N, N, N), L, mu)
        u, _ = mac_fft_solve(g, h, mu)
        errs.append(np.abs(u - uc).max())
    order = np.polyfit(np.log(Ns), np.log(errs), 1)[0]
    assert -2.1 < order < -1.9, (errs, order)


@pytest.mark.parametrize("n, box", [((16, 16, 16), 1.0), ((16, 12, 20), (1.0, 0.9, 1.1))])
def test_krylov_equals_fft_mac_and_iterations(n, box):
    rng = np.random.default_rng(4)
    mu = 2.0
    s = make_solver("mac", kernel="peskin4", mu=mu, box=box, n=n, petsc={"ksp_rtol": 1e-12})
    g = rng.standard_normal((3,) + n)
    u = s.solve_grid(g)
    ue, _ = mac_fft_solve(g, s.opts.h, mu)
    err = np.abs(u - ue).max() / np.abs(ue).max()
    assert err < 1e-10, err
    assert s.last_iterations <= 12, s.last_iterations


def test_iterations_flat_in_N():
    """Default options (rtol 1e−10): iteration counts for N = 16, 32 (docs/grid.md: 7–8)."""
    its = []
    rng = np.random.default_rng(0)
    for N in (16, 32):
        s = make_solver("mac", kernel="peskin4", mu=1.0, box=1.0, n=N)
        s.solve_grid(rng.standard_normal((3, N, N, N)))
        its.append(s.last_iterations)
        s.close()
    assert max(its) <= 10 and abs(its[1] - its[0]) <= 2, its


def test_null_space():
    s = make_solver("mac", kernel="peskin4", mu=1.0, box=1.0, n=8)
    vecs = s.nullspace.getVecs()
    assert len(vecs) == 4
    y = s.A.createVecLeft()
    for v in vecs:
        s.A.mult(v, y)
        assert y.norm() < 1e-12
    assert s.nullspace.test(s.A)
    w = make_solver("mac", kernel="peskin4", mu=1.0, box=1.0, n=8, walls="z")
    vw = w.nullspace.getVecs()
    assert len(vw) == 1 and np.abs(vw[0].getArray()[:3]).max() == 0.0
    assert w.nullspace.test(w.A)


def test_options_database():
    s = make_solver("mac", kernel="peskin4", mu=1.0, box=1.0, n=8)
    assert s.ksp.getType() == "fgmres" and s.ksp.getPC().getType() == "fieldsplit"
    sub = s.ksp.getPC().getFieldSplitSubKSP()
    assert sub[0].getPC().getType() == "hypre" and sub[0].getType() == "preonly"
    assert abs(s.ksp.getTolerances()[0] - 1e-10) < 1e-20
    # the case-file dict overrides the defaults ...
    s2 = make_solver("mac", kernel="peskin4", mu=1.0, box=1.0, n=8,
                     petsc={"ksp_type": "gmres", "ksp_rtol": 1e-6})
    assert s2.ksp.getType() == "gmres" and abs(s2.ksp.getTolerances()[0] - 1e-6) < 1e-20
    # ... and the command line (options already in the database) overrides the dict
    db = PETSc.Options()
    db.setValue("mac_ksp_type", "bcgs")
    try:
        s3 = make_solver("mac", kernel="peskin4", mu=1.0, box=1.0, n=8, petsc={"ksp_type": "gmres"})
        assert s3.ksp.getType() == "bcgs"
    finally:
        db.delValue("mac_ksp_type")
    # inserted options do not leak into the next solver
    assert not db.hasName("mac_ksp_type") and not db.hasName("mac_pc_type")
    with pytest.raises(ValueError):
        make_solver("mac", mu=1.0, box=1.0, n=8, kernel="blob")
    with pytest.raises(ValueError):
        make_solver("mac", kernel="peskin4", mu=1.0, box=1.0, n=8, walls="x")
    with pytest.raises(ValueError):
        make_solver("mac", kernel="peskin4", mu=1.0, box=1.0, n=8, bogus=1)


def test_one_kernel_default_from_python_and_case_files():
    """make_solver("mac") without a kernel is the regularized Stokeslet, as [fluid] kernel of a
    case file is on every backend (one default: fluids/base.DEFAULT_KERNEL). Checked on the
    physics: it matches the spectral periodic blob of the FFT solver to the MAC far part's
    O((h/ξ)²) (tests/test_ewald.py: 7e−3 at h = L/48), which peskin4 on that grid does not."""
    import dataclasses

    from ibsolver.fluids.base import DEFAULT_KERNEL, settings_class
    from ibsolver.params import FLUID_BACKENDS, FluidParams
    defaults = {b: next(f.default for f in dataclasses.fields(settings_class(b)) if f.name == "kernel")
                for b in FLUID_BACKENDS}
    assert set(defaults.values()) == {DEFAULT_KERNEL} == {FluidParams().kernel} == {"blob"}
    case = FluidParams(solver="mac", mac={"box": 8.0, "n": 48}).solver_settings()
    L, eps, mu = 8.0, 0.2, 1.0
    rng = np.random.default_rng(3)
    X = L / 2 + rng.uniform(-2.0, 2.0, (30, 3))
    G, M = rng.standard_normal((2, 30, 3))
    ref, _ = make_solver("fft", mu=mu, eps=eps, box=L, n=64, ewald_xi=0.5,
                         ewald_tol=1e-8).velocities(X, G, M)
    kw = dict(mu=mu, eps=eps, box=L, n=48, linear_solver="fft")
    s = make_solver("mac", **kw, ewald_xi=0.5, ewald_tol=1e-8)
    assert s.info().options["kernel"] == case["kernel"] == "blob"
    U, _ = s.velocities(X, G, M)
    Up, _ = make_solver("mac", **kw, kernel="peskin4").velocities(X, G, M)
    err = np.linalg.norm(U - ref) / np.linalg.norm(ref)
    err_p = np.linalg.norm(Up - ref) / np.linalg.norm(ref)
    assert err < 2e-2 and err_p > 5 * err, (err, err_p)
    with pytest.raises(ValueError, match="kernel: 'blob' on the MAC grid is for the periodic"):
        make_solver("mac", mu=mu, eps=eps, box=L, n=16, walls="z")   # walls need an IB kernel


@pytest.mark.parametrize("kernel, RH, var_max", [("peskin4", 1.2545, 2e-2), ("bkp6", 1.468, 1e-3)])
def test_hydrodynamic_radius_mac(kernel, RH, var_max):
    """Exact periodic MAC solve, L = 32h, 12 random positions; Hasimoto-corrected R_H."""
    n, mu = 32, 1.0
    s = make_solver("mac", mu=mu, box=float(n), n=n, kernel=kernel, linear_solver="fft")
    a = []
    for X in np.random.default_rng(0).random((12, 3)) + 5.0:
        U, _ = s.velocities(X[None], np.array([[1.0, 0.0, 0.0]]))
        a.append(brentq(lambda r: (1 - HASIMOTO * r / n + 4.19 * (r / n) ** 3)
                        / (6 * math.pi * mu * r) - U[0, 0], 0.1, 10))
    a = np.array(a)
    assert abs(a.mean() - RH) < 1e-3 * RH, a.mean()
    assert np.ptp(a) / a.mean() < var_max, np.ptp(a) / a.mean()


def _mobility(s, X):
    N = len(X)
    Mob = np.zeros((6 * N, 6 * N))
    for c in range(6 * N):
        e = np.zeros(6 * N)
        e[c] = 1.0
        GM = e.reshape(2, N, 3)
        U, W = s.velocities(X, GM[0], GM[1])
        Mob[:, c] = np.concatenate([U.ravel(), W.ravel()])
    return Mob


@pytest.mark.parametrize("walls", [None, "z"])
def test_mobility_symmetric_positive(walls):
    X = np.random.default_rng(2).random((3, 3)) * [8.0, 8.0, 7.0] + [0, 0, 0.4]
    s = make_solver("mac", mu=0.8, box=8.0, n=(16, 16, 20), kernel="bkp6", walls=walls,
                    petsc={"ksp_rtol": 1e-12})
    Mob = _mobility(s, X)
    asym = np.abs(Mob - Mob.T).max() / np.abs(Mob).max()
    assert asym < 1e-10, asym
    ev = np.linalg.eigvalsh(0.5 * (Mob + Mob.T))
    assert ev.min() > 0, ev.min()


def test_curl_adjoint_with_walls():
    rng = np.random.default_rng(0)
    n1, n2, m = 5, 4, 6
    h = (0.7, 0.5, 0.3)
    u, v, w = (rng.standard_normal((n1, n2, m)) for _ in range(3))
    w[:, :, 0] = 0.0                                    # wall face
    pad = [np.concatenate([-a[:, :, :1], a, -a[:, :, -1:]], axis=2) for a in (u, v)]
    pad.append(np.concatenate([np.zeros((n1, n2, 1)), w, np.zeros((n1, n2, 1))], axis=2))
    ox, oy, oz = edge_curl(*pad, h, top_ghost=True)
    tx, ty = rng.standard_normal((n1, n2, m + 1)), rng.standard_normal((n1, n2, m + 1))
    tz = rng.standard_normal((n1, n2, m))
    gx, gy, gz = face_curl_T(tx, ty, tz, h, m, wall_lo=True, wall_hi=True)
    lhs = (ox * tx).sum() + (oy * ty).sum() + (oz * tz).sum()
    rhs = (u * gx).sum() + (v * gy).sum() + (w * gz).sum()
    assert abs(lhs - rhs) < 1e-12 * abs(lhs), (lhs, rhs)
    # discretely divergence-free torque forcing in the interior cells (the cells touching a
    # wall are not: the ghost rule u₋₁ = −u₀ breaks curl∘grad = 0 there; the solve projects)
    div = (np.roll(gx, -1, 0) - gx) / h[0] + (np.roll(gy, -1, 1) - gy) / h[1] \
        + (np.concatenate([gz[:, :, 1:], np.zeros((n1, n2, 1))], 2) - gz) / h[2]
    assert np.abs(div[:, :, 1:-1]).max() < 1e-11 * np.abs(gx).max() / h[0]


def test_angular_velocity_is_half_curl():
    """u = (sin(bz), 0, 0) on faces: ω_y = ½ b cos(bz). The centred difference multiplies it by
    sinc(bh/2) and BKP6 interpolation by φ̂(bh) = 1 − K(bh)²/2 + O((bh)⁴), K = 0.714."""
    from ibsolver.fluids.kernels import BKP6_K
    from ibsolver.fluids import spreading as S
    from ibsolver.fluids.mac import EDGE_SHIFT
    N, L = 32, 1.0
    h = (L / N,) * 3
    b = 2 * np.pi / L
    x = face_coords(0, (N, N, N), h)
    u = np.stack([np.sin(b * x[2]), 0 * x[2], 0 * x[2]])
    pad = [np.concatenate([a[:, :, -1:], a], axis=2) for a in u]
    ox, oy, oz = edge_curl(*pad, h)
    T = np.random.default_rng(1).random((5, 3))
    wy = 0.5 * S.interpolate(oy[None], T, h=h, kernel="bkp6", shift=EDGE_SHIFT[1])[:, 0]
    bh = b * h[2]
    pred = 0.5 * b * np.cos(b * T[:, 2]) * np.sin(bh / 2) / (bh / 2) * (1 - BKP6_K * bh**2 / 2)
    assert np.abs(wy - pred).max() < 1e-4 * 0.5 * b, np.abs(wy - pred).max() / (0.5 * b)
    assert np.abs(ox).max() < 1e-12 and np.abs(oz).max() < 1e-12


def test_poiseuille_walls():
    """Uniform g_x between walls at z = 0, H: u = g z(H − z)/(2μ); with the ghost u_g = −u₀
    the discrete solution is the exact one shifted by exactly +g h²/(8μ) (docs/grid.md: the
    parabola + c satisfies the interior equations; the ghost rule fixes c = g h²/(8μ))."""
    n, L, mu, gx = (6, 6, 16), (1.0, 1.0, 2.0), 0.7, 3.0
    s = make_solver("mac", kernel="peskin4", mu=mu, box=L, n=n, walls="z",
                    petsc={"ksp_rtol": 1e-13})
    g = np.zeros((3,) + n)
    g[0] = gx
    u = s.solve_grid(g)
    hz = L[2] / n[2]
    z = (np.arange(n[2]) + 0.5) * hz
    exact = gx * z * (L[2] - z) / (2 * mu)
    diff = u[0] - exact[None, None, :]
    assert np.abs(diff - gx * hz**2 / (8 * mu)).max() < 1e-10, diff[0, 0]
    assert np.abs(u[1:]).max() < 1e-10
    assert s.last_iterations <= 15, s.last_iterations


def test_manufactured_walls_second_order():
    """u = ∂ψ/∂z, w = −∂ψ/∂x, ψ = sin(ax) sin²(πz/H) (no-slip, divergence-free), p = 0,
    g = −μΔu; max face error at N = 8, 16, 32 should fall at order ≈ 2 (design estimate: 1.94–2.01)."""
    mu, L = 1.0, (1.0, 1.0, 1.0)
    a, b = 2 * np.pi / L[0], 2 * np.pi / L[2]

    def fields(x, z):
        u = np.sin(a * x) * (np.pi / L[2]) * np.sin(b * z)
        w = -(a / 2) * np.cos(a * x) * (1 - np.cos(b * z))
        gu = mu * (a * a + b * b) * u
        gw = -mu * (-(a / 2)) * (-a * a * np.cos(a * x) * (1 - np.cos(b * z))
                                 + np.cos(a * x) * b * b * np.cos(b * z))
        return u, w, gu, gw

    errs, its = [], []
    Ns = (8, 16, 32)
    for N in Ns:
        n = (N, 6, N)
        h = tuple(L[d] / n[d] for d in range(3))
        s = make_solver("mac", kernel="peskin4", mu=mu, box=L, n=n, walls="z",
                        petsc={"ksp_rtol": 1e-12})
        xu = face_coords(0, n, h)
        xw = face_coords(2, n, h)
        ue, _, gu, _ = fields(xu[0], xu[2])
        _, we, _, gw = fields(xw[0], xw[2])
        g = np.stack([gu, np.zeros(n), gw])
        g[2][:, :, 0] = 0.0
        U = s.solve_grid(g)
        errs.append(max(np.abs(U[0] - ue).max(), np.abs(U[2] - we).max()))
        its.append(s.last_iterations)
        s.close()
    order = -np.polyfit(np.log(Ns), np.log(errs), 1)[0]
    assert 1.85 < order < 2.15, (errs, order)
    assert max(its) <= 20, its


def test_zero_velocity_on_walls():
    X = np.array([[0.3, 0.4, 0.12], [0.6, 0.5, 0.8]])
    G = np.array([[1.0, -0.5, 0.3], [0.2, 0.1, -1.0]])
    M = np.array([[0.1, 0.2, 0.3], [-0.2, 0.0, 0.1]])
    s = make_solver("mac", mu=1.0, box=1.0, n=16, walls="z", kernel="peskin4",
                    petsc={"ksp_rtol": 1e-12})
    T = np.array([[0.1, 0.2, 0.0], [0.7, 0.3, 0.0], [0.5, 0.5, 1.0]])
    U, _ = s.velocities_at(T, X, G, M)
    U0, _ = s.velocities(X, G, M)
    assert np.abs(U).max() < 1e-12 * np.abs(U0).max(), np.abs(U).max()


@pytest.mark.slow
def test_near_wall_self_mobility():
    """BKP6 marker (R_H = 1.468h) at height H in a 48h channel, 48h periodic laterally.
    Perpendicular: (M0 − M)/(3/(16πμH)) against the single-wall series 1 − (4/9)(a/H)²
    [Lorentz/Brenner: M/M0 = 1 − 9/8 (a/H) + 1/2 (a/H)³]; measured 0.886, 0.933, 0.971 at
    H = 3h, 4h, 6h vs series 0.893, 0.940, 0.973. Parallel: the channel's mean flow
    (a net force in a laterally periodic channel) and the far wall pull the ratio below 1
    (measured 0.946, 0.952, 0.922): asserted only loosely."""
    mu, a, N = 1.0, 1.468, 48
    s = make_solver("mac", mu=mu, box=float(N), n=N, kernel="bkp6", walls="z",
                    petsc={"ksp_rtol": 1e-10})
    M0 = 1 / (6 * math.pi * mu * a)
    for H in (3.0, 4.0, 6.0):
        X = np.array([[24.3, 24.6, H]])
        Up, _ = s.velocities(X, np.array([[0.0, 0.0, 1.0]]))
        Ux, _ = s.velocities(X, np.array([[1.0, 0.0, 0.0]]))
        perp = (M0 - Up[0, 2]) / (3 / (16 * math.pi * mu * H))
        par = (M0 - Ux[0, 0]) / (3 / (32 * math.pi * mu * H))
        series = 1 - (4 / 9) * (a / H) ** 2
        assert abs(perp - series) < 0.02, (H, perp, series)
        assert 0.85 < par < 1.05, (H, par)


@pytest.mark.slow
def test_iterations_flat_to_64():
    """Default options: 6–7 (periodic) and 11 (walls) iterations from 16³ to 64³ (measured;
    96³ gave 7 and 11 as well, see docs/grid.md)."""
    rng = np.random.default_rng(0)
    for walls, hi in ((None, 9), ("z", 14)):
        its = []
        for N in (16, 32, 64):
            s = make_solver("mac", kernel="peskin4", mu=1.0, box=1.0, n=N, walls=walls)
            s.solve_grid(rng.standard_normal((3, N, N, N)))
            its.append(s.last_iterations)
            s.close()
        assert max(its) <= hi and max(its) - min(its) <= 2, (walls, its)


@pytest.mark.parametrize("kernel, wall_err", [("peskin4", 0.0625), ("bkp6", 0.0759)])
def test_angular_velocity_poiseuille_walls(kernel, wall_err):
    """Poiseuille between walls: ω_y = ½ u'(z) = g(H − 2z)/(4μ) is linear, so interpolation is
    exact (to the solve) farther than the kernel's half-width from a wall. Within it, the even
    fold of the edge values (kernel reaching through the wall) gives an O(h) error, largest on
    the wall: measured 6.25e−2 (peskin4) and 7.59e−2 (bkp6) of max|ω| at h = H/16."""
    n, L, mu, gx = (8, 8, 16), (1.0, 1.0, 2.0), 0.7, 3.0
    s = make_solver("mac", mu=mu, box=L, n=n, walls="z", kernel=kernel,
                    petsc={"ksp_rtol": 1e-13})
    g = np.zeros((3,) + n)
    g[0] = gx
    u = s.solve_grid(g)
    z = np.linspace(0, L[2], 33)
    T = np.stack([0.3 + 0 * z, 0.4 + 0 * z, z], 1)
    wy = s._interpolate_uw(u, T)[:, 4]
    exact = gx * (L[2] - 2 * z) / (4 * mu)
    err = np.abs(wy - exact) / np.abs(exact).max()
    half = {"peskin4": 2, "bkp6": 3}[kernel] * L[2] / n[2]
    interior = (z >= half) & (z <= L[2] - half)
    assert err[interior].max() < 1e-10, err[interior].max()
    assert abs(err.max() - wall_err) < 2e-3, err.max()


# ------------------------------------------------------------------ the blob route's mode shares
def test_fourier_sums_range_equal_the_full_sums():
    """One rank's share of the modes (a box of consecutive m, spreading.fourier_sums_range and
    its adjoint) equals the full mode set's direct sums there (a separate code path: FFT
    order, no modulation), for FINUFFT and the direct sum; empty boxes give zeros."""
    from ibsolver.fluids import spreading as sp
    rng = np.random.default_rng(5)
    box, n = (3.0, 4.0, 5.0), (8, 7, 6)
    X = rng.uniform(-4.0, 9.0, (9, 3))                       # outside the box too
    C = rng.standard_normal((9, 4))
    full = sp.fourier_sums(X, C, box, n, method="direct")    # FFT order
    F = rng.standard_normal((4,) + n) + 1j * rng.standard_normal((4,) + n)
    for start, count in [((-4, 0, -3), (8, 4, 6)), ((-1, -3, 1), (3, 2, 2)), ((2, 1, -2), (1, 3, 4))]:
        idx = [np.arange(start[d], start[d] + count[d]) % n[d] for d in range(3)]  # FFT order
        ref = full[np.ix_(range(4), *idx)]
        sub = F[np.ix_(range(4), *idx)]
        mask = np.zeros(n, bool)
        mask[np.ix_(*idx)] = True
        ref_eval = sp.fourier_eval(F * mask, X, box, method="direct")
        for method in ("finufft", "direct"):
            S = sp.fourier_sums_range(X, C, box, start, count, method=method, tol=1e-14)
            assert np.abs(S - ref).max() < 1e-12 * np.abs(full).max(), method
            u = sp.fourier_eval_range(sub, X, box, start, method=method, tol=1e-14)
            assert np.abs(u - ref_eval).max() < 1e-12 * np.abs(ref_eval).max(), method
    assert not sp.fourier_sums_range(X, C, box, (0, 0, 0), (8, 0, 6)).any()
    assert not sp.fourier_eval_range(np.zeros((4, 8, 0, 6)), X, box, (0, 0, 0)).any()
    with pytest.raises(ValueError, match="method"):
        sp.fourier_sums_range(X, C, box, (0, 0, 0), (8, 0, 6), method="fft")


def _blob_markers():
    rng = np.random.default_rng(0)
    X = rng.random((14, 3)) * 8.0
    X[:3] = [[0.05, 7.97, 3.0], [7.9, 0.1, 7.95], [-0.1, 8.2, 16.3]]   # across the boundary
    G, M = rng.standard_normal((2, 14, 3))
    return X, G, M


@pytest.mark.parametrize("backend", ["slab", "dmstag"])
@pytest.mark.parametrize("n", [(24, 24, 24), (20, 18, 15)])
def test_blob_route_distributed_transforms_on_one_process(monkeypatch, n, backend):
    """The mpi4py-fft route (the one several ranks take; on DMStag with its slab ↔ box
    scatter), forced onto one process, gives the slab backend's numpy route's velocities:
    forces and torques, and forces alone."""
    pytest.importorskip("mpi4py_fft")
    from ibsolver.fluids import mac
    X, G, M = _blob_markers()
    kw = dict(mu=0.8, eps=0.3, box=8.0, n=n, kernel="blob", ewald_tol=1e-6,
              petsc={"ksp_rtol": 1e-12})
    ref = make_solver("mac", **kw)
    assert ref._pfft is None            # one process: numpy's transforms of the whole grid
    monkeypatch.setattr(mac, "_use_pfft", lambda size, nz: True)
    s = make_solver("mac", backend=backend, **kw)
    assert s._pfft is not None
    for MM in (M, None):
        a, b = ref.velocities(X, G, MM), s.velocities(X, G, MM)
        for x, y in zip(a, b):
            assert np.abs(x - y).max() < 1e-12 * np.abs(x).max()
    ref.close()
    s.close()


def test_blob_route_one_process_is_the_global_pipeline():
    """On one process the blob route is, bit for bit, the global pipeline (docs/grid.md):
    type-1 sums, the far symbol and half-cell phase, an inverse FFT, the exact MAC solve, the
    FFT back with the adjoint phase, ½ i k × û, type-2 evaluation and the near part."""
    from ibsolver.fluids import ewald as ew
    from ibsolver.fluids import spreading as sp
    from ibsolver.fluids.mac import _blob_modes, _curl_half
    X, G, M = _blob_markers()
    L, n, eps, mu = 8.0, (20, 18, 16), 0.3, 0.8
    s = make_solver("mac", mu=mu, eps=eps, box=L, n=n, kernel="blob", ewald_tol=1e-6,
                    linear_solver="fft")
    U, W = s.velocities(X, G, M)
    o = s.opts
    k, sym, mask, phase = _blob_modes(o.box, n, o.h, eps, s._near)
    S = sp.fourier_sums_real(X, np.concatenate([G, M], 1), o.box, n, tol=1e-13)
    gh = S[:3] + _curl_half(k, S[3:])
    N = float(np.prod(n))
    g = np.stack([np.fft.ifftn(gh[c] * sym * phase[c]).real * N for c in range(3)])
    u, _ = mac_fft_solve(g, o.h, mu)
    uh = np.stack([np.fft.fftn(u[c]) / N * np.conj(phase[c]) * mask for c in range(3)])
    out = sp.fourier_eval_real(np.concatenate([uh, _curl_half(k, uh)]), X, o.box, tol=1e-13)
    Ur, Wr = np.ascontiguousarray(out[:, :3]), np.ascontiguousarray(out[:, 3:])
    ew.near_field(s._near, o.box, X, X, G, M, Ur, Wr)
    assert np.array_equal(U, Ur) and np.array_equal(W, Wr)


def test_global_far_part_is_named(monkeypatch):
    """On several ranks the blob route says why it falls back to global transforms."""
    from ibsolver.fluids import mac
    assert mac._global_far_part(1, 16) is None
    monkeypatch.setattr(mac, "_PFFT", object())
    assert mac._global_far_part(2, 16) is None
    assert "z-planes" in mac._global_far_part(17, 16)
    monkeypatch.setattr(mac, "_PFFT", None)
    assert "not installed" in mac._global_far_part(2, 16)
