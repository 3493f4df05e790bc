"""Time-step limit of the explicit integrators, estimated for a given swimmer before it runs.

The semi-discrete model is dY/dt = F(Y), Y = (marker positions X, triad rotation vectors θ);
near any state its Jacobian J = ∂F/∂Y is, up to the slow motor-driven part, −𝓜K (mobility
times the Hessian of the elastic and penalty energy): real, negative eigenvalues whose largest
magnitude |λ|max comes from the shortest-wavelength modes (docs/stability.md). Forward Euler is
stable for dt < 2/|λ|max, first-order RKC with s stages and damping η for dt < β(s, η)/|λ|max.

:func:`spectral_radius` estimates |λ|max by power iteration with central-difference products
J v ≈ (F(Y + hv) − F(Y − hv)) / 2h at the initial state, one pair of velocity evaluations per
iteration; :func:`stable_dt` turns it into the integrator's limit. Power iteration approaches
|λ|max from below, so the estimate of the limit errs on the large side by the last iterations'
change (reported as ``spread``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ibsolver.integrators import rkc_stability_bound
from ibsolver.params import IntegratorParams
from ibsolver.rotations import rotate_frames

__all__ = ["StabilityEstimate", "spectral_radius", "stable_dt"]


@dataclass(frozen=True)
class StabilityEstimate:
    """|λ|max [1/s], the integrator's limit dt_max [s] and the relative change of |λ| over the
    last iterations (``spread``)."""

    spectral_radius: float
    dt_max: float
    spread: float
    iterations: int
    method: str


def _rhs(sim, X, D, t):
    """(U, W at the frame rows) at a trial state, the rigid solve started from the
    simulation's own guess (which an evaluation never changes)."""
    U, W, _ = sim.velocities(X, D, t, sim.guess)
    nF, M = D.shape[:2]
    return U, W[sim.model.layout.flagella].reshape(nF, M, 3)


def spectral_radius(sim, *, iterations: int = 40, h: float = 1e-6, seed: int = 0
                    ) -> tuple[float, float, int]:
    """Estimate |λ|max of the linearized right-hand side at ``sim``'s current state.

    h [µm, rad] is the size of the perturbation (max-norm); returns (|λ|max, spread, iterations).
    """
    X, D, t = sim.X, sim.D, sim.t
    rng = np.random.default_rng(seed)
    vX = rng.normal(size=X.shape)
    vT = rng.normal(size=D.shape[:2] + (3,))
    lam_hist: list[float] = []
    for k in range(iterations):
        scale = max(np.abs(vX).max(), np.abs(vT).max())
        vX, vT = vX / scale, vT / scale
        Up, Wp = _rhs(sim, X + h * vX, rotate_frames(D, h * vT), t)
        Um, Wm = _rhs(sim, X - h * vX, rotate_frames(D, -h * vT), t)
        jX, jT = (Up - Um) / (2 * h), (Wp - Wm) / (2 * h)
        lam_hist.append(max(np.abs(jX).max(), np.abs(jT).max()))   # ‖J v‖∞ with ‖v‖∞ = 1
        vX, vT = jX, jT
        if k >= 10 and abs(lam_hist[-1] - lam_hist[-6]) < 1e-3 * lam_hist[-1]:
            break
    tail = lam_hist[-5:]
    lam = float(np.mean(tail))
    return lam, float((max(tail) - min(tail)) / lam), len(lam_hist)


def stable_dt(sim, integrator: IntegratorParams | None = None, **kw) -> StabilityEstimate:
    """The explicit limit on dt for ``integrator`` (default: the simulation's own)."""
    ip = integrator or sim.params.integrator
    lam, spread, its = spectral_radius(sim, **kw)
    beta = 2.0 if ip.method == "euler" else rkc_stability_bound(ip.stages, ip.damping)
    return StabilityEstimate(lam, beta / lam, spread, its, ip.method)
