"""The Ewald split of the periodic blob sum (ibsolver.fluids.ewald, ``fft`` with ``ewald_xi``).

References that do not come from the split: the closed-form blob kernels (stokeslet.py), the
unsplit Fourier-side blob sum resolved to ε/h = 7 (docs/grid.md: truncation ~1e−9), and the
split's own invariance under ξ (near and far parts change by O(1), their sum must not).
"""
import numpy as np
import pytest

from ibsolver.fluids import ewald as ew
from ibsolver.fluids import make_solver
from ibsolver.fluids.kernels import blob_hat

MU = 1e-6
FAST = {"nufft_opts": {"upsampfac": 1.25}, "nufft_tol": 1e-11}


@pytest.fixture(scope="module")
def unsplit_ref():
    """The unsplit blob sum at ε/h = 7 in the 8 µm box, ε = 0.25 (shared: it is the slow part)."""
    return make_solver("fft", mu=MU, eps=0.25, box=8.0, n=224, **FAST)


def rel(a, b):
    return float(np.abs(a - b).max() / np.abs(b).max())


def cloud(n, L, width, seed=0):
    rng = np.random.default_rng(seed)
    X = L / 2 + rng.uniform(-width / 2, width / 2, (n, 3))
    G = rng.standard_normal((n, 3))
    return X, G - G.mean(0), 0.2 * rng.standard_normal((n, 3))


@pytest.mark.parametrize("eps", [0.1, 0.25])
def test_hankel_transforms_reproduce_the_closed_form_blob(eps):
    """With s = ψ̂ alone the tabulated transforms are the stokeslet.py kernels H1, H2, ½Q, ¼D1,
    ¼D2 (an independent check of the formulas for a…e and of the quadrature)."""
    r = np.linspace(0.0, 8 * eps, 60)
    num = ew.radial_coefficients(r, lambda k: blob_hat(k, eps), 45 / eps, MU, panels=400)
    ref = ew.closed_form_coefficients(r, eps, MU)
    assert ew._near_magnitude(r, num - ref, eps, MU).max() < 1e-12


def test_screening_and_cutoff():
    k = np.linspace(0, 20, 11)
    assert ew.screen_hat(np.array([0.0]), 0.7)[0] == 1.0
    assert np.all(np.diff(ew.screen_hat(k, 0.7)) < 0)
    tab = ew.near_table(0.1, 0.5, MU, 1e-8)
    # e^{−r²/ξ²} first, then the blob's algebraic tail: r_c ≈ 4.9ξ at 1e−8 (module docstring)
    assert 4.0 < tab.rc / 0.5 < 6.0
    r = np.linspace(tab.rc, 3 * tab.rc, 50)
    near = ew.closed_form_coefficients(r, 0.1, MU) - ew.radial_coefficients(
        r, lambda q: ew.far_symbol(q, 0.1, 0.5), ew._kmax(0.5), MU)
    assert ew._near_magnitude(r, near, 0.1, MU).max() < 1e-8


def test_split_is_independent_of_xi():
    """Two ξ a factor 1.6 apart (different modes, different near parts): the same sum."""
    L, eps, tol = 8.0, 0.1, 1e-8
    X, G, M = cloud(60, L, 2.0)
    out = []
    for xi, n in ((0.32, 74), (0.5, 48)):
        s = make_solver("fft", mu=MU, eps=eps, box=L, n=n, ewald_xi=xi, ewald_tol=tol)
        assert s.info().options["ewald_xi"] == xi
        out.append(s.velocities(X, G, M))
    assert rel(out[0][0], out[1][0]) < 2e-7
    assert rel(out[0][1], out[1][1]) < 2e-7


def test_split_matches_the_resolved_unsplit_sum(unsplit_ref):
    """Against the unsplit blob at ε/h = 7 (truncation ~1e−8 in U, ~1e−7 in W: docs/grid.md),
    markers and passive targets."""
    L, eps = 8.0, 0.25
    X, G, M = cloud(25, L, 2.5, seed=1)
    T = L / 2 + np.random.default_rng(2).uniform(-2, 2, (15, 3))
    ref = unsplit_ref
    sp = make_solver("fft", mu=MU, eps=eps, box=L, n=56, ewald_xi="auto", ewald_tol=1e-8)
    xi = sp.info().options["ewald_xi"]
    assert 0.3 < xi < 0.5
    for a, b in ((ref.velocities(X, G, M), sp.velocities(X, G, M)),
                 (ref.velocities_at(T, X, G, M), sp.velocities_at(T, X, G, M))):
        assert rel(b[0], a[0]) < 5e-8
        assert rel(b[1], a[1]) < 5e-7
    assert set(sp.timings) == {"spread", "solve", "interpolate", "near"}


