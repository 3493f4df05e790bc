"""Linearly implicit Euler with the local stiffness implicit (IMEX): one fluid solve per step.

The massless swimmer is dY/dt = 𝓜(Y) F(Y, t), Y = (X all marker positions, θ rotation
increments of the rod triads), F = (G, T) the forces and torques on the fluid. Its stiffness is
local: rod bending/twist/stretch, the body penalty α, the attachment penalties β and γ and active
repulsion, each seen through the mobility of the structure itself (docs/stability.md). One step:

    U_n = 𝓜 F(Y_n, t_n)                  one call of the fluid solver (any backend)
    (I + dt A J) ΔY = dt U_n              J = −∂F/∂Y at Y_n, every structure term
    Y_{n+1} = Y_n ⊕ ΔY                    X += ΔX, D ← exp([Δθ]_x) D

A is the *local* mobility: block-diagonal, one block per structure (the body's markers; each
flagellum's points with rotlets), from the free-space blob kernel with the markers' own ε. For
the linear problem dY/dt = −𝓜KY (𝓜 SPD, K = J symmetric PSD) the step is
(I + dt A K) Y⁺ = (I − dt (𝓜 − A) K) Y, stable for every dt when 2A − 𝓜 ≥ 0: with A the
block-diagonal part of 𝓜 and two blocks, 2A − 𝓜 = S𝓜S (S = diag(I, −I)) is positive definite.
With more blocks it can fail only on modes that several structures share through the far field,
whose stiffness is that of the slow couplings (docs/stability.md measures the limits).

The linear system is solved by GMRES (scipy) whose operator is the exact one: J v by a
directional difference of the whole force assembly (rods, repulsion, attachment, motors and the
body's rigid solve, :func:`ibsolver.structures.swimmer.forces_on_fluid`), A v by dense local
blocks. It is preconditioned block by block with (I + dt A_s J_s)⁻¹:

* body: J_B = α(I − Π), Π the projection onto rigid motions of the markers. In the body frame the
  body's mobility M_Z (at the reference markers Z) and Π are fixed, so the inverse is formed once
  per dt and rotated with R.
* flagellum n: J_n = the rod's own stiffness (elasticity, attachment at the frozen body pose),
  assembled by coloured central differences (the force at point j depends on points j−1…j+1 only),
  and the LU of the dense 6M × 6M block I + dt M_n J_n. A flagellum mostly turns rigidly, and
  mobility and stiffness turn with it, so the factorization is kept and rotated by the best-fit
  rotation of the points (Kabsch) until the shape has changed by more than ``refresh_tol`` (RMS of
  the points after the fit, in units of ds) or ``refresh_every`` steps have passed; the rod's block
  of A is the same rotated M_n, so operator and preconditioner stay consistent.

Cost per step: one fluid solve, GMRES iterations of one force assembly + dense local products
each (no fluid solve), and now and then a refresh. First order in dt, like forward Euler.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp
from numpy.typing import NDArray

from ibsolver.fluids.stokeslet import mobility_matrix
from ibsolver.rotations import rotate_frames
from ibsolver.structures import rod
from ibsolver.structures.swimmer import SwimmerModel

_DEBUG = False
Array = NDArray[np.float64]
ForceFn = Callable[[Array, Array, float], tuple[Array, Array, Any]]

__all__ = ["ImexEuler", "ImexStats", "rigid_projector", "kabsch", "gmres"]


def gmres(L: Callable[[Array], Array], Pinv: Callable[[Array], Array], b: Array, x0: Array,
          rtol: float, maxiter: int) -> tuple[Array, int, float]:
    """Right-preconditioned GMRES (Saad 2003, alg. 9.5) for L x = b, from x0.

    Stops when the residual ‖b − L x‖ (true, not preconditioned) falls below rtol ‖b‖ or after
    maxiter iterations (no restart). Returns (x, iterations, relative residual)."""
    nb = float(np.linalg.norm(b))
    if nb == 0.0:
        return np.zeros_like(b), 0, 0.0
    r = b - L(x0)
    beta = float(np.linalg.norm(r))
    if beta <= rtol * nb:
        return x0, 0, beta / nb
    V, Zs = [r / beta], []
    H = np.zeros((maxiter + 1, maxiter))
    g = np.zeros(maxiter + 1)
    g[0] = beta
    y, res, k = np.zeros(0), beta, 0
    for k in range(1, maxiter + 1):
        z = Pinv(V[-1])
        w = L(z)
        Zs.append(z)
        for _ in range(2):                       # modified Gram-Schmidt, twice (orthogonality)
            for i, v in enumerate(V):
                c = float(v @ w)
                H[i, k - 1] += c
                w = w - c * v
        H[k, k - 1] = float(np.linalg.norm(w))
        y, *_ = np.linalg.lstsq(H[:k + 1, :k], g[:k + 1], rcond=None)
        res = float(np.linalg.norm(g[:k + 1] - H[:k + 1, :k] @ y))
        if res <= rtol * nb or H[k, k - 1] <= 1e-14 * beta:
            break
        V.append(w / H[k, k - 1])
    x = x0 + np.asarray(Zs).T @ y
    return x, k, res / nb


def rigid_projector(Z: Array) -> Array:
    """Orthonormal basis (3 n, 6) of the rigid motions (translations, rotations about the
    centroid) of the points Z (n, 3), flattened point by point."""
    n = Z.shape[0]
    Zc = Z - Z.mean(axis=0)
    V = np.zeros((3 * n, 6))
    for a in range(3):
        e = np.zeros(3)
        e[a] = 1.0
        V[:, a] = np.tile(e, n)
        V[:, 3 + a] = np.cross(e, Zc).ravel()
    Q, _ = np.linalg.qr(V)
    return Q


def kabsch(P: Array, Q: Array) -> tuple[Array, float]:
    """Rotation Rm (3, 3) minimizing Σ|(Q_i − q̄) − Rm (P_i − p̄)|², and the RMS residual."""
    p, q = P - P.mean(axis=0), Q - Q.mean(axis=0)
    U, _, Vt = np.linalg.svd(p.T @ q)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    Rm = Vt.T @ np.diag([1.0, 1.0, d]) @ U.T
    res = q - p @ Rm.T
    return Rm, float(np.sqrt((res * res).sum(axis=1).mean()))


def _rotate_blocks(v: Array, Rm: Array) -> Array:
    """Apply Rm to every 3-vector of the flat vector v (3 k,)."""
    return (v.reshape(-1, 3) @ Rm.T).ravel()


@dataclass
class _RodBlock:
    """A flagellum's factorized local block at a reference configuration."""

    X_ref: Array          # (M, 3) points at the factorization
    Mob: Array            # (6M, 6M) local mobility at X_ref, layout [x (3M); θ (3M)]
    J: Any                # (6M, 6M) sparse stiffness at X_ref
    lu: Any               # LU of I + dt Mob J at X_ref
    Y: Array              # (6M, 6) (I + dt Mob J)^-1 dt Mob at the base point's x and θ columns
    age: int = 0
    Rm: Array = field(default_factory=lambda: np.eye(3))   # current best-fit rotation from X_ref


