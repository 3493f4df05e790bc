"""Automatic classification of the swimming mode (the paper's nine modes, or ``transient``).

The criteria, their thresholds and the reasons for them are documented in docs/postprocess.md;
the thresholds are the fields of :class:`Thresholds` (defaults = the module constants).

Features of the steady window (see :mod:`postprocess.bundle` for the geometry):
  direction_n  sign of the mean motor torque (+1 CW, -1 CCW, 0 off)
  stalled_n    |mean motor rate relative to the body| < stall_rate_hz
  bundles      which flagella form bundles (n flagella, any subset): two flagella are in contact
               when their filament separation < bundle_separation helix radii in at least
               bundled_fraction of the window's frames; the bundles are the connected groups of
               that contact graph (:func:`bundle_groups`), a flagellum in no pair is free
  bundled      one bundle holds every flagellum (for two flagella: the pair is in contact)
  wrapped_n    mean fraction of the flagellum's filament beside/ahead of the pole > wrapped_fraction
  aligned      mean tilt of the bundle from -e_z < align_tilt_deg
  buckled_n    mean tilt of the flagellum from -e_z > buckle_tilt_deg
  erratic      some flagellum's tilt fluctuates by more than irregular_tilt_std_deg (std)

Decision (first match): jamming (all motors stalled) -> bundled: wrapping (some flagellum
beside the body and coiled around it) | folding (beside it, not coiled) | pull (aligned, all CW, travelling flagella-first) | push (aligned, all CCW, travelling
body-first) | irregular (aligned, one direction, travelling the other way) | wrapping (buckled, CW) |
overwhirling (buckled, CCW) | irregular (mixed directions) -> unbundled: semi-wrapping (some
but not all wrapped) | wrapping (all wrapped) | irregular (some buckled or erratic) | repelling
(opposite directions, weaker/stronger torque >= weak_torque_ratio) | cylindrical-enveloping.
``transient``: too few frames or motor turns for a steady state, or the two halves of the window
classify differently (unless one of them is irregular: then ``irregular``).
"""
from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from postprocess import kinematics as kin
from postprocess.bundle import bundle_series
from postprocess.data import RunData

__all__ = ["MODES", "Thresholds", "bundle_groups", "features", "decide", "classify"]

MODES = ("jamming", "cylindrical-enveloping", "pull", "wrapping", "folding", "overwhirling",
         "push", "irregular", "semi-wrapping", "repelling", "transient")

MIN_FRAMES = 10              # frames in the run
MIN_WINDOW_FRAMES = 8        # frames in the steady window
MIN_TURNS = 10.0             # turns of the fastest motor over the run (steady state needs time)
MIN_STALL_S = 0.01           # s: how long all motors must have run before "stalled" is believed
STALL_RATE_HZ = 10.0         # Hz: a motor slower than this (relative to the body) is stalled
BUNDLE_SEPARATION = 3.0      # helix radii: filaments closer than this are bundled
BUNDLED_FRACTION = 0.6       # of the window's frames
ALIGN_TILT_DEG = 40.0        # bundle within 40 deg of -e_z: standing behind the body
BUCKLE_TILT_DEG = 60.0       # flagellum/bundle more than 60 deg off -e_z: buckled
WRAPPED_FRACTION = 0.3       # of a flagellum's filament beside/ahead of the pole
COIL_TURNS = 0.2             # turns about the body axis of the part beside it: coiled (wrapping),
                             # below: folded back along the side (folding; 0.02 synthetic, coil 0.42)
WEAK_TORQUE_RATIO = 0.25     # |tau|_min / |tau|_max below this: "one torque very small"
IRREGULAR_TILT_STD_DEG = 20.0  # deg: tilt fluctuation of an erratic flagellum
ALIAS_TURNS_PER_FRAME = 0.25  # measured turns per frame above which rates may be aliased
TORQUE_OFF = 1e-9            # g um^2 s^-2: a motor with |tau| below this is off


@dataclass(frozen=True)
class Thresholds:
    """The classifier's thresholds (docs/postprocess.md gives the reasons)."""

    min_frames: int = MIN_FRAMES
    min_window_frames: int = MIN_WINDOW_FRAMES
    min_turns: float = MIN_TURNS
    min_stall_s: float = MIN_STALL_S
    stall_rate_hz: float = STALL_RATE_HZ
    bundle_separation: float = BUNDLE_SEPARATION
    bundled_fraction: float = BUNDLED_FRACTION
    align_tilt_deg: float = ALIGN_TILT_DEG
    buckle_tilt_deg: float = BUCKLE_TILT_DEG
    wrapped_fraction: float = WRAPPED_FRACTION
    coil_turns: float = COIL_TURNS
    weak_torque_ratio: float = WEAK_TORQUE_RATIO
    irregular_tilt_std_deg: float = IRREGULAR_TILT_STD_DEG
    torque_off: float = TORQUE_OFF


