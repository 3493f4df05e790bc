"""Large-step IMEX integrator (ibsolver.implicit): order in dt against a small-step reference,
stability far beyond the explicit limits, force- and torque-free steps, the linear algebra."""
import dataclasses

import numpy as np
import pytest

from ibsolver.implicit import pose_coupling, rigid_retract, rod_jacobian, rod_stiffness
from ibsolver.params import (BodyParams, FlagellumParams, IntegratorParams, RepulsionConfig,
                             SimulationParams, SwimmerParams)
from ibsolver.rotations import rodrigues
from ibsolver.simulation import Simulation
from ibsolver.structures.motor import TorqueSchedule
from ibsolver.structures.swimmer import net_force_torque, total_energy


def _small(motors=(TorqueSchedule.constant(-0.0025),) * 2, intrinsic="reference", **integ):
    """A small swimmer (short filaments, coarse body): the default model and code path."""
    sp = SwimmerParams(body=BodyParams(length=1.6, radius=0.35, spacing=0.25, eps=0.2),
                       flagellum=FlagellumParams(ds=0.1, eps=0.2, filament_length=2.0,
                                                 intrinsic=intrinsic),
                       n_flagella=len(motors), motors=tuple(motors),
                       # the range of before it followed ε (1.2 ε = 0.24 would make the three
                       # bases of the 10° ring collide on this small body)
                       repulsion=RepulsionConfig(range=0.12))
    return SimulationParams(swimmer=sp, integrator=IntegratorParams(**integ))


def _start(params, t0=4e-4):
    """Simulation of ``params`` from the state an RKC1 run reached at t0 (past the start-up)."""
    pre = Simulation(_small(method="rkc", dt=2e-6, stages=10, motors=params.swimmer.motors,
                            intrinsic=params.swimmer.flagellum.intrinsic))
    while pre.t < t0 - 1e-12:
        pre.step()
    sim = Simulation(params)
    sim.X, sim.D, sim.t, sim.guess = pre.X.copy(), pre.D.copy(), pre.t, pre.guess
    return sim


def _advance(sim, t_end):
    while sim.t < t_end - 1e-12:
        sim.step()
    return sim.X[sim.model.layout.flagella]


# End of the order test: 0.6 ms after the start. With the ramped rest strains this small
# swimmer (ds 0.1) meets a sensitive stretch after ~1.1 ms where every imex error (and any
# perturbation) grows several-fold, which hides the order; up to here the error shrinks ~4x.
T_ORDER = 1.0e-3


@pytest.fixture(scope="module")
def reference():
    sim = _start(_small(method="rkc", dt=1e-6, stages=10))
    return _advance(sim, T_ORDER)


@pytest.mark.parametrize("order", [3, 2, 1])
def test_imex_converges_at_its_order(reference, order):
    """Flagellar points at 1 ms against RKC1 at dt = 1e-6 s: ROS34PW2 shrinks the error ~8x
    when dt halves (measured rates 3.0, 2.3), ROS2 ~4x (1.8, 1.8); linearly implicit Euler
    converges at least at first order. A wrong Jacobian would show as instability in the next
    test; a wrong stage chart (first-order dexp⁻¹ or rigid chart) caps ROS34PW2 at order 2."""
    errs = []
    for dt in (1.2e-4, 6e-5, 3e-5):
        sim = _start(_small(method="imex", dt=dt, order=order))
        errs.append(np.abs(_advance(sim, T_ORDER) - reference).max())
    rates = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    lo, hi = {3: (2.0, 3.6), 2: (1.3, 2.6), 1: (0.6, 2.6)}[order]   # stiff order reduction:
    assert np.all(rates > lo) and np.all(rates < hi), (errs, rates)   # Euler ~1-1.9
    if order == 2:
        assert errs[-1] < 0.006, errs         # um (0.06 ds), at ~25 steps per motor turn
    if order == 3:
        assert errs[-1] < 0.0015, errs        # measured 7.3e-4, 3.7x below ROS2's 2.7e-3


