"""Large steps for the massless swimmer: a Rosenbrock-W method with the local stiffness implicit.

The swimmer is dY/dt = f(Y, t) = 𝓜(Y) F(Y, t), Y = (X all marker positions, θ rotation
increments of the rod triads), F = (G, T) the forces and torques on the fluid. Its stiffness is
local: rod bending/twist/shear/stretch, the body penalty α, the attachment penalties β and γ,
each seen through the mobility of the structure itself (docs/stability.md). One step of a
Rosenbrock-W method (:class:`RosenbrockTableau`), by default the two-stage ROS2 (Verwer, Spee,
Blom & Hundsdorfer 1999; γ = 1 + 1/√2, L-stable):

    W = I + γ dt A K                                  (the same W for every stage)
    W K1 = dt f(Y_n, t_n)
    W K2 = dt f(Y_n ⊕ K1, t_n + dt) − 2 K1
    Y_{n+1} = Y_n ⊕ (3/2 K1 + 1/2 K2)

Two fluid solves per step with any backend. A W-method is of its order for any W; W is chosen
for stability, but its error constant depends on it strongly (docs/stability.md), so W is the
exact local linearization, rebuilt every step. ``order = 1`` is linearly implicit Euler,
W K1 = dt f, one fluid solve per step; ``order = 3`` the four-stage ROS34PW2 (Rang &
Angermann 2005, order 3 for any W, L-stable), four fluid solves per step, its stage rates
mapped into the chart exactly (:func:`rigid_chart_rate`, :func:`~ibsolver.rotations.dexp_inv`).

W = I + h A K (h = γ dt), all of it local, none of it a fluid solve:

* A, the local mobility: two blocks, the body's markers and all flagellar points together
  (Stokeslets and rotlets), from the free-space blob kernel with the markers' own ε. The flagella
  share a block because where they come close (the base region, a bundle) their cross-rotlet
  mobility is as stiff as their own. With ``body_coupling = "full"`` A is the whole blob
  mobility of the markers (the body block at its rigid copy): the cross blocks G between the
  body's forces and the flagellar points enter W too. Left explicit, they made the start-up
  speed tens of per cent too fast at 5e-5 s (docs/results.md): the flow of the stiff attachment
  and body forces at the 6 µm filaments and back.
* K = −∂F/∂Y of the local terms: each flagellum's exact Jacobian of its own forces and torques
  plus its attachment at a frozen body pose (:func:`rod_jacobian`; or the Gauss–Newton
  stiffness :func:`rod_stiffness`, ``jacobian = "model"``, without the stress-dependent terms:
  about as accurate, docs/results.md), the repulsion of flagellar points in contact and
  their contact with a wall of the fluid (C/D e_z e_zᵀ), α I on the body (the wall contact of
  body markers is explicit), and the body pose q = (C, R) eliminated as the rigid solve does:
  the Gauss–Newton terms of the body springs and the attachment residuals C + R Z^F − X_0 (β)
  and D³_0 − E (γ) give K = H_yy − H_yq H_qq⁻¹ H_qy, a rank-6 correction (:func:`pose_coupling`).
* W⁻¹, a direct solve: P = I + h A H_yy is block-diagonal — the body block (I + h α M_Z)⁻¹ is
  fixed in the body frame (formed once per h, rotated with R), the flagella block is factorized
  every step (single precision: W only has to be the same for all stages) — and the rank-6
  pose coupling is added by the Woodbury identity, W⁻¹ = P⁻¹ + Y (H_qq − Uᵀ Y)⁻¹ Uᵀ P⁻¹ with
  U = H_yq and Y = P⁻¹ h A U. With the cross blocks G the body is eliminated from P by its
  Schur complement: the flagella block becomes I + h (A_F − h α G P_B⁻¹ Gᵀ) K_F, and
  h α P_B⁻¹ = R Φ Rᵀ with Φ = h α P_Z⁻¹ fixed in the body frame. The body-mediated term
  G R Φ Rᵀ Gᵀ is symmetric positive semi-definite and
  numerically of low rank, so it is formed from a randomized Nyström approximation of
  adaptive rank (:func:`nystrom_psd`; 64 on the default swimmer, 13× less work than the
  product), rebuilt every ``coupling_interval`` of simulated time (it changes slowly; the
  flagella block itself must be current: docs/stability.md). The same projection gives the
  solves' body–flagella blocks, G R Φ ≈ (G R Q) Qᵀ with the flagella side at the current G: a
  solve then needs one product with the dense body block instead of two, and none with G.

Charts (⊕): each triad turns by exp([K_θ]_x); each structure's point displacement is split
into its least-squares rigid part, applied as a finite rigid motion, and the rest applied
linearly (:func:`rigid_retract`; X + ΔX would push the points of a turning helix outwards and
change its pitch and radius, and the swimming speed). The second stage's rates are mapped into
the charts: dexp⁻¹ for the triads (w − ½ K1_θ × w), :func:`rigid_chart_rate` for the points.

Why it is stable: for the linear problem dY/dt = −𝓜KY (𝓜 SPD, K PSD) linearly implicit Euler
is (I + dt A K) Y⁺ = (I − dt (𝓜 − A) K) Y, stable for every dt when 2A − 𝓜 ≥ 0 on the range of
K; with A the block-diagonal part of 𝓜 and two blocks, 2A − 𝓜 = S𝓜S (S = diag(I, −I)) is
positive definite. With ``body_coupling = "full"`` A = 𝓜 but for the body block taken at the
body's rigid copy, so 2A − 𝓜 = 𝓜 + 2(A_BB − M_BB), positive as long as the body's markers stay
close to their rigid copy (they do: α holds them there).

A step whose largest flagellar displacement or triad rotation exceeds ``max_displacement`` ds or
``max_rotation`` rad, or which changes a flagellar segment's length by more than
``max_strain_change`` of ds, is replaced by two half steps (recursively): the start from rest is
resolved, and the linearization never carries a large change. The strain guard is for contact:
two flagella pressed to 0.02 µm (a fifth of the repulsion range) slide off each other faster
than a 3e-5 s step can follow (the pair force's transverse stiffness, C(1 − d/D)/d, is not in
W), and a segment was compressed by 50 % within a few such steps (docs/stability.md). So is a
step whose second stage lands on a state where the body's rigid solve fails.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from numba import njit, prange
from numpy.typing import NDArray

from scipy.spatial import cKDTree

from ibsolver.fluids.ewald import NearTable, closed_form_coefficients, near_table
from ibsolver.fluids.stokeslet import cross_mobility, mobility_matrix
from ibsolver.rotations import dexp_inv, rodrigues1, rotate_frames, skew
from ibsolver.structures import contact, rod
from ibsolver.structures.swimmer import SwimmerModel

Array = NDArray[np.float64]
# Largest step measured stable on the default swimmer past its start-up, guard off, by order
# (benchmarks/imex_stability.py, docs/stability.md): linearly implicit Euler stable at 2.5e-5 s,
# unstable at 5e-5 s; ROS2 unstable at 2e-4 s (5e-5 s at ε = ds); ROS34PW2 stable at 7.5e-5 s,
# unstable at 1e-4 s.
MEASURED_STABLE_DT = {1: 2.5e-5, 2: 1.0e-4, 3: 7.5e-5}
# ... and with a hook stiffer than the default 1e-3 g µm³ s⁻² (3e-3 and 7e-3: ROS2 unstable at
# 5e-5 s, stable at 2.5e-5 s; docs/stability.md)
MEASURED_STABLE_DT_STIFF_HOOK = 2.5e-5
Rhs = Callable[[Array, Array, float], tuple[Array, Array, Any]]

__all__ = ["RosenbrockW", "RosenbrockTableau", "TABLEAUS", "ImexStats", "nystrom_psd",
           "rigid_retract", "rigid_chart_rate", "rod_stiffness",
           "rod_jacobian",
           "pose_coupling"]


@njit(cache=True, parallel=True)
def _add_mob_times_sparse(PT, Mob, indptr, indices, data, h):
    """PT += h (Mob K)ᵀ for a symmetric Mob and K in CSC form: row c of (Mob K)ᵀ is
    Σ_r K[r, c] Mob[r, :] over the few non-zeros of column c (contiguous rows of Mob); rows in
    parallel (each thread writes its own)."""
    n = PT.shape[0]
    for c in prange(n):
        for idx in range(indptr[c], indptr[c + 1]):
            r = indices[idx]
            v = h * data[idx]
            for k in range(n):
                PT[c, k] += v * Mob[r, k]


def rigid_retract(P: Array, d: Array) -> Array:
    """P ⊕ d for points P (k, 3) and displacements d (k, 3): the least-squares rigid part of d,
    v + w × (P − c), is applied as the finite motion c + v + exp([w]_x)(P − c) and the rest
    linearly. Same first-order increment as P + d, but a rigidly turning structure keeps its
    size: P + d alone pushes every point out by |w|²r/2 per step, which the soft modes of a
    helix cannot take back within a step and which changed its pitch and radius, and the
    swimming speed, at large steps."""
    return _rigid_retract(np.ascontiguousarray(P, dtype=np.float64),
                          np.ascontiguousarray(d, dtype=np.float64))


def rigid_chart_rate(P: Array, d: Array, U: Array) -> Array:
    """Velocities U (k, 3) at P ⊕ d (:func:`rigid_retract`) as rates ḋ of d, exactly: with r
    the points about their centroid, w the rigid rate of d and r' = exp([w]_x) r, d/dt (P ⊕ d)
    = ḋ + a × r' − ẇ × r with a = dexp_w(ẇ); the rigid part of ḋ is ẇ, so a solves
    L(a × r') = ω (ω the rigid rate of U; a 3 × 3 system) and ḋ = U − a × r' + ẇ × r. Its first
    order, U − ½(ω × (w × r) + w × (ω × r)), is enough for a second-order method; the
    third-order one needs the second (like dexp⁻¹ for the triads)."""
    return _rigid_chart_rate(*(np.ascontiguousarray(a, dtype=np.float64) for a in (P, d, U)))


# Compiled: called for every structure at every stage, where numpy's per-call overhead on
# (k, 3) arrays cost ~15 ms of a step.
@njit(cache=True)
def _cross(a, b):
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


@njit(cache=True)
def _inertia(r):
    """Σ (|r|² I − r rᵀ) of points r (k, 3) about their centroid."""
    return (r * r).sum() * np.eye(3) - r.T @ r


@njit(cache=True)
def _rigid_rate(r, d):
    """w of the least-squares rigid part v + w × r of d (r about the centroid)."""
    dm = np.zeros(3)
    for i in range(r.shape[0]):
        dm += d[i]
    dm /= r.shape[0]
    m = np.zeros(3)
    for i in range(r.shape[0]):
        m += _cross(r[i], d[i] - dm)
    return np.linalg.solve(_inertia(r), m)


@njit(cache=True)
def _skew1(w):
    """[w]_x of one vector (rotations.skew, compiled)."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


@njit(cache=True)
def _exp_so3(w):
    """exp([w]_x) (Rodrigues; Taylor series below |w| = 1e-4 as in rotations.rodrigues)."""
    a2 = w @ w
    if a2 < 1e-8:
        c1, c2 = 1.0 - a2 / 6.0 + a2 * a2 / 120.0, 0.5 - a2 / 24.0 + a2 * a2 / 720.0
    else:
        a = np.sqrt(a2)
        c1, c2 = np.sin(a) / a, (1.0 - np.cos(a)) / a2
    K = _skew1(w)
    return np.eye(3) + c1 * K + c2 * (K @ K)


@njit(cache=True)
def _dexp_inv1(th, w):
    """rotations.dexp_inv for one vector."""
    a2 = th @ th
    if a2 < 1e-6:
        c = 1.0 / 12.0 + a2 / 720.0
    else:
        a = np.sqrt(a2)
        c = (1.0 - 0.5 * a / np.tan(0.5 * a)) / a2
    tw = _cross(th, w)
    return w - 0.5 * tw + c * _cross(th, tw)


@njit(cache=True)
def _centred(P):
    c = np.zeros(3)
    for i in range(P.shape[0]):
        c += P[i]
    c /= P.shape[0]
    r = np.empty_like(P)
    for i in range(P.shape[0]):
        r[i] = P[i] - c
    return r


@njit(cache=True)
def _rigid_retract(P, d):
    r = _centred(P)
    w = _rigid_rate(r, d)
    return P + d + r @ (_exp_so3(w) - np.eye(3) - _skew1(w)).T


@njit(cache=True)
def _rigid_chart_rate(P, d, U):
    r = _centred(P)
    w, om = _rigid_rate(r, d), _rigid_rate(r, U)
    rp = r @ _exp_so3(w).T                                   # rows exp([w]_x) r
    B = (r * rp).sum() * np.eye(3) - rp.T @ r                 # Σ r × (a × r') = B a
    a = np.linalg.solve(B, _inertia(r) @ om)
    wdot = _dexp_inv1(w, a)
    out = np.empty_like(U)
    for i in range(U.shape[0]):
        out[i] = U[i] - _cross(a, rp[i]) + _cross(wdot, r[i])
    return out


def _rot3(v: Array, Rm: Array) -> Array:
    """Apply Rm to every 3-vector of v (3 k,) or to every 3-row block of v (3 k, c)."""
    if v.ndim == 1:
        return (v.reshape(-1, 3) @ Rm.T).ravel()
    c = v.shape[1]
    return np.einsum("ab,kbc->kac", Rm, v.reshape(-1, 3, c)).reshape(-1, c)


def rod_stiffness(X: Array, D: Array, params: rod.RodParams, *, beta: float = 0.0,
                  gamma: float = 0.0, repulsion: Any = None) -> sp.csc_matrix:
    """Gauss–Newton stiffness (6M, 6M) of one flagellum, dofs [x (3M); θ (3M)] point by point.

    Elastic part Bᵀ diag(ds b, ds a) B with B = ∂(Γ, Ω)/∂(x, θ), by central differences with
    two colours (the strains at half point j depend on points j and j+1 only); plus the
    attachment springs of the base point at a frozen body pose (β I on x_0, γ (I − D³D³ᵀ) on
    θ_0) and the repulsion of the flagellum with itself (C/D n nᵀ per pair in contact).
    """
    M, ds, h = X.shape[0], params.ds, 1e-7
    j = np.arange(M - 1)
    rows, cols, vals = [], [], []
    for c in range(2):
        owner = np.where(j % 2 == c, j, j + 1)
        for d in range(6):
            dX = np.zeros((M, 3))
            dT = np.zeros((M, 3))
            (dX if d < 3 else dT)[np.arange(M) % 2 == c, d % 3] = h
            Gp, Op = rod.strains(X + dX, rotate_frames(D, dT), ds)
            Gm, Om = rod.strains(X - dX, rotate_frames(D, -dT), ds)
            col = np.concatenate([Gp - Gm, Op - Om], axis=1) / (2 * h)      # (M-1, 6)
            cidx = (0 if d < 3 else 3 * M) + 3 * owner + d % 3
            rows.append((6 * j[:, None] + np.arange(6)).ravel())
            cols.append(np.repeat(cidx, 6))
            vals.append(col.ravel())
    B = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(6 * (M - 1), 6 * M))
    w = ds * np.concatenate([params.shear_stretch, params.bend_twist], axis=1).ravel()
    K = (B.T @ sp.diags(w) @ B).tolil()
    K[0:3, 0:3] += beta * np.eye(3)
    d3 = D[0, 2]
    K[3 * M:3 * M + 3, 3 * M:3 * M + 3] += gamma * (np.eye(3) - np.outer(d3, d3))
    if repulsion is not None and repulsion.strength > 0:
        a, b = np.triu_indices(M, repulsion.n_exclude + 1)
        r = X[a] - X[b]
        dist = np.linalg.norm(r, axis=1)
        on = (dist < repulsion.range) & (dist > 0)
        k = repulsion.strength / repulsion.range
        for ia, ib, n in zip(a[on], b[on], r[on] / dist[on, None]):
            blk = k * np.outer(n, n)
            for p_, q_, sgn in ((ia, ia, 1), (ib, ib, 1), (ia, ib, -1), (ib, ia, -1)):
                K[3 * p_:3 * p_ + 3, 3 * q_:3 * q_ + 3] += sgn * blk
    return K.tocsc()


