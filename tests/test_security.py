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

MAC = "[fluid]\nsolver = 'mac'\n[fluid.options]\nbox = 12.0\nn = 16\nkernel = 'peskin4'\n{more}\n"


def mac_case(tmp_path, more, name="case"):
    d = tmp_path / name
    d.mkdir()
    text = TINY.format(t_end=2.0e-6, ckpt=10, extra="")
    d.joinpath("case.toml").write_text(text.replace("[integrator]", MAC.format(more=more)
                                                    + "\n[integrator]"))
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


@pytest.mark.parametrize("name", sorted(HOSTILE))
def test_case_file_cannot_open_petsc_viewers(tmp_path, capsys, name):
    target = tmp_path / "victim.txt"
    more, msg = HOSTILE[name]
    case = mac_case(tmp_path, more.format(t=target))
    assert main(["run", str(case)]) == 2
    err = capsys.readouterr().err
    assert msg in err, err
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
    case = mac_case(tmp_path, "prefix = 'grid_'\npetsc = {ksp_type = 'gmres', ksp_rtol = 1e-9}")
    import tomllib
    _, cfg = load_case_data(tomllib.loads((case / "case.toml").read_text()))
    assert cfg["params"].fluid.options["petsc"]["ksp_type"] == "gmres"


@pytest.mark.parametrize("value", ["gmres -ksp_view", "a/b", "../x", "1e400", "x:y", "-"])
def test_option_values_are_plain_words_or_numbers(value):
    with pytest.raises(ValueError, match="ksp_type"):
        check_case_petsc_options({"ksp_type": value})