def test_split_mobility_is_symmetric():
    L = 8.0
    s = make_solver("fft", mu=MU, eps=0.1, box=L, n=64, ewald_xi="auto", ewald_tol=1e-8)
    X, G1, M1 = cloud(40, L, 3.0, seed=3)
    _, G2, M2 = cloud(40, L, 3.0, seed=4)
    U1, W1 = s.velocities(X, G1, M1)
    U2, W2 = s.velocities(X, G2, M2)
    a = np.sum(G2 * U1) + np.sum(M2 * W1)
    b = np.sum(G1 * U2) + np.sum(M1 * W2)
    assert abs(a - b) < 1e-12 * (abs(a) + abs(b))


def test_markers_across_the_periodic_boundary(unsplit_ref):
    """A pair straddling the box edge sees its nearest images (the near sum wraps)."""
    L, eps = 8.0, 0.25
    X = np.array([[0.05, 4.0, 4.0], [7.9, 4.1, 3.95]])
    G = np.array([[1.0, 0.2, -0.3], [-1.0, -0.2, 0.3]])
    M = np.array([[0.1, 0.0, 0.0], [0.0, -0.2, 0.1]])
    ref = unsplit_ref.velocities(X, G, M)
    sp = make_solver("fft", mu=MU, eps=eps, box=L, n=56, ewald_xi="auto", ewald_tol=1e-8)
    U, W = sp.velocities(X, G, M)
    assert rel(U, ref[0]) < 5e-8 and rel(W, ref[1]) < 5e-7
    U2, W2 = sp.velocities(X + np.array([L, -L, 2 * L]), G, M)   # shifted by whole boxes
    assert rel(U2, U) < 1e-12 and rel(W2, W) < 1e-12


def test_near_sum_in_target_chunks_is_the_same(monkeypatch):
    """Many passive targets (flow fields) go through the near sum in chunks: same result."""
    L = 8.0
    s = make_solver("fft", mu=MU, eps=0.1, box=L, n=64, ewald_xi="auto", ewald_tol=1e-8)
    X, G, M = cloud(40, L, 3.0, seed=8)
    T = L / 2 + np.random.default_rng(9).uniform(-3, 3, (500, 3))
    U, W = s.velocities_at(T, X, G, M)
    monkeypatch.setattr(ew, "_MAX_PAIRS", 40 * 7)   # chunks of 7 targets
    Uc, Wc = s.velocities_at(T, X, G, M)
    assert rel(Uc, U) < 1e-13 and rel(Wc, W) < 1e-13   # pair order differs: round-off only


@pytest.mark.parametrize("settings, match", [
    (dict(kernel="peskin4", ewald_xi=0.5), "ewald_xi: the Ewald split is for kernel 'blob'"),
    (dict(ewald_xi=-1.0), "ewald_xi: expected one of \\('auto', 'grid'\\), a positive width"),
    (dict(ewald_xi="big"), "ewald_xi: expected one of \\('auto', 'grid'\\), a positive width"),
    (dict(ewald_xi=0.05), "ewald_xi: 0.05 µm is not resolved by n"),
    (dict(ewald_xi="auto", ewald_tol=0.5), "ewald_tol"),
    (dict(ewald_xi=1.0), "must be below half the smallest box edge"),
    (dict(ewald_xi="auto", n=24), "must be below half the smallest box edge"),
    (dict(ewald_xi="grid", n=24), "must be below half the smallest box edge"),
])
def test_bad_split_settings_are_named(settings, match):
    kw = dict(mu=MU, eps=0.1, box=8.0, n=48)
    kw.update(settings)
    with pytest.raises(ValueError, match=match):
        make_solver("fft", **kw)