@njit(cache=True)
def _rotate_rows(D, th):
    """exp([th_j]_x) applied to the rows (directors) of D_j, every point j."""
    out = np.empty_like(D)
    for j in range(D.shape[0]):
        Rm = rodrigues1(th[j])
        for i in range(3):
            for k in range(3):
                out[j, i, k] = Rm[k, 0] * D[j, i, 0] + Rm[k, 1] * D[j, i, 1] + Rm[k, 2] * D[j, i, 2]
    return out


@njit(cache=True)
def _rod_force_attached(X, D, a, b, kappa, ds, YF, E, beta, gamma, out):
    """out (6M,) = [g; m] of the rod plus its attachment at the frozen pose (YF, E)."""
    M = X.shape[0]
    g = np.zeros((M, 3))
    m = np.zeros((M, 3))
    rod._forces_kernel(X, D, a, b, kappa, ds, g, m)
    f_hat, n_hat = contact.attachment(X[0], D[0, 2], YF, E, beta, gamma)
    g[0] += f_hat
    m[0] += n_hat
    out[:3 * M] = g.ravel()
    out[3 * M:] = m.ravel()


@njit(cache=True)
def _jacobian_columns(X, D, a, b, kappa, ds, YF, E, beta, gamma, h):
    """(18, 6M): −(f(+h) − f(−h))/2h for every third point perturbed in one of 6 dofs."""
    M = X.shape[0]
    cols = np.empty((18, 6 * M))
    fp = np.empty(6 * M)
    fm = np.empty(6 * M)
    for c in range(3):
        for d in range(6):
            dX = np.zeros((M, 3))
            dT = np.zeros((M, 3))
            for j in range(c, M, 3):
                if d < 3:
                    dX[j, d] = h
                else:
                    dT[j, d - 3] = h
            _rod_force_attached(X + dX, _rotate_rows(D, dT), a, b, kappa, ds, YF, E, beta, gamma, fp)
            _rod_force_attached(X - dX, _rotate_rows(D, -dT), a, b, kappa, ds, YF, E, beta, gamma, fm)
            cols[6 * c + d] = -(fp - fm) / (2.0 * h)
    return cols


