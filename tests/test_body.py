"""Rigid capsule body with penalty coupling (ibsolver.structures.body, geometry.capsule_markers)."""
import numpy as np

from ibsolver.fluids import make_solver
from ibsolver.fluids.stokeslet import mobility_matrix
from ibsolver.geometry import capsule_markers
from ibsolver.rotations import rodrigues, rotation_vector
from ibsolver.structures import body

MU = 1.0e-6


def test_capsule_markers_quasi_uniform_and_centred():
    from scipy.spatial import cKDTree
    Z = capsule_markers(2.5, 0.45, 0.1)
    assert abs(Z.shape[0] - 707) < 30  # area / h^2 = 7.07 um^2 / 0.01 um^2
    assert np.abs(Z.mean(0)).max() < 1e-15
    d, _ = cKDTree(Z).query(Z, 2)
    nn = d[:, 1]
    assert 0.85 < nn.min() / 0.1 and nn.max() / 0.1 < 1.15, f"nearest spacing {nn.min():.3f}..{nn.max():.3f}"
    # on the surface: distance to the axis segment equals the radius
    zc = np.clip(Z[:, 2], -0.8, 0.8)
    r = np.sqrt(Z[:, 0] ** 2 + Z[:, 1] ** 2 + (Z[:, 2] - zc) ** 2)
    assert np.abs(r - 0.45).max() < 1e-12


def test_solve_recovers_prescribed_pose():
    Z = capsule_markers(2.5, 0.45, 0.2)
    C_true = np.array([0.3, -1.2, 2.0])
    R_true = rodrigues(np.array([0.4, -0.2, 1.1]))
    XB = body.rigid_positions(C_true, R_true, Z)
    C, R, info = body.solve_rigid(XB, Z, 0.1, np.zeros(3), rodrigues(np.array([0.1, 0.2, 0.6])))
    assert np.abs(C - C_true).max() < 1e-13
    err = np.abs(rotation_vector(R @ R_true.T)).max()
    assert err < 1e-13, f"rotation error {err:.2e} rad after {info.iterations} iterations"


def test_solve_balances_a_pose_dependent_load():
    """A load that depends on (C, R) (like the attachment springs): at the solution the springs
    carry exactly minus the load, force and torque."""
    rng = np.random.default_rng(3)
    Z = capsule_markers(2.5, 0.45, 0.15)
    XB = body.rigid_positions(np.zeros(3), np.eye(3), Z) + 1e-3 * rng.normal(size=Z.shape)
    P0 = np.array([[0.1, 0.2, -1.2], [-0.1, -0.2, -1.2]])
    E0 = np.array([[0.0, 0.0, -1.0], [0.0, 0.1, -1.0]]) / np.array([[1.0], [np.hypot(0.1, 1)]])
    D3 = np.array([[0.05, 0.0, -1.0], [0.0, 0.0, -1.0]])
    beta, gamma, tau = 1.0, 0.05, np.array([2.5e-3, -1e-3])
    anchors = body.AnchorLoad(P0, E0, P0 + 0.01, D3, tau, beta, gamma)

    def load(C, R):                                # the same load, written out independently
        Y, E = C + P0 @ R.T, E0 @ R.T
        f_rod = beta * (Y - (P0 + 0.01))          # pulls the anchor points towards P0 + 0.01
        n_rod = gamma * np.cross(D3, E) - tau[:, None] * E
        return -f_rod.sum(0), (np.cross(Y - C, -f_rod) - n_rod).sum(0)

    alpha = 0.1
    f_c, n_c = np.array([1e-4, 0, -2e-4]), np.array([0, 3e-4, 0])
    C, R, info = body.solve_rigid(XB, Z, alpha, np.zeros(3), np.eye(3), anchors=anchors,
                                  f_ext=f_c, n_ext=n_c)
    F = body.spring_forces(XB, C, R, Z, alpha)
    f, n = load(C, R)
    f, n = f + f_c, n + n_c
    ef = np.abs(F.sum(0) + f).max()
    en = np.abs(np.cross(Z @ R.T, F).sum(0) + n).max()
    assert ef < 1e-12 * np.abs(f).max() and en < 1e-12 * np.abs(n).max(), f"balance residual force {ef:.2e}, torque {en:.2e}"
    assert info.iterations < 20


