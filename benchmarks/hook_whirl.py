"""Does the hook whirl? The default push swimmer with a given hook (modulus, length) and rest
strains, from rest, or a finished run read back from its directory: the tilt of each base
tangent D^3_0 off the attachment normal E, in the body frame, and the dominant frequency of its
transverse motion; the bend of the hook (the angle from D^3_0 to D^3 at the hook's end); and the
window kinematics, whose motor rate is the spin of the base triad relative to the body.

Usage:
  NUMBA_NUM_THREADS=1 python benchmarks/hook_whirl.py T_END SPEC [key=value ...]
      e.g. 0.02 rkc:5e-6:stages=10 bend_hook=1e-4 intrinsic=reference [tau=-0.0025]
  python benchmarks/hook_whirl.py --run RUN_DIR [T0 [T1]]
      (a run written by `ibsolver run`/`sweep`; window [T0, T1], default its second half)

SPEC as in benchmarks/integrator_accuracy.py; key=value set FlagellumParams fields (bend_hook,
hook_length, ds, eps, intrinsic, ...) and tau (both motors). One JSON line: base-tangent tilt
[deg] (mean, max) over the window, the frequency [Hz] and amplitude of the largest peak of the
transverse base-tangent signal (body frame, relative to E), the hook bend [deg] (mean, max), the
largest base-triad turn between two samples (above 0.5 the motor rate is aliased), and the
window kinematics (speed, motor and body rates).
"""
from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _machine import machine  # noqa: E402
from integrator_accuracy import parse_spec, window  # noqa: E402

from ibsolver import io  # noqa: E402
from ibsolver.params import FlagellumParams, SimulationParams, SwimmerParams  # noqa: E402
from ibsolver.kinematics import base_angles  # noqa: E402
from ibsolver.simulation import run  # noqa: E402
from ibsolver.structures.motor import TorqueSchedule  # noqa: E402
from ibsolver.structures.swimmer import build_model  # noqa: E402
from postprocess.data import run_file  # noqa: E402


def whirl_measures(t, C, R, D, E, j_hook: int, t0: float, t1: float) -> dict:
    """Hook measures over the samples in [t0, t1]: t (K,), C (K,3), R (K,3,3), D (K,n,M,3,3) the
    flagellar triads (D[..., 2, :] the tangent D^3), E (n,3) the attachment normals in the body
    frame, j_hook the index of the hook's last point."""
    keep = np.concatenate([[True], np.diff(t) > 1e-12])     # a final frame repeated at the end
    t, C, R, D = t[keep], C[keep], R[keep], D[keep]
    win = (t >= t0 - 1e-12) & (t <= t1 + 1e-12)
    dt = float(np.median(np.diff(t[win])))
    d3 = np.einsum("kba,knb->kna", R, D[:, :, 0, 2, :])     # R^T D^3_0: base tangent, body frame
    tilt = np.degrees(np.arccos(np.clip(np.einsum("kna,na->kn", d3, E), -1, 1)))[win]
    bend = np.degrees(np.arccos(np.clip(np.einsum("kna,kna->kn", D[:, :, 0, 2, :],
                                                  D[:, :, j_hook, 2, :]), -1, 1)))[win]
    peaks = []
    for n in range(E.shape[0]):
        u = np.cross(E[n], [1.0, 0, 0]) if abs(E[n, 0]) < 0.9 else np.cross(E[n], [0, 1.0, 0])
        u /= np.linalg.norm(u)
        v = np.cross(E[n], u)
        z = (d3[win, n] @ u + 1j * (d3[win, n] @ v))
        z = z - z.mean()
        f = np.fft.fftfreq(z.size, dt)
        P = np.abs(np.fft.fft(z)) / z.size
        k = int(np.argmax(P[1:]) + 1)
        peaks.append({"freq_hz": float(f[k]), "amplitude": float(P[k]),
                      "rms": float(np.sqrt(np.mean(np.abs(z) ** 2)))})
    ang = base_angles(R, D[:, :, 0], E)
    step_turns = np.abs(np.diff(ang[win], axis=0)).max(axis=0) / (2 * np.pi)
    return {"window_s": [t0, t1], "sample_dt_s": dt, "tilt_deg_mean": tilt.mean(axis=0).tolist(),
            "tilt_deg_max": tilt.max(axis=0).tolist(), "transverse_peak": peaks,
            "hook_bend_deg_mean": bend.mean(axis=0).tolist(), "hook_bend_deg_max": bend.max(axis=0).tolist(),
            "max_turns_per_sample": step_turns.tolist(), "window": window(t, C, R, ang, t0, t1)}


def main(t_end: float, spec: str, kv: dict) -> dict:
    tau = float(kv.pop("tau", -0.0025))
    fp = FlagellumParams(**{k: (v if k == "intrinsic" else float(v)) for k, v in kv.items()})
    sp = SwimmerParams(flagellum=fp, motors=(TorqueSchedule.constant(tau),) * 2)
    p = SimulationParams(swimmer=sp, integrator=parse_spec(spec))
    w0 = time.perf_counter()
    h = run(p, t_end, record_every=1e-5, snapshot_every=1e-5)
    wall = time.perf_counter() - w0
    a = h.arrays()
    D = np.array([s[2] for s in h.snapshots])        # (t, X, D) at the same cadence as a["t"]
    ts = np.array([s[0] for s in h.snapshots])
    idx = np.searchsorted(ts, a["t"] - 1e-12).clip(0, len(ts) - 1)
    m = whirl_measures(a["t"], a["C"], a["R"], D[idx], build_model(sp).E_ref,
                       hook_points(fp.hook_length, fp.ds), 0.5 * t_end, t_end)
    return {"spec": spec, "tau": tau, "flagellum": kv, "t_end": t_end, "wall_s": wall,
            "n_evals": h.n_evals, **m, "machine": machine()}


def hook_points(hook_length: float, ds: float) -> int:
    """Index of the hook's last point (the rod takes one uniform ds)."""
    return int(round(hook_length / ds))


def from_run(path: str, t0: float | None, t1: float | None) -> dict:
    """The measures of a run directory written by `ibsolver run` or `sweep` (its run.h5)."""
    with io.RunReader(run_file(path)) as r:
        t, C, R, D, E = (np.asarray(r.times), r.series("C"), r.series("R"),
                         r.series("D_flagella"), r.static("E_ref"))
        sw = ((r.config or {}).get("params") or {})["swimmer"]
    fl = sw["flagellum"]
    t1 = float(t[-1]) if t1 is None else t1
    t0 = 0.5 * t1 if t0 is None else t0
    return {"run": str(path), "tau": [m["values"][0] for m in sw["motors"]],
            "hook_length": fl["hook_length"], "bend_hook": fl["bend_hook"],
            "polar_angle_deg": sw["attachment"]["polar_angle_deg"],
            **whirl_measures(t, C, R, D, E, hook_points(fl["hook_length"], fl["ds"]), t0, t1)}


if __name__ == "__main__":
    if sys.argv[1] == "--run":
        w = [float(x) for x in sys.argv[3:5]] + [None] * (2 - len(sys.argv[3:5]))
        print(json.dumps(from_run(sys.argv[2], *w)), flush=True)
    else:
        kv = dict(x.split("=", 1) for x in sys.argv[3:])
        print(json.dumps(main(float(sys.argv[1]), sys.argv[2], kv)), flush=True)