def _tableau_run(tab, W_of, h: float, T: float = 1.0):
    """A nonlinear 2-D ODE integrated by ``tab`` in the form of RosenbrockW._advance (flat
    space), W = I − γ h J̃ with J̃ = W_of(y)."""
    f = lambda y: np.array([-2 * y[0] + np.sin(y[1]), y[0] * y[1] - 0.5 * y[1] ** 2 + 1.0])
    y = np.array([0.3, 0.7])
    for _ in range(int(round(T / h))):
        W = np.eye(2) - tab.gamma * h * W_of(y)
        v = []
        for i in range(len(tab.m)):
            arg = y + sum(tab.a[i, j] * v[j] for j in range(i))
            v.append(np.linalg.solve(W, h * f(arg) + sum(tab.C[i, j] * v[j] for j in range(i))))
        y = y + sum(mi * vi for mi, vi in zip(tab.m, v))
    return y


@pytest.mark.parametrize("order", [1, 2, 3])
def test_tableaus_are_w_methods_of_their_order(order):
    """Each tableau, converted from its published (γ, Γ, α, b), converges at its order on a
    nonlinear ODE with the exact Jacobian, a wrong one and none (a W-method's order holds for
    any W); a single wrong digit in a coefficient breaks the third order."""
    from ibsolver.implicit import TABLEAUS
    J = lambda y: np.array([[-2.0, np.cos(y[1])], [y[1], y[0] - y[1]]])
    ref = _tableau_run(TABLEAUS[3], J, 1e-4)
    for W_of in (J, lambda y: np.array([[-3.0, 0.5], [0.2, -1.0]]), lambda y: np.zeros((2, 2))):
        e = [np.abs(_tableau_run(TABLEAUS[order], W_of, h) - ref).max() for h in (0.02, 0.01)]
        assert abs(np.log2(e[0] / e[1]) - order) < 0.1, (order, e)
    t = TABLEAUS[order]
    e_emb = [np.abs(_tableau_run(type(t)(t.name, t.order, t.gamma, t.a, t.C, t.c, t.m - t.e,
                                         t.e), J, h) - ref).max() for h in (0.02, 0.01)]
    if order > 1:      # the embedded method is one order less
        assert abs(np.log2(e_emb[0] / e_emb[1]) - (order - 1)) < 0.15, (order, e_emb)


def test_stage_charts_are_exact():
    """The stage rates mapped into the chart at Y_n: d/dt (P ⊕ (d + t ḋ)) = U for ḋ =
    rigid_chart_rate(P, d, U), and exp([θ + t θ̇]) turns the triads at ω for θ̇ = dexp⁻¹_θ ω,
    by central differences, at finite d and θ (a first-order chart is off by O(|d|²))."""
    from ibsolver.implicit import rigid_chart_rate
    from ibsolver.rotations import dexp_inv, rotate_frames
    rng = np.random.default_rng(1)
    P = rng.normal(size=(30, 3))
    d = 0.3 * rng.normal(size=(30, 3)) + np.cross([0.4, -0.2, 0.5], P - P.mean(axis=0))
    U = rng.normal(size=(30, 3))
    dd, h = rigid_chart_rate(P, d, U), 1e-6
    fd = (rigid_retract(P, d + h * dd) - rigid_retract(P, d - h * dd)) / (2 * h)
    assert np.abs(fd - U).max() < 1e-8 * np.abs(U).max()
    for th in (np.array([0.5, -0.7, 0.9]), np.array([1e-5, 0.0, 2e-5]), np.zeros(3)):
        w = rng.normal(size=3)
        thd = dexp_inv(th, w)
        Dp, Dm = (rotate_frames(np.eye(3)[None], (th + s * h * thd)[None])[0] for s in (1, -1))
        Dc = rotate_frames(np.eye(3)[None], th[None])[0]
        assert np.abs((Dp - Dm) / (2 * h) - np.cross(w, Dc)).max() < 1e-8


