"""The run loop: trajectory + checkpoints, kill -9 and --resume (bit-identical), health aborts."""
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ibsolver import io
from ibsolver.cli import main

TINY = """
[case]
type = "swimmer"
name = "tiny"

[swimmer]
n_flagella = 2
motors = [-0.0025, -0.002]

[swimmer.body]
length = 1.6
radius = 0.4
spacing = 0.25
eps = 0.2

[swimmer.flagellum]
hook_length = 0.2
filament_length = 1.4
ds = 0.1
eps = 0.2

[integrator]
method = "euler"
dt = 1.0e-6

[run]
t_end = {t_end}

[output]
trajectory_every = 2.0e-6
checkpoint_every = {ckpt}
{extra}
"""


def tiny_case(tmp_path: Path, name="case", t_end=1.0e-4, ckpt=10, extra="") -> Path:
    d = tmp_path / name
    d.mkdir()
    (d / "case.toml").write_text(TINY.format(t_end=t_end, ckpt=ckpt, extra=extra))
    return d


def test_tiny_run_writes_trajectory_checkpoint_and_summary(tmp_path):
    case = tiny_case(tmp_path, t_end=2.0e-5, extra="vtk = true\n[output.tracers]\ncounts = [2, 3]\n"
                     "[output.field]\nevery = 1.0e-5\nshape = [3, 1, 4]")
    assert main(["run", str(case)]) == 0
    out = case / "output"
    s = json.loads((out / "summary.json").read_text())
    assert s["t"] == pytest.approx(2.0e-5)
    assert s["n_evals"] == 21                            # 20 Euler steps + the final frame
    assert s["evals_per_simulated_s"] == pytest.approx(21 / 2.0e-5)
    with io.RunReader(out / "run.h5") as r:
        assert r.n_frames == 11                          # t = 0, 2e-6, …, 2e-5
        assert np.allclose(np.diff(r.times), 2e-6)
        assert r.series("tracers").shape == (11, 6, 3)
        assert np.abs(r.series("net_force")).max() < 1e-12   # force-free at every frame
        assert r.field_names == ("angular_velocity", "velocity")
        E = r.series("energy")
        assert E.shape == (11, 2, 4) and np.all(E >= 0) and E[-1].sum() > 0
        assert r.series("torsion").shape == (11, 2, r.layout["n_points"] - 1)
        ang = np.unwrap(r.series("motor_angle"), axis=0)         # base triad vs body [rad]
        rate = -(ang[-1] - ang[0]) / (2 * np.pi * (r.times[-1] - r.times[0]))
        assert np.all(rate < 0)                                   # CCW motors (τ < 0) turn CCW
        assert r.case_text is not None and "tiny" in r.case_text
    assert (out / "run_flagella.xdmf").is_file() and (out / "checkpoint.h5").is_file()
    assert not (out / "run.xdmf").exists()           # one collection per file (meshio)
    assert len(list((out / "vtk").glob("*.vtu"))) >= 11


def _series(path):
    with io.RunReader(path) as r:
        return {k: r.series(k) for k in (*r.keys, *r.diagnostics, "time", "step")}


