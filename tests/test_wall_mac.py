"""The Stokeslet backend's plane wall (ibsolver/fluids/wall.py) against an independent solver:
the MAC grid with no-slip walls (ibsolver/fluids/mac.py), issue 17 part 1. docs/wall.md
"Cross-check against the MAC grid" has the study (benchmarks/wall_mac_crosscheck.py) that set
the tolerances.

The MAC walls are the box faces z = 0 and z = H (periodic in x, y) and take only IB kernels, so
the compared quantity is the *wall effect* at the markers of a cluster near the bottom wall:
the Stokeslet kernel with the wall minus without it (same ε), against the walled MAC channel
minus the periodic MAC cube of the same h with the markers at the same subcell positions
(corrected to free space for the net force and torque). The near field, where the IB kernel and
the blob differ, cancels within each method.
"""
import math

import numpy as np
import pytest

pytest.importorskip("petsc4py")

from ibsolver.fluids import make_solver  # noqa: E402

MU = 1e-6
HASIMOTO = 2.837297
BKP6_K = 59 / 60 - math.sqrt(29) / 20       # BKP6's second moment (docs/grid.md)
EPS_PER_H = 2 * math.sqrt(BKP6_K)          # 1.690: the blob with the second moment of the MAC
                                            # response (BKP6 spread and interpolated), docs/cross-check.md §4


def cluster(K=6, seed=1, moment_free=True):
    """K markers 1–2 µm above the wall z = 0 within ±0.5 µm laterally, with forces G and torques
    M on the fluid: Σ G∥ = 0 (a net parallel force drives a mean flow through the laterally
    periodic channel, which does not decay with the box), Σ G∥ z = 0 if ``moment_free`` (the
    wall stresslet, the slowest lateral far field), a net normal force (carried by the walls),
    random torques."""
    rng = np.random.default_rng(seed)
    P = np.column_stack([rng.uniform(-0.5, 0.5, K), rng.uniform(-0.5, 0.5, K),
                         rng.uniform(1.0, 2.0, K)])
    G = rng.standard_normal((K, 3))
    A = np.column_stack([np.ones(K), P[:, 2]]) if moment_free else np.ones((K, 1))
    for c in (0, 1):
        G[:, c] -= A @ np.linalg.lstsq(A, G[:, c], rcond=None)[0]
    G[:, 2] += 0.5
    M = 0.3 * rng.standard_normal((K, 3))
    return P, 1e-6 * G, 1e-6 * M


def cells(length, h, what):
    n = int(round(length / h))
    if abs(n * h - length) > 1e-9 * length or n % 2:
        raise ValueError(f"{what} = {length} is not an even number of cells h = {h}")
    return n


def mac_walls(P, G, M, L, H, h, kernel="bkp6", rtol=1e-10):
    """(U | W) (K, 6) in the walled MAC channel L × L × H (walls z = 0 and H), the cluster at
    the lateral centre; and the Krylov iterations."""
    n = cells(L, h, "L")
    s = make_solver("mac", mu=MU, box=(L, L, H), n=(n, n, cells(H, h, "H")), kernel=kernel,
                    walls="z", petsc={"ksp_rtol": rtol})
    try:
        U, W = s.velocities(P + [L / 2, L / 2, 0.0], G, M)
        return np.hstack([U, W]), s.last_iterations
    finally:
        s.close()


def mac_free(P, G, M, Lp, h, kernel="bkp6"):
    """(U | W) in free space from the periodic MAC cube Lp (exact FFT-MAC solve), the cluster
    moved by whole cells (same subcell positions as in the channel), corrected for the net
    force (Hasimoto: + 2.837297 ΣG/(6πμLp)) and net torque (+ ΣM/(6μLp³)); the remainder is
    O(Lp⁻³) (measured in the study)."""
    n = cells(Lp, h, "Lp")
    s = make_solver("mac", mu=MU, box=Lp, n=n, kernel=kernel, linear_solver="fft")
    try:
        U, W = s.velocities(P + [Lp / 2, Lp / 2, (n // 2) * h], G, M)
    finally:
        s.close()
    return np.hstack([U + HASIMOTO / (6 * math.pi * MU * Lp) * G.sum(0),
                      W + M.sum(0) / (6 * MU * Lp ** 3)])


def stokeslet_wall_effect(P, G, M, eps):
    """(U | W) of the Stokeslet backend with the wall z0 = 0 minus free space, same ε."""
    Uw, Ww = make_solver("stokeslet", mu=MU, eps=eps, wall=0.0).velocities(P, G, M)
    Uf, Wf = make_solver("stokeslet", mu=MU, eps=eps).velocities(P, G, M)
    return np.hstack([Uw - Uf, Ww - Wf])


def rel(a, b):
    """max|a − b| / max|b| over the U columns and over the W columns."""
    return (float(np.abs(a[:, :3] - b[:, :3]).max() / np.abs(b[:, :3]).max()),
            float(np.abs(a[:, 3:] - b[:, 3:]).max() / np.abs(b[:, 3:]).max()))


def test_mac_wall_effect_matches_the_stokeslet_wall():
    """Channel 8 × 8 × 8 µm, h = 0.25 µm (BKP6, 32³ cells), reference cube 16 µm, kernel at
    ε = 1.69h: measured 1.22 % (U) and 3.47 % (W) of the wall effect (the study: an O(h²)
    grid part and a box part of 1.3 % / 2.3 % at L = 8, docs/wall.md). With one term of the
    image system edited (locally, sympy): no images 99 / 97 %, the Stokeslet image's sign
    130 / 64 %, the potential dipole's 85 / 5.9 %, the Stokes doublet's 152 / 138 %, the ε²
    rotlet term with the uncorrected (Ainley et al.) sign 1.6 / 7.1 %; the image part of one
    block negated: u from torques 2.9 / 3.5 %, ω from torques 1.2 / 32 %, ω from forces
    1.2 / 170 % — each fails below."""
    P, G, M = cluster()
    h = 0.25
    Dw, its = mac_walls(P, G, M, 8.0, 8.0, h)
    D = Dw - mac_free(P, G, M, 16.0, h)
    S = stokeslet_wall_effect(P, G, M, EPS_PER_H * h)
    eu, ew = rel(D, S)
    assert eu < 0.02 and ew < 0.045, (eu, ew)
    # the wall effect is a large part of the velocity (no marker is "far" from the wall)
    Uf, _ = make_solver("stokeslet", mu=MU, eps=EPS_PER_H * h).velocities(P, G, M)
    assert np.abs(S[:, :3]).max() > 0.3 * np.abs(Uf).max()
    assert its < 60
