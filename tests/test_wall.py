"""The Stokeslet backend's no-slip plane wall against answers that do not come from the code
(docs/wall.md): Blake's (1971) singular Stokeslet image and Blake & Chwang's (1974) rotlet
image far from the blob, free space far from the wall, zero velocity on the wall, a sphere of
blobs against the classical wall corrections, symmetry and positive definiteness."""
import warnings

import numpy as np
import pytest

from ibsolver.fluids.base import make_solver
from ibsolver.fluids.rigid import resistance_matrix
from ibsolver.fluids.stokeslet import mobility_matrix, velocities, velocities_at
from test_rigid_validation import fibonacci_sphere

MU = 1.0e-6


def blake_singular(Xt, Y):
    """Blake (1971), 8πμ × u_i / g_j for a Stokeslet at Y (height h) above the wall z = 0:
    S(r) − S(R) + 2h M_jk ∂_{R_k}[h R_i/|R|³ − (δ_i3/|R| + R_i R_3/|R|³)], M = diag(1, 1, −1)."""
    Y = np.asarray(Y, float)
    hh = Y[2]
    r = Xt - Y
    R = Xt - Y * [1, 1, -1]
    nr, nR = np.linalg.norm(r), np.linalg.norm(R)
    I = np.eye(3)
    out = (I / nr + np.outer(r, r) / nr ** 3) - (I / nR + np.outer(R, R) / nR ** 3)
    Mj = np.array([1.0, 1.0, -1.0])
    for j in range(3):
        for i in range(3):
            k = j   # M is diagonal
            d_pd = hh * (I[i, k] / nR ** 3 - 3 * R[i] * R[k] / nR ** 5)
            d_sd = (-I[i, 2] * R[k] / nR ** 3 + (I[i, k] * R[2] + R[i] * I[2, k]) / nR ** 3
                    - 3 * R[i] * R[2] * R[k] / nR ** 5)
            out[i, j] += 2 * hh * Mj[j] * (d_pd - d_sd)
    return out


def blake_chwang_rotlet(Xt, Y, m):
    """Blake & Chwang (1974), 8πμ × u of a rotlet (torque m on the fluid) at Y above z = 0:
    the rotlet (m × r)/r³; its image −(m × R)/R³ (the whole image of the normal part); for the
    parallel part t = m × e3... written as t_j = ε_kj3 m_k, a source doublet and a Stokes
    doublet: −2h [t/R³ − 3 (R·t) R/R⁵] − 6 R3 (R·t) R/R⁵."""
    hh = Y[2]
    r = Xt - Y
    R = Xt - Y * [1, 1, -1]
    nr, nR = np.linalg.norm(r), np.linalg.norm(R)
    t = np.array([-m[1], m[0], 0.0])      # ε_kj3 m_k: t_1 = ε_213 m_2 = −m_2, t_2 = ε_123 m_1
    u = np.cross(m, r) / nr ** 3 - np.cross(m, R) / nR ** 3
    u -= 2 * hh * (t / nR ** 3 - 3 * (R @ t) * R / nR ** 5) + 6 * R[2] * (R @ t) * R / nR ** 5
    return u


def kernel_columns(Xt, Y, eps, wall=0.0, torque=False):
    """8πμ × the wall kernel at target Xt from unit loads at Y: u from g (or from m), (3, 3)."""
    out = np.empty((3, 3))
    for j in range(3):
        e = np.zeros((1, 3))
        e[0, j] = 1.0
        G, M = (np.zeros((1, 3)), e) if torque else (e, None)
        U, _ = velocities_at(np.asarray(Xt, float)[None], np.asarray(Y, float)[None], G, M, eps,
                             1.0, wall=wall)
        out[:, j] = 8 * np.pi * U[0]
    return out


POINTS = [((0.9, -0.3, 0.6), (0.1, 0.2, 1.1)), ((-1.5, 2.0, 2.5), (0.3, -0.4, 0.4)),
          ((0.2, 0.1, 0.3), (0.0, 0.0, 0.8))]


