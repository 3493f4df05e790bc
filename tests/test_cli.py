"""Command line: info, run, refusal to overwrite, invalid cases (exit 2, nothing written)."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ibsolver.cli import main

ROOT = Path(__file__).resolve().parents[1]


def test_info_reports_every_component(capsys):
    assert main(["info", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    comps = rep["components"]
    for key in ("ibsolver", "python", "numpy", "numba", "PETSc", "MPI", "HDF5", "VTK", "meshio"):
        assert key in comps and comps[key] != "MISSING", (key, comps.get(key))
    assert "hypre yes" in comps["PETSc"]
    assert rep["problems"] == []


def test_info_fails_clearly_when_a_dependency_is_missing():
    code = ("import sys; sys.modules['h5py'] = None; from ibsolver.cli import main; "
            "sys.exit(main(['info']))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 1
    assert "HDF5" in p.stderr and "missing" in p.stderr


def test_run_helix_case_and_refuse_overwrite(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(ROOT / "cases" / "helix"), "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["direction"] == "-z"            # left-handed, CCW seen from behind: forward
    assert abs(s["speed_vs_rft"]) < 0.03
    assert s["net_force_on_fluid"] < 1e-15
    assert (out / "helix.vtu").is_file() and (out / "run.log").is_file()
    before = (out / "summary.json").read_bytes()
    assert main(["run", str(ROOT / "cases" / "helix"), "--out", str(out)]) == 2
    assert "--overwrite" in capsys.readouterr().err
    assert (out / "summary.json").read_bytes() == before
    assert main(["run", str(ROOT / "cases" / "helix"), "--out", str(out), "--overwrite"]) == 0


BAD = {
    "unknown key": ("[case]\ntype='rigid-helix'\n[helix]\nradus=0.2\n", "radus: unknown key (did you mean 'radius'?)"),
    "negative eps": ("[case]\ntype='rigid-helix'\n[fluid]\neps=-0.1\n", "eps = -0.1: must be positive"),
    "wrong type": ("[case]\ntype='rigid-helix'\n[helix]\nturns='five'\n", "turns: expected float"),
    "unknown type": ("[case]\ntype='sphere'\n", "unknown case type"),
    "missing type": ("[case]\nname='x'\n", "[case] type: missing"),
    "bad toml": ("[case\n", "not valid TOML"),
    "unknown table": ("[case]\ntype='rigid-helix'\n[fluids]\nmu=1\n", "unknown table(s)"),
    "bad solver": ("[case]\ntype='rigid-helix'\n[fluid]\nsolver='mac'\n", "supports only 'stokeslet'"),
    "too coarse": ("[case]\ntype='rigid-helix'\n[helix]\nds=5.0\n", "markers"),
    "boolean": ("[case]\ntype='rigid-helix'\n[helix]\npitch=true\n", "got a boolean"),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_invalid_case_exits_2_and_writes_nothing(tmp_path, capsys, name):
    text, msg = BAD[name]
    case = tmp_path / "case"
    case.mkdir()
    (case / "case.toml").write_text(text)
    assert main(["run", str(case)]) == 2
    err = capsys.readouterr().err
    assert msg in err, err
    assert not (case / "output").exists()


def test_missing_case_dir(tmp_path, capsys):
    assert main(["run", str(tmp_path / "nope")]) == 2
    assert "no such case directory" in capsys.readouterr().err


def test_petsc_options_pass_through_and_bad_arguments(tmp_path, capsys):
    assert main(["run", str(ROOT / "cases" / "helix"), "--out", str(tmp_path / "o"),
                 "-mac_ksp_type", "gmres", "-mac_ksp_rtol", "1e-9"]) == 0
    from petsc4py import PETSc
    db = PETSc.Options()
    assert db.getString("mac_ksp_type") == "gmres" and db.getReal("mac_ksp_rtol") == 1e-9
    db.delValue("mac_ksp_type")
    db.delValue("mac_ksp_rtol")
    with pytest.raises(SystemExit) as e:
        main(["info", "-mac_ksp_type", "gmres"])
    assert e.value.code == 2
    assert "unrecognized arguments" in capsys.readouterr().err


def test_steps_sets_the_duration(tmp_path):
    from test_driver import tiny_case
    case = tiny_case(tmp_path, t_end=1.0e-3)
    assert main(["run", str(case), "--steps", "3"]) == 0
    assert json.loads((case / "output" / "summary.json").read_text())["t"] == pytest.approx(3.0e-6)
    assert main(["run", str(case), "--steps", "0", "--overwrite"]) == 2


def test_run_too_short_to_summarise_still_succeeds(tmp_path):
    """One step leaves 2 frames: the run and its output stand, the summary says why it is empty."""
    from test_driver import tiny_case
    case = tiny_case(tmp_path, t_end=1.0e-3)
    assert main(["run", str(case), "--steps", "1"]) == 0
    s = json.loads((case / "output" / "summary.json").read_text())
    assert s["speed_um_per_s"] is None and "too short" in s["note"]
    assert (case / "output" / "run.h5").exists()


def test_run_logs_to_stderr_and_json_on_stdout(tmp_path, capsys):
    """Logs go to stderr (and run.log); stdout holds one summary line, or with --json only the
    summary JSON; --quiet leaves only warnings on stderr."""
    from test_driver import tiny_case
    case = tiny_case(tmp_path, t_end=2.0e-5)
    assert main(["run", str(case), "--json"]) == 0
    cap = capsys.readouterr()
    s = json.loads(cap.out)                                   # nothing else on stdout
    assert "n_evals" in s and "case " in cap.err and "done in" in cap.err
    assert main(["run", str(case), "--overwrite", "--quiet"]) == 0
    cap = capsys.readouterr()
    assert len(cap.out.strip().splitlines()) == 1 and "summary.json" in cap.out
    assert "done in" not in cap.err
    assert "done in" in (case / "output" / "run.log").read_text()


@pytest.mark.parametrize("steps", ["2.5", "ten", "0", "-3", "nan"])
def test_steps_must_be_a_whole_number(tmp_path, capsys, steps):
    from test_driver import tiny_case
    case = tiny_case(tmp_path)
    assert main(["run", str(case), "--steps", steps]) == 2
    err = capsys.readouterr().err
    assert f"--steps {steps}: must be a whole number" in err and len(err.strip().splitlines()) == 1
    assert not (case / "output").exists()


def test_petsc_options_never_used_are_named_at_the_end_of_a_run(tmp_path):
    """PETSc's own options-left check: a misspelt command-line option and a case-file option
    the chosen preconditioner never reads get one warning line; the used ones are not named.
    A fresh process, so that no earlier test's options are in PETSc's database."""
    from test_security import mac_case
    case = mac_case(tmp_path, "petsc = {pc_gamg_threshold = 0.05, ksp_rtol = 1e-9}")
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "ibsolver.cli", "run", str(case), "--out", str(out),
                        "-mac_ksp_gmres_restartt", "40", "-mac_ksp_max_it", "300"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    warn = [ln for ln in p.stderr.splitlines() if "PETSc options never used" in ln]
    assert len(warn) == 1, p.stderr[-2000:]
    assert "-mac_ksp_gmres_restartt 40" in warn[0] and "-mac_pc_gamg_threshold 0.05" in warn[0]
    assert "ksp_max_it" not in warn[0] and "ksp_rtol" not in warn[0] and "out" not in \
        warn[0].split("):", 1)[1], warn[0]
    assert "'mac' solver" in warn[0]
    assert warn[0].split("] ", 1)[1] in (out / "run.log").read_text()


def _history(turns, rate=100.0, speed=10.0, k=401):
    """A synthetic run: body along +z at ``speed`` µm/s, one motor turning at ``rate`` Hz for
    ``turns`` turns."""
    from ibsolver.params import SimulationParams
    from ibsolver.simulation import History
    E = np.array([[1.0, 0.0, 0.0]])
    e1 = np.cross(E[0], [0.0, 0.0, 1.0])            # the basis of ibsolver.kinematics
    e2 = np.cross(E[0], e1)
    h = History(E_ref=E, params=SimulationParams())
    for t in np.linspace(0.0, turns / rate, k):
        th = -2 * np.pi * rate * t
        D = np.stack([np.cos(th) * e1 + np.sin(th) * e2, -np.sin(th) * e1 + np.cos(th) * e2, E[0]])
        h.t.append(t)
        h.C.append(np.array([0.0, 0.0, speed * t]))
        h.R.append(np.eye(3))
        h.base_frames.append(D[None])
        h.tau.append(np.zeros(1))
        h.net_force.append(0.0)
        h.net_torque.append(0.0)
    return h


def test_a_summary_says_whether_the_run_reached_a_steady_state():
    """Steady when the run's second half holds the summary_turns motor turns it averages."""
    from ibsolver.simulation import summary
    s = summary(_history(12.0), turns=5.0)
    assert s["steady_state"] is True and "note" not in s
    assert s["speed_um_per_s"] == pytest.approx(10.0) and s["motor_rate_hz"] == pytest.approx([100.0])
    s = summary(_history(8.0), turns=5.0)
    assert s["steady_state"] is False and "holds 4 motor turns, fewer than the 5" in s["note"]
    assert summary(_history(8.0), turns=3.0)["steady_state"] is True


