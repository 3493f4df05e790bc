"""Push / pull swimming runs of the default swimmer and their refinement (docs/results.md).

Usage: NUMBA_NUM_THREADS=1 python benchmarks/swim_runs.py TAU T_END [dt=..] [stages=..] [method=..]
          [out=PATH.npz] [<any FlagellumParams field>=..] [att_<AttachmentParams field>=..]
          [rep_<RepulsionConfig field>=..] [body_<BodyParams field>=..]
          (e.g. ds=0.1 bend_hook=3.5e-3 att_polar_angle_deg=10 body_spacing=0.07)
Prints one JSON object: the summary() of the run (last 5 motor turns), the parameters varied,
and the speed / motor rates / body rate in consecutive windows of 5 ms (to show whether the run
is steady). Units g, um, s.
"""
from __future__ import annotations

import json
import platform
import subprocess
import sys

import numpy as np

from ibsolver.params import FlagellumParams, IntegratorParams, SimulationParams, SwimmerParams
from ibsolver.kinematics import base_angles
from ibsolver.simulation import run, summary
from ibsolver.structures.motor import TorqueSchedule


def windows(h, width=5e-3):
    a = h.arrays()
    t, C, R = a["t"], a["C"], a["R"]
    ang = base_angles(R, a["base_frames"], h.E_ref)
    out = []
    t0 = 0.0
    while t0 + width <= t[-1] + 1e-12:
        i0, i1 = np.searchsorted(t, t0 - 1e-12), np.searchsorted(t, t0 + width - 1e-12)
        i1 = min(i1, len(t) - 1)
        ax = R[i0:i1 + 1, :, 2].mean(0)
        ax /= np.linalg.norm(ax)
        dtw = t[i1] - t[i0]
        out.append({"t0": t0, "speed": float((C[i1] - C[i0]) @ ax / dtw),
                    "motor_hz": [float(x) for x in -(ang[i1] - ang[i0]) / (2 * np.pi * dtw)]})
        t0 += width
    return out


if __name__ == "__main__":
    tau, t_end = float(sys.argv[1]), float(sys.argv[2])
    kw = dict(a.split("=") for a in sys.argv[3:])
    import dataclasses
    names = {f.name for f in dataclasses.fields(FlagellumParams)}
    fl = {k: float(v) for k, v in kw.items() if k in names}
    ip = IntegratorParams(method=kw.get("method", "rkc"), dt=float(kw.get("dt", 5e-6)),
                          stages=int(kw.get("stages", 10)))
    from ibsolver.params import AttachmentParams, BodyParams, RepulsionConfig
    att = {k[4:]: float(v) for k, v in kw.items() if k.startswith("att_")}
    rep = {k[4:]: float(v) for k, v in kw.items() if k.startswith("rep_")}
    body = {k[5:]: float(v) for k, v in kw.items() if k.startswith("body_")}
    sp = SwimmerParams(body=BodyParams(**body), flagellum=FlagellumParams(**fl),
                       attachment=AttachmentParams(**att), repulsion=RepulsionConfig(**rep),
                       motors=(TorqueSchedule.constant(tau),) * 2)
    fl.update({"att_" + k: v for k, v in att.items()})
    fl.update({"rep_" + k: v for k, v in rep.items()})
    fl.update({"body_" + k: v for k, v in body.items()})
    if kw.get("check_stability", "1") != "0":
        from ibsolver.simulation import Simulation
        from ibsolver.stability import stable_dt
        est = stable_dt(Simulation(SimulationParams(swimmer=sp, integrator=ip)), ip)
        print(json.dumps({"dt_max": est.dt_max, "dt": ip.dt}), file=sys.stderr, flush=True)
        if ip.dt > est.dt_max:
            sys.exit(f"dt = {ip.dt} above the estimated limit {est.dt_max:.3g}")
    h = run(SimulationParams(swimmer=sp, integrator=ip), t_end, record_every=1e-5)
    s = summary(h)
    s.update({"tau": tau, "dt": ip.dt, "method": ip.method, "stages": ip.stages, **fl,
              "windows_5ms": windows(h), "timers": h.timers, "machine": platform.node(),
              "commit": subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                                       text=True).stdout.strip()})
    if "out" in kw:
        a = h.arrays()
        np.savez_compressed(kw["out"], **a, X_final=h.snapshots[-1][1], D_final=h.snapshots[-1][2])
    print(json.dumps(s), flush=True)
