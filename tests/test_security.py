"""Security: a case or sweep file never chooses where the program writes (issue 13).

Each test here would have caught one of the holes of the issue: PETSc viewers opened from case
files, sweeps writing outside their tree, --overwrite deleting unrelated folders, two runs into
one directory, resumes of a changed case.
"""
import pytest

from ibsolver.cli import main
from ibsolver.fluids.petsc_options import check_case_petsc_options, check_case_prefix
from ibsolver.runner import load_case_data
from test_driver import TINY

MAC = "[fluid]\nsolver = '{solver}'\nkernel = '{kernel}'\n[fluid.{table}]\nbox = 12.0\nn = 16\n{more}\n"

# where the MAC settings go: the older [fluid.options], the backend's own [fluid.mac], and a
# [fluid.mac] the case does not use (solver = "stokeslet": still checked before anything runs)
LAYOUTS = {"options": ("mac", "peskin4", "options"), "mac": ("mac", "peskin4", "mac"),
           "unselected": ("stokeslet", "blob", "mac")}


def mac_case(tmp_path, more, name="case", layout="options"):
    solver, kernel, table = LAYOUTS[layout]
    d = tmp_path / name
    d.mkdir()
    text = TINY.format(t_end=2.0e-6, ckpt=10, extra="")
    fluid = MAC.format(solver=solver, kernel=kernel, table=table, more=more)
    d.joinpath("case.toml").write_text(text.replace("[integrator]", fluid + "\n[integrator]"))
    return d


# (TOML lines in [fluid.options], fragment of the one-line message)
HOSTILE = {
    "view_pre to a path": ("petsc = {{ksp_view_pre = 'ascii:{t}'}}", "[fluid.options.petsc] ksp_view_pre"),
    "monitor to a path": ("petsc = {{ksp_monitor = 'ascii:{t}'}}", "[fluid.options.petsc] ksp_monitor"),
    "inner monitor": ("petsc = {{fieldsplit_u_ksp_monitor = 'ascii:{t}'}}", "fieldsplit_u_ksp_monitor"),
    "log_view": ("petsc = {{log_view = 'ascii:{t}'}}", "[fluid.options.petsc] log_view"),
    "options_monitor": ("petsc = {{options_monitor = 'ascii:{t}'}}", "options_monitor"),
    "info": ("petsc = {{'-info' = '{t}'}}", "-info"),
    "viewer file name": ("petsc = {{viewer_binary_filename = '{t}'}}", "viewer_binary_filename"),
    "converged reason": ("petsc = {{ksp_converged_reason = 'ascii:{t}'}}", "ksp_converged_reason"),
    "mg dump": ("petsc = {{pc_mg_dump = ''}}", "pc_mg_dump"),
    "history": ("petsc = {{history = '{t}'}}", "history"),
    "mumps output stream": ("petsc = {{mat_mumps_icntl_4 = 4}}", "mat_mumps_icntl_4"),
    "upper case name": ("petsc = {{KSP_VIEW = 'ascii:{t}'}}", "KSP_VIEW"),
    "unknown family": ("petsc = {{malloc_debug = true}}", "malloc_debug"),
    "viewer spec as a value": ("petsc = {{ksp_type = 'ascii:{t}'}}", "ksp_type = 'ascii:"),
    "path as a value": ("petsc = {{pc_type = '{t}'}}", "[fluid.options.petsc] pc_type = "),
    "newline injection": ("petsc = {{ksp_type = \"gmres\\n-ksp_view_pre ascii:{t}\"}}",
                          "control characters"),
    "space in a name": ("petsc = {{'ksp_type -ksp_view_pre' = 'ascii:{t}'}}", "not an option name"),
    "prefix into a global family": ("prefix = 'log_'\npetsc = {{ksp_type = 'gmres'}}",
                                    "[fluid.options] prefix = 'log_'"),
    "control character elsewhere": ("linear_solver = \"krylov\\r\"", "control characters"),
}