def rod_jacobian(X: Array, D: Array, params: rod.RodParams, YF: Array, E: Array, beta: float,
                 gamma: float) -> sp.csc_matrix:
    """J_n = −∂[g; m]/∂[x; θ] (6M, 6M) of the rod's own forces and torques plus its attachment
    at a frozen body pose (YF, E): the exact local Jacobian, with the stress-dependent
    (geometric) terms that the Gauss–Newton stiffness leaves out. Coloured central differences
    (the force at point i depends on points i−1…i+1: every third point is perturbed at once),
    in one compiled kernel."""
    M = X.shape[0]
    cols18 = _jacobian_columns(np.ascontiguousarray(X, dtype=np.float64),
                               np.ascontiguousarray(D, dtype=np.float64), params.bend_twist,
                               params.shear_stretch, params.intrinsic, float(params.ds),
                               np.asarray(YF, dtype=np.float64), np.asarray(E, dtype=np.float64),
                               float(beta), float(gamma), 1e-6)
    i = np.arange(M)
    rows, cols, vals = [], [], []
    for c in range(3):
        owner = np.full(M, -1)
        for k in (i - 1, i, i + 1):
            ok = (k >= 0) & (k < M) & (k % 3 == c)
            owner[ok] = k[ok]
        has = owner >= 0
        r_pt = np.repeat(i[has], 3) * 3 + np.tile(np.arange(3), has.sum())
        k_pt = np.repeat(owner[has], 3)
        for d in range(6):
            col = cols18[6 * c + d]
            cidx = (0 if d < 3 else 3 * M) + 3 * k_pt + d % 3
            for part in (0, 3 * M):
                rows.append(part + r_pt)
                cols.append(cidx)
                vals.append(col[part + r_pt])
    return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(6 * M, 6 * M))


def near_cross_mobility(XF: Array, XB: Array, tab: NearTable) -> tuple[Array, Array]:
    """The short-range part of the flagella–body mobility: (G (6 m, 3 |N|), N).

    G maps forces on the body markers N (those within r_c of some flagellar point) to the
    velocities and angular velocities [u; w] of the m flagellar points under the near kernel of
    the Ewald split, blob − far part (ibsolver/fluids/ewald.py): ψ̂_ε (1 − φ_ξ)/(μk²) in Fourier
    space, positive like the whole mobility, so that A stays a positive split of 𝓜 (module
    docstring), and decaying like e^{−r²/ξ²}, so that only the markers around the bases
    enter. Rows [x of all points; θ of all points] as the flagella block, columns marker by
    marker."""
    m = XF.shape[0]
    pairs = cKDTree(XF).sparse_distance_matrix(cKDTree(XB), tab.rc, output_type="ndarray")
    p, j = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
    N, col = np.unique(j, return_inverse=True)
    r = XF[p] - XB[j]
    d = np.linalg.norm(r, axis=1)
    grid = (np.arange(tab.table.shape[1]) - 1) * tab.dr
    a, b, c = (closed_form_coefficients(d, tab.eps, tab.mu)[q] - np.interp(d, grid, tab.table[q])
               for q in range(3))
    G = np.zeros((6 * m, 3 * len(N)))
    for k in range(3):
        for l in range(3):
            G[3 * p + k, 3 * col + l] = (a if k == l else 0.0) + b * r[:, k] * r[:, l]
    # w = c (g × r) = −c [r]_x g
    Sk = skew(r)
    for k in range(3):
        for l in range(3):
            G[3 * m + 3 * p + k, 3 * col + l] = -c * Sk[:, k, l]
    return G, N


