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
wall stresslet F∥ z of a parallel force has the slowest far field; study "moment" measures
its box error, 2× larger at L = 12), a net normal force Σ F_z ≠ 0 (the walls carry
it; the periodic reference is corrected by Hasimoto's 2.837297/(6πμLp) Σ G and the rotational
ΣM/(6μLp³)).

Errors: max over markers and components |Δ_M − Δ_S| / max |Δ_S|, separately for U and W.
Studies (one JSON object per line on stdout; docs/data/wall_mac_crosscheck.jsonl):
  ref    the periodic reference in cubes Lp = 16, 24, 32 against Lp = 40 (h = 0.25)
  box    walled boxes L = H = 8, 12, 16, 20 and (L, H) = (16, 8), (8, 16) at h = 0.25
  grid   h = 0.25, 0.2, 1/6, 0.125 at L = H = 12 (the reference cube is Lp = 24 in all rows)
  moment the box study (L = H = 8, 12, 16) without the Σ F∥ z = 0 projection
  peskin the grid study (h = 0.25, 0.2, 1/6) with Peskin's 4-point kernel instead of BKP6
         ("matched" there still means ε = 1.69h, BKP6's width: compare the ε → 0 columns)
  additive  the channel L = H = 16 at h = 1/6: is the box part (L = 12 → 16) the same at
         h = 1/6 as at h = 0.25? (the "corrected" grid errors assume so)
--summary FILE [--plot PNG] prints the derived numbers (orders, corrected errors, h → 0 limit).

Run (≈ 10 min on one thread):
    NUMBA_NUM_THREADS=1 .venv/bin/python benchmarks/wall_mac_crosscheck.py > OUT.jsonl
    .venv/bin/python benchmarks/wall_mac_crosscheck.py --summary OUT.jsonl --plot PNG
The functions (cluster, MAC channel, periodic reference, kernel wall effect) are those of the
test, tests/test_wall_mac.py.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from ibsolver.fluids import make_solver  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
from test_wall_mac import (EPS_PER_H, MU, cluster, mac_free, mac_walls, rel,  # noqa: E402
                           stokeslet_wall_effect)

LP = 24.0                                  # the periodic reference cube [µm]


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


def _order(e1, e2, q):
    """Observed order from errors e1, e2 at parameters whose ratio is q > 1."""
    return float(np.log(e1 / e2) / np.log(q)) if e1 > 0 and e2 > 0 else None


def summarise(path):
    """Derived numbers for docs/wall.md from the study rows in ``path`` (one JSON line each):
    box convergence against the largest box, the grid errors raw and with the box and
    reference parts (measured at h = 0.25) removed, observed orders, and the h → 0 limit."""
    rows = [json.loads(x) for x in open(path) if '"delta_mac"' in x]
    P, G, M = cluster()
    S0 = stokeslet_wall_effect(P, G, M, 1e-3)
    su, sw = np.abs(S0[:, :3]).max(), np.abs(S0[:, 3:]).max()

    def norm(v):
        return float(np.abs(v[:, :3]).max() / su), float(np.abs(v[:, 3:]).max() / sw)

    def pick(study, **kw):
        return [r for r in rows if r["study"] == study
                and all(abs(r[k] - v) < 1e-12 for k, v in kw.items())]

    box = pick("box", h=0.25)
    big = max(r["L"] for r in box)
    Dbig = np.array(pick("box", h=0.25, L=big, H=big)[0]["delta_mac"])
    out = []
    for r in box:
        cu, cw = norm(np.array(r["delta_mac"]) - Dbig)
        out.append(dict(summary="box", L=r["L"], H=r["H"], change_vs_largest_U=cu,
                        change_vs_largest_W=cw, largest=big))
    cub = sorted((r for r in box if r["L"] == r["H"] and r["L"] < big), key=lambda r: r["L"])
    for a, b, c in zip(cub, cub[1:], cub[2:]):
        d1 = np.array(a["delta_mac"]) - np.array(b["delta_mac"])
        d2 = np.array(b["delta_mac"]) - np.array(c["delta_mac"])
        # successive differences of C L^-p: (La^-p − Lb^-p)/(Lb^-p − Lc^-p); solve for p
        from scipy.optimize import brentq
        res = {}
        for k, sl in (("U", slice(0, 3)), ("W", slice(3, 6))):
            ratio = np.abs(d1[:, sl]).max() / np.abs(d2[:, sl]).max()
            f = lambda p: ((a["L"] ** -p - b["L"] ** -p) / (b["L"] ** -p - c["L"] ** -p)  # noqa: E731
                           - ratio)
            res[k] = float(brentq(f, 0.1, 12.0)) if f(0.1) * f(12.0) < 0 else None
        out.append(dict(summary="box_order", L=[a["L"], b["L"], c["L"]], order_U=res["U"],
                        order_W=res["W"]))
    for study in ("grid", "peskin"):
        grid = sorted(pick(study), key=lambda r: -r["h"])
        if not grid:
            continue
        kernel = grid[0]["kernel"]
        L = grid[0]["L"]
        # the box part is the BKP6 one measured at h = 0.25 (a smooth far field: the same for
        # Peskin's kernel to O(h²)); the reference's part is computed with the study's kernel
        cbox = (np.array(pick("box", h=0.25, L=L, H=L)[0]["delta_mac"]) - Dbig)
        cref = mac_free(P, G, M, LP, 0.25, kernel) - mac_free(P, G, M, 40.0, 0.25, kernel)
        # Δ_M = walls − free; an excess of the reference (free) lowers Δ_M: add it back
        corr = -cbox + cref
        prev = None
        Ds = []
        for r in grid:
            D = np.array(r["delta_mac"])
            Dc = D + corr
            Ds.append((r["h"], Dc))
            e = {}
            for tag, eps in (("matched", EPS_PER_H * r["h"]), ("eps0", 1e-3)):
                S = stokeslet_wall_effect(P, G, M, eps)
                e[tag] = (rel(D, S), rel(Dc, S))
            row_ = dict(summary=study, kernel=kernel, h=r["h"], L=L,
                        raw_U_matched=e["matched"][0][0], raw_W_matched=e["matched"][0][1],
                        corrected_U_matched=e["matched"][1][0],
                        corrected_W_matched=e["matched"][1][1],
                        raw_U_eps0=e["eps0"][0][0], raw_W_eps0=e["eps0"][0][1],
                        corrected_U_eps0=e["eps0"][1][0], corrected_W_eps0=e["eps0"][1][1])
            if prev is not None:
                q = prev[0] / r["h"]
                for k in ("corrected_U_matched", "corrected_W_matched", "corrected_U_eps0",
                          "corrected_W_eps0"):
                    row_["order_" + k] = _order(prev[1][k], row_[k], q)
            prev = (r["h"], row_)
            out.append(row_)
        # self-convergence of the MAC wall effect and its h² extrapolation
        for (h1, D1), (h2, D2), (h3, D3) in zip(Ds, Ds[1:], Ds[2:]):
            a_, b_ = norm(D1 - D2), norm(D2 - D3)
            out.append(dict(summary=study + "_cauchy", kernel=kernel, h=[h1, h2, h3],
                            diff_U=[a_[0], b_[0]], diff_W=[a_[1], b_[1]]))
        (h1, D1), (h2, D2) = Ds[-2], Ds[-1]
        Dx = D2 + (D2 - D1) * h2 ** 2 / (h1 ** 2 - h2 ** 2)
        eu, ew = rel(Dx, S0)
        out.append(dict(summary=study + "_h_to_0", kernel=kernel, from_h=[h1, h2],
                        vs_eps0_U=eu, vs_eps0_W=ew,
                        note="h^2 extrapolation of the box- and reference-corrected MAC wall "
                             "effect against the kernel at eps = 1e-3 um"))
    add = pick("additive")
    if add:
        h = add[0]["h"]
        fine = np.array(add[0]["delta_mac"]) - np.array(pick("grid", h=h)[0]["delta_mac"])
        coarse = (np.array(pick("box", h=0.25, L=16.0, H=16.0)[0]["delta_mac"])
                  - np.array(pick("box", h=0.25, L=12.0, H=12.0)[0]["delta_mac"]))
        bu, bw = norm(fine)
        du, dw = norm(fine - coarse)
        out.append(dict(summary="additive", h=h, box_part_12_to_16_U=bu, box_part_12_to_16_W=bw,
                        differs_from_h025_U=du, differs_from_h025_W=dw))
    for o in out:
        print(json.dumps(o), flush=True)
    return out


def plot(summary, png):
    """Two panels: the corrected grid errors against h, the box change against L."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    g = [o for o in summary if o["summary"] == "grid"]
    b = sorted((o for o in summary if o["summary"] == "box" and o["L"] == o["H"]
                and o["change_vs_largest_U"] > 0), key=lambda o: o["L"])
    fig, ax = plt.subplots(1, 2, figsize=(9, 3.8))
    h = np.array([o["h"] for o in g])
    for key, lab, st in (("corrected_U_matched", "U, kernel at ε = 1.69h", "o-"),
                         ("corrected_W_matched", "W, kernel at ε = 1.69h", "s-"),
                         ("corrected_U_eps0", "U, kernel at ε = 1e−3 µm", "o--"),
                         ("corrected_W_eps0", "W, kernel at ε = 1e−3 µm", "s--")):
        ax[0].loglog(h, [o[key] for o in g], st, label=lab)
    ax[0].loglog(h, 0.3 * h ** 2, "k:", label="∝ h²")
    ax[0].set_xlabel("MAC grid spacing h [µm]")
    ax[0].set_ylabel("|Δ_MAC − Δ_Stokeslet| / max|Δ|")
    ax[0].set_title("wall effect, box 12 µm (box part removed)", fontsize=9)
    ax[0].legend(fontsize=7)
    L = np.array([o["L"] for o in b])
    ax[1].loglog(L, [o["change_vs_largest_U"] for o in b], "o-", label="U")
    ax[1].loglog(L, [o["change_vs_largest_W"] for o in b], "s-", label="W")
    ax[1].loglog(L, 0.013 * (L / 8) ** -4, "k:", label="∝ L⁻⁴")
    ax[1].set_xlabel("channel L = H [µm] (h = 0.25 µm)")
    ax[1].set_ylabel("change of Δ_MAC to L = 20 µm, / max|Δ|")
    ax[1].set_title("far boundaries (periodic sides, top wall)", fontsize=9)
    ax[1].legend(fontsize=7)
    from matplotlib.ticker import FixedLocator, NullFormatter, NullLocator
    for a_, ticks in ((ax[0], h), (ax[1], L)):
        a_.xaxis.set_minor_locator(NullLocator())
        a_.xaxis.set_minor_formatter(NullFormatter())
        a_.xaxis.set_major_locator(FixedLocator(ticks))
        a_.set_xticklabels([f"{t:.3g}" for t in ticks])
    fig.tight_layout()
    fig.savefig(png, dpi=120)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--summary", metavar="JSONL",
                    help="print the derived numbers (orders, corrected errors) of a study file")
    ap.add_argument("--study", nargs="+", default=["ref", "box", "grid", "moment"],
                    choices=["ref", "box", "grid", "moment", "peskin", "additive"])
    ap.add_argument("--plot", metavar="PNG", help="with --summary: write the figure")
    a = ap.parse_args(argv)
    if a.summary:
        out = summarise(a.summary)
        if a.plot:
            plot(out, a.plot)
        return 0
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
    if "additive" in a.study:
        row("additive", P, G, M, 16.0, 16.0, 1 / 6, LP)
    if "peskin" in a.study:
        for h in (0.25, 0.2, 1 / 6):
            row("peskin", P, G, M, 12.0, 12.0, h, LP, kernel="peskin4")
    return 0


if __name__ == "__main__":
    sys.exit(main())