@pytest.mark.parametrize("layout", sorted(LAYOUTS))
@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_case_file_cannot_open_petsc_viewers(tmp_path, capsys, name, layout):
    target = tmp_path / "victim.txt"
    more, msg = HOSTILE[name]
    case = mac_case(tmp_path, more.format(t=target), layout=layout)
    assert main(["run", str(case)]) == 2
    err = capsys.readouterr().err
    assert msg.replace("[fluid.options", f"[fluid.{LAYOUTS[layout][2]}") in err, err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert not target.exists()                    # nothing opened ...
    assert not (case / "output").exists()         # ... and nothing written
    assert sorted(p.name for p in tmp_path.iterdir()) == ["case"]


def test_solver_options_a_case_needs_are_accepted(tmp_path):
    from ibsolver.fluids.mac import DEFAULT_PETSC_OPTIONS
    check_case_petsc_options(DEFAULT_PETSC_OPTIONS)
    check_case_petsc_options({"-ksp_type": "gmres", "ksp_rtol": 1e-8, "ksp_max_it": 200,
                              "fieldsplit_u_pc_hypre_boomeramg_strong_threshold": 0.5,
                              "fieldsplit_u_mg_levels_ksp_type": "chebyshev",
                              "ksp_chebyshev_eigenvalues": "0.1,1.1", "pc_factor_levels": 1,
                              "ksp_initial_guess_nonzero": True, "ksp_norm_type": None})
    check_case_prefix("mac_")
    import tomllib
    for layout in LAYOUTS:
        case = mac_case(tmp_path, "prefix = 'grid_'\npetsc = {ksp_type = 'gmres', ksp_rtol = 1e-9}",
                        name=layout, layout=layout)
        _, cfg = load_case_data(tomllib.loads((case / "case.toml").read_text()))
        fluid = cfg["params"].fluid
        assert getattr(fluid, LAYOUTS[layout][2])["petsc"]["ksp_type"] == "gmres"
        assert fluid.solver_settings().get("prefix") == (None if layout == "unselected" else "grid_")


@pytest.mark.parametrize("value", ["gmres -ksp_view", "a/b", "../x", "1e400", "x:y", "-"])
def test_option_values_are_plain_words_or_numbers(value):
    with pytest.raises(ValueError, match="ksp_type"):
        check_case_petsc_options({"ksp_type": value})


# ------------------------------------------------------------------------------ sweeps
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def helix_sweep(d, sweep_head, grid='"helix.rotation_hz" = [50.0]'):
    d.mkdir(parents=True, exist_ok=True)
    shutil.copytree(ROOT / "cases" / "helix", d / "helix", ignore=shutil.ignore_patterns("output"))
    f = d / "sweep.toml"
    f.write_text(f"[sweep]\n{sweep_head}\n[grid]\n{grid}\n")
    return f


def test_sweep_out_outside_its_tree_is_refused(tmp_path, capsys):
    victim = tmp_path / "elsewhere"
    victim.mkdir()
    (victim / "summary.csv").write_text("precious\n")
    (victim / "notes.txt").write_text("keep me\n")
    f = helix_sweep(tmp_path / "sw", 'base = "helix"\nout = "../elsewhere"')
    assert main(["sweep", str(f)]) == 2
    err = capsys.readouterr().err
    assert "[sweep] out" in err and "--allow-outside" in err and len(err.strip().splitlines()) == 1
    assert sorted(p.name for p in victim.iterdir()) == ["notes.txt", "summary.csv"]
    assert (victim / "summary.csv").read_text() == "precious\n"


def test_sweep_out_through_a_symlink_is_refused(tmp_path, capsys):
    victim = tmp_path / "elsewhere"
    victim.mkdir()
    f = helix_sweep(tmp_path / "sw", 'base = "helix"\nout = "runs"')
    (tmp_path / "sw" / "runs").symlink_to(victim)
    assert main(["sweep", str(f)]) == 2
    assert "[sweep] out" in capsys.readouterr().err
    assert list(victim.iterdir()) == []


def test_sweep_base_outside_its_tree_is_refused(tmp_path, capsys):
    shutil.copytree(ROOT / "cases" / "helix", tmp_path / "far" / "helix",
                    ignore=shutil.ignore_patterns("output"))
    f = helix_sweep(tmp_path / "a" / "b" / "sw", 'base = "../../../far/helix"\nout = "runs"')
    assert main(["sweep", str(f)]) == 2
    assert "[sweep] base" in capsys.readouterr().err
    assert not (tmp_path / "a" / "b" / "sw" / "runs").exists()