def pose_coupling(model: SwimmerModel, R: Array, C: Array, D3: Array) -> tuple[Array, Array, Array]:
    """The Gauss–Newton terms that couple the body pose q = (C, φ) (φ a lab-frame rotation
    vector) to the markers: (U_B (n_B, 3, 6), U_F (n_F, 6, 6), H_qq (6, 6)) with U = H_yq the
    mixed Hessian (body markers; each flagellum's base rows [x_0; θ_0]) and H_qq the pose block.

    Residuals: body springs X^B_i − C − R Z_i (weight α), attachment C + R Z^F − X_0 (β) and
    D³_0 − R E_ref (γ; γ(1 − D³·E) = γ/2 |D³ − E|² for unit vectors)."""
    p = model.params
    alpha, beta, gamma = p.body.alpha, p.attachment.beta, p.attachment.gamma
    RZ = model.Z @ R.T
    Bq = np.zeros((len(RZ), 3, 6))                  # ∂(X^B_i − C − R Z_i)/∂q = [−I, [R Z_i]_x]
    Bq[:, :, :3] = -np.eye(3)
    Bq[:, :, 3:] = skew(RZ)
    UB = alpha * Bq
    Hqq = alpha * np.einsum("kai,kaj->ij", Bq, Bq)
    UF = np.zeros((model.layout.n_flagella, 6, 6))
    for n in range(model.layout.n_flagella):
        bF = np.hstack([np.eye(3), -skew(R @ model.ZF[n])])     # ∂(C + R Z^F − X_0)/∂q
        E = R @ model.E_ref[n]
        bE = np.hstack([np.zeros((3, 3)), skew(E)])              # ∂(D³ − E)/∂q
        UF[n, :3] = -beta * bF                                   # ∂/∂x_0 of the β residual is −I
        UF[n, 3:] = gamma * skew(D3[n]) @ bE                     # ∂(D³)/∂θ_0 = −[D³]_x
        Hqq += beta * bF.T @ bF + gamma * bE.T @ bE
    return UB, UF, Hqq


# The body-mediated term's Nyström approximation: first rank, and the relative size of the
# last eigenvalue kept below which the rank is enough (its error is then ~1e-6 of the term's
# largest entry on the default swimmer, below the single-precision LU's).
_NYSTROM_RANK = 64
_NYSTROM_TOL = 1e-6


def nystrom_psd(Y: Array, Om: Array) -> tuple[Array, Array, Array]:
    """(U, λ, M) with C ≈ U diag(λ) Uᵀ from Y = C Ω (double precision) of a symmetric positive
    semi-definite C: the stabilized Nyström approximation Y (Ωᵀ Y)⁺ Yᵀ
    (Tropp, Yurtsever, Udell & Cevher 2017), λ descending. The shift ν, of the size of Y's
    rounding, keeps Ωᵀ(Y + νΩ) positive definite; it grows tenfold while the Cholesky factor
    still fails (a C of lower rank than Ω's, rounded). M (k, k) solves (Y + νΩ) M =
    U diag(√(λ + ν)): for C = B Bᵀ the approximation is B P Bᵀ, P the orthogonal projector onto
    the range of BᵀΩ, and the same projection gives any product B P E ≈ U diag(√(λ + ν))
    (Eᵀ Bᵀ Ω M)ᵀ at the cost of Eᵀ Bᵀ Ω (the body–flagella blocks: RosenbrockW._body_term)."""
    nu = np.sqrt(Y.shape[0]) * np.finfo(np.float64).eps * np.linalg.norm(Y, 2)
    for _ in range(6):
        Ynu = Y + nu * Om
        try:
            Lc = np.linalg.cholesky(0.5 * (Om.T @ Ynu + Ynu.T @ Om))
            break
        except np.linalg.LinAlgError:
            nu *= 10.0
    else:
        raise np.linalg.LinAlgError("nystrom_psd: Ωᵀ C Ω is not positive semi-definite")
    U, S, Vt = np.linalg.svd(sla.solve_triangular(Lc, Ynu.T, lower=True).T, full_matrices=False)
    return U, np.maximum(S * S - nu, 0.0), sla.solve_triangular(Lc.T, Vt.T, lower=False)


@dataclass(frozen=True)
class RosenbrockTableau:
    """A Rosenbrock-W method in the form used here (Hairer & Wanner IV.7's transformed stages,
    scaled by γ): with W = I + γ dt A K,

        W v_i = dt f(Y_n ⊕ Σ_j a_ij v_j, t_n + c_i dt) + Σ_j C_ij v_j,   Y_{n+1} = Y_n ⊕ Σ_i m_i v_i,

    and Σ_i e_i v_i the difference to the embedded method of one order less. Made from the
    published (γ, Γ, α, b, b̂) by :meth:`from_standard`: a = α Γ⁻¹ γ, C = (diag(1/γ) − Γ⁻¹) γ,
    m = b Γ⁻¹ γ."""

    name: str
    order: int
    gamma: float
    a: Array          # (s, s) strictly lower
    C: Array          # (s, s) strictly lower
    c: Array          # (s,)
    m: Array          # (s,)
    e: Array          # (s,)

    @classmethod
    def from_standard(cls, name: str, order: int, gamma: float, Gamma: Array, alpha: Array,
                      b: Array, b_hat: Array) -> "RosenbrockTableau":
        Gamma = np.asarray(Gamma, dtype=float) + gamma * np.eye(len(b))
        Gi = np.linalg.inv(Gamma)
        alpha = np.asarray(alpha, dtype=float)
        m = gamma * (np.asarray(b, dtype=float) @ Gi)
        return cls(name, order, gamma, gamma * (alpha @ Gi), np.eye(len(b)) - gamma * Gi,
                   alpha.sum(axis=1), m, m - gamma * (np.asarray(b_hat, dtype=float) @ Gi))


_G2 = 1.0 + 1.0 / np.sqrt(2.0)
_G3 = 0.43586652150845900
#: The W-methods of ``order``: 1 linearly implicit Euler; 2 ROS2 (Verwer, Spee, Blom &
#: Hundsdorfer 1999; L-stable, embedded Euler); 3 ROS34PW2 (Rang & Angermann 2005: four stages,
#: order 3 for any W, L-stable, stiffly accurate, embedded order 2).
TABLEAUS = {
    1: RosenbrockTableau.from_standard("linearly implicit Euler", 1, 1.0, [[0.0]], [[0.0]],
                                       [1.0], [1.0]),
    2: RosenbrockTableau.from_standard("ROS2", 2, _G2, [[0, 0], [-2 * _G2, 0]], [[0, 0], [1, 0]],
                                       [0.5, 0.5], [1.0, 0.0]),
    3: RosenbrockTableau.from_standard(
        "ROS34PW2", 3, _G3,
        [[0, 0, 0, 0],
         [-8.7173304301691801e-01, 0, 0, 0],
         [-9.0338057013044082e-01, 5.4180672388095326e-02, 0, 0],
         [2.4212380706095346e-01, -1.2232505839045147e+00, 5.4526025533510214e-01, 0]],
        [[0, 0, 0, 0],
         [8.7173304301691801e-01, 0, 0, 0],
         [8.4457060015369423e-01, -1.1299064236484185e-01, 0, 0],
         [0, 0, 1, 0]],
        [2.4212380706095346e-01, -1.2232505839045147e+00, 1.5452602553351020e+00,
         4.3586652150845900e-01],
        [3.7810903145819369e-01, -9.6042292212423178e-02, 0.5, 2.1793326075422950e-01]),
}