def test_body_term_low_rank_equals_the_product():
    """The body-mediated term G R Φ Rᵀ Gᵀ from its adaptive Nyström approximation equals the
    product to 1e-6 (small swimmer, rank 64), and a term of slowly decaying spectrum doubles the
    rank up to the exact product rather than truncate it."""
    from ibsolver.fluids.stokeslet import cross_mobility
    from ibsolver.implicit import nystrom_psd
    sim = _start(_small(method="imex", dt=5e-5, body_coupling="full"), t0=2e-4)
    imp, lay, m = sim.implicit, sim.model.layout, sim.model
    fl, nB, h = lay.flagella, lay.n_body, 3e-5
    G = cross_mobility(sim.X[fl], m.eps[fl], sim.X[:nB], m.eps[:nB], imp.mu)
    GR = (G.reshape(-1, 3) @ sim.guess.R).reshape(G.shape)
    Cex = GR @ ((h * m.params.body.alpha) * imp._body_blocks(h)[0]) @ GR.T
    assert np.abs(imp._body_term(GR, h).C - Cex).max() < 1e-6 * np.abs(Cex).max()
    assert imp._rank == 64
    rng = np.random.default_rng(2)
    Q, _ = np.linalg.qr(rng.normal(size=(GR.shape[0], GR.shape[0])))
    lam = 1.0 / (1.0 + np.arange(GR.shape[0]))              # slow decay: no low rank
    Cslow = (Q * lam) @ Q.T
    U, l, _ = nystrom_psd(Cslow @ imp._omega[:, :64], imp._omega[:, :64])
    assert l[-1] > 1e-3 * l[0]                              # rank 64 is not enough here
    imp._body_phi = lambda h_: np.diag(lam)                  # GR = Q: the term is Cslow
    imp._rank = 64
    assert np.abs(imp._body_term(Q, h).C - Cslow).max() < 1e-10