def test_kill9_then_resume_is_bit_identical(tmp_path):
    ref = tiny_case(tmp_path, "ref", t_end=8.0e-5)
    assert main(["run", str(ref)]) == 0
    case = tiny_case(tmp_path, "killed", t_end=8.0e-5)
    env = dict(os.environ, NUMBA_NUM_THREADS=os.environ.get("NUMBA_NUM_THREADS", "2"))
    p = subprocess.Popen([sys.executable, "-m", "ibsolver.cli", "run", str(case)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env)
    ck = case / "output" / "checkpoint.h5"
    t0 = time.time()
    step = 0
    while time.time() - t0 < 120 and p.poll() is None:
        if ck.is_file():
            try:
                step = io.load_checkpoint(ck)[1]["step"]
            except Exception:
                step = 0
            if step >= 30:
                break
        time.sleep(0.05)
    assert p.poll() is None, "the run finished before it could be killed: " + p.stderr.read().decode()[-800:]
    os.kill(p.pid, signal.SIGKILL)
    p.wait()
    assert not (case / "output" / "summary.json").exists()
    with io.RunReader(case / "output" / "run.h5") as r:   # readable after kill -9
        assert r.n_frames >= 15
    assert main(["run", str(case), "--resume"]) == 0
    a, b = _series(ref / "output" / "run.h5"), _series(case / "output" / "run.h5")
    for k in a:
        assert a[k].shape == b[k].shape, k
        if k != "rigid_iterations":
            assert np.array_equal(a[k], b[k]), f"{k}: max diff {np.abs(a[k] - b[k]).max():.3e}"
    sa = json.loads((ref / "output" / "summary.json").read_text())
    sb = json.loads((case / "output" / "summary.json").read_text())
    for k in ("speed_um_per_s", "motor_rate_hz", "body_rate_hz"):
        assert sa[k] == sb[k], k


def test_resume_refusals(tmp_path, capsys):
    case = tiny_case(tmp_path, t_end=4.0e-6)
    assert main(["run", str(case), "--resume"]) == 2
    assert "no checkpoint.h5" in capsys.readouterr().err
    assert main(["run", str(case)]) == 0
    (case / "case.toml").write_text((case / "case.toml").read_text().replace("tiny", "other"))
    assert main(["run", str(case), "--resume"]) == 2
    assert "differs from the one" in capsys.readouterr().err
    assert main(["run", str(case), "--resume", "--overwrite"]) == 2


def test_runaway_stretch_aborts_with_diagnostic_and_keeps_checkpoint(tmp_path, capsys):
    # forward Euler far above its stability limit blows up within a few steps
    case = tiny_case(tmp_path, t_end=1.0e-3, ckpt=1)
    (case / "case.toml").write_text((case / "case.toml").read_text()
                                    .replace("dt = 1.0e-6", "dt = 2.0e-4")
                                    .replace("[run]\n", "[run]\ncheck_stability = false\n")
                                    .replace("trajectory_every = 2.0e-6", "trajectory_every = 2.0e-4"))
    assert main(["run", str(case)]) == 1
    err = capsys.readouterr().err
    assert ("runaway stretch: flagellum" in err or "non-finite" in err), err
    assert "t = " in err
    state, meta = io.load_checkpoint(case / "output" / "checkpoint.h5")
    assert np.all(np.isfinite(state["X"]))
    assert not (case / "output" / "summary.json").exists()


# one case, settings for all three backends; `solver` is the one line that picks one (one
# Ewald width ξ for both grids: the near table, seconds of Hankel transforms, is made once)
BACKENDS = """
[fluid]
solver = "stokeslet"

[fluid.fft]
box = 12.0
n = 32
ewald_xi = 1.3
ewald_tol = 1.0e-6

[fluid.mac]
box = 12.0
n = 24
linear_solver = "fft"
ewald_xi = 1.3
ewald_tol = 1.0e-6
"""


def _first_step_velocities(tmp_path, name, text):
    """Run one forward-Euler step of the tiny swimmer; the markers' velocities (N, 3) [µm/s]
    from the two frames, and the solver the run recorded."""
    case = tmp_path / name
    case.mkdir()
    (case / "case.toml").write_text(text)
    assert main(["run", str(case)]) == 0
    with io.RunReader(case / "output" / "run.h5") as r:
        assert r.n_frames == 2
        assert np.abs(r.series("net_force")).max() < 1e-12          # force-free on every grid
        X = np.concatenate([r.series("X_body"), r.series("X_flagella").reshape(2, -1, 3)], 1)
        return (X[1] - X[0]) / 1.0e-6, r.config["params"]["fluid"]["solver"]


def test_one_line_changes_the_backend_not_the_physics(tmp_path):
    """Changing only `solver` runs the same regularized Stokeslet (the swimmer's ε = 0.2 µm)
    on the periodic grids: the first step's marker velocities agree with the free-space sum
    (largest difference over the largest speed, measured 1.0e-5 fft, 6.7e-4 mac: the images of
    the 12 µm box and the MAC discretisation of the far part). The check has teeth: the IB
    kernel peskin4 on the same mac grid (what `mac` took by default before [fluid] kernel) is
    99 % off."""
    base = (TINY.format(t_end=1.0e-6, ckpt=10, extra="")
            .replace("trajectory_every = 2.0e-6", "trajectory_every = 1.0e-6")
            .replace("[run]\n", "[run]\ncheck_stability = false\n")    # one step: no need
            .replace("[integrator]", BACKENDS + "\n[integrator]"))
    U0, name = _first_step_velocities(tmp_path, "stokeslet", base)
    assert name == "stokeslet"
    scale = np.abs(U0).max()

    def error(text, name):
        U, got = _first_step_velocities(tmp_path, name, text)
        return np.abs(U - U0).max() / scale, got

    for solver in ("fft", "mac"):
        text = base.replace('solver = "stokeslet"', f'solver = "{solver}"')
        lines = list(zip(base.splitlines(), text.splitlines()))
        assert len(lines) == len(text.splitlines()) and sum(a != b for a, b in lines) == 1
        err, got = error(text, solver)
        assert got == solver and err < 5e-3, (solver, err)
    err, _ = error(base.replace('solver = "stokeslet"', 'solver = "mac"\nkernel = "peskin4"'),
                   "peskin4")
    assert err > 0.5, err


def test_summary_turns_sets_the_averaging_window(tmp_path):
    """[run] summary_turns is honoured (it was validated and then ignored: always 5 turns)."""
    windows = {}
    for turns in (0.5, 5.0):
        case = tiny_case(tmp_path, name=f"t{turns}", t_end=4.0e-3)
        text = (case / "case.toml").read_text().replace(
            'method = "euler"\ndt = 1.0e-6', 'method = "imex"\ndt = 5.0e-5').replace(
            "trajectory_every = 2.0e-6", "trajectory_every = 5.0e-5").replace(
            "[run]\n", f"[run]\nsummary_turns = {turns}\n")
        (case / "case.toml").write_text(text)
        assert main(["run", str(case)]) == 0
        s = json.loads((case / "output" / "summary.json").read_text())
        windows[turns] = (s["window_s"], np.abs(s["motor_rate_hz"]))
    w_half, rates = windows[0.5]
    # half a turn of the motors: the window is set from the mean rate over the run's second
    # half (the motors slow down as the run goes on), the rates reported are the window's own
    assert 0.75 * 0.5 / rates.max() <= w_half <= 1.25 * 0.5 / rates.min(), windows
    assert windows[5.0][0] == pytest.approx(2.0e-3, abs=1e-4)  # 5 turns > half the run: half


def test_tracer_seeds_inside_the_body_are_left_out(tmp_path):
    """A seeding line through the tiny body (radius 0.4 µm, length 1.6 µm): the seed at x = 0
    lies inside the capsule and is left out (and said so); the four outside are advected."""
    case = tiny_case(tmp_path, t_end=4.0e-6, extra="[output.tracers]\norigin = [-1.0, 0.0, 0.0]\n"
                     "u = [2.0, 0.0, 0.0]\nv = [0.0, 0.0, 1.0]\ncounts = [5, 1]")
    assert main(["run", str(case)]) == 0
    out = case / "output"
    assert "1 of 5 seeds lie inside the body" in (out / "run.log").read_text()
    with io.RunReader(out / "run.h5") as r:
        P = r.series("tracers")
    assert P.shape[1] == 4 and np.allclose(np.sort(np.abs(P[0, :, 0])), [0.5, 0.5, 1.0, 1.0])
    from ibsolver.geometry import outside_capsule
    pts = np.array([[0.0, 0.0, 0.79], [0.0, 0.0, 0.81], [0.39, 0.0, 0.0], [0.0, 0.41, 0.0]])
    kept, inside = outside_capsule(pts, np.zeros(3), np.array([0.0, 0.0, 1.0]), 1.6, 0.4)
    assert inside == 2 and np.allclose(kept, pts[[1, 3]])


def test_fields_and_tracers_on_a_grid_add_no_fluid_solve(tmp_path, monkeypatch):
    """On a grid backend the flow field and the tracers are interpolated from the step's own
    solve (its first evaluation, kept through the RKC stages): the solver solves exactly once
    per evaluation. With the reuse switched off each field frame and each tracer step costs a
    solve of its own (what it did before), and gives the same values to round-off."""
    from ibsolver.driver import drive
    from ibsolver.fluids import base, make_solver
    from ibsolver.runner import load_case
    from ibsolver.structures.swimmer import build_model
    case = tiny_case(tmp_path, t_end=4.0e-6, extra="[output.tracers]\ncounts = [2, 3]\n"
                     "[output.field]\nevery = 2.0e-6\nshape = [3, 1, 4]")
    text = (case / "case.toml").read_text().replace(
        'method = "euler"', 'method = "rkc"\nstages = 3').replace(
        "[integrator]", '[fluid]\nsolver = "fft"\nkernel = "peskin4"\n[fluid.fft]\nbox = 12.0\n'
                        "n = 16\n\n[integrator]")
    (case / "case.toml").write_text(text)
    _, cfg, _ = load_case(case)
    params = cfg["params"]

    def run(out, output=cfg["output"]):
        out.mkdir()
        fp = params.fluid
        solver = make_solver(fp.solver, mu=fp.mu, eps=build_model(params.swimmer).eps,
                             **fp.solver_settings())
        s = drive(params, out, 4.0e-6, output, log=lambda m: None, progress=False,
                  solver=solver)
        kept.append(solver._kept is not None)
        if output.tracers is None:
            return solver.n_solves, s["n_evals"]
        with io.RunReader(out / "run.h5") as r:
            fields = [r.field("velocity", k).values for k in range(len(r.field_times("velocity")))]
            return solver.n_solves, s["n_evals"], r.series("tracers"), np.array(fields)

    kept = []
    n, n_evals, P, F = run(tmp_path / "reused")
    assert n_evals == 4 * 3 + 1 and n == n_evals           # 4 RKC steps of 3 stages, the end
    # without outputs at points no solve is kept (no grid held for nothing)
    plain = dataclasses.replace(cfg["output"], tracers=None, field=None)
    assert run(tmp_path / "plain", plain) == (n_evals, n_evals) and kept == [True, False]
    monkeypatch.setattr(base._Kept, "solved_for", lambda self, X, G, M: False)
    n_off, _, P_off, F_off = run(tmp_path / "solved again")
    assert len(F) == 2 and n_off == n_evals + 4 + len(F)     # a tracer solve per step, a field's
    assert np.abs(P - P_off).max() <= 1e-12 * np.abs(P).max()
    assert np.abs(F - F_off).max() <= 1e-12 * np.abs(F).max() and np.abs(F).max() > 0


@pytest.mark.parametrize("solver, settings, X, message", [
    ("stokeslet", dict(eps=0.1, wall=0.5), [[0, 0, 1.0], [0, 0, 0.5], [1, 0, 0.2]],
     "2 marker(s) crossed the no-slip wall z = 0.5 µm (lowest z = 0.2000 µm) at step 7, "
     "t = 1.000000e-03 s"),
    ("mac", dict(box=(4.0, 4.0, 6.0), n=8, kernel="peskin4", walls="z"),
     [[0, 0, 1.0], [0, 0, -0.1], [0, 0, 6.2]],
     "marker 1 at z = -0.1000 µm crossed a wall (0 < z < 6.0) at step 7, t = 1.000000e-03 s"),
    ("mac", dict(box=(4.0, 4.0, 6.0), n=8, kernel="peskin4", walls="z"),
     [[0, 0, 1.0], [0, 4.2, 2.0]],
     "the swimmer spans 4.200 µm along axis y, more than the periodic box (4.0 µm) at step 7, "
     "t = 1.000000e-03 s"),
    ("fft", dict(box=(4.0, 5.0, 6.0), n=8, kernel="peskin4"), [[0, 0, 1.0], [0, 1.0, 8.5]],
     "the swimmer spans 7.500 µm along axis z, more than the periodic box (6.0 µm) at step 7, "
     "t = 1.000000e-03 s"),
])
def test_markers_out_of_the_domain_stop_the_run_saying_where(solver, settings, X, message):
    """driver._health asks the solver's domain: a marker past a wall or a swimmer wider than
    the periodic box is a RunAborted with the message of before (one stray comma less)."""
    from types import SimpleNamespace

    from ibsolver.driver import RunAborted, _health
    from ibsolver.fluids import available, make_solver
    if solver not in available():
        pytest.skip(f"{solver} does not import here")
    with make_solver(solver, mu=1e-6, **settings) as s:
        sim = SimpleNamespace(X=np.array(X, dtype=float), t=1e-3, solver=s,
                              model=SimpleNamespace(layout=SimpleNamespace(n_flagella=0),
                                                    rod=SimpleNamespace(ds=0.05)))
        with pytest.raises(RunAborted) as err:
            _health(sim, 0.5, 7)
        assert str(err.value) == message
        sim.X = np.array([[1.0, 1.0, 1.0], [2.0, 1.5, 2.5]])     # inside, narrower than a box
        _health(sim, 0.5, 8)


def test_a_swimmer_placed_outside_the_domain_stops_before_the_run_files(tmp_path, capsys):
    """The initial state is checked as every step's is: the tiny swimmer (about 3.3 µm long
    along z) in a 2.5 µm periodic box stops at step 0 with the domain's message, no run.h5."""
    case = tiny_case(tmp_path, t_end=2.0e-6)
    text = (case / "case.toml").read_text().replace(
        "[integrator]", '[fluid]\nsolver = "fft"\nkernel = "peskin4"\n[fluid.fft]\nbox = 2.5\n'
                        "n = 8\n\n[integrator]").replace("[run]\n", "[run]\ncheck_stability = false\n")
    (case / "case.toml").write_text(text)
    assert main(["run", str(case)]) == 1
    err = capsys.readouterr().err
    assert "along axis z, more than the periodic box (2.5 µm) at step 0, t = 0.000000e+00 s" in err
    assert not (case / "output" / "run.h5").exists()
