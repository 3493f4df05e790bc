"""Conformance: every registered fluid backend obeys the same interface and physics.

One list of (backend, known-good settings); the same checks run for each entry that imports
here: linearity, reciprocity (symmetric mobility), the one-blob
self-mobility, shape/error handling, and agreement with the free-space reference for a compact
force- and torque-free configuration within the periodic-image bound of docs/grid.md.
"""
import numpy as np
import pytest

from ibsolver.fluids import available, make_solver, registered

MU = 1.0e-6
EPS = 0.25
L = 4.0
HASIMOTO = 2.837297

# backend -> (settings, one-blob translational self-mobility, its tolerance, tolerance of the
# mobility symmetry).
# fft: ε/h = 4, Fourier truncation error of the self-mobility 1.4e−5 (docs/grid.md), plus the
# O((ε/L)⁴) terms the three-term periodic expansion leaves out (2.8e−6 measured at ε/h = 6).
ENTRIES = {
    "stokeslet": (dict(mu=MU, eps=EPS), 1 / (4 * np.pi * MU * EPS), 1e-14, 1e-13),
    "fft": (dict(mu=MU, eps=EPS, box=L, n=64, kernel="blob"),
            1 / (4 * np.pi * MU * EPS) - HASIMOTO / (6 * np.pi * MU * L) + EPS ** 2 / (6 * MU * L ** 3),
            3e-5, 1e-10),
    # mac, Peskin 4-point kernel: hydrodynamic radius 1.2545h on the MAC grid, varying by
    # ~2.5e−3 over a cell (docs/grid.md); Krylov rtol 1e−10.
    "mac": (dict(mu=MU, box=L, n=32, kernel="peskin4"),
            1 / (6 * np.pi * MU * 1.2545 * L / 32) - HASIMOTO / (6 * np.pi * MU * L),
            1e-2, 1e-7),
}
# entries whose markers are regularized-Stokeslet blobs of width EPS (comparable pointwise
# with the free-space reference; IB kernels agree only in the far field)
BLOB = {"stokeslet", "fft"}
BACKENDS = [name for name in ENTRIES if name in available()]


def test_every_registered_backend_has_a_conformance_entry():
    missing = [n for n in available() if n not in ENTRIES]
    assert not missing, f"add conformance settings for {missing}"
    assert set(ENTRIES) <= set(registered())


def markers(n=6, seed=3):
    rng = np.random.default_rng(seed)
    X = L / 2 + rng.uniform(-1.0, 1.0, (n, 3))   # inside the periodic box [0, L)^3
    return X, rng.normal(size=(n, 3)), rng.normal(size=(n, 3))


@pytest.fixture(params=BACKENDS)
def backend(request):
    settings, self_mob, self_tol, sym_tol = ENTRIES[request.param]
    solver = make_solver(request.param, **settings)
    yield request.param, solver, (self_mob, self_tol), sym_tol
    solver.close()


def test_linearity(backend):
    name, solver, _, _ = backend
    X, G, M = markers()
    G2, M2 = G[::-1].copy(), 2 * M
    U1, W1 = solver.velocities(X, G, M)
    U2, W2 = solver.velocities(X, G2, M2)
    U, W = solver.velocities(X, 0.3 * G - 1.7 * G2, 0.3 * M - 1.7 * M2)
    for A, B in ((U, 0.3 * U1 - 1.7 * U2), (W, 0.3 * W1 - 1.7 * W2)):
        err = np.abs(A - B).max() / np.abs(A).max()
        assert err < 1e-11, f"{name}: linearity error {err:.2e}"


def test_reciprocity(backend):
    name, solver, _, tol = backend
    X, _, _ = markers(3)
    n = len(X)
    A = np.empty((6 * n, 6 * n))
    for c in range(6 * n):
        v = np.zeros(6 * n)
        v[c] = 1.0
        U, W = solver.velocities(X, v[:3 * n].reshape(n, 3), v[3 * n:].reshape(n, 3))
        A[:, c] = np.concatenate([U.ravel(), W.ravel()])
    # compare blocks at their own scale (rotational entries are ~1/ε² larger)
    D = 1 / np.sqrt(np.abs(np.diag(A)))
    S = D[:, None] * A * D[None, :]
    asym = np.abs(S - S.T).max()
    assert asym < tol, f"{name}: mobility asymmetry {asym:.2e}"
    assert np.linalg.eigvalsh(0.5 * (S + S.T)).min() > 0, f"{name}: mobility not positive definite"


def test_self_mobility(backend):
    name, solver, (expected, tol), _ = backend
    U, _ = solver.velocities(np.array([[1.0, 2.0, 3.0]]), np.array([[0.0, 0.0, 1.0]]), None)
    err = abs(U[0, 2] / expected - 1)
    assert err < tol, f"{name}: self-mobility {U[0, 2]:.8e} vs {expected:.8e} ({err:.1e})"
    assert np.abs(U[0, :2]).max() < 1e-9 * abs(U[0, 2])