def test_sweep_out_must_be_a_sweeps_and_not_hold_the_base(tmp_path, capsys):
    f = helix_sweep(tmp_path / "sw", 'base = "helix"\nout = "data"')
    (tmp_path / "sw" / "data").mkdir()
    (tmp_path / "sw" / "data" / "x.csv").write_text("1\n")
    assert main(["sweep", str(f)]) == 2
    assert "no sweep.json" in capsys.readouterr().err
    f.write_text(f.read_text().replace('out = "data"', 'out = "."'))
    assert main(["sweep", str(f)]) == 2
    assert "[sweep] out" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "sw").iterdir()) == ["data", "helix", "sweep.toml"]


def test_sweep_outside_with_the_flag_and_symlinked_table_not_followed(tmp_path, capsys):
    f = helix_sweep(tmp_path / "sw", 'base = "helix"\nout = "../elsewhere"')
    assert main(["sweep", str(f), "--allow-outside"]) == 0
    out = tmp_path / "elsewhere"
    assert (out / "summary.csv").is_file() and (out / "case_0000" / "summary.json").is_file()
    victim = tmp_path / "victim.csv"
    victim.write_text("precious\n")
    (out / "summary.csv").unlink()
    (out / "summary.csv").symlink_to(victim)      # a rerun replaces the link, never writes through it
    assert main(["sweep", str(f), "--allow-outside"]) == 0
    assert victim.read_text() == "precious\n"
    assert not (out / "summary.csv").is_symlink() and "case" in (out / "summary.csv").read_text()
    capsys.readouterr()


# --------------------------------------------------------------------------- --overwrite
HELIX = ROOT / "cases" / "helix"


def helix_copy(tmp_path):
    d = tmp_path / "helix"
    shutil.copytree(HELIX, d, ignore=shutil.ignore_patterns("output"))
    return d


def test_overwrite_never_replaces_the_case_directory_or_its_ancestors(tmp_path, capsys):
    case = helix_copy(tmp_path)
    before = {p.name: p.read_bytes() for p in case.iterdir()}
    for out in (case, tmp_path, tmp_path.parent):
        assert main(["run", str(case), "--out", str(out), "--overwrite"]) == 2
        err = capsys.readouterr().err
        assert "is the case directory" in err and len(err.strip().splitlines()) == 1, err
    assert {p.name: p.read_bytes() for p in case.iterdir()} == before


def test_overwrite_refuses_a_folder_that_is_not_a_run(tmp_path, capsys):
    case = helix_copy(tmp_path)
    data = tmp_path / "data"
    data.mkdir()
    (data / "measurements.csv").write_text("1,2\n")
    (data / "case.toml").write_text("not a run\n")
    for extra in ([], ["--overwrite"]):
        assert main(["run", str(case), "--out", str(data), *extra]) == 2
        assert "holds no ibsolver run" in capsys.readouterr().err
    assert sorted(p.name for p in data.iterdir()) == ["case.toml", "measurements.csv"]


def test_overwrite_replaces_runs_marked_or_written_before_the_marker(tmp_path, capsys):
    case = helix_copy(tmp_path)
    out = tmp_path / "run"
    assert main(["run", str(case), "--out", str(out)]) == 0
    assert json.loads((out / ".ibsolver-run").read_text())["created_by"].startswith("ibsolver")
    assert not (out / ".ibsolver-lock").exists()            # released at the end
    (out / "extra.txt").write_text("old\n")
    assert main(["run", str(case), "--out", str(out), "--overwrite"]) == 0
    assert not (out / "extra.txt").exists()
    (out / ".ibsolver-run").unlink()                         # a run from before the marker
    assert main(["run", str(case), "--out", str(out), "--overwrite"]) == 0
    assert (out / ".ibsolver-run").is_file()
    capsys.readouterr()


