"""Cross-check of the Stokeslet backend's plane wall (ibsolver/fluids/wall.py) against the MAC
grid solver with no-slip walls (issue 17 part 1, docs/wall.md "Cross-check against the MAC grid").

The MAC walls are the box faces z = 0 and z = L₃, periodic in x and y; with walls it offers only
IB kernels (the blob route is periodic only). So the compared quantity is the *wall effect*:

    Stokeslet:  Δ_S = (U, W)[wall z0 = 0, ε] − (U, W)[free space, ε]
    MAC:        Δ_M = (U, W)[walls, box L × L × H, h] − (U, W)[periodic cube Lp, same h, same
                subcell positions, FFT-MAC solve, corrected to free space]

at the K markers of one cluster near the bottom wall. The free-space part, where the IB kernel
and the blob differ most (the markers' near field), cancels within each method; what is left is
each marker's interaction with the images of all markers, at distances ≥ 2 × the lowest height.
The Stokeslet side uses ε = 1.69 h, the blob with BKP6's second moment (spread and interpolation
together: ε²/2 = 2Kh², K = 59/60 − √29/20; docs/cross-check.md §4), and ε = 1e-3 µm (≈ the
singular Blake image system, the limit of both as h → 0).

Configuration (fixed seed): K = 6 markers, heights 1–2 µm, lateral ±0.5 µm, random forces and
torques, the parallel forces projected so that Σ F∥ = 0 (a net parallel force drives a mean flow
through the laterally periodic channel that does not decay with the box) and Σ F∥ z = 0 (the
wall stresslet F∥ z of a parallel force has the slowest far field, r⁻², and makes the lateral
images converge slowly: study "moment" shows it), a net normal force Σ F_z ≠ 0 (the walls carry
it; the periodic reference is corrected by Hasimoto's 2.837297/(6πμLp) Σ G and the rotational
ΣM/(6μLp³)).

Errors: max over markers and components |Δ_M − Δ_S| / max |Δ_S|, separately for U and W.
Studies (one JSON object per line on stdout; docs/data/wall_mac_crosscheck.jsonl):
  ref    the periodic reference in cubes Lp = 16, 24, 32 against Lp = 40 (h = 0.25)
  box    walled boxes L = H = 8, 12, 16, 20 and (L, H) = (16, 8), (8, 16) at h = 0.25
  grid   h = 0.25, 0.2, 1/6, 0.125 at L = H = 12
(the reference is the cube Lp = 24 everywhere)
  moment the box study (L = H = 8, 12, 16) without the Σ F∥ z = 0 projection
  flip   (not a study) nothing; the sign checks are done by editing wall.py locally

Run:  NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/wall_mac_crosscheck.py --study box grid
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

from ibsolver.fluids import make_solver

MU = 1e-6                       # g µm⁻¹ s⁻¹ (water)
HASIMOTO = 2.837297
BKP6_K = 59 / 60 - math.sqrt(29) / 20
EPS_PER_H = 2 * math.sqrt(BKP6_K)          # 1.690: the blob with BKP6's second moment (twice)
LP = 24.0                                  # the periodic reference cube [µm]


def cluster(K: int = 6, seed: int = 1, moment_free: bool = True):
    """Markers P (K, 3) [µm] above the wall z = 0, forces G [g µm s⁻²] and torques M on the
    fluid: Σ G∥ = 0, (Σ G∥ z = 0 if ``moment_free``), Σ G_z = 0.5·K/6 ×1e-6, random torques."""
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


def _cells(length: float, h: float, what: str) -> int:
    n = int(round(length / h))
    if abs(n * h - length) > 1e-9 * length or n % 2:
        raise ValueError(f"{what} = {length} is not an even number of cells h = {h}")
    return n


def mac_walls(P, G, M, L: float, H: float, h: float, kernel: str = "bkp6", rtol: float = 1e-10):
    """(U, W) (K, 6) at the markers in the walled MAC channel L × L × H (walls z = 0, H)."""
    n = _cells(L, h, "L")
    s = make_solver("mac", mu=MU, box=(L, L, H), n=(n, n, _cells(H, h, "H")), kernel=kernel,
                    walls="z", petsc={"ksp_rtol": rtol})
    try:
        U, W = s.velocities(P + [L / 2, L / 2, 0.0], G, M)
        its = s.last_iterations
    finally:
        s.close()
    return np.hstack([U, W]), its


def mac_free(P, G, M, Lp: float, h: float, kernel: str = "bkp6"):
    """(U, W) at the markers in free space from the periodic MAC cube Lp (exact FFT-MAC solve),
    the cluster moved by whole cells (same subcell positions as in the channel), corrected for
    the net force (Hasimoto) and the net torque (−ΣM/(6μLp³)); remainder O(Lp⁻³)."""
    n = _cells(Lp, h, "Lp")
    s = make_solver("mac", mu=MU, box=Lp, n=n, kernel=kernel, linear_solver="fft")
    try:
        U, W = s.velocities(P + [Lp / 2, Lp / 2, (n // 2) * h], G, M)
    finally:
        s.close()
    U = U + HASIMOTO / (6 * math.pi * MU * Lp) * G.sum(0)
    W = W + M.sum(0) / (6 * MU * Lp**3)
    return np.hstack([U, W])


def stokeslet_wall_effect(P, G, M, eps: float):
    """Δ_S: the Stokeslet backend with the wall z0 = 0 minus free space, same ε, (K, 6)."""
    sw = make_solver("stokeslet", mu=MU, eps=eps, wall=0.0)
    sf = make_solver("stokeslet", mu=MU, eps=eps)
    Uw, Ww = sw.velocities(P, G, M)
    Uf, Wf = sf.velocities(P, G, M)
    return np.hstack([Uw - Uf, Ww - Wf])


def rel(a, b):
    """max|a − b| / max|b| over the U columns and over the W columns."""
    return (float(np.abs(a[:, :3] - b[:, :3]).max() / np.abs(b[:, :3]).max()),
            float(np.abs(a[:, 3:] - b[:, 3:]).max() / np.abs(b[:, 3:]).max()))


def row(study, P, G, M, L, H, h, Lp, kernel="bkp6", **extra):
    t0 = time.perf_counter()
    Uw, its = mac_walls(P, G, M, L, H, h, kernel)
    t1 = time.perf_counter()
    D = Uw - mac_free(P, G, M, Lp, h, kernel)
    t2 = time.perf_counter()
    out = dict(study=study, kernel=kernel, L=L, H=H, h=h, Lp=Lp, **extra)
    for tag, eps in (("matched", EPS_PER_H * h), ("eps0", 1e-3)):
        S = stokeslet_wall_effect(P, G, M, eps)
        eu, ew = rel(D, S)
        out[f"errU_{tag}"], out[f"errW_{tag}"] = eu, ew
        if tag == "eps0":
            out["wall_U_max"] = float(np.abs(S[:, :3]).max())
            out["wall_W_max"] = float(np.abs(S[:, 3:]).max())
    out["eps_matched"] = EPS_PER_H * h
    out["delta_mac"] = D.tolist()
    out.update(iterations=its, t_walls_s=round(t1 - t0, 2), t_free_s=round(t2 - t1, 2),
               load=round(os.getloadavg()[0], 2))
    print(json.dumps(out), flush=True)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--study", nargs="+", default=["ref", "box", "grid", "moment"],
                    choices=["ref", "box", "grid", "moment"])
    a = ap.parse_args(argv)
    P, G, M = cluster()
    print(json.dumps(dict(config=dict(P=P.tolist(), G=G.tolist(), M=M.tolist(), mu=MU),
                          net_force=G.sum(0).tolist(),
                          parallel_moment=(G[:, :2] * P[:, 2:]).sum(0).tolist(),
                          stokeslet_free_U_max=float(np.abs(make_solver(
                              "stokeslet", mu=MU, eps=EPS_PER_H * 0.25).velocities(P, G, M)[0]
                          ).max()))), flush=True)
    if "ref" in a.study:
        h = 0.25
        base = mac_free(P, G, M, 40.0, h)
        S = stokeslet_wall_effect(P, G, M, 1e-3)
        for Lp in (16.0, 24.0, 32.0):
            t0 = time.perf_counter()
            F = mac_free(P, G, M, Lp, h)
            d = F - base
            print(json.dumps(dict(study="ref", h=h, Lp=Lp,
                                  change_vs_Lp40_over_wallU=float(np.abs(d[:, :3]).max()
                                                                  / np.abs(S[:, :3]).max()),
                                  change_vs_Lp40_over_wallW=float(np.abs(d[:, 3:]).max()
                                                                  / np.abs(S[:, 3:]).max()),
                                  t_s=round(time.perf_counter() - t0, 2),
                                  load=round(os.getloadavg()[0], 2))), flush=True)
    if "box" in a.study:
        for L, H in ((8.0, 8.0), (12.0, 12.0), (16.0, 16.0), (20.0, 20.0), (16.0, 8.0),
                     (8.0, 16.0)):
            row("box", P, G, M, L, H, 0.25, LP)
    if "grid" in a.study:
        for h in (0.25, 0.2, 1 / 6, 0.125):
            row("grid", P, G, M, 12.0, 12.0, h, LP)
    if "moment" in a.study:
        Pm, Gm, Mm = cluster(moment_free=False)
        for L in (8.0, 12.0, 16.0):
            row("moment", Pm, Gm, Mm, L, L, 0.25, LP, moment_free=False)
    return 0


if __name__ == "__main__":
    sys.exit(main())