def test_a_run_too_short_for_a_steady_state_prints_no_speed(tmp_path, capsys):
    """20 µs of the tiny swimmer is a small part of a motor turn: the summary line says so
    instead of a speed; summary.json keeps the window's means, marked not steady."""
    from test_driver import tiny_case
    case = tiny_case(tmp_path, t_end=2.0e-5)
    assert main(["run", str(case)]) == 0
    cap = capsys.readouterr()
    line = cap.out.strip()
    assert line.startswith("run too short for a steady state:") and "µm/s" not in line, line
    assert "speed " not in cap.err.split("done in")[0].splitlines()[-1]
    s = json.loads((case / "output" / "summary.json").read_text())
    assert s["steady_state"] is False and isinstance(s["speed_um_per_s"], float)
    assert s["note"] in line


@pytest.mark.parametrize("argv,meant", [(["run", "CASE", "--overwite"], "--overwrite"),
                                        (["run", "CASE", "--t_end", "1"], "--t-end"),
                                        (["run", "CASE", "-q"], "--quiet"),
                                        (["sweep", "F", "--alow-outside"], "--allow-outside"),
                                        (["info", "--jsn"], "--json")])
def test_misspelt_options_get_a_suggestion_and_nothing_runs(tmp_path, capsys, argv, meant):
    from test_driver import tiny_case
    case = tiny_case(tmp_path)
    argv = [str(case) if a == "CASE" else a for a in argv]
    try:
        code = main(argv)
    except SystemExit as e:       # argparse's own exit for its usage errors
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and f"did you mean {meant}?" in err, err
    assert not (case / "output").exists()