# ------------------------------------------------------------------ the blob on the MAC grid
def test_mac_blob_converges_to_the_spectral_split_at_second_order():
    """Same ξ, same near part: only the MAC discretisation of the smooth far part differs,
    O((h/ξ)²). Measured (80 markers): U 7.27e−3 / 1.79e−3 at h = L/48 / L/96 (ratio 4.06)."""
    pytest.importorskip("petsc4py")
    L, eps = 8.0, 0.2
    X, G, M = cloud(50, L, 3.0, seed=5)
    T = L / 2 + np.random.default_rng(10).uniform(-2.5, 2.5, (20, 3))   # passive targets
    ref = make_solver("fft", mu=MU, eps=eps, box=L, n=64, ewald_xi=0.5, ewald_tol=1e-8)
    Ur, Wr = ref.velocities(X, G, M)
    Tr, _ = ref.velocities_at(T, X, G, M)
    err = []
    for n in (48, 96):
        s = make_solver("mac", mu=MU, eps=eps, box=L, n=n, kernel="blob", ewald_xi=0.5,
                        ewald_tol=1e-8, linear_solver="fft")
        U, W = s.velocities(X, G, M)
        Ut, _ = s.velocities_at(T, X, G, M)
        err.append((rel(U, Ur), rel(W, Wr), rel(Ut, Tr)))
    for q in range(3):
        assert err[0][q] < 2e-2
        assert 3.5 < err[0][q] / err[1][q] < 4.6, err


def test_mac_blob_krylov_equals_fft_and_is_symmetric():
    pytest.importorskip("petsc4py")
    L = 8.0
    X, G, M = cloud(30, L, 3.0, seed=6)
    _, G2, M2 = cloud(30, L, 3.0, seed=7)
    kw = dict(mu=MU, eps=0.2, box=L, n=48, kernel="blob", ewald_tol=1e-8)
    ks = make_solver("mac", **kw)   # default options: FGMRES rtol 1e−10
    U, W = ks.velocities(X, G, M)
    Uf, Wf = make_solver("mac", **kw, linear_solver="fft").velocities(X, G, M)
    assert rel(U, Uf) < 1e-9 and rel(W, Wf) < 1e-9
    assert 0 < ks.last_iterations <= 15
    U2, W2 = ks.velocities(X, G2, M2)
    a = np.sum(G2 * U) + np.sum(M2 * W)
    b = np.sum(G * U2) + np.sum(M * W2)
    assert abs(a - b) < 1e-9 * abs(a)
    ks.close()


@pytest.mark.parametrize("settings, match", [
    (dict(walls="z"), "periodic box only"),
    (dict(eps=None), "eps: kernel 'blob' needs"),
    (dict(ewald_xi="box"), "ewald_xi: expected one of"),
    (dict(ewald_xi=0.0), "ewald_xi: expected one of"),
    (dict(ewald_tol=0.0), "ewald_tol"),
    (dict(ewald_xi=0.05), "ewald_xi: 0.05 µm is not resolved by n"),      # explicit ξ: as before
    (dict(ewald_xi=3.0), "must be below half the smallest box edge"),
    (dict(eps=[0.2, 0.3]), "single blob width"),
])
def test_mac_blob_bad_settings(settings, match):
    pytest.importorskip("petsc4py")
    kw = dict(mu=MU, eps=0.2, box=8.0, n=48, kernel="blob", linear_solver="fft")
    kw.update(settings)
    if kw.get("walls"):
        kw["linear_solver"] = "krylov"
    with pytest.raises(ValueError, match=match):
        make_solver("mac", **kw)


# --------------------------------------- the MAC blob route under refinement (issue 16)
@pytest.fixture(scope="module")
def cluster_ref():
    """20 blobs (ε = 0.5) in a 10 µm box, and the unsplit periodic blob sum at ε/h = 5.6 (it
    differs from ε/h = 8 by 1e−7 in U, 8e−6 in W: far below the MAC errors here)."""
    X, G, M = cloud(20, 10.0, 4.0, seed=0)
    ref = make_solver("fft", mu=MU, eps=0.5, box=10.0, n=112, **FAST)
    return X, G, M, ref.velocities(X, G, M)