@pytest.mark.parametrize("where", ["below a file", "proc"])
def test_unusable_output_path_exits_2_in_one_line(tmp_path, capsys, where):
    case = helix_copy(tmp_path)
    (tmp_path / "file").write_text("x")
    out = tmp_path / "file" / "run" if where == "below a file" else Path("/proc/ibsolver-nope/run")
    assert main(["run", str(case), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "cannot" in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


# ------------------------------------------------------------------------------- the lock
HOLD = ("import sys, time; sys.path.insert(0, {root!r}); from ibsolver.rundir import OutputLock; "
        "l = OutputLock({out!r}).acquire(); print('held', flush=True); time.sleep(60)")


def test_a_live_run_locks_its_directory_and_a_dead_ones_lock_is_stale(tmp_path, capsys):
    case = helix_copy(tmp_path)
    out = tmp_path / "run"
    assert main(["run", str(case), "--out", str(out)]) == 0
    before = (out / "summary.json").read_bytes()
    p = subprocess.Popen([sys.executable, "-c", HOLD.format(root=str(ROOT), out=str(out))],
                         stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        assert main(["run", str(case), "--out", str(out)]) == 2
        assert "--overwrite" in capsys.readouterr().err
        assert main(["run", str(case), "--out", str(out), "--overwrite"]) == 2
        assert f"in use by a running ibsolver (pid {p.pid}" in capsys.readouterr().err
        assert (out / "summary.json").read_bytes() == before          # the first run's files stay
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
    assert (out / ".ibsolver-lock").is_file()                         # left by the killed holder
    assert main(["run", str(case), "--out", str(out), "--overwrite"]) == 0   # stale: removed
    assert not (out / ".ibsolver-lock").exists()
    capsys.readouterr()


def test_resume_is_refused_while_the_run_lives(tmp_path, capsys):
    from test_driver import tiny_case
    case = tiny_case(tmp_path, t_end=4.0e-6)
    assert main(["run", str(case)]) == 0
    out = case / "output"
    p = subprocess.Popen([sys.executable, "-c", HOLD.format(root=str(ROOT), out=str(out))],
                         stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        assert main(["run", str(case), "--resume"]) == 2
        assert "in use by a running ibsolver" in capsys.readouterr().err
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.wait()
    assert main(["run", str(case), "--resume"]) == 0
    capsys.readouterr()


# ----------------------------------------------------------------------------- --resume
def test_resume_refuses_a_missing_or_changed_stored_case(tmp_path, capsys):
    from test_driver import tiny_case
    case = tiny_case(tmp_path, t_end=4.0e-6)
    assert main(["run", str(case)]) == 0
    out = case / "output"
    stored = (out / "case.toml").read_text()
    (out / "case.toml").unlink()
    assert main(["run", str(case), "--resume"]) == 2
    assert "case.toml is missing" in capsys.readouterr().err
    # the same edit in both files: the stored case matches, the checkpoint's hash does not
    other = stored.replace("-0.002]", "-0.003]")
    assert other != stored
    (out / "case.toml").write_text(other)
    (case / "case.toml").write_text(other)
    assert main(["run", str(case), "--resume"]) == 2
    assert "made with another case file" in capsys.readouterr().err
    (case / "case.toml").write_text(stored)
    (out / "case.toml").write_text(stored)
    assert main(["run", str(case), "--resume"]) == 0
    capsys.readouterr()


def test_an_unreadable_lock_is_not_taken_over(tmp_path, capsys):
    case = helix_copy(tmp_path)
    out = tmp_path / "run"
    assert main(["run", str(case), "--out", str(out)]) == 0
    (out / ".ibsolver-lock").write_text("garbage")
    assert main(["run", str(case), "--out", str(out), "--overwrite"]) == 2
    assert "is unreadable" in capsys.readouterr().err
    assert (out / "summary.json").is_file()


def test_sweep_out_from_the_command_line(tmp_path, capsys):
    """--out is the user's choice (the command line, not the file): any place, but still never
    a non-empty directory that is not a sweep's nor one holding the base case."""
    f = helix_sweep(tmp_path / "sw", 'base = "helix"\nout = "runs"')
    out = tmp_path / "chosen"
    assert main(["sweep", str(f), "--out", str(out)]) == 0
    assert (out / "summary.csv").is_file() and not (tmp_path / "sw" / "runs").exists()
    data = tmp_path / "data"
    data.mkdir()
    (data / "x.csv").write_text("1\n")
    assert main(["sweep", str(f), "--out", str(data)]) == 2
    assert "no sweep.json" in capsys.readouterr().err
    assert main(["sweep", str(f), "--out", str(tmp_path / "sw")]) == 2
    assert "[sweep] out" in capsys.readouterr().err
    assert sorted(p.name for p in data.iterdir()) == ["x.csv"]