@dataclass
class _BodyTerm:
    """The body-mediated term C = G R Φ Rᵀ Gᵀ (dense) and, from its Nyström approximation, the
    body side Q (3 n_B, k; body frame; None where C was formed exactly) of its projection
    G R Φ ≈ (G R Q) Qᵀ."""

    C: Array
    Q: Array | None


@dataclass
class _FlagellaBlock:
    """All flagella's factorized block of W."""

    lu: Any               # LU of I + h A_F' K_F, layout [x of all points; θ of all points]
    AF: Array             # (6 n_F M, 6 n_F M) the flagella's mobility A_F
    G: Array              # (6 n_F M, 3 |N|) near flagella – body-marker mobility
    N3: Array             # the body-marker components of G's columns
    K: Any                # (6 n_F M, 6 n_F M) sparse stiffness K_F
    P: Array | None       # with the Nyström body term: G R Q at the current G (6 n_F M, k)
    Q: Array | None       # its body side (3 n_B, k), body frame


@dataclass
class ImexStats:
    """Work of the integrator: accepted steps, linear solves (two per ROS2 step), LU
    factorizations of the flagella block (one per step and halving), halvings by the guard,
    products of the body-mediated term (``body_coupling = "full"``)."""

    steps: int = 0
    solves: int = 0
    factorizations: int = 0
    halvings: int = 0
    couplings: int = 0