def mac_blob_errors(cluster_ref, n, **kw):
    """(rel. error of U, of W, info options) of the MAC blob route at n³ against the reference."""
    X, G, M, (Ur, Wr) = cluster_ref
    s = make_solver("mac", mu=MU, eps=0.5, box=10.0, n=n, kernel="blob", linear_solver="fft",
                    **kw)
    U, W = s.velocities(X, G, M)
    return rel(U, Ur), rel(W, Wr), s.info().options


def test_box_xi_is_the_widest_rung_that_fits():
    """ξ does not depend on n; its cutoff fits in half the box and the next rung's does not."""
    xi = ew.box_xi((10.0,) * 3, 0.5, 1e-6)
    assert ew.near_cutoff(0.5, xi, 1e-6) < 5.0
    wider = ew.near_cutoff(0.5, xi / ew._RUNG, 1e-6)
    assert wider is None or wider >= 5.0
    assert ew.box_xi((10.0,) * 3, 0.5, 1e-10) is None   # the blob's own tail is too long


def test_mac_blob_default_route_converges_at_second_order(cluster_ref):
    """Default settings: ξ is the same at 24³ and 48³, so the error (MAC error of the far part,
    O((h/ξ)²)) falls 4× (measured U 1.27e−2 → 3.07e−3, W 8.1e−3 → 2.0e−3: 4.1× each); with ξ
    tied to the grid ("grid") it does not fall (1.3 %, 1.5 % at 24³, 48³: docs/grid.md)."""
    pytest.importorskip("petsc4py")
    coarse, fine = mac_blob_errors(cluster_ref, 24), mac_blob_errors(cluster_ref, 48)
    assert coarse[2]["ewald_xi"] == fine[2]["ewald_xi"] and fine[2]["ewald_route"] == "split"
    for q in range(2):
        assert coarse[q] / fine[q] > 3.0, (coarse, fine)
    assert fine[0] < 5e-3 and fine[1] < 3e-3


def test_mac_blob_coarse_grid_runs(cluster_ref, caplog):
    """16³: the old rule raised (r_c ≥ half the box); the default splits at the box's ξ, which
    these cells do not resolve to ewald_tol (logged as a warning), and is still several times
    closer to the blob sum than the unsplit route (measured 3.0 % / 1.9 % against 7.4 % / 54 %
    for U / W)."""
    pytest.importorskip("petsc4py")
    with pytest.raises(ValueError, match="must be below half the smallest box edge"):
        mac_blob_errors(cluster_ref, 16, ewald_xi="grid")
    with caplog.at_level("INFO", logger="ibsolver.fluids.mac"):
        eU, eW, opts = mac_blob_errors(cluster_ref, 16)
    assert opts["ewald_route"] == "split" and opts["mode_truncation"] > opts["ewald_tol"]
    assert any(r.levelname == "WARNING" and "split at xi" in r.getMessage()
               for r in caplog.records)
    assert eU < 4e-2 and eW < 2.5e-2
    uU, uW, _ = mac_blob_errors(cluster_ref, 16, ewald_xi=None)
    assert uU > 2 * eU and uW > 2 * eW


def test_mac_blob_unsplit_where_no_split_fits(cluster_ref, caplog):
    """ewald_tol 1e−10: no ξ fits the 10 µm box for ε = 0.5, so "auto" takes the unsplit route
    (the modes carry ψ̂_ε, truncated at k_c) with a warning, exactly ewald_xi = None; its error
    is set by the modes it drops, ψ̂_ε(k_c) (measured 7.0 % / 6.2 % for U / W at 32³;
    docs/grid.md)."""
    pytest.importorskip("petsc4py")
    with caplog.at_level("INFO", logger="ibsolver.fluids.mac"):
        eU, eW, opts = mac_blob_errors(cluster_ref, 32, ewald_tol=1e-10)
    assert opts["ewald_route"] == "unsplit" and opts["ewald_xi"] is None
    assert any(r.levelname == "WARNING" and "unsplit: no split width" in r.getMessage()
               for r in caplog.records)
    # the same route as ewald_xi = None: equal to round-off (threaded reductions differ in the
    # last bits from run to run; measured 2.3e-15 relative)
    unsplit = mac_blob_errors(cluster_ref, 32, ewald_xi=None)[:2]
    assert unsplit == pytest.approx((eU, eW), rel=1e-10)
    assert eU < 0.1 and eW < 0.1