def test_full_body_coupling_converges_and_is_rebuilt_at_its_cadence(reference):
    """body_coupling = "full" (every body marker coupled to the flagella in W) converges like the
    two-block W and is several times more accurate at each step (measured: 0.0011 / 0.00038 µm
    against 0.0095 / 0.0027 µm at 6e-5 / 3e-5 s), also with the body-mediated term kept for
    1.2e-4 s; it is rebuilt once per ``coupling_interval`` of simulated time."""
    errs = {}
    for coupling, interval in (("none", 1e-4), ("full", 0.0), ("full", 1.2e-4)):
        errs[coupling, interval] = []
        for dt in (6e-5, 3e-5):
            sim = _start(_small(method="imex", dt=dt, body_coupling=coupling,
                                coupling_interval=interval))
            errs[coupling, interval].append(np.abs(_advance(sim, T_ORDER) - reference).max())
            st = sim.implicit.stats
            every = max(1, round(interval / dt))            # steps of one interval: 1, 2, 4
            if coupling == "full" and not st.halvings:
                assert st.couplings == -(-st.steps // every), (st, every)
            else:
                assert coupling == "full" or st.couplings == 0
    for key, (e1, e2) in errs.items():
        assert np.log2(e1 / e2) > 1.3, (key, errs)
    for dt_i in range(2):
        assert errs["full", 0.0][dt_i] < 0.3 * errs["none", 1e-4][dt_i], errs
        assert errs["full", 1.2e-4][dt_i] < 1.2 * errs["full", 0.0][dt_i], errs


def test_imex_stable_where_explicit_schemes_blow_up():
    """dt = 1e-4 s: forward Euler and RKC1 (s = 10) diverge on this swimmer, IMEX runs with the
    flagellar energy bounded and one GMRES solve of a few iterations per stage."""
    for kw in ({"method": "euler"}, {"method": "rkc", "stages": 10}):
        sim = _start(_small(dt=1e-4, **kw))
        E0 = sum(e.total for e in total_energy(sim.model, sim.X, sim.D))
        with pytest.raises((FloatingPointError, RuntimeError, ValueError)):
            for _ in range(30):
                sim.step()
                E = sum(e.total for e in total_energy(sim.model, sim.X, sim.D))
                if not np.isfinite(E) or E > 100 * E0:
                    raise FloatingPointError(f"{kw}: energy {E:.3e} from {E0:.3e}")
    sim = _start(_small(method="imex", dt=1e-4))
    E0 = sum(e.total for e in total_energy(sim.model, sim.X, sim.D))
    for _ in range(30):
        sim.step()
        E = sum(e.total for e in total_energy(sim.model, sim.X, sim.D))
        assert np.isfinite(E) and E < 3 * E0, (E, E0)
    st = sim.implicit.stats
    assert sim.n_evals <= 2 * 30 + 2 * st.halvings + 1 and st.halvings <= 3


def test_imex_force_and_torque_free_through_torque_reversal_and_relaxation():
    """A reversing motor on one flagellum and a motor-less one relaxing to its helix: every
    evaluation is force- and torque-free to round-off, the relaxing rod's energy falls. (The
    step rest strains, so that the second rod starts pre-stressed and has something to relax.)"""
    motors = (TorqueSchedule.reversal(-0.003, 6e-4, 1e-4), TorqueSchedule.constant(0.0))
    sim = _start(_small(motors=motors, method="imex", dt=8e-5, intrinsic="step"))
    worst, E_prev = 0.0, None
    for _ in range(12):
        X = sim.X
        G, T, rep = sim.step()
        f, q = net_force_torque(X, G, T)
        scale = np.abs(G).sum() + np.abs(T).sum()
        worst = max(worst, np.abs(f).max() / scale, np.abs(q).max() / (scale * np.abs(X).max()))
        E = total_energy(sim.model, sim.X, sim.D)[1].total
        if E_prev is not None:
            assert E <= E_prev * (1 + 1e-3), (E, E_prev)
        E_prev = E
    assert worst < 1e-12, worst
    assert sim.t > 8e-4 and rep.tau[0] > 0          # the reversal happened inside the run


def test_rigid_retract_turns_a_rigid_motion_exactly():
    rng = np.random.default_rng(4)
    P = rng.normal(size=(30, 3))
    w, v = np.array([0.3, -0.2, 0.1]), np.array([0.5, 0.0, -0.1])
    r = P - P.mean(0)
    Q = rigid_retract(P, v + np.cross(w, r))             # the first-order increment of (v, w)
    np.testing.assert_allclose(Q, P.mean(0) + v + r @ rodrigues(w).T, rtol=0, atol=1e-14)
    d = rng.normal(size=P.shape) * 1e-3                   # a non-rigid part is added linearly
    Q2 = rigid_retract(P, v + np.cross(w, r) + d - d.mean(0) - np.cross(
        np.linalg.solve((r * r).sum() * np.eye(3) - r.T @ r, np.cross(r, d - d.mean(0)).sum(0)), r))
    assert np.abs(Q2 - Q).max() < 1e-2


def test_stiffness_models_against_the_forces():
    """The local Jacobian is −∂(forces)/∂(x, θ) of the rod (checked on random directions);
    the Gauss–Newton stiffness is symmetric, positive semi-definite, and vanishes on a rigid
    motion of the rod with its frames; the pose coupling reproduces α(I − Π) for the body."""
    from ibsolver.rotations import rotate_frames
    from ibsolver.structures import rod
    sim = _start(_small(method="imex", dt=5e-5), t0=2e-4)
    lay, model = sim.model.layout, sim.model
    X, D = sim.X[lay.flagellum(0)], sim.D[0]
    ap = model.params.attachment
    C, R = sim.guess
    YF, E = C + R @ model.ZF[0], R @ model.E_ref[0]
    J = rod_jacobian(X, D, model.rod, YF, E, ap.beta, ap.gamma)

    def force(Xp, Dp):
        g, m = rod.forces_and_torques(Xp, Dp, model.rod)
        g[0] += ap.beta * (YF - Xp[0])
        m[0] += ap.gamma * np.cross(Dp[0, 2], E)
        return np.concatenate([g.ravel(), m.ravel()])
    rng = np.random.default_rng(5)
    M = X.shape[0]
    for _ in range(3):
        v = rng.normal(size=6 * M)
        h = 1e-6
        fd = -(force(X + h * v[:3 * M].reshape(-1, 3), rotate_frames(D, h * v[3 * M:].reshape(-1, 3)))
               - force(X - h * v[:3 * M].reshape(-1, 3), rotate_frames(D, -h * v[3 * M:].reshape(-1, 3)))) / (2 * h)
        assert np.abs(J @ v - fd).max() < 1e-5 * np.abs(fd).max()
    K = rod_stiffness(X, D, model.rod).toarray()
    assert np.abs(K - K.T).max() < 1e-6 * np.abs(K).max()
    assert np.linalg.eigvalsh(0.5 * (K + K.T)).min() > -1e-6 * np.abs(K).max()
    w = np.array([0.2, -0.1, 0.4])
    rigid = np.concatenate([np.cross(w, X - X.mean(0)).ravel(), np.tile(w, M)])
    assert np.abs(K @ rigid).max() < 1e-5 * np.abs(K).max() * np.abs(rigid).max()
    # pose coupling: on a rigid motion of the whole swimmer (body markers, base points and
    # base triads) the Gauss-Newton stiffness of springs + attachment, with the pose
    # eliminated, vanishes; on a body deformation it is alpha (up to the rigid projection)
    UB, UF, Hqq = pose_coupling(model, R, C, sim.D[:, 0, 2])
    alpha, nB, nF = model.params.body.alpha, lay.n_body, lay.n_flagella
    n = 3 * nB + 6 * nF
    U = np.concatenate([UB.reshape(-1, 6)] + [UF[k] for k in range(nF)])
    Hyy = np.zeros((n, n))
    Hyy[:3 * nB, :3 * nB] = alpha * np.eye(3 * nB)
    for k in range(nF):
        o = 3 * nB + 6 * k
        d3 = sim.D[k, 0, 2]
        Hyy[o:o + 3, o:o + 3] = ap.beta * np.eye(3)
        Hyy[o + 3:o + 6, o + 3:o + 6] = ap.gamma * (np.eye(3) - np.outer(d3, d3))
    Keff = Hyy - U @ np.linalg.solve(Hqq, U.T)
    v0 = np.array([0.1, -0.2, 0.3])
    XB = C + model.Z @ R.T                               # the rigid copy (the pose's markers)
    X0 = C + model.ZF @ R.T
    rig = np.concatenate([(v0 + np.cross(w, XB)).ravel()]
                         + [np.concatenate([v0 + np.cross(w, X0[k]), w]) for k in range(nF)])
    # Gauss-Newton terms see a rigid turn only through the residuals themselves (they turn
    # with it): |K rig| ~ beta |Y^F - X_0| |w| + gamma |D3 - E| |w|, small, never alpha |rig|
    XF0 = sim.X[[lay.base_index(k) for k in range(nF)]]
    res = max(ap.beta * np.abs(X0 - XF0).max(),
              ap.gamma * np.abs(sim.D[:, 0, 2] - model.E_ref @ R.T).max())
    assert np.abs(Keff @ rig).max() < 20 * res * np.abs(w).max() + 1e-9
    assert np.linalg.eigvalsh(0.5 * (Keff + Keff.T)).min() > -1e-9


def test_integrator_params_validation():
    with pytest.raises(ValueError, match="order"):
        IntegratorParams(method="imex", order=4)
    with pytest.raises(ValueError, match="jacobian"):
        IntegratorParams(method="imex", jacobian="exact")
    with pytest.raises(ValueError, match="method"):
        IntegratorParams(method="implicit")
    with pytest.raises(ValueError, match="body_coupling"):
        IntegratorParams(method="imex", body_coupling="near")
    with pytest.raises(ValueError, match="near_xi"):
        IntegratorParams(method="imex", body_coupling="full", near_xi=0.2)
    with pytest.raises(ValueError, match="coupling_interval"):
        IntegratorParams(method="imex", coupling_interval=-1e-4)


def _imex_case(tmp_path, dt, t_end, fluid=""):
    """The tiny case of tests/test_driver.py with method = "imex" at dt, a frame every step."""
    from test_driver import TINY
    d = tmp_path / "case"
    d.mkdir()
    text = TINY.format(t_end=t_end, ckpt=5, extra="").replace(
        'method = "euler"\ndt = 1.0e-6', f'method = "imex"\ndt = {dt!r}').replace(
        "trajectory_every = 2.0e-6", f"trajectory_every = {dt!r}").replace(
        "[integrator]", fluid + "[integrator]")
    (d / "case.toml").write_text(text)
    return d


def test_imex_case_runs_from_the_command_line(tmp_path):
    """[integrator] method = "imex" in a case file: the run is written, summary.json counts
    the fluid solves (two per ROS2 step, plus the halved ones and the final frame)."""
    import json
    from ibsolver.cli import main
    d = _imex_case(tmp_path, 5.0e-5, 1.0e-3)
    assert main(["run", str(d)]) == 0
    s = json.loads((d / "output" / "summary.json").read_text())
    st = s["imex"]
    assert st["steps"] == 20 + st["halvings"]                # a halving: two accepted halves
    assert st["linear_solves"] == 2 * (st["steps"] + st["halvings"])   # rejected tries too
    assert s["n_evals"] == 2 * st["steps"] + st["halvings"] + 1
    assert s["max_net_force"] < 1e-12


@pytest.mark.parametrize("fluid", [
    "[fluid]\nsolver = 'fft'\noptions = {box = 12.0, n = 32}\n",
    "[fluid]\nsolver = 'mac'\noptions = {box = 12.0, n = 24, kernel = 'peskin4'}\n",
])
def test_imex_runs_on_the_grid_backends(tmp_path, fluid):
    """The local blocks come from the free-space blob kernel whatever the backend: imex at
    5e-5 s (far beyond the explicit limits) runs on the periodic grid solvers too, force-free."""
    from ibsolver import io
    from ibsolver.cli import main
    d = _imex_case(tmp_path, 5.0e-5, 4.0e-4, fluid)
    assert main(["run", str(d)]) == 0
    with io.RunReader(d / "output" / "run.h5") as r:
        assert r.n_frames == 9
        assert np.abs(r.series("net_force")).max() < 1e-12
        E = r.series("energy").sum(axis=(1, 2))
        # from a stress-free start the motors load the rods; bounded by both flagella twisted
        # along their whole length by the larger torque, tau^2 L / (2 a_3) each
        assert np.all(np.isfinite(E)) and E[0] < 1e-20 and 0 < E[-1] < 2 * 0.0025 ** 2 * 1.6 / (2 * 3.5e-3)


def test_imex_warns_above_its_measured_stable_step(tmp_path):
    from ibsolver.cli import main
    d = _imex_case(tmp_path, 2.0e-4, 4.0e-4)
    assert main(["run", str(d)]) == 0
    log = (d / "output" / "run.log").read_text()
    assert "warning: [integrator] dt = 0.0002 s is above the largest imex step" in log


def test_imex_stable_step_warning_is_per_order():
    """The preflight's limit is the one measured for the method's order: ROS34PW2 (unstable at
    1e-4 s) is warned about at 8e-5 s, ROS2 (stable at 1e-4 s) is not."""
    from ibsolver.cases.swimmer import preflight
    warn = lambda order, dt: preflight({"run": {"check_stability": True}, "params":  # noqa: E731
                                        _small(method="imex", dt=dt, order=order)})
    assert "order 3" in warn(3, 8e-5)["warning"]
    assert warn(3, 7e-5) == {} and warn(2, 8e-5) == {}
    assert "order 2" in warn(2, 1.5e-4)["warning"]
    assert "order 1" in warn(1, 5e-5)["warning"] and warn(1, 2.5e-5) == {}
    stiff = _small(method="imex", dt=5e-5, order=2)
    stiff = dataclasses.replace(stiff, swimmer=dataclasses.replace(
        stiff.swimmer, flagellum=dataclasses.replace(stiff.swimmer.flagellum, bend_hook=3e-3)))
    w = preflight({"run": {"check_stability": True}, "params": stiff})["warning"]
    assert "a hook stiffer than the default" in w and "2.5e-05 s" in w


@pytest.mark.parametrize("n_flagella", [0, 1, 3])
def test_imex_any_number_of_flagella(n_flagella):
    sim = Simulation(_small(motors=(TorqueSchedule.constant(-0.0025),) * n_flagella,
                            method="imex", dt=5e-5))
    sim.X[:sim.model.layout.n_body] += 1e-3 * np.random.default_rng(6).normal(
        size=(sim.model.layout.n_body, 3))                 # something for the body to relax
    for _ in range(10):
        X = sim.X
        G, T, rep = sim.step()
        f, q = net_force_torque(X, G, T)
        assert np.abs(f).max() < 1e-13 and np.abs(q).max() < 1e-13
    assert np.all(np.isfinite(sim.X)) and sim.implicit.stats.steps >= 10


@pytest.mark.parametrize("near_xi, coupling, nystrom_tol, tol", [
    (0.0, "none", None, 2e-4), (0.15, "none", None, 2e-4),
    (0.0, "full", 1e-12, 2e-4),     # Nyström rank 128: the algebra, to the single-precision LU
    (0.0, "full", None, 1.5e-3)])   # rank 64: its blocks G R Φ ≈ P Qᵀ are off by ~√(1e-6)
def test_direct_solve_equals_the_assembled_W(near_xi, coupling, nystrom_tol, tol, monkeypatch):
    """The block / Schur / Woodbury solve reproduces W⁻¹ b of W = I + h A K assembled densely
    (A = the body and all-flagella blocks, with near_xi their near coupling computed here from
    the split's quadrature, not the code's table, or with body_coupling = "full" the whole
    cross blocks of the mobility of all markers; K with the body pose eliminated). With "full"
    the solve's body–flagella blocks come from the Nyström projection of the body term, exact
    as its rank grows."""
    import ibsolver.implicit as implicit
    if nystrom_tol is not None:
        monkeypatch.setattr(implicit, "_NYSTROM_TOL", nystrom_tol)
    from ibsolver.fluids.ewald import closed_form_coefficients, far_symbol, radial_coefficients
    from ibsolver.fluids.stokeslet import mobility_matrix
    from ibsolver.rotations import skew
    sim = _start(_small(method="imex", dt=5e-5, near_xi=near_xi, body_coupling=coupling), t0=2e-4)
    imp, lay, m = sim.implicit, sim.model.layout, sim.model
    X, D = sim.X, sim.D
    _, _, (G, T, rep) = sim.velocities(X, D, sim.t, sim.guess)
    h = 3e-5
    solve = imp._solver(X, D, rep, h)
    nB, mu = lay.n_body, sim.params.fluid.mu
    XF = X[lay.flagella]
    AF = mobility_matrix(XF, m.eps[lay.flagella], mu)
    Rb = np.kron(np.eye(nB), rep.R)
    n = 3 * nB + AF.shape[0]
    A = np.zeros((n, n))
    A[:3 * nB, :3 * nB] = Rb @ imp._MZ @ Rb.T                      # the body at its rigid copy
    A[3 * nB:, 3 * nB:] = AF
    n_near = 0
    if coupling == "full":     # the cross blocks of the whole mobility, body forces only
        n_all = nB + XF.shape[0]
        Mall = mobility_matrix(np.concatenate([X[:nB], XF]),
                               np.concatenate([m.eps[:nB], m.eps[lay.flagella]]), mu)
        rows = np.r_[3 * nB:3 * n_all, 3 * n_all + 3 * nB:6 * n_all]
        A[3 * nB:, :3 * nB] = Mall[np.ix_(rows, np.arange(3 * nB))]
        A[:3 * nB, 3 * nB:] = A[3 * nB:, :3 * nB].T
        n_near = nB
    if near_xi:
        eps = m.params.body.eps
        r = XF[:, None, :] - X[None, :nB, :]                         # (m, nB, 3)
        d = np.linalg.norm(r, axis=2)
        close = d < 8 * near_xi
        n_near = int(close.any(axis=0).sum())
        dd = d[close]
        a, b, c = closed_form_coefficients(dd, eps, mu)[:3] - radial_coefficients(
            dd, lambda k: far_symbol(k, eps, near_xi), 13.5 / near_xi, mu)[:3]
        rr = r[close]
        blk_u = a[:, None, None] * np.eye(3) + b[:, None, None] * rr[:, :, None] * rr[:, None, :]
        blk_w = -c[:, None, None] * skew(rr)
        mF = XF.shape[0]
        P, J = np.nonzero(close)
        for k in range(len(P)):
            p, j = P[k], J[k]
            for off, blk in ((0, blk_u[k]), (3 * mF, blk_w[k])):
                A[3 * nB + off + 3 * p:3 * nB + off + 3 * p + 3, 3 * j:3 * j + 3] = blk
                A[3 * j:3 * j + 3, 3 * nB + off + 3 * p:3 * nB + off + 3 * p + 3] = blk.T
    K = imp.dense_stiffness(X, D, rep)
    W = np.eye(n) + h * A @ K
    b = np.random.default_rng(7).normal(size=n)
    xe = np.linalg.solve(W, b)
    assert (n_near > 0) == (near_xi > 0 or coupling == "full")
    assert np.abs(solve(b) - xe).max() < tol * np.abs(xe).max()    # single-precision LU
    if n_near:   # and the coupling matters: without it the solve is far off
        A0 = A.copy()
        A0[:3 * nB, 3 * nB:] = 0.0
        A0[3 * nB:, :3 * nB] = 0.0
        x0 = np.linalg.solve(np.eye(n) + h * A0 @ K, b)
        assert np.abs(x0 - xe).max() > 30 * np.abs(solve(b) - xe).max()


def test_near_coupling_keeps_the_split_positive():
    """The stability argument (docs/stability.md): linearly implicit Euler is unconditionally
    stable for dY/dt = −𝓜KY when 2A − 𝓜 ≥ 0. With the body–flagella near coupling A holds
    the body and flagella blocks of 𝓜 and the near part of the cross blocks; then
    2A − 𝓜 = S 𝓕 S + 𝓝 (𝓕, 𝓝 the far and near parts of the split, both positive). A
    cross block cut off sharply (the same entries inside r_c, zero outside) is not."""
    from ibsolver.fluids.stokeslet import mobility_matrix
    from ibsolver.implicit import near_cross_mobility
    sim = _start(_small(method="imex", dt=5e-5, near_xi=0.4), t0=2e-4)
    lay, m, nB = sim.model.layout, sim.model, sim.model.layout.n_body
    X, XF = sim.X, sim.X[lay.flagella]
    mF = XF.shape[0]
    n_all = nB + mF
    Mall = mobility_matrix(np.concatenate([X[:nB], XF]),
                           np.concatenate([m.eps[:nB], m.eps[lay.flagella]]), sim.params.fluid.mu)
    idx = np.r_[0:3 * n_all, 3 * n_all + 3 * nB:6 * n_all]         # body x, flagella x, θ
    Mm = Mall[np.ix_(idx, idx)]
    G, N = near_cross_mobility(XF, X[:nB], sim.implicit._near_tab)
    N3 = (3 * N[:, None] + np.arange(3)).ravel()
    fl = 3 * nB + np.arange(6 * mF)

    def min_eig(cross):
        A = Mm.copy()
        A[:3 * nB, 3 * nB:] = 0.0
        A[3 * nB:, :3 * nB] = 0.0
        A[np.ix_(fl, N3)] = cross
        A[np.ix_(N3, fl)] = cross.T
        ev = np.linalg.eigvalsh(2 * A - Mm)
        return ev.min() / ev.max()

    assert len(N) > 5
    assert min_eig(G) > 1e-6
    assert min_eig(Mm[np.ix_(fl, N3)]) < 0          # the sharp cut of the full cross mobility


def test_strain_guard_halves_a_step_that_changes_a_segment_length():
    """max_strain_change: a step changing a flagellar segment's length by more than that
    fraction of ds is halved; at the default (0.05) the small swimmer past its start takes no
    halvings, with a limit no step can meet the guard halves until it gives up and says why;
    the measured change equals the segment lengths' own."""
    sim = _start(_small(method="imex", dt=5e-5, body_coupling="full"))
    for _ in range(5):
        sim.step()
    assert sim.implicit.stats.halvings == 0
    imp, fl = sim.implicit, sim.model.layout.flagella
    X2 = sim.X.copy()
    X2[fl.start + 3] += np.array([0.0, 0.0, 0.02])             # one point of flagellum 0 moved
    seg = lambda Z: np.linalg.norm(np.diff(Z[fl][:sim.model.layout.n_points], axis=0), axis=1)
    expect = np.abs(seg(X2) - seg(sim.X)).max() / sim.model.rod.ds
    assert imp._strain_change(sim.X, X2) == pytest.approx(expect, rel=1e-12) and expect > 0.01
    tight = _start(_small(method="imex", dt=5e-5, body_coupling="full", max_strain_change=1e-12))
    tight.implicit.max_halvings = 2
    with pytest.raises(FloatingPointError, match="segment's length"):
        tight.step()
    assert tight.implicit.stats.halvings == 2                  # depth 0 and 1 halved, 2 gave up
