"""The assembled swimmer (ibsolver.structures.swimmer, ibsolver.params, ibsolver.simulation)."""
import numpy as np
import pytest

from ibsolver.params import (BodyParams, FlagellumParams, IntegratorParams, SimulationParams,
                             SwimmerParams)
from ibsolver.simulation import Simulation, run, summary
from ibsolver.structures.motor import TorqueSchedule
from ibsolver.structures.swimmer import build_model, initial_state, net_force_torque, total_energy


def test_layout_and_initial_state():
    p = SwimmerParams()
    model = build_model(p)
    lay = model.layout
    assert lay.n_markers == lay.n_body + 2 * lay.n_points
    assert lay.flagellum(0).start == lay.n_body and lay.flagellum(1).stop == lay.n_markers
    X, D, C, R = initial_state(model)
    for n in range(2):
        base = X[lay.base_index(n)]
        assert np.abs(base - model.ZF[n]).max() < 1e-14, "base not at its attachment point"
        assert abs(D[n, 0, 2] @ model.E_ref[n] - 1) < 1e-12, "base tangent not along the normal"
        ds = np.linalg.norm(np.diff(X[lay.flagellum(n)], axis=0), axis=1)
        assert np.abs(ds / p.flagellum.ds - 1).max() < 1e-3
    # hook half points carry the hook moduli and no intrinsic curvature
    n_hook = int(round(p.flagellum.hook_length / p.flagellum.ds))
    assert np.all(model.rod.bend_twist[:n_hook, 0] == p.flagellum.bend_hook)
    assert np.all(model.rod.intrinsic[:n_hook] == 0)
    assert np.all(model.rod.intrinsic[n_hook:, 2] < 0), "filament must be left-handed (kappa3 < 0)"
    assert np.all(model.eps[:lay.n_body] == p.body.eps) and np.all(model.eps[lay.n_body:] == p.flagellum.eps)


def test_swimmer_is_force_and_torque_free_every_step():
    """Net force and torque (about the origin) on the fluid vanish to round-off at every step,
    with a reversing motor on one flagellum and a constant one on the other."""
    motors = (TorqueSchedule.constant(-0.0025), TorqueSchedule.reversal(0.004, 5e-7))
    sp = SwimmerParams(motors=motors)
    sim = Simulation(SimulationParams(swimmer=sp, integrator=IntegratorParams(method="euler", dt=1e-7)))
    worst = 0.0
    for _ in range(15):
        X = sim.X
        G, T, rep = sim.step()
        f, q = net_force_torque(X, G, T)
        scale = np.abs(G).sum() + np.abs(T).sum() / 1.0
        worst = max(worst, np.abs(f).max() / scale, np.abs(q).max() / (scale * np.abs(X).max()))
        # the body receives the motors' counter-torque: without it the torque would be ~|tau|
        assert np.abs(q).max() < 1e-12 * 0.0025 * 1e3
    assert worst < 1e-12, f"net force/torque relative to the load: {worst:.2e}"


def _coarse(tau, t_end=0.012):
    """A coarse swimmer (ds 0.1, eps 0.2, short filaments, body spacing 0.2) for a fast direction
    check; the same model and code path as the default one."""
    sp = SwimmerParams(
        body=BodyParams(spacing=0.2, eps=0.2),
        flagellum=FlagellumParams(ds=0.1, eps=0.2, filament_length=4.0, hook_length=0.2),
        motors=(TorqueSchedule.constant(tau),) * 2)
    p = SimulationParams(swimmer=sp, integrator=IntegratorParams(method="rkc", dt=1e-5, stages=8))
    return summary(run(p, t_end, record_every=2e-5))