class RosenbrockW:
    """The W-method of the module docstring for one swimmer model.

    Parameters
    ----------
    model : SwimmerModel (layout, ε per marker, rod, body and attachment parameters).
    mu : viscosity [g µm⁻¹ s⁻¹] of the local blocks (the fluid solver's).
    order : 2 (ROS2, two fluid solves per step), 1 (linearly implicit Euler, one) or 3
        (ROS34PW2, four): :data:`TABLEAUS`.
    max_displacement [ds], max_rotation [rad], max_strain_change, max_halvings : the
        step-halving guard.
    jacobian : "local" (each rod's exact Jacobian) or "model" (its Gauss–Newton stiffness).
    near_xi [µm] : with ξ > 0 the body markers near the flagella are coupled to them in A by the
        near part of the Ewald split of width ξ (:func:`near_cross_mobility`); 0: no coupling.
    body_coupling : "none" (the two blocks) or "full" (every body marker coupled to every
        flagellar point by the blob kernel; module docstring).
    coupling_interval [s] : with "full", the body-mediated term of the flagella block is rebuilt
        once this much simulated time has passed since it was built (and whenever the step
        size changes); 0: every step. Kept longer than ~2e-4 s it made the scheme unstable at
        1e-4 s (4 steps of 1e-4 s unstable, 4 of 5e-5 s stable: docs/stability.md).
    """

    def __init__(self, model: SwimmerModel, mu: float, *, order: int = 2,
                 max_displacement: float = 1.0, max_rotation: float = 0.3,
                 max_strain_change: float = 0.05, max_halvings: int = 10,
                 jacobian: str = "local", near_xi: float = 0.0,
                 body_coupling: str = "none", coupling_interval: float = 0.0) -> None:
        if order not in TABLEAUS:
            raise ValueError(f"imex order: one of {sorted(TABLEAUS)}, got {order!r}")
        if jacobian not in ("local", "model"):
            raise ValueError(f"imex jacobian: 'local' or 'model', got {jacobian!r}")
        if body_coupling not in ("none", "full"):
            raise ValueError(f"imex body_coupling: 'none' or 'full', got {body_coupling!r}")
        if body_coupling == "full" and near_xi > 0:
            raise ValueError("imex: body_coupling = 'full' already couples every body marker; "
                             "near_xi must be 0 with it")
        self.body_coupling = body_coupling
        self.coupling_interval = float(coupling_interval)
        self._coupling: tuple[float, _BodyTerm] | None = None  # (h, the term)
        self._coupling_age = 0.0                              # simulated s since C was built
        self.model, self.mu, self.order, self.jacobian = model, float(mu), int(order), jacobian
        self.tableau = TABLEAUS[int(order)]
        self.gamma = self.tableau.gamma
        self.max_dx = float(max_displacement) * model.rod.ds
        self.max_dtheta, self.max_halvings = float(max_rotation), int(max_halvings)
        self.max_dstrain = float(max_strain_change)
        lay = model.layout
        self.nB, self.nF, self.M = lay.n_body, lay.n_flagella, lay.n_points
        self.nX = 3 * lay.n_markers
        self.n = self.nX + 3 * self.nF * self.M
        self.stats = ImexStats()
        self.last_error = (0.0, 0.0)   # max |ROS2 − embedded Euler| of the last step: x [um], θ [rad]
        self._MZ = mobility_matrix(model.Z, model.params.body.eps, self.mu, rotlets=False) \
            if self.nB else None
        # M_Z U_B(Z): the flow at the body markers of its six rigid-pose modes (body frame)
        self._MZ_UZ = self._MZ @ pose_coupling(model, np.eye(3), np.zeros(3), np.zeros(
            (self.nF, 3)))[0].reshape(-1, 6) if self.nB else None
        self._body: dict[float, tuple[Array, Array]] = {}
        self._body_phis: dict[float, Array] = {}
        # the Nyström probes of the body-mediated term: fixed (a run and its resume see the same)
        nf6 = 6 * self.nF * self.M
        self._omega = np.random.default_rng(0).standard_normal(
            (nf6, nf6 // 2)) if body_coupling == "full" else None
        self._rank = _NYSTROM_RANK
        # candidate repulsion pairs of flagellar points, as in contact.repulsion_forces:
        # different flagella and, unless the Gauss-Newton rod block has them, one's own beyond
        # the excluded neighbours (fixed: computed once, not every step)
        a, b = np.triu_indices(self.nF * self.M, 1)
        pairs = a // self.M != b // self.M
        if jacobian != "model":
            pairs |= (a // self.M == b // self.M) & (b - a > model.repulsion.n_exclude)
        self._rep_pairs = (a[pairs], b[pairs])
        self._near_tab = None
        if near_xi > 0 and self.nB and self.nF:
            eb, ef = float(model.params.body.eps), float(model.params.flagellum.eps)
            # the blob of a body–flagellum pair (the pair rule of stokeslet.py); a loose
            # tolerance: W only has to be a positive split, not the exact near part
            self._near_tab = near_table(np.sqrt(0.5 * (eb * eb + ef * ef)), float(near_xi),
                                        self.mu, tol=1e-4)

    # flat vectors: [X (3N); θ of the flagellar points (3 n_F M)]

    # ---- the blocks of P ---------------------------------------------------------------------
    @staticmethod
    def _cached(cache: dict, h: float, make: Callable[[], Any]) -> Any:
        """cache[h], made by make() if missing; at most 4 step sizes, the least recently used
        out first (each body block is (3 n_B)² numbers: 37 MB by default)."""
        if h in cache:
            cache[h] = cache.pop(h)
        else:
            if len(cache) >= 4:
                cache.pop(next(iter(cache)))
            cache[h] = make()
        return cache[h]

    def _body_blocks(self, h: float) -> tuple[Array, Array]:
        """Body frame: (I + h α M_Z)⁻¹ and Y_Z = (I + h α M_Z)⁻¹ h M_Z U_B(Z), once per h."""
        def make() -> tuple[Array, Array]:
            alpha = self.model.params.body.alpha
            Pinv = np.linalg.inv(np.eye(3 * self.nB) + (h * alpha) * self._MZ)
            return Pinv, Pinv @ (h * self._MZ_UZ)
        return self._cached(self._body, h, make)

    def _body_phi(self, h: float) -> Array:
        """Φ = h α (I + h α M_Z)⁻¹ (3 n_B, 3 n_B), body frame, once per h: the body's response
        h α P_B⁻¹ = R Φ Rᵀ to the flow at its markers (double: its eigenvalues span h α to
        1/λ_max(M_Z), and G Φ Gᵀ rounded in single precision loses 1e-4 of the term)."""
        def make() -> Array:
            PinvZ, _ = self._body_blocks(h)
            return (h * self.model.params.body.alpha) * PinvZ
        return self._cached(self._body_phis, h, make)

    def _body_term(self, GR: Array, h: float) -> _BodyTerm:
        """The body-mediated term C = G R Φ Rᵀ Gᵀ of the flagella block (GR = G R: body-frame
        columns), dense (6 n_F M)², from a randomized Nyström approximation: C is symmetric
        positive semi-definite and numerically of low rank (the body's reflection of the
        flagella's flow is smooth where the filaments are: default swimmer, eigenvalue 50 of
        1500 is 1e-5 of the first), so C ≈ Y (Ωᵀ Y)⁻¹ Yᵀ with Y = G R T, T = Φ (G R)ᵀ Ω for a
        fixed Gaussian Ω of k columns costs 2 × 3 n_B × 6 n_F M × k + (3 n_B)² k instead of the
        (3 n_B)² × 6 n_F M of the product. The same projection gives the body–flagella block
        G R Φ ≈ (G R Q) Qᵀ, Q = T M (:func:`nystrom_psd`), so the solves need no product with
        the dense body block. The rank
        doubles until the k-th eigenvalue is below ``_NYSTROM_TOL`` of the first (k is kept for
        the next rebuild, halved when half was enough); past half the size C is formed
        exactly (and Q is None)."""
        n = GR.shape[0]
        Phi = self._body_phi(h)
        while 2 * self._rank <= n:
            Om = self._omega[:, :self._rank]
            T = Phi @ (GR.T @ Om)
            Y = GR @ T
            U, lam, Mny = nystrom_psd(Y, Om)
            if lam[-1] <= _NYSTROM_TOL * lam[0]:
                if self._rank > _NYSTROM_RANK and lam[self._rank // 2 - 1] <= _NYSTROM_TOL * lam[0]:
                    self._rank //= 2                             # half would have done
                return _BodyTerm((U * lam) @ U.T, T @ Mny)
            self._rank *= 2
        C = GR @ Phi @ GR.T
        return _BodyTerm(0.5 * (C + C.T), None)

    def _stiffness(self, X: Array, D: Array, rep: Any) -> sp.csc_matrix:
        """K_F of all flagella, [x of all points; θ of all points]: each flagellum's own
        (local Jacobian or Gauss–Newton stiffness, attachment at the frozen pose) and the
        repulsion between flagellar points in contact (C/D n nᵀ per pair, the pairs of
        contact.repulsion_forces) and with the fluid's walls (C/D e_z e_zᵀ within D of one,
        contact.wall_stiffness)."""
        lay, M, nF = self.model.layout, self.M, self.nF
        ap, rp = self.model.params.attachment, self.model.repulsion
        m = 3 * nF * M
        blocks = []
        for n in range(nF):
            Xr = X[lay.flagellum(n)]
            if self.jacobian == "model":
                Kn = rod_stiffness(Xr, D[n], self.model.rod, beta=ap.beta, gamma=ap.gamma,
                                   repulsion=rp)
            else:
                Kn = rod_jacobian(Xr, D[n], self.model.rod, rep.C + rep.R @ self.model.ZF[n],
                                  rep.R @ self.model.E_ref[n], ap.beta, ap.gamma)
            blocks.append(Kn.tocoo())
        rows, cols, vals = [], [], []
        for n, Kn in enumerate(blocks):                 # rod dofs -> all-flagella dofs
            def place(i):
                part = i >= 3 * M
                return np.where(part, m + 3 * n * M + i - 3 * M, 3 * n * M + i)
            rows.append(place(Kn.row))
            cols.append(place(Kn.col))
            vals.append(Kn.data)
        if rp.strength > 0 and nF:
            XF = X[lay.flagella]
            a, b = self._rep_pairs
            r = XF[a] - XF[b]
            dist = np.linalg.norm(r, axis=1)
            on = (dist < rp.range) & (dist > 0)
            k = rp.strength / rp.range
            nn = r[on] / dist[on, None]
            blk = k * nn[:, :, None] * nn[:, None, :]               # (pairs, 3, 3)
            for p_, q_, sgn in ((a[on], a[on], 1), (b[on], b[on], 1), (a[on], b[on], -1),
                                (b[on], a[on], -1)):
                rows.append((3 * p_[:, None, None] + np.arange(3)[None, :, None]
                             + 0 * np.arange(3)[None, None, :]).ravel())
                cols.append((3 * q_[:, None, None] + 0 * np.arange(3)[None, :, None]
                             + np.arange(3)[None, None, :]).ravel())
                vals.append((sgn * blk).ravel())
        if rp.walls and rp.strength > 0 and nF:
            # the wall contact, exact: C/D e_z e_zᵀ at each flagellar point within D of a wall
            kw = contact.wall_stiffness(X[lay.flagella], rp)
            on = np.flatnonzero(kw)
            rows.append(3 * on + 2)
            cols.append(3 * on + 2)
            vals.append(kw[on])
        return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(2 * m, 2 * m))

    def _flagella_block(self, X: Array, D: Array, rep: Any, h: float) -> _FlagellaBlock:
        """The flagella's block of W at the current state, the body eliminated from it.

        With the near body coupling (``near_xi``) A couples the flagella to the body markers N
        by G = the near flagella–N mobility; with P_B = I + h α M_B the body block, the Schur
        complement of W on the flagella is I + h A_F' K_F, A_F' = A_F − h α G P_B⁻¹[N, N] Gᵀ.
        Its LU, in single precision (W only has to be the same for both stages, and sgetrf is
        the faster). With ``body_coupling = "full"`` N is every body marker and G the
        whole cross block; its costly product G P_B⁻¹ Gᵀ is kept for ``coupling_interval``
        (measured harmless at 1e-4 s: docs/results.md). Built every step: a block kept from earlier steps and turned with
        each flagellum's best-fit rotation made the speed 24 % slower at 5e-5 s
        (docs/stability.md): the W-method's error depends on W even if its order does not."""
        fl = self.model.layout.flagella
        AF = mobility_matrix(X[fl], self.model.eps[fl], self.mu)
        AFe, G, N3 = AF, np.zeros((AF.shape[0], 0)), np.zeros(0, dtype=np.int64)
        body_term = None
        if self.body_coupling == "full" and self.nB:
            body = self.model.layout.body
            G = cross_mobility(X[fl], self.model.eps[fl], X[body], self.model.eps[body], self.mu)
            N3 = np.arange(3 * self.nB)
            # h α G P_B⁻¹ Gᵀ = (G R L)(G R L)ᵀ with h α P_Z⁻¹ = L Lᵀ fixed in the body frame
            cached = self._coupling
            if (cached is None or cached[0] != h
                    or self._coupling_age >= self.coupling_interval * (1 - 1e-9)):
                GR = (G.reshape(-1, 3) @ rep.R).reshape(G.shape)  # columns: body-frame forces
                self._coupling = cached = (h, self._body_term(GR, h))
                self._coupling_age = 0.0
                self.stats.couplings += 1
            body_term = cached[1]
            AFe = AF - body_term.C
        elif self._near_tab is not None:
            G, N = near_cross_mobility(X[fl], X[self.model.layout.body], self._near_tab)
            N3 = (3 * N[:, None] + np.arange(3)).ravel()
            if len(N):
                PinvZ, _ = self._body_blocks(h)
                Rb = np.kron(np.eye(len(N)), rep.R)
                GP = G @ (Rb @ PinvZ[np.ix_(N3, N3)] @ Rb.T)
                AFe = AF - (h * self.model.params.body.alpha) * 0.5 * (GP @ G.T + G @ GP.T)
        K = self._stiffness(X, D, rep)
        PT = np.eye(AF.shape[0], dtype=np.float32)
        _add_mob_times_sparse(PT, AFe, K.indptr, K.indices, K.data, h)
        lu = sla.lu_factor(PT.T, overwrite_a=True, check_finite=False)   # Fortran order: in place
        self.stats.factorizations += 1
        P = Q = None
        if body_term is not None and body_term.Q is not None:
            # the projection's body side is kept with C; its flagella side follows G (a stale
            # G R Φ in the solves was 10× less accurate on the small swimmer when C is kept)
            Q = body_term.Q
            P = G @ _rot3(Q, rep.R)
        return _FlagellaBlock(lu, AF, G, N3, K, P, Q)

    @property
    def _base_cols(self) -> list[int]:
        """Columns of the base points' [x; θ] (6 each) in the all-flagella layout."""
        m = 3 * self.nF * self.M
        return [c for n in range(self.nF) for c in
                [3 * n * self.M + k for k in range(3)] + [m + 3 * n * self.M + k for k in range(3)]]

    def dense_stiffness(self, X: Array, D: Array, rep: Any) -> Array:
        """K = H_yy − U H_qq⁻¹ Uᵀ assembled densely, [body x; flagella x; flagella θ]: the
        stiffness W is built from, for checks of the block solve and for diagnostics (small
        swimmers: (3 n_B + 6 n_F M)² doubles)."""
        nB3 = 3 * self.nB
        UB, UF, Hqq = pose_coupling(self.model, rep.R, rep.C, D[:, 0, 2])
        Hyy = np.zeros((self.n, self.n))
        Hyy[:nB3, :nB3] = self.model.params.body.alpha * np.eye(nB3)
        Hyy[nB3:, nB3:] = self._stiffness(X, D, rep).toarray()
        Uc = np.zeros((self.n, 6))
        Uc[:nB3] = UB.reshape(-1, 6)
        Uc[nB3 + np.array(self._base_cols, dtype=int)] = UF.reshape(-1, 6)
        return Hyy - Uc @ np.linalg.solve(Hqq, Uc.T)

    # ---- W⁻¹ ---------------------------------------------------------------------------------
    def _solver(self, X: Array, D: Array, rep: Any, h: float) -> Callable[[Array], Array]:
        """solve(b) = W⁻¹ b, W = I + h A K at (X, D) and the solved body pose of ``rep``: the
        body block (fixed in the body frame), the flagella block with the body eliminated
        (Schur complement through the near markers N, if any) and the rank-6 body-pose coupling
        (Woodbury). W0 = I + h A H_yy: z_B = P_B⁻¹ b_B; x_F = S_F⁻¹ (b_F − h α G z_B[N]);
        x_B = z_B − P_B⁻¹[:, N] h Gᵀ K_F x_F."""
        R = rep.R
        nB3, nX, nF = 3 * self.nB, self.nX, self.nF
        alpha = self.model.params.body.alpha
        flag = self._flagella_block(X, D, rep, h) if nF else None
        N3 = flag.N3 if nF else np.zeros(0, dtype=np.int64)
        UB, UF, Hqq = pose_coupling(self.model, R, rep.C, D[:, 0, 2])
        Qt = np.kron(np.eye(2), R.T)                             # 6 x 6: lab q -> body-frame q
        if self.nB:
            PinvZ, YZ = self._body_blocks(h)
            PinvZN = PinvZ if len(N3) == 3 * self.nB else PinvZ[:, N3]   # "full": every marker

        def body_inv_N(c: Array) -> Array:                       # P_B⁻¹[:, N] c
            return _rot3(PinvZN @ _rot3(c, R.T), R)

        # with the Nyström blocks G R Φ ≈ P Qᵀ the solves need no product with G or P_B⁻¹[:, N]:
        # h α G P_B⁻¹ b_B ≈ P Qᵀ Rᵀ b_B and P_B⁻¹ h Gᵀ v ≈ R Q Pᵀ v / α
        low = flag if nF and flag.P is not None else None

        def w0(zB: Array | None, bF: Array | None,
               bBz: Array | None) -> tuple[Array | None, Array | None]:
            """(z_B, x_F) from z_B = P_B⁻¹ b_B, b_F (and b_B in the body frame, bBz)."""
            if not nF:
                return zB, None
            if zB is not None and len(N3):
                bF = bF - (low.P @ (low.Q.T @ bBz) if low else (h * alpha) * (flag.G @ zB[N3]))
            xF = sla.lu_solve(flag.lu, bF.astype(np.float32), check_finite=False).astype(np.float64)
            if zB is not None and len(N3):
                KxF = flag.K @ xF
                zB = zB - (_rot3(low.Q @ (low.P.T @ KxF), R) / alpha if low
                           else body_inv_N(h * (flag.G.T @ KxF)))
            return zB, xF

        def split(v: Array) -> Array:                            # the flagella's components
            return np.concatenate([v[nB3:nX], v[nX:]])

        def merge(out: Array, w: Array) -> None:
            out[nB3:nX], out[nX:] = w[:nX - nB3], w[nX - nB3:]

        U = np.zeros((self.n, 6))
        U[:nB3] = UB.reshape(-1, 6)
        zB = bF = bBz = None
        if self.nB:
            zB = _rot3(YZ, R) @ Qt                               # P_B⁻¹ h M_B U_B
            bBz = (h * self._MZ_UZ) @ Qt                         # h M_B U_B, body frame
        if nF:
            UFb = UF.reshape(-1, 6)                              # base rows [x_0; θ_0] per rod
            Uf = np.zeros((6 * nF * self.M, 6))
            Uf[self._base_cols] = UFb
            merge(U, Uf)
            bF = h * (flag.AF[:, self._base_cols] @ UFb)         # h A_F U_F
            if self.nB and len(N3):
                bF = bF + h * (flag.G @ U[:nB3][N3])             # + h A_FN U_B
                AU = h * (flag.G[self._base_cols].T @ UFb)       # h A_NF U_F
                zB = zB + body_inv_N(AU)
                if low:                                          # N = every body marker
                    bBz = bBz + _rot3(AU, R.T)
        xB, xF = w0(zB, bF, bBz)
        Y = np.zeros((self.n, 6))
        if self.nB:
            Y[:nB3] = xB
        if nF:
            merge(Y, xF)
        S = sla.lu_factor(Hqq - U.T @ Y, check_finite=False)

        def solve(b: Array) -> Array:
            bBz = _rot3(b[:nB3], R.T) if self.nB else None
            xB, xF = w0(_rot3(PinvZ @ bBz, R) if self.nB else None, split(b) if nF else None, bBz)
            z = np.empty_like(b)
            if self.nB:
                z[:nB3] = xB
            if nF:
                merge(z, xF)
            self.stats.solves += 1
            return z + Y @ sla.lu_solve(S, U.T @ z, check_finite=False)
        return solve

    # ---- the step ------------------------------------------------------------------------------
    def step(self, rhs: Rhs, X: Array, D: Array, t: float, dt: float) -> tuple[Array, Array, Any]:
        """One step of size dt: (X_new, D_new, aux of the evaluation at t)."""
        U, W, first = rhs(X, D, t)
        X_new, D_new = self._advance(rhs, X, D, t, dt, U, W, first, 0)
        return X_new, D_new, first

    def _advance(self, rhs: Rhs, X: Array, D: Array, t: float, dt: float, U: Array, W: Array,
                 first: Any, depth: int) -> tuple[Array, Array]:
        """The stages of :attr:`tableau` from (X, D) at t (its rates U, W already evaluated):
        stage i's state is Y_n ⊕ Σ_j a_ij v_j, its rates mapped into that chart (dexp⁻¹ for the
        triads, :func:`rigid_chart_rate` for the points), then W v_i = dt f_i + Σ_j C_ij v_j."""
        fl, nX, tab = self.model.layout.flagella, self.nX, self.tableau
        nF, M = self.nF, self.M
        solve = self._solver(X, D, first[2], tab.gamma * dt)
        v = [solve(dt * np.concatenate([U.ravel(), W[fl].ravel()]))]
        for i in range(1, len(tab.m)):
            inc = sum(tab.a[i, j] * v[j] for j in range(i))
            dX, th = inc[:nX].reshape(-1, 3), inc[nX:].reshape(-1, 3)
            try:
                Ui, Wi, _ = rhs(self._retract(X, dX), rotate_frames(D, th.reshape(nF, M, 3)),
                                t + tab.c[i] * dt)
            except RuntimeError:              # the stage state's body solve failed: too large a step
                if depth >= self.max_halvings:
                    raise
                return self._halve(rhs, X, D, t, dt, U, W, first, depth)
            fi = np.concatenate([self._chart_rate(X, dX, Ui).ravel(), dexp_inv(th, Wi[fl]).ravel()])
            v.append(solve(dt * fi + sum(tab.C[i, j] * v[j] for j in range(i))))
        y = sum(mi * vi for mi, vi in zip(tab.m, v))
        if len(v) > 1:
            e = sum(ei * vi for ei, vi in zip(tab.e, v))      # minus the embedded method
            self.last_error = (float(np.abs(e[3 * self.nB:nX]).max()) if nF else 0.0,
                               float(np.abs(e[nX:]).max()) if nF else 0.0)
        if not np.all(np.isfinite(y)):
            raise FloatingPointError(f"imex: non-finite step at t = {t:.6e} s (dt = {dt:.3e} s)")
        dx = np.abs(y[3 * self.nB:nX]).max() if nF else 0.0     # flagellar points
        dth = np.abs(y[nX:]).max() if nF else 0.0
        X_new = self._retract(X, y[:nX].reshape(-1, 3))
        dst = self._strain_change(X, X_new)
        if dx > self.max_dx or dth > self.max_dtheta or dst > self.max_dstrain:
            if depth >= self.max_halvings:
                raise FloatingPointError(
                    f"imex: at t = {t:.6e} s a step of {dt:.3e} s still moves a flagellar point by "
                    f"{dx:.3e} um, turns a triad by {dth:.3e} rad or changes a segment's length by "
                    f"{dst:.3e} ds (limits {self.max_dx:.3e} um, {self.max_dtheta:.3e} rad, "
                    f"{self.max_dstrain:.3e} ds) after {depth} halvings")
            return self._halve(rhs, X, D, t, dt, U, W, first, depth)
        self.stats.steps += 1
        self._coupling_age += dt
        return X_new, rotate_frames(D, y[nX:].reshape(nF, M, 3))

    def _strain_change(self, X: Array, X_new: Array) -> float:
        """Largest change of a flagellar segment's length over the step, in units of ds."""
        if not self.nF:
            return 0.0
        fl = self.model.layout.flagella
        seg = [np.linalg.norm(np.diff(Z[fl].reshape(self.nF, self.M, 3), axis=1), axis=2)
               for Z in (X, X_new)]
        return float(np.abs(seg[1] - seg[0]).max()) / self.model.rod.ds

    def _halve(self, rhs: Rhs, X: Array, D: Array, t: float, dt: float, U: Array, W: Array,
               first: Any, depth: int) -> tuple[Array, Array]:
        """The step replaced by two half steps (by the guard, or after a stage whose body solve
        failed; counted in stats.halvings)."""
        self.stats.halvings += 1
        h = 0.5 * dt
        Xh, Dh = self._advance(rhs, X, D, t, h, U, W, first, depth + 1)
        Uh, Wh, fh = rhs(Xh, Dh, t + h)
        return self._advance(rhs, Xh, Dh, t + h, h, Uh, Wh, fh, depth + 1)

    def _structures(self) -> list[slice]:
        lay = self.model.layout
        return [lay.body] * bool(self.nB) + [lay.flagellum(n) for n in range(self.nF)]

    def _chart_rate(self, X: Array, dX: Array, U: Array) -> Array:
        """:func:`rigid_chart_rate`, structure by structure."""
        out = np.empty_like(U)
        for sl in self._structures():
            out[sl] = rigid_chart_rate(X[sl], dX[sl], U[sl])
        return out

    def _retract(self, X: Array, dX: Array) -> Array:
        """X ⊕ dX, structure by structure (body markers, each flagellum): :func:`rigid_retract`."""
        out = np.empty_like(X)
        for sl in self._structures():
            out[sl] = rigid_retract(X[sl], dX[sl])
        return out