def test_penalty_body_reproduces_rigid_resistance():
    """The penalty body under a constant external force and torque moves like the rigid body
    with the same markers: its velocity and angular velocity equal the solution of the rigid
    resistance problem (dense regularized-Stokeslet mobility), to O(load / (alpha n_B))."""
    Z = capsule_markers(2.5, 0.45, 0.25)
    n = Z.shape[0]
    eps, alpha = 0.1, 0.1
    Mfull = mobility_matrix(Z, eps, MU)
    Mt = Mfull[:3 * n, :3 * n]
    # rigid resistance: forces giving unit translations / rotations
    K = np.zeros((6, 6))
    for k in range(6):
        v = np.zeros((n, 3))
        if k < 3:
            v[:, k] = 1.0
        else:
            v = np.cross(np.eye(3)[k - 3], Z)
        g = np.linalg.solve(Mt, v.ravel()).reshape(n, 3)
        K[:3, k] = g.sum(0)
        K[3:, k] = np.cross(Z, g).sum(0)
    f_ext = np.array([2e-5, -1e-5, 3e-5])
    n_ext = np.array([1e-5, 2e-5, -4e-5])
    V_pred = np.linalg.solve(K, np.concatenate([f_ext, n_ext]))

    solver = make_solver("stokeslet", mu=MU, eps=eps)
    XB = Z.copy()
    C, R = np.zeros(3), np.eye(3)
    dt = 5e-6
    hist = []
    for _ in range(300):
        C, R, _ = body.solve_rigid(XB, Z, alpha, C, R, f_ext=f_ext, n_ext=n_ext)
        hist.append((C.copy(), R.copy()))
        G = -body.spring_forces(XB, C, R, Z, alpha)
        U, _ = solver.velocities(XB, G, None)
        XB = XB + dt * U
    (C1, R1), (C2, R2) = hist[-101], hist[-1]
    V = (C2 - C1) / (100 * dt)
    Om = rotation_vector(R2 @ R1.T) / (100 * dt)
    errV = np.abs(V - V_pred[:3]).max() / np.abs(V_pred[:3]).max()
    errO = np.abs(Om - V_pred[3:]).max() / np.abs(V_pred[3:]).max()
    assert errV < 2e-3 and errO < 2e-3, f"velocity error {errV:.2e}, angular velocity error {errO:.2e}"
    # the two copies stay together: ~1 % of the spacing or better
    dev = np.abs(XB - body.rigid_positions(C, R, Z)).max()
    assert dev < 0.01 * 0.25, f"X^B - Y^B = {dev:.2e} um"


def test_solve_converges_when_the_load_turns_strongly_with_the_pose():
    """Strong attachment springs and a large start error: the load's Jacobian changes along
    the iteration, so the chord iteration on the first Jacobian crawls; solve_rigid rebuilds it
    when an iteration fails to halve the residual and converges in a few iterations."""
    Z = capsule_markers(2.5, 0.45, 0.2)
    XB = body.rigid_positions(np.zeros(3), np.eye(3), Z)
    P0 = np.array([[0.1, 0.2, -1.2], [-0.1, -0.2, -1.2]])
    E0 = np.array([[0.0, 0.0, -1.0], [0.0, 0.0, -1.0]])
    anchors = body.AnchorLoad(P0, E0, P0 + np.array([0.3, -0.2, 0.1]), np.array([[0.6, 0.0, -0.8],
                              [0.0, 0.6, -0.8]]), np.array([6e-3, 6e-3]), 20.0, 2.0)
    C, R, info = body.solve_rigid(XB, Z, 0.1, np.array([0.5, 0.5, 0.0]),
                                  rodrigues(np.array([0.0, 0.9, 0.4])), anchors=anchors)
    f, n = body.body_load(C, R, anchors)
    F = body.spring_forces(XB, C, R, Z, 0.1)
    assert np.abs(F.sum(0) + f).max() < 1e-12 * np.abs(f).max()
    assert np.abs(np.cross(Z @ R.T, F).sum(0) + n).max() < 1e-12 * np.abs(n).max()
    assert info.iterations < 25, info