@pytest.mark.parametrize("tau, sign", [(-0.0025, +1), (0.0025, -1)])
def test_push_swims_body_first_pull_flagella_first(tau, sign):
    """Left-handed filaments: tau < 0 (CCW) swims body-first, tau > 0 (CW) flagella-first; the
    motors turn with the sign of tau relative to the body and the body counter-rotates."""
    s = _coarse(tau)
    assert np.sign(s["speed_um_per_s"]) == sign and abs(s["speed_um_per_s"]) > 2.0, s
    assert all(np.sign(r) == np.sign(tau) and abs(r) > 20 for r in s["motor_rate_hz"]), s
    # the body turns opposite to the bundle: about +axis for CCW (push), -axis for CW
    assert np.sign(s["body_rate_hz"]) == -np.sign(tau), s
    assert s["max_net_force"] < 1e-12 and s["max_net_torque"] < 1e-12


def test_params_from_dict_rejects_unknown_keys_and_bad_values():
    p = SimulationParams.from_dict({"swimmer": {"n_flagella": 3, "motors": -0.002,
                                                "flagellum": {"ds": 0.1}},
                                    "integrator": {"method": "euler", "dt": 1e-7}})
    assert p.swimmer.n_flagella == 3 and len(p.swimmer.motors) == 3
    assert p.swimmer.motors[2](0.0) == -0.002 and p.swimmer.flagellum.ds == 0.1
    with pytest.raises(ValueError, match="bend_hok.*did you mean 'bend_hook'"):
        SimulationParams.from_dict({"swimmer": {"flagellum": {"bend_hok": 1e-4}}})
    with pytest.raises(ValueError, match="unknown key"):
        SimulationParams.from_dict({"swimer": {}})
    with pytest.raises(ValueError, match="alpha"):
        BodyParams(alpha=-1.0)
    with pytest.raises(ValueError, match="one schedule per flagellum"):
        SwimmerParams(n_flagella=3)
    with pytest.raises(ValueError, match="handedness"):
        FlagellumParams(handedness=0)


def test_torque_schedules():
    s = TorqueSchedule.ramp(0.0, -0.004, 1e-3, 2e-3)
    assert s(0.0) == 0.0 and s(1.5e-3) == pytest.approx(-0.002, abs=1e-15) and s(5e-3) == -0.004
    r = TorqueSchedule.reversal(0.0025, 1e-3)
    assert r(0.999e-3) == 0.0025 and r(1e-3) == -0.0025
    pz = TorqueSchedule.pause(-0.0025, 1e-3, 2e-3, ramp=1e-4)
    assert pz(0.5e-3) == -0.0025 and pz(1.5e-3) == 0.0 and pz(0.95e-3) == pytest.approx(-0.00125, abs=1e-15)
    assert TorqueSchedule.from_dict({"kind": "reversal", "tau": 1e-3, "t_switch": 0.1})(0.2) == -1e-3
    with pytest.raises(ValueError, match="non-decreasing"):
        TorqueSchedule((1.0, 0.0), (1.0, 2.0))
    with pytest.raises(ValueError, match="unknown"):
        TorqueSchedule.from_dict({"kind": "sine"})