@dataclass
class ImexStats:
    """Work done by the implicit integrator: steps, GMRES iterations, rod-block refreshes,
    force assemblies (the directional differences included); fluid solves are counted by the
    simulation (one per step)."""

    steps: int = 0
    krylov_iterations: int = 0
    refreshes: int = 0
    force_evals: int = 0
    halvings: int = 0
    max_iterations: int = 0
    unconverged: int = 0


class ImexEuler:
    """The linearly implicit IMEX Euler step of the module docstring, for one swimmer model.

    Parameters
    ----------
    model : SwimmerModel (layout, ε per marker, rod and body parameters).
    mu : viscosity [g µm⁻¹ s⁻¹] of the local blocks (the fluid solver's).
    forces : callable (X, D, t) -> (G, T, ForceReport), the force assembly of the state
        (forces_on_fluid with the current body-pose guess), without side effects.
    krylov_rtol : relative residual at which GMRES stops; krylov_maxiter : its iteration cap.
    refresh_tol : refactor a rod block when the RMS change of its shape after the best-fit
        rotation exceeds refresh_tol × ds; refresh_every : and at the latest after that many steps.
    max_displacement [ds], max_rotation [rad] : a step whose largest flagellar displacement or
        triad rotation exceeds these is replaced by two half steps (recursively, at most
        max_halvings times): fast transients (the start from rest, a torque reversal) are
        resolved, and the linearization is never asked to carry a large change.
    """

    def __init__(self, model: SwimmerModel, mu: float, forces: ForceFn, *, krylov_rtol: float = 1e-6,
                 krylov_maxiter: int = 60, refresh_tol: float = 0.1, refresh_every: int = 20,
                 max_displacement: float = 1.0, max_rotation: float = 0.3, max_halvings: int = 10
                 ) -> None:
        self.model, self.mu, self.forces = model, float(mu), forces
        self.rtol, self.maxiter = float(krylov_rtol), int(krylov_maxiter)
        self.refresh_tol, self.refresh_every = float(refresh_tol), int(refresh_every)
        self.max_halvings = int(max_halvings)
        lay = model.layout
        self.nB, self.nF, self.M = lay.n_body, lay.n_flagella, lay.n_points
        self.nX = 3 * lay.n_markers
        self.n = self.nX + 3 * self.nF * self.M
        self.stats = ImexStats()
        self._rods: list[_RodBlock | None] = [None] * self.nF
        self._dt: float | None = None
        if self.nB:
            ab = model.params.body
            self._MZ = mobility_matrix(model.Z, ab.eps, self.mu, rotlets=False)
            self._PZ = rigid_projector(model.Z)
        self._body_cache: dict[float, tuple[Array, Array]] = {}
        self.max_dx = float(max_displacement) * model.rod.ds
        self.max_dtheta = float(max_rotation)

    # ---- index helpers -------------------------------------------------------------------
    def _rod_rows(self, n: int) -> tuple[slice, slice]:
        """Rows of flagellum n's points (x) and rotations (θ) in the flat vectors."""
        a = 3 * (self.nB + n * self.M)
        b = self.nX + 3 * n * self.M
        return slice(a, a + 3 * self.M), slice(b, b + 3 * self.M)

    def _rod_get(self, v: Array, n: int) -> Array:
        sx, st = self._rod_rows(n)
        return np.concatenate([v[sx], v[st]])

    def _rod_put(self, out: Array, n: int, w: Array) -> None:
        sx, st = self._rod_rows(n)
        out[sx], out[st] = w[:3 * self.M], w[3 * self.M:]

    def _flat_forces(self, G: Array, T: Array) -> Array:
        return np.concatenate([G.ravel(), T[self.model.layout.flagella].ravel()])

    # ---- local blocks ----------------------------------------------------------------------
    def _body_inverse(self, dt: float) -> None:
        """(I + dt α M_Z (I − Π))⁻¹ in the body frame, once per dt (kept for a few dt: the
        displacement limit halves the step during fast transients)."""
        if dt != self._dt:
            self._dt, self._rods = dt, [None] * self.nF      # rod blocks hold dt: refactor
        if not self.nB:
            return
        if dt not in self._body_cache:
            if len(self._body_cache) >= 6:
                self._body_cache.pop(next(iter(self._body_cache)))
            alpha = self.model.params.body.alpha
            MZP = self._MZ - (self._MZ @ self._PZ) @ self._PZ.T
            Binv = np.linalg.inv(np.eye(3 * self.nB) + dt * alpha * MZP)
            self._body_cache[dt] = (Binv, Binv @ (dt * (self._MZ @ self._PZ)))
        self._BinvZ, self._YZ = self._body_cache[dt]

    def _rod_force(self, n: int, Xr: Array, Dr: Array, YF: Array, E: Array) -> Array:
        """Flat [g; m] (6M,) of the rod alone plus its attachment at the frozen pose (YF, E)."""
        g, m = rod.forces_and_torques(Xr, Dr, self.model.rod)
        ap = self.model.params.attachment
        g[0] += ap.beta * (YF - Xr[0])
        m[0] += ap.gamma * np.cross(Dr[0, 2], E)
        return np.concatenate([g.ravel(), m.ravel()])

    def _rod_stiffness(self, n: int, Xr: Array, Dr: Array, YF: Array, E: Array) -> sp.csc_matrix:
        """J_n = −∂[g; m]/∂[x; θ] (6M, 6M), sparse, by coloured central differences: the force
        at point i depends on points i−1…i+1, so perturbing every third point at once leaves
        each row with one perturbed neighbour, its column's owner."""
        M, h = self.M, 1e-6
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
                dX = np.zeros((M, 3))
                dT = np.zeros((M, 3))
                (dX if d < 3 else dT)[i % 3 == c, d % 3] = h
                col = -(self._rod_force(n, Xr + dX, rotate_frames(Dr, dT), YF, E)
                        - self._rod_force(n, Xr - dX, rotate_frames(Dr, -dT), YF, E)) / (2 * h)
                self.stats.force_evals += 2
                cidx = (0 if d < 3 else 3 * M) + 3 * k_pt + d % 3
                for part in (0, 3 * M):
                    rows.append(part + r_pt)
                    cols.append(cidx)
                    vals.append(col[part + r_pt])
        return sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                             shape=(6 * M, 6 * M))

    def _refresh_rod(self, n: int, X: Array, D: Array, rep: Any, dt: float) -> None:
        lay = self.model.layout
        Xr, Dr = X[lay.flagellum(n)], D[n]
        YF = rep.C + rep.R @ self.model.ZF[n]
        E = rep.R @ self.model.E_ref[n]
        Mob = mobility_matrix(Xr, self.model.eps[lay.flagellum(n)], self.mu)
        J = self._rod_stiffness(n, Xr, Dr, YF, E)
        P = np.eye(6 * self.M) + dt * np.asarray((J.T @ Mob.T).T)
        lu = sla.lu_factor(P, check_finite=False)
        base = [0, 1, 2, 3 * self.M, 3 * self.M + 1, 3 * self.M + 2]
        Y = sla.lu_solve(lu, dt * Mob[:, base], check_finite=False)
        self._rods[n] = _RodBlock(Xr.copy(), Mob, J, lu, Y)
        self.stats.refreshes += 1

    def _update_rods(self, X: Array, D: Array, rep: Any, dt: float) -> None:
        lay = self.model.layout
        for n in range(self.nF):
            blk = self._rods[n]
            if blk is not None:
                blk.Rm, res = kabsch(blk.X_ref, X[lay.flagellum(n)])
                blk.age += 1
                if res <= self.refresh_tol * self.model.rod.ds and blk.age < self.refresh_every:
                    continue
            self._refresh_rod(n, X, D, rep, dt)

    # ---- the operator, the preconditioner, the step -----------------------------------------
    def _apply_A(self, f: Array, R: Array) -> Array:
        """Local mobility A times a flat force vector f."""
        out = np.zeros_like(f)
        if self.nB:
            gB = f[:3 * self.nB].reshape(-1, 3) @ R          # to the body frame (R^T g per row)
            out[:3 * self.nB] = ((self._MZ @ gB.ravel()).reshape(-1, 3) @ R.T).ravel()
        for n, blk in enumerate(self._rods):
            w = _rotate_blocks(blk.Mob @ _rotate_blocks(self._rod_get(f, n), blk.Rm.T), blk.Rm)
            self._rod_put(out, n, w)
        return out

    def _apply_Pinv(self, v: Array, R: Array) -> Array:
        out = np.zeros_like(v)
        if self.nB:
            vB = v[:3 * self.nB].reshape(-1, 3) @ R
            out[:3 * self.nB] = ((self._BinvZ @ vB.ravel()).reshape(-1, 3) @ R.T).ravel()
        for n, blk in enumerate(self._rods):
            w = _rotate_blocks(sla.lu_solve(blk.lu, _rotate_blocks(self._rod_get(v, n), blk.Rm.T),
                                            check_finite=False), blk.Rm)
            self._rod_put(out, n, w)
        return out

    def _coarse(self, R: Array, Jv: Callable[[Array], Array]) -> tuple[Array, Array, Array]:
        """The coupling between structures through the body pose, as a Woodbury correction of
        the block preconditioner: (U_c, Y_c, S⁻¹K_c) with U_c (n, n_c) the body's rigid motions
        and each flagellum's base point (x, θ), Y_c = P⁻¹ dt A U_c, K_c = U_cᵀ (J − J_d) U_c
        (n_c force assemblies), S = I + K_c U_cᵀ Y_c. The coupling J − J_d (attachment and motor
        reactions through the rigid solve) has its range and domain in span U_c."""
        cols_U, cols_Y, cols_Jd = [], [], []

        def lab(v3: Array, Rm: Array) -> Array:
            return (v3.reshape(-1, 3, v3.shape[-1]).transpose(0, 2, 1) @ Rm.T).transpose(0, 2, 1
                                                                                     ).reshape(v3.shape)
        if self.nB:
            for Ub, Yb in ((self._PZ, self._YZ),):
                u = np.zeros((self.n, 6))
                y = np.zeros((self.n, 6))
                u[:3 * self.nB] = lab(Ub, R)
                y[:3 * self.nB] = lab(Yb, R)
                cols_U.append(u)
                cols_Y.append(y)
                cols_Jd.append(np.zeros((self.n, 6)))
        for n, blk in enumerate(self._rods):
            Rm = blk.Rm
            u = np.zeros((self.n, 6))
            y = np.zeros((self.n, 6))
            jd = np.zeros((self.n, 6))
            sx, st = self._rod_rows(n)
            u[sx.start:sx.start + 3, :3] = np.eye(3)
            u[st.start:st.start + 3, 3:] = np.eye(3)
            for part in (slice(0, 3), slice(3, 6)):
                yr = blk.Y[:, part] @ Rm.T                  # columns for the lab unit vectors
                Jr = np.asarray(blk.J[:, [c + (0 if part.start == 0 else 3 * self.M - 3)
                                         for c in range(part.start, part.stop)]].todense()) @ Rm.T
                for k in range(3):
                    self._rod_put(y[:, part.start + k], n, _rotate_blocks(yr[:, k], Rm))
                    self._rod_put(jd[:, part.start + k], n, _rotate_blocks(Jr[:, k], Rm))
            cols_U.append(u)
            cols_Y.append(y)
            cols_Jd.append(jd)
        Uc, Yc, JdU = (np.concatenate(c, axis=1) for c in (cols_U, cols_Y, cols_Jd))
        JU = np.stack([Jv(Uc[:, j]) for j in range(Uc.shape[1])], axis=1)
        Kc = Uc.T @ (JU - JdU)
        S = np.eye(Uc.shape[1]) + Kc @ (Uc.T @ Yc)
        return Uc, Yc, np.linalg.solve(S, Kc)

    def step(self, rhs: Callable, X: Array, D: Array, t: float, dt: float
             ) -> tuple[Array, Array, Any]:
        """One step of size dt: returns (X_new, D_new, aux of the evaluation at t)."""
        U, W, first = rhs(X, D, t)
        X_new, D_new = self._advance(rhs, X, D, t, dt, U, W, first, 0)
        return X_new, D_new, first

    def _advance(self, rhs: Callable, X: Array, D: Array, t: float, dt: float, U: Array, W: Array,
                 first: Any, depth: int) -> tuple[Array, Array]:
        y = self._solve(X, D, t, dt, U, W, first)
        dx = np.abs(y[3 * self.nB:self.nX]).max() if self.nF else 0.0     # flagellar points
        dth = np.abs(y[self.nX:]).max() if self.nF else 0.0
        if _DEBUG:
            print(f"  dt={dt:.2e} dx={dx:.3e} dth={dth:.3e} body={np.abs(y[:3*self.nB]).max():.3e}")
        if dx > self.max_dx or dth > self.max_dtheta:
            if depth >= self.max_halvings:
                raise FloatingPointError(
                    f"imex: at t = {t:.6e} s a step of {dt:.3e} s still moves a marker by {dx:.3e} um "
                    f"or turns a triad by {dth:.3e} rad (limits {self.max_dx:.3e} um, "
                    f"{self.max_dtheta:.3e} rad) after {depth} halvings")
            self.stats.halvings += 1
            h = 0.5 * dt
            Xh, Dh = self._advance(rhs, X, D, t, h, U, W, first, depth + 1)
            U2, W2, f2 = rhs(Xh, Dh, t + h)
            return self._advance(rhs, Xh, Dh, t + h, h, U2, W2, f2, depth + 1)
        return X + y[:self.nX].reshape(-1, 3), rotate_frames(D, y[self.nX:].reshape(self.nF, self.M, 3))

    def _solve(self, X: Array, D: Array, t: float, dt: float, U: Array, W: Array, first: Any) -> Array:
        """ΔY of one linearly implicit step from the evaluation (U, W, first) at (X, D, t)."""
        G, T, rep = first
        lay = self.model.layout
        b = dt * np.concatenate([U.ravel(), W[lay.flagella].ravel()])
        self._body_inverse(dt)
        self._update_rods(X, D, rep, dt)
        F0 = self._flat_forces(G, T)
        nF, M, R = self.nF, self.M, rep.R

        def Jv(v: Array) -> Array:
            scale = np.abs(v).max()
            if scale == 0.0:
                return np.zeros_like(v)
            h = 1e-6 / scale
            Xp = X + h * v[:self.nX].reshape(-1, 3)
            Dp = rotate_frames(D, h * v[self.nX:].reshape(nF, M, 3))
            Gp, Tp, _ = self.forces(Xp, Dp, t)
            self.stats.force_evals += 1
            return -(self._flat_forces(Gp, Tp) - F0) / h

        def L(v: Array) -> Array:
            return v + dt * self._apply_A(Jv(v), R)

        Uc, Yc, SK = self._coarse(R, Jv)

        def Pinv(v: Array) -> Array:
            z = self._apply_Pinv(v, R)
            return z - Yc @ (SK @ (Uc.T @ z))

        y, its, res = gmres(L, Pinv, b, Pinv(b), self.rtol, self.maxiter)
        self.last_residual = res
        self.stats.steps += 1
        self.stats.krylov_iterations += its
        self.stats.max_iterations = max(self.stats.max_iterations, its)
        if res > self.rtol:
            self.stats.unconverged += 1
        if not np.all(np.isfinite(y)):
            raise FloatingPointError(f"imex: non-finite GMRES solution at t = {t:.6e} s")
        return y
