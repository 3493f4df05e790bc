"""Does the hook whirl? The default push swimmer with a given hook (modulus, length) and rest
strains, from rest: the tilt of each base tangent D^3_0 off the attachment normal E, in the
body frame, and the dominant frequency of its transverse motion.

Usage:
  NUMBA_NUM_THREADS=1 python benchmarks/hook_whirl.py T_END SPEC [key=value ...]
      e.g. 0.02 rkc:5e-6:stages=10 bend_hook=1e-4 intrinsic=reference [tau=-0.0025]

SPEC as in benchmarks/integrator_accuracy.py; key=value set FlagellumParams fields (bend_hook,
hook_length, ds, eps, intrinsic, ...) and tau (both motors). One JSON line: base-tangent tilt
[deg] (mean, max) over the second half of the run, the frequency [Hz] and amplitude of the
largest peak of the transverse base-tangent signal (body frame, relative to E), and the window
kinematics (speed, motor and body rates) of the second half.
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

from ibsolver.params import FlagellumParams, SimulationParams, SwimmerParams  # noqa: E402
from ibsolver.kinematics import base_angles  # noqa: E402
from ibsolver.simulation import run  # noqa: E402
from ibsolver.structures.motor import TorqueSchedule  # noqa: E402
from ibsolver.structures.swimmer import build_model  # noqa: E402


def main(t_end: float, spec: str, kv: dict) -> dict:
    tau = float(kv.pop("tau", -0.0025))
    fp = FlagellumParams(**{k: (v if k == "intrinsic" else float(v)) for k, v in kv.items()})
    sp = SwimmerParams(flagellum=fp, motors=(TorqueSchedule.constant(tau),) * 2)
    p = SimulationParams(swimmer=sp, integrator=parse_spec(spec))
    w0 = time.perf_counter()
    h = run(p, t_end, record_every=1e-5)
    wall = time.perf_counter() - w0
    a = h.arrays()
    E = build_model(sp).E_ref
    d3 = np.einsum("kba,knb->kna", a["R"], a["base_frames"][:, :, 2, :])    # R^T D^3_0
    half = a["t"] >= 0.5 * t_end
    tilt = np.degrees(np.arccos(np.clip(np.einsum("kna,na->kn", d3, E), -1, 1)))[half]
    peaks = []
    for n in range(E.shape[0]):
        u = np.cross(E[n], [1.0, 0, 0]) if abs(E[n, 0]) < 0.9 else np.cross(E[n], [0, 1.0, 0])
        u /= np.linalg.norm(u)
        v = np.cross(E[n], u)
        z = (d3[half, n] @ u + 1j * (d3[half, n] @ v))
        z = z - z.mean()
        f = np.fft.fftfreq(z.size, 1e-5)
        P = np.abs(np.fft.fft(z)) / z.size
        k = int(np.argmax(P[1:]) + 1)
        peaks.append({"freq_hz": float(f[k]), "amplitude": float(P[k]),
                      "rms": float(np.sqrt(np.mean(np.abs(z) ** 2)))})
    ang = base_angles(a["R"], a["base_frames"], h.E_ref)
    return {"spec": spec, "tau": tau, "flagellum": kv, "t_end": t_end, "wall_s": wall,
            "n_evals": h.n_evals, "tilt_deg_mean": tilt.mean(axis=0).tolist(),
            "tilt_deg_max": tilt.max(axis=0).tolist(), "transverse_peak": peaks,
            "window": window(a["t"], a["C"], a["R"], ang, 0.5 * t_end, t_end),
            "machine": machine()}


if __name__ == "__main__":
    kv = dict(x.split("=", 1) for x in sys.argv[3:])
    print(json.dumps(main(float(sys.argv[1]), sys.argv[2], kv)), flush=True)