def test_body_solve_balances_the_attachment_and_motor_load():
    """The one body solve with the flagella's anchors: at the solved pose the springs carry
    minus the attachment reactions and the motors' counter-torque, written out here
    independently (beta (Y^F - X0), gamma D3 x E on the rods, -tau E from the motors)."""
    from ibsolver.structures import body
    from ibsolver.rotations import rodrigues
    rng = np.random.default_rng(5)
    model = build_model(SwimmerParams())
    X, D, C, R = initial_state(model)
    lay = model.layout
    XB = X[lay.body] + 1e-4 * rng.normal(size=(lay.n_body, 3))
    X0 = X[[lay.base_index(n) for n in range(2)]] + 1e-3 * rng.normal(size=(2, 3))
    D3 = D[:, 0, 2] + 0.05 * rng.normal(size=(2, 3))
    tau, beta, gamma = np.array([-0.0025, 0.004]), 1.0, 0.05
    C0, R0 = np.array([0.01, 0, 0]), rodrigues(np.array([0.0, 0.02, 0.01]))
    anchors = body.AnchorLoad(model.ZF, model.E_ref, X0, D3, tau, beta, gamma)
    C1, R1, info = body.solve_rigid(XB, model.Z, 0.1, C0, R0, anchors=anchors)
    YF, E = C1 + model.ZF @ R1.T, model.E_ref @ R1.T
    f_rod, n_rod = beta * (YF - X0), gamma * np.cross(D3, E) - tau[:, None] * E
    f_body, n_body = -f_rod.sum(0), (np.cross(YF - C1, -f_rod) - n_rod).sum(0)
    np.testing.assert_allclose(body.body_load(C1, R1, anchors), (f_body, n_body), rtol=0, atol=1e-15)
    F = body.spring_forces(XB, C1, R1, model.Z, 0.1)
    r = np.concatenate([F.sum(0) + f_body, np.cross(model.Z @ R1.T, F).sum(0) + n_body])
    assert np.abs(r).max() < 1e-13, f"balance residual {np.abs(r).max():.2e}"
    assert info.iterations <= 12


def test_summary_on_a_prescribed_motion():
    """summary() recovers the speed, body rate and motor rates of a synthetic history: body
    translating at 20 um/s along its axis (body-first) while spinning at +50 Hz about it; base
    triads turning at -150 Hz (CCW, about +E) relative to the body."""
    from ibsolver.rotations import rodrigues
    from ibsolver.simulation import History
    from ibsolver.structures.swimmer import ForceReport
    model = build_model(SwimmerParams())
    h = History(E_ref=model.E_ref.copy(), params=SimulationParams())
    axis0 = np.array([0.0, 0.6, 0.8])
    R0 = np.array([[1.0, 0, 0], [0, 0.8, 0.6], [0, -0.6, 0.8]])  # R0 e_z = axis0
    X, D, _, _ = initial_state(model)
    D0 = D[:, 0].copy()
    for k in range(2001):
        t = k * 1e-5
        R = rodrigues(2 * np.pi * 50 * t * axis0) @ R0
        C = 20.0 * t * axis0
        base = np.stack([R @ rodrigues(2 * np.pi * 150 * t * model.E_ref[n]) @ D0[n].T for n in range(2)])
        Dk = D.copy()
        Dk[:, 0] = np.transpose(base, (0, 2, 1))
        rep = ForceReport(C, R, np.zeros(2), np.zeros((2, 3)), np.zeros((2, 3)), 1)
        h.record(t, X, Dk, np.zeros_like(X), np.zeros_like(X), rep)
    s = summary(h, turns=5)
    assert abs(s["speed_um_per_s"] - 20.0) < 1e-9
    assert abs(s["body_rate_hz"] - 50.0) < 1e-6
    assert all(abs(r + 150.0) < 1e-6 for r in s["motor_rate_hz"]), s["motor_rate_hz"]
    assert abs(s["window_s"] - min(5 / 150, 0.5 * 0.02)) < 2e-5  # 5 turns, at most half the run


def _rest_shape(kappa, ds, n_hook_points):
    """Integrate the rest shape of intrinsic strains kappa (M-1, 3) from a straight start along
    e_z (Darboux vector sum_i kappa_i D^i per half point; O(ds^2))."""
    from ibsolver.rotations import rodrigues
    D = np.eye(3)
    X = [np.zeros(3)]
    for k in kappa:
        w = ds * (k @ D)                       # lab-frame rotation vector of the segment
        Rh = rodrigues(0.5 * w)
        X.append(X[-1] + ds * (Rh @ D[2]))     # chord along the half-point tangent
        D = D @ rodrigues(w).T
    return np.array(X)