@pytest.mark.parametrize("Xt, Y", POINTS)
def test_far_from_blob_is_blakes_stokeslet_image(Xt, Y):
    """|r| ≫ ε: the regularized Blakelet → Blake's singular one, the error falling as ε²."""
    ref = blake_singular(np.array(Xt), np.array(Y))
    errs = [np.abs(kernel_columns(Xt, Y, e) - ref).max() / np.abs(ref).max() for e in (0.02, 0.01)]
    assert errs[1] < 2e-3
    assert 3.5 < errs[0] / errs[1] < 4.5, f"errors {errs}"


def test_blake_chwang_reference_is_no_slip():
    """The rotlet image written in this file satisfies no-slip itself (it is a check, not a fit)."""
    rng = np.random.default_rng(2)
    for _ in range(5):
        Y = np.r_[rng.normal(size=2), rng.uniform(0.3, 2)]
        Xw = np.r_[rng.normal(size=2), 0.0]
        assert np.abs(blake_chwang_rotlet(Xw, Y, rng.normal(size=3))).max() < 1e-14


@pytest.mark.parametrize("Xt, Y", POINTS)
def test_far_from_blob_is_blake_chwang_rotlet_image(Xt, Y):
    ref = np.stack([blake_chwang_rotlet(np.array(Xt), np.array(Y), m) for m in np.eye(3)], 1)
    errs = [np.abs(kernel_columns(Xt, Y, e, torque=True) - ref).max() / np.abs(ref).max()
            for e in (0.02, 0.01)]
    assert errs[1] < 2e-3
    assert 3.5 < errs[0] / errs[1] < 4.5, f"errors {errs}"


def test_far_from_wall_is_free_space():
    """The wall at distance L below: (U, W) → free space, the difference ∝ 1/L (Blake image)."""
    rng = np.random.default_rng(4)
    X = rng.uniform(-1, 1, (20, 3))
    G, M = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    U0, W0 = velocities(X, G, M, 0.1, MU)
    d = []
    for L in (1e2, 1e3, 1e4):
        U, W = velocities(X, G, M, 0.1, MU, wall=-L)
        d.append(max(np.abs(U - U0).max() / np.abs(U0).max(), np.abs(W - W0).max() / np.abs(W0).max()))
    assert d[-1] < 1e-3
    assert 8 < d[0] / d[1] < 12 and 8 < d[1] / d[2] < 12, f"differences {d}"


def test_zero_velocity_on_the_wall_per_marker_eps():
    rng = np.random.default_rng(6)
    z0 = -0.7
    X = np.c_[rng.uniform(-1, 1, (30, 2)), z0 + rng.uniform(0.05, 1.0, 30)]
    eps = rng.uniform(0.03, 0.2, 30)
    G, M = rng.normal(size=(30, 3)), rng.normal(size=(30, 3))
    on = np.c_[rng.uniform(-2, 2, (50, 2)), np.full(50, z0 + 1e-13)]
    near = on + [0, 0, 0.05]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        U, _ = velocities_at(on, X, G, M, eps, MU, wall=z0)
        Un, _ = velocities_at(near, X, G, M, eps, MU, wall=z0)
        Ub, Wb = velocities_at(on - [0, 0, 1.0], X, G, M, eps, MU, wall=z0)
    assert np.abs(U).max() < 1e-9 * np.abs(Un).max()
    assert np.all(Ub == 0) and np.all(Wb == 0)   # behind the wall: no fluid


def test_markers_below_the_wall_stop_with_a_clear_error():
    X = np.array([[0, 0, 1.0], [0, 0, -0.5], [1, 0, 0.2]])
    G = np.ones((3, 3))
    with pytest.raises(ValueError, match=r"2 marker\(s\) on or below the no-slip wall z = 0.2"):
        velocities(X, G, None, 0.1, MU, wall=0.2)
    s = make_solver("stokeslet", mu=MU, eps=0.1, wall=-1.0)
    assert s.info().domain == "wall" and s.info().options["wall"] == -1.0
    with pytest.raises(ValueError, match="1 marker"):
        s.velocities(X - [0, 0, 1.0], G)
    for bad in ("low", True, float("nan"), [0.0]):
        with pytest.raises(ValueError, match="wall"):
            make_solver("stokeslet", mu=MU, eps=0.1, wall=bad)