def test_shapes_and_errors(backend):
    name, solver, _, _ = backend
    X, G, M = markers()
    U, W = solver.velocities(X, G, None)
    assert U.shape == X.shape and W.shape == X.shape and U.dtype == np.float64
    with pytest.raises(ValueError, match="G"):
        solver.velocities(X, G[:3], None)
    with pytest.raises(ValueError, match="X"):
        solver.velocities(X[:, :2], G, None)
    assert solver.info().name == name


def test_force_free_configuration_agrees_with_free_space(backend):
    """A compact force- and torque-free cluster: |u − u_free| / |u| ≲ 1.5 (D/L)² ε/L (docs/grid.md)."""
    name, solver, _, _ = backend
    if name not in BLOB:
        pytest.skip(f"{name}: IB kernel markers are not blobs of width {EPS}")
    rng = np.random.default_rng(11)
    X = L / 2 + rng.uniform(-0.4, 0.4, (12, 3))
    G = rng.normal(size=(12, 3))
    G -= G.mean(0)                                       # force-free
    M = rng.normal(size=(12, 3))
    M -= M.mean(0) + np.cross(X - X.mean(0), G).sum(0) / 12  # torque-free about the centre
    assert np.abs(M.sum(0) + np.cross(X - X.mean(0), G).sum(0)).max() < 1e-12
    ref = make_solver("stokeslet", mu=MU, eps=EPS)
    U0, W0 = ref.velocities(X, G, M)
    U, W = solver.velocities(X, G, M)
    D = np.ptp(X, axis=0).max()
    bound = 1.5 * (D / L) ** 2 * EPS / L if name != "stokeslet" else 1e-14
    err_u = np.abs(U - U0).max() / np.abs(U0).max()
    assert err_u < 3 * bound + 1e-13, f"{name}: velocity difference {err_u:.2e} (bound {bound:.1e})"


@pytest.mark.parametrize("name", BACKENDS)
def test_settings_are_one_class_each_and_misspellings_are_named(name):
    """Every backend's settings (and defaults) are its settings class's fields, nothing else:
    the recorded options carry the class's defaults, and a misspelt setting is refused with
    the nearest valid name."""
    import dataclasses

    from ibsolver.fluids.base import settings_class
    settings = ENTRIES[name][0]
    cls = settings_class(name)
    solver = make_solver(name, **settings)
    opts = solver.opts
    assert type(opts) is cls
    given = set(settings) - {"mu"}
    for f in dataclasses.fields(cls):
        if f.name not in given and f.default is not dataclasses.MISSING:
            assert getattr(opts, f.name) == f.default, f.name
    solver.close()
    wrong = {"stokeslet": "wal", "fft": "nufft_tl", "mac": "linear_solvr"}[name]
    with pytest.raises(ValueError, match=f"{wrong}: not a setting of the '{name}' solver "
                                         f"\\(did you mean '{wrong[:-2]}"):
        make_solver(name, **settings, **{wrong: None})


# ---- the domain each backend answers for ---------------------------------------------------
def test_every_backend_answers_for_its_domain(backend):
    """solver.domain is a Domain, named as in the provenance, holding the markers."""
    from ibsolver.fluids.base import Domain
    name, solver, _, _ = backend
    X, _, _ = markers()
    assert isinstance(solver.domain, Domain) and solver.info().domain == solver.domain.kind
    assert solver.domain.contains(X).all() and solver.domain.misfit(X) is None


DOMAINS = {   # settings -> (kind, period, walls)
    "stokeslet": (dict(mu=MU, eps=EPS), ("free", (None, None, None), ())),
    "stokeslet wall": (dict(mu=MU, eps=EPS, wall=0.5), ("wall", (None, None, None), (0.5,))),
    "fft": (dict(mu=MU, eps=EPS, box=(4.0, 5.0, 6.0), n=8, kernel="peskin4"),
            ("periodic", (4.0, 5.0, 6.0), ())),
    "mac": (dict(mu=MU, box=(4.0, 5.0, 6.0), n=8, kernel="peskin4", linear_solver="fft"),
            ("periodic", (4.0, 5.0, 6.0), ())),
    "mac walls": (dict(mu=MU, box=(4.0, 5.0, 6.0), n=8, kernel="peskin4", walls="z"),
                  ("walls_z", (4.0, 5.0, None), (0.0, 6.0))),
}