def _axis_angle_deg(X, j0, pitch_points):
    """Angle between the helix axis (mean chord over whole turns from point j0) and e_z."""
    n = (X.shape[0] - 1 - j0) // pitch_points * pitch_points
    a = X[j0 + n] - X[j0]
    return float(np.degrees(np.arccos(a[2] / np.linalg.norm(a))))


def test_reference_rest_strains_make_the_start_stress_free():
    """The default rest strains are those of the discrete ramped reference flagellum: the
    initial elastic energy vanishes to round-off (the step strains leave the ramped start
    pre-stressed), kappa is zero on the straight hook, ramps up, and reaches the helix's
    constant values (geometry.helix_strains) on the filament; the rest helix continues the hook
    (its axis along it) where the step strains tilt it by the helix pitch angle
    arctan(2 pi R / lambda) = 38 deg."""
    from ibsolver.geometry import helix_strains
    fp = FlagellumParams()
    ref, step = (build_model(SwimmerParams(flagellum=FlagellumParams(intrinsic=k)))
                 for k in ("reference", "step"))
    for model in (ref, step):
        X, D, _, _ = initial_state(model)
        E = total_energy(model, X, D)
        if model is ref:
            assert max(max(e.bending, e.twist, e.shear, e.stretch) for e in E) < 1e-25, E
        else:
            assert min(e.bending for e in E) > 1e-3, E        # the pre-stressed start
    k = ref.rod.intrinsic
    n_hook = int(round(fp.hook_length / fp.ds))
    assert np.abs(k[:n_hook]).max() < 1e-12
    s_half = (np.arange(k.shape[0]) + 0.5) * fp.ds
    for past_hook, tol in ((2.0, 2e-2), (4.0, 2e-3)):    # O(ds^2) and the ramp's e^(-c s^2)
        far = s_half > fp.hook_length + past_hook
        np.testing.assert_allclose(k[far], np.tile(helix_strains(0.25, 2.0, -1), (far.sum(), 1)),
                                   rtol=0, atol=tol)
    assert np.abs(k[n_hook:n_hook + 3, :2]).max() < 1.6      # the ramp: less curved than the helix
    pitch_points = int(round(2.0 * np.hypot(1, 2 * np.pi * 0.25 / 2.0) / fp.ds))
    j0 = n_hook + int(round(2.0 / fp.ds))
    ang_ref = _axis_angle_deg(_rest_shape(k, fp.ds, n_hook), j0, pitch_points)
    ang_step = _axis_angle_deg(_rest_shape(step.rod.intrinsic, fp.ds, n_hook), n_hook, pitch_points)
    assert ang_ref < 1.5, ang_ref
    assert abs(ang_step - np.degrees(np.arctan(2 * np.pi * 0.25 / 2.0))) < 2.0, ang_step


def test_intrinsic_option_is_validated():
    with pytest.raises(ValueError, match="intrinsic"):
        FlagellumParams(intrinsic="ramped")


def test_repulsion_range_follows_the_filament_thickness():
    """Without a range the repulsion acts at 1.2 ε_F (two filaments of effective radius ≈ 0.61 ε
    touch): 0.12 µm on the default flagellum, 0.24 µm on the coarse one; a given range is kept;
    the resolved range is what the model and the same-flagellum exclusion use."""
    from ibsolver.params import FlagellumParams, RepulsionConfig, SwimmerParams
    from ibsolver.structures.swimmer import build_model
    assert SwimmerParams().repulsion.range == 0.12
    coarse = SwimmerParams(flagellum=FlagellumParams(ds=0.1, eps=0.2))
    assert abs(coarse.repulsion.range - 0.24) < 1e-15
    assert build_model(coarse).repulsion.n_exclude == int(np.ceil(0.24 / 0.1)) + 1
    kept = SwimmerParams(flagellum=FlagellumParams(ds=0.1, eps=0.2),
                         repulsion=RepulsionConfig(range=0.12))
    assert kept.repulsion.range == 0.12 and build_model(kept).repulsion.range == 0.12