def test_solver_matches_dense_mobility_which_is_symmetric():
    rng = np.random.default_rng(8)
    X = np.c_[rng.uniform(0, 2, (25, 2)), rng.uniform(0.3, 2, 25)]
    eps = rng.uniform(0.05, 0.15, 25)
    G, M = rng.normal(size=(25, 3)), rng.normal(size=(25, 3))
    U, W = make_solver("stokeslet", mu=MU, eps=eps, wall=0.0).velocities(X, G, M)
    A = mobility_matrix(X, eps, MU, wall=0.0)
    got = A @ np.r_[G.ravel(), M.ravel()]
    assert np.allclose(got, np.r_[U.ravel(), W.ravel()], rtol=1e-12, atol=1e-12 * np.abs(got).max())
    assert np.abs(A - A.T).max() < 1e-13 * np.abs(A).max()


def series(x):
    """Wall corrections of a sphere (radius a, centre at height d, x = a/d), mobility / free:
    translation parallel (Faxén), normal (Brenner's exact result as its method-of-reflections
    series), rotation about a parallel and about the normal axis (Goldman, Cox & Brenner 1967
    far field; Jeffery / Brenner)."""
    return np.array([1 - 9 / 16 * x + x ** 3 / 8 - 45 / 256 * x ** 4 - x ** 5 / 16,
                     1 - 9 / 8 * x + x ** 3 / 2 - 57 / 100 * x ** 4 + x ** 5 / 5 + 7 / 200 * x ** 11
                     - x ** 12 / 25,
                     1 - 5 / 16 * x ** 3 + 15 / 256 * x ** 6,
                     1 - x ** 3 / 8])


@pytest.mark.parametrize("d", [3.0, 5.0])
def test_sphere_near_wall_matches_classical_corrections_first_order(d):
    """Mobility ratio (wall / free, same blobs) of a sphere of blobs: errors O(h) in the marker
    spacing h (measured 0.95 %, 0.69 %, 0.50 % at N = 200, 400, 800 for the parallel
    translation at d/a = 3; docs/wall.md)."""
    a = 1.0
    errs, hs = [], []
    for n in (200, 400, 800):
        h = np.sqrt(4 * np.pi * a * a / n)
        X = fibonacci_sphere(n, a)
        M0 = np.linalg.inv(resistance_matrix(X, np.zeros(3), 0.25 * h, MU))
        Mw = np.linalg.inv(resistance_matrix(X + [0, 0, d], [0, 0, d], 0.25 * h, MU, wall=0.0))
        assert np.abs(Mw - Mw.T).max() < 1e-10 * np.abs(Mw).max()
        assert np.linalg.eigvalsh(0.5 * (Mw + Mw.T)).min() > 0
        got = np.array([Mw[0, 0] / M0[0, 0], Mw[2, 2] / M0[2, 2], Mw[3, 3] / M0[3, 3],
                        Mw[5, 5] / M0[5, 5]])
        assert abs(Mw[0, 0] - Mw[1, 1]) < 1e-3 * Mw[0, 0]   # isotropic in the wall plane
        errs.append(np.abs(got / series(a / d) - 1))
        hs.append(h)
    errs = np.array(errs)
    assert errs[-1].max() < 0.013 * 3 / d
    for c in (0, 1):      # translations: first order in h
        p = np.polyfit(np.log(hs), np.log(errs[:, c]), 1)[0]
        assert 0.7 < p < 1.3, f"observed order {p:.2f} for column {c}"