def bundle_groups(in_contact: np.ndarray, n: int) -> list[list[int]]:
    """The connected groups (each sorted, ordered by their first member) of n flagella whose
    pairs (0, 1), (0, 2), ..., (n-2, n-1) (itertools.combinations order) are in contact where
    ``in_contact`` (P,) is True."""
    pairs = np.array(list(itertools.combinations(range(n), 2)), dtype=int).reshape(-1, 2)
    on = np.asarray(in_contact, bool)
    if len(on) != len(pairs):
        raise ValueError(f"in_contact: need {len(pairs)} pairs for {n} flagella, got {len(on)}")
    a, b = pairs[on].T
    graph = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    groups = [np.flatnonzero(label == k).tolist() for k in np.unique(label)]
    return sorted(groups, key=lambda g: g[0])


def _sub(g: dict[str, np.ndarray], i0: int, i1: int) -> dict[str, np.ndarray]:
    keep = (g["index"] >= i0) & (g["index"] <= i1)
    return {k: v[keep] for k, v in g.items()}


def features(run: RunData, i0: int, i1: int | None = None,
             th: Thresholds = Thresholds(), geometry: dict | None = None) -> dict[str, object]:
    """Measured features of frames i0..i1 (inclusive) and the per-criterion booleans.
    ``geometry``: a :func:`bundle_series` covering those frames (computed if None)."""
    i1 = run.n_frames - 1 if i1 is None else i1 % run.n_frames
    w = kin.window_means(run, i0, i1)
    g = bundle_series(run, i0, i1) if geometry is None else _sub(geometry, i0, i1)
    tau = np.asarray(w["motor_torque"])
    rate = np.asarray(w["motor_rate_hz"])
    # one flagellum is its own "bundle": push/pull/wrapping/overwhirling as for a single helix
    sep = g["separation"].max(axis=1) if g["separation"].size else np.zeros(len(g["t"]))
    amax = np.abs(tau).max(initial=0.0)
    f = {
        "t0": w["t0"], "t1": w["t1"], "n_frames": int(len(g["t"])),
        "motor_torque": tau.tolist(), "motor_rate_hz": rate.tolist(),
        "speed_um_per_s": w["speed_um_per_s"],
        "direction": [int(np.sign(x)) if abs(x) > th.torque_off else 0 for x in tau],
        "torque_ratio": float(np.abs(tau).min() / amax) if amax > th.torque_off else 0.0,
        "separation_mean": float(np.mean(sep)),
        "bundled_fraction": float(np.mean(sep < th.bundle_separation)),
        "tilt_mean_deg": g["tilt"].mean(axis=0).tolist(),
        "tilt_std_deg": g["tilt"].std(axis=0).tolist(),
        "bundle_tilt_deg": float(g["bundle_tilt"].mean()),
        "wrap_fraction": g["wrap"].mean(axis=0).tolist(),
        "coil_turns": g["coil"].mean(axis=0).tolist(),
        "winding_turns": float(np.nanmean(g["winding"])) if np.isfinite(g["winding"]).any()
        else None,
    }
    nf = len(tau)
    pair_frac = (g["separation"] < th.bundle_separation).mean(axis=0) if g["separation"].size \
        else np.zeros(0)
    groups = bundle_groups(pair_frac >= th.bundled_fraction, nf)
    f["pair_bundled_fraction"] = pair_frac.tolist()
    # a lone flagellum is its own bundle; among several, a group of one is free
    f["bundles"] = groups if nf == 1 else [x for x in groups if len(x) > 1]
    f["free"] = [] if nf == 1 else [x[0] for x in groups if len(x) == 1]
    f["n_bundles"] = len(f["bundles"])
    f["stalled"] = [bool(abs(r) < th.stall_rate_hz) for r in rate]
    f["bundled"] = bool(len(groups) == 1)
    f["wrapped"] = [bool(x > th.wrapped_fraction) for x in f["wrap_fraction"]]
    f["coiled"] = [bool(w and c > th.coil_turns) for w, c in zip(f["wrapped"], f["coil_turns"])]
    f["aligned"] = bool(f["bundle_tilt_deg"] < th.align_tilt_deg)
    f["buckled"] = [bool(x > th.buckle_tilt_deg) for x in f["tilt_mean_deg"]]
    f["erratic"] = bool(max(f["tilt_std_deg"]) > th.irregular_tilt_std_deg)
    return f