@pytest.mark.parametrize("entry", DOMAINS)
def test_domain_of_each_backend_and_what_lies_outside(entry):
    """Each backend's domain from its own settings (a wall, a box, walls z = 0 and L_z);
    points on or past a wall are outside; a periodic axis holds every coordinate; markers
    wider than a periodic box do not fit (their images would overlap them)."""
    settings, (kind, period, walls) = DOMAINS[entry]
    name = entry.split()[0]
    if name not in available():
        pytest.skip(f"{name} does not import here")
    with make_solver(name, **settings) as s:
        d = s.domain
        assert (d.kind, d.period, d.walls) == (kind, period, walls)
        P = np.array([[-50.0, 80.0, 1.0], [0.0, 0.0, 0.5], [0.0, 0.0, 0.0], [1.0, 1.0, 7.0]])
        expect = {"free": [1, 1, 1, 1], "wall": [1, 0, 0, 1], "periodic": [1, 1, 1, 1],
                  "walls_z": [1, 1, 0, 0]}[kind]
        assert d.contains(P).tolist() == [bool(e) for e in expect]
        wide = np.array([[0.0, 0.0, 1.0], [4.5, 0.0, 1.5]])     # 4.5 µm along x
        assert (d.misfit(wide) is None) == (period[0] is None)
        if period[0] is not None:
            assert d.misfit(wide) == ("the swimmer spans 4.500 µm along axis x, more than "
                                      "the periodic box (4.0 µm)")


def test_domain_refuses_walls_out_of_order():
    from ibsolver.fluids.base import Domain
    with pytest.raises(ValueError, match="walls"):
        Domain("x", walls=(2.0, 1.0))


# ---- targets from the step's solve -----------------------------------------------------------
# every grid route, small: (backend, settings)
GRID_ROUTES = {
    "fft blob": ("fft", dict(mu=MU, eps=EPS, box=L, n=16, kernel="blob")),
    "fft blob split": ("fft", dict(mu=MU, eps=EPS, box=2 * L, n=32, kernel="blob", ewald_xi=0.65,
                                   ewald_tol=1e-6)),
    "fft peskin4": ("fft", dict(mu=MU, eps=EPS, box=L, n=16, kernel="peskin4")),
    "mac slab krylov": ("mac", dict(mu=MU, box=L, n=12, kernel="peskin4")),
    "mac walls": ("mac", dict(mu=MU, box=L, n=12, kernel="peskin4", walls="z")),
    "mac dmstag": ("mac", dict(mu=MU, box=L, n=12, kernel="peskin4", backend="dmstag")),
    "mac blob": ("mac", dict(mu=MU, eps=EPS, box=L, n=12, kernel="blob", linear_solver="fft")),
}


@pytest.mark.parametrize("route", GRID_ROUTES)
def test_targets_at_the_kept_sources_reuse_the_grid_solve(route):
    """velocities(..., keep=True) then velocities_at for the same sources: no second solve,
    and the values of a fresh solver's full solve to round-off; later solves of other sources
    (an RKC step's further stages) leave the kept one in place; other sources solve anew."""
    name, settings = GRID_ROUTES[route]
    if name not in available():
        pytest.skip(f"{name} does not import here")
    X, G, M = markers()
    X2, G2, M2 = markers(seed=5)
    P = np.random.default_rng(7).uniform(0.0, L, (20, 3))
    P[:, 2] = np.clip(P[:, 2], 0.3, L - 0.3)       # off the walls of the walled route
    with make_solver(name, **settings) as s, make_solver(name, **settings) as fresh:
        U, W = s.velocities(X, G, M, keep=True)
        assert s.n_solves == 1
        s.velocities(X2, G2, M2)                    # a later stage: solved, not kept
        assert s.n_solves == 2
        Ut, Wt = s.velocities_at(P, X, G, M)
        Um, Wm = s.velocities_at(X, X, G, M)
        assert s.n_solves == 2, "targets at the kept sources solved again"
        Uf, Wf = fresh.velocities_at(P, X, G, M)
        assert fresh.n_solves == 1
        for A, B in ((Ut, Uf), (Wt, Wf), (Um, U), (Wm, W)):
            assert np.abs(A - B).max() <= 1e-12 * np.abs(B).max(), route
        s.velocities_at(P, X, 2.0 * G, M)           # other sources: a solve of their own
        assert s.n_solves == 3


def test_the_stokeslet_sums_evaluate_targets_directly():
    """No grid, nothing kept: every evaluation is one direct sum, exact for its targets."""
    X, G, M = markers()
    P = np.random.default_rng(7).uniform(0.0, L, (20, 3))
    with make_solver("stokeslet", mu=MU, eps=EPS) as s:
        s.velocities(X, G, M, keep=True)
        Ut, Wt = s.velocities_at(P, X, G, M)
        assert s.n_solves == 2
        from ibsolver.fluids.stokeslet import velocities_at
        U0, W0 = velocities_at(P, X, G, M, EPS, MU, None)
        assert np.array_equal(Ut, U0) and np.array_equal(Wt, W0)