def test_krylov_monitors_print_for_the_run_only_not_during_the_stability_preflight(tmp_path):
    """-mac_ksp_monitor: one monitor block per fluid solve of the run (n_evals), none from the
    stability preflight's solves (before: ~30 blocks ahead of the run's own)."""
    from test_security import mac_case
    case = mac_case(tmp_path, "")
    out = tmp_path / "out"
    p = subprocess.run([sys.executable, "-m", "ibsolver.cli", "run", str(case), "--out", str(out),
                        "--steps", "1", "-mac_ksp_monitor"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "estimated stability limit" in p.stderr               # the preflight did run
    n = json.loads((out / "summary.json").read_text())["n_evals"]
    assert n >= 1 and p.stdout.count("Residual norms for mac_ solve") == n, p.stdout[:2000]
    assert "PETSc options never used" not in p.stderr


def test_license_and_version_are_stated_once(capsys):
    """LICENSE is the licence pyproject.toml names; the version lives only in
    ibsolver/__init__.py (pyproject reads it from there) and `ibsolver --version` prints it."""
    import tomllib

    import ibsolver
    proj = tomllib.loads((ROOT / "pyproject.toml").read_text())
    assert proj["project"]["license"] == {"text": "BSD-3-Clause"}
    lic = (ROOT / "LICENSE").read_text()
    assert lic.startswith("BSD 3-Clause License") and "Neither the name of the copyright holder" in lic
    assert "version" not in proj["project"] and proj["project"]["dynamic"] == ["version"]
    assert proj["tool"]["setuptools"]["dynamic"]["version"] == {"attr": "ibsolver.__version__"}
    tracked = subprocess.run(["git", "grep", "-l", "-F", ibsolver.__version__, "--", "*.py",
                              "*.toml", "*.cfg", "*.md"], cwd=ROOT, capture_output=True, text=True)
    if tracked.returncode in (0, 1):          # 1: no match; otherwise not a git checkout
        assert tracked.stdout.split() == ["ibsolver/__init__.py"], tracked.stdout
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out == f"ibsolver {ibsolver.__version__}\n"


def test_run_case_from_python_is_the_command_line(tmp_path):
    """ibsolver.runner.run_case and `ibsolver run` are one code path (runner.CaseRun): the same
    trajectory bit for bit and the same summary; the same refusals, named as the caller names
    the options (keywords from Python, flags on the command line)."""
    from test_driver import tiny_case

    from ibsolver import io
    from ibsolver.casefile import CaseError
    from ibsolver.runner import OutputError, run_case
    case = tiny_case(tmp_path, t_end=1.0e-3)
    s_py = run_case(case, tmp_path / "py", steps=3)
    assert main(["run", str(case), "--out", str(tmp_path / "cli"), "--steps", "3"]) == 0
    s_cli = json.loads((tmp_path / "cli" / "summary.json").read_text())
    assert s_py["t"] == pytest.approx(3.0e-6) and s_py["n_steps"] == s_cli["n_steps"] == 3
    with io.RunReader(tmp_path / "py" / "run.h5") as a, io.RunReader(tmp_path / "cli" / "run.h5") as b:
        assert a.n_frames == b.n_frames and np.array_equal(a.series("X_flagella"), b.series("X_flagella"))
        assert np.array_equal(a.series("C"), b.series("C"))
    for kw, msg in ((dict(steps=0), "steps 0: must be a whole number"),
                    (dict(steps="ten"), "steps ten: must be a whole number"),
                    (dict(t_end=-1.0), "t_end -1.0: must be positive"),
                    (dict(resume=True, overwrite=True), "resume and overwrite exclude each other")):
        with pytest.raises(CaseError, match=msg):
            run_case(case, tmp_path / "py", **kw)
    with pytest.raises(OutputError):                     # a finished run is not replaced
        run_case(case, tmp_path / "py", steps=1)
    run_case(case, tmp_path / "py", t_end=4.0e-6, resume=True)    # continues from step 3
    with io.RunReader(tmp_path / "py" / "run.h5") as r:
        assert r.steps[-1] == 4