def decide(f: dict[str, object], th: Thresholds = Thresholds()) -> tuple[str, str]:
    """(mode, reason) from features (the decision list of the module docstring)."""
    d = f["direction"]
    cw, ccw = all(x > 0 for x in d), all(x < 0 for x in d)
    if all(f["stalled"]):
        return "jamming", "all motors stalled (|rate| < %g Hz)" % th.stall_rate_hz
    if f["bundled"]:
        if any(f["coiled"]):
            return "wrapping", "bundled, a flagellum coils around the body"
        if any(f["wrapped"]):
            return "folding", "bundled, folded back along the body without coiling around it"
        if f["aligned"]:
            v = f["speed_um_per_s"]          # pull travels flagella-first, push body-first
            if cw:
                if v < 0:
                    return "pull", "bundled, aligned with the body axis, motors CW, flagella-first"
                return "irregular", "bundled and aligned, motors CW, but not travelling flagella-first"
            if ccw:
                if v > 0:
                    return "push", "bundled, aligned with the body axis, motors CCW, body-first"
                return "irregular", "bundled and aligned, motors CCW, but not travelling body-first"
            return "irregular", "bundled with motors in mixed directions"
        if cw:
            return "wrapping", "bundled, buckled away from the body axis, motors CW"
        if ccw:
            return "overwhirling", "bundled, buckled away from the body axis, motors CCW"
        return "irregular", "bundled and buckled with motors in mixed directions"
    nw = sum(f["wrapped"])
    if 0 < nw < len(f["wrapped"]):
        return "semi-wrapping", "unbundled, some flagella beside the body, others not"
    if nw and nw == len(f["wrapped"]):
        if any(f["coiled"]):
            return "wrapping", "unbundled, every flagellum beside the body, coiled around it"
        return "folding", "unbundled, every flagellum folded back along the body"
    if any(f["buckled"]) or f["erratic"]:
        return "irregular", "unbundled, a flagellum buckled or its tilt erratic"
    if any(x > 0 for x in d) and any(x < 0 for x in d) and f["torque_ratio"] >= th.weak_torque_ratio:
        return "repelling", "unbundled, motors in opposite directions with similar torques"
    return "cylindrical-enveloping", "unbundled, flagella standing behind the body and rotating"


def _turns_total(run: RunData) -> float:
    ang = kin.motor_angles(run)
    return float(np.abs(np.diff(ang, axis=0)).sum(axis=0).max(initial=0.0) / (2 * np.pi))


def classify(run: RunData, i0: int | None = None, th: Thresholds = Thresholds(),
             geometry: dict | None = None) -> dict[str, object]:
    """Mode of the steady window [t[i0], t[-1]] (default :func:`kinematics.window`).
    ``geometry``: :func:`bundle_series` of frames i0.. if already computed.

    Returns {"mode", "reason", "features" (full window), "halves" (modes of the window's two
    halves), "notes", "thresholds"}."""
    out = {"mode": "transient", "reason": "", "features": None, "halves": None, "notes": [],
           "thresholds": asdict(th)}
    n = run.n_frames
    if n < th.min_frames:
        out["reason"] = f"only {n} frames (need {th.min_frames})"
        return out
    if kin.max_turn_per_frame(run) > ALIAS_TURNS_PER_FRAME:
        out["notes"].append("motors or body turn more than a quarter turn between frames: "
                            "rates may be aliased; write frames more often")
    i0 = kin.window(run) if i0 is None else i0
    if n - i0 < th.min_window_frames:
        i0 = max(0, n - th.min_window_frames)
    geo = geometry if geometry is not None and geometry["index"][0] == i0 \
        else bundle_series(run, i0)
    f = features(run, i0, None, th, geo)
    out["features"] = f
    duration = float(run.t[-1] - run.t[0])
    turns = _turns_total(run)
    f["run_turns"] = turns
    if all(f["stalled"]):
        if duration < th.min_stall_s:
            out["reason"] = (f"motors stalled but the run lasted only {duration:.3g} s "
                             f"(< {th.min_stall_s} s)")
            return out
    elif turns < th.min_turns:
        out["reason"] = f"fastest motor made {turns:.3g} turns (< {th.min_turns}) over the run"
        return out
    mode, why = decide(f, th)
    im = (i0 + n - 1) // 2
    halves = [decide(features(run, i0, im, th, geo), th)[0],
              decide(features(run, im, None, th, geo), th)[0]]
    out["halves"] = halves
    if halves[0] != halves[1] or halves[0] != mode:
        if "irregular" in halves or mode == "irregular":
            mode, why = "irregular", f"mode changes within the window ({halves[0]} -> {halves[1]})"
        else:
            mode, why = "transient", f"mode changes within the window ({halves[0]} -> {halves[1]})"
    out["mode"], out["reason"] = mode, why
    return out