def test_positive_definiteness_near_the_wall_and_the_warning():
    """Measured: the force-only mobility stays positive definite down to 0.01ε; with rotlets
    one marker's 6×6 loses it below 0.17ε. Closer than 0.5ε warns."""
    eps = 0.1
    X = np.array([[a, b, 0.01 * eps] for a in np.arange(4) * eps for b in np.arange(4) * eps])
    with pytest.warns(RuntimeWarning, match="not positive definite"):
        A3 = mobility_matrix(X, eps, 1.0, rotlets=False, wall=0.0)
    assert np.linalg.eigvalsh(A3).min() > 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        low = np.linalg.eigvalsh(mobility_matrix([[0, 0, 0.16 * eps]], eps, 1.0, wall=0.0)).min()
        high = np.linalg.eigvalsh(mobility_matrix([[0, 0, 0.18 * eps]], eps, 1.0, wall=0.0)).min()
    assert low < 0 < high
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        mobility_matrix([[0, 0, 0.51 * eps]], eps, 1.0, wall=0.0)   # no warning


def test_case_fluid_wall_field_is_validated_and_reaches_the_solver():
    from ibsolver.params import FluidParams
    fp = FluidParams.from_dict({"solver": "stokeslet", "wall": -3.0})
    assert fp.solver_settings() == {"kernel": "blob", "wall": -3.0}
    assert FluidParams.from_dict({}).solver_settings() == {"kernel": "blob"}
    for bad, msg in (({"wall": "floor"}, "FluidParams.wall"), ({"wall": True}, "FluidParams.wall"),
                     ({"wall": 1e9}, "FluidParams.wall"),
                     ({"solver": "fft", "wall": 0.0}, "only the 'stokeslet'"),
                     ({"wall": 0.0, "options": {"wall": 0.0}}, "give it once")):
        with pytest.raises(ValueError, match=msg):
            FluidParams.from_dict(bad)


def test_swimmer_initial_pose_from_position_orientation_roll():
    """[swimmer] position, orientation, roll: C, the body axis and the flagella's azimuth."""
    from ibsolver.params import SwimmerParams
    from ibsolver.structures.swimmer import build_model, initial_pose, initial_state
    sp = SwimmerParams.from_dict({"position": [1.0, -2.0, 2.0], "orientation": [2.0, 0, 0],
                                  "roll": 90.0})
    C, R = initial_pose(sp)
    assert np.allclose(C, [1, -2, 2]) and np.allclose(R @ R.T, np.eye(3))
    assert np.allclose(R[:, 2], [1, 0, 0]) and np.isclose(np.linalg.det(R), 1.0)
    model = build_model(sp)
    X, _, C0, R0 = initial_state(model, C, R)
    Xr, _, _, _ = initial_state(model)          # default pose: the same shape moved rigidly
    assert np.allclose(X, C + Xr @ R.T)
    base = np.array([X[model.layout.flagellum(n)][0] for n in range(2)])
    assert np.ptp(base[:, 2]) < 1e-9            # roll 90: the flagella side by side, same height
    d = SwimmerParams()
    assert initial_pose(d)[0].tolist() == [0, 0, 0] and np.allclose(initial_pose(d)[1], np.eye(3))
    for bad, msg in (({"position": [0, 0]}, "position"), ({"orientation": [0, 0, 0]}, "orientation"),
                     ({"roll": "x"}, "roll"), ({"position": [0, 0, float("nan")]}, "position")):
        with pytest.raises(ValueError, match=msg):
            SwimmerParams.from_dict(bad)


def test_run_health_check_stops_markers_that_cross_the_wall():
    """driver._health: a state with markers at or below the wall is a RunAborted naming them."""
    from types import SimpleNamespace

    from ibsolver.driver import RunAborted, _health
    solver = make_solver("stokeslet", mu=MU, eps=0.1, wall=0.5)
    X = np.array([[0, 0, 1.0], [0, 0, 0.5], [1, 0, 0.2]])
    sim = SimpleNamespace(X=X, t=1e-3, solver=solver,
                          model=SimpleNamespace(layout=SimpleNamespace(n_flagella=0),
                                                rod=SimpleNamespace(ds=0.05)))
    with pytest.raises(RunAborted, match=r"2 marker\(s\) crossed the no-slip wall z = 0.5"):
        _health(sim, 0.5, 7)
    sim.X = X + [0, 0, 1.0]
    _health(sim, 0.5, 8)        # all above: passes
