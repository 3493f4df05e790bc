"""Parameter sweeps: planning, validation, 2 MPI ranks, rerun skips finished cases."""
import csv
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ibsolver.casefile import CaseError
from ibsolver.sweep import plan_sweep, set_path

ROOT = Path(__file__).resolve().parents[1]
HELIX = ROOT / "cases" / "helix"


def write_sweep(tmp_path, grid, extra=""):
    tmp_path.mkdir(parents=True, exist_ok=True)
    shutil.copytree(HELIX, tmp_path / "helix", ignore=shutil.ignore_patterns("output"))
    f = tmp_path / "sweep.toml"
    f.write_text(f'[sweep]\nbase = "helix"\nout = "runs"\n{extra}\n[grid]\n{grid}\n')
    return f


def test_set_path_tables_and_lists():
    d = {"swimmer": {"motors": [-1.0, -2.0]}}
    set_path(d, "swimmer.motors[1]", 5.0)
    set_path(d, "fluid.mu", 2.0)
    assert d == {"swimmer": {"motors": [-1.0, 5.0]}, "fluid": {"mu": 2.0}}
    with pytest.raises(CaseError, match="index 2 out of range"):
        set_path(d, "swimmer.motors[2]", 1.0)
    with pytest.raises(CaseError, match="not a list"):
        set_path({"swimmer": {"motors": -1.0}}, "swimmer.motors[0]", 1.0)
    with pytest.raises(CaseError, match="not a dotted path"):
        set_path(d, "swimmer..x", 1.0)


def test_plan_product_symmetry_and_validation(tmp_path):
    f = write_sweep(tmp_path, '"helix.rotation_hz" = [1.0, 2.0, 3.0]\n"helix.pitch" = [1.0, 2.0, 3.0]',
                    'symmetric = ["helix.rotation_hz", "helix.pitch"]')
    info, cases = plan_sweep(f)
    assert len(cases) == 6                          # 3×3 grid, keep rotation_hz <= pitch
    assert all(c.values["helix.rotation_hz"] <= c.values["helix.pitch"] for c in cases)
    assert [c.out.name for c in cases] == [f"case_{i:04d}" for i in range(6)]
    assert not (tmp_path / "runs").exists()        # planning writes nothing
    with pytest.raises(CaseError, match=r"sweep case 1 .*ds = -1.0: must be positive"):
        plan_sweep(write_sweep(tmp_path / "b", '"helix.ds" = [0.05, -1.0]'))
    with pytest.raises(CaseError, match="radus: unknown key"):
        plan_sweep(write_sweep(tmp_path / "c", '"helix.radus" = [1.0]'))


@pytest.mark.mpi
@pytest.mark.skipif(shutil.which("mpirun") is None, reason="mpirun not found")
def test_sweep_on_two_ranks_then_rerun_skips(tmp_path):
    f = write_sweep(tmp_path, '"helix.rotation_hz" = [50.0, 100.0]\n"helix.handedness" = ["left", "right"]\n'
                              '"helix.turns" = [3.0]')
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
               OMPI_MCA_rmaps_base_oversubscribe="1", OMP_NUM_THREADS="1")
    cmd = ["mpirun", "-n", "2", sys.executable, "-m", "ibsolver.cli", "sweep", str(f)]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stdout + p.stderr[-3000:]
    assert "{'done': 4}" in p.stdout
    ranks = {line.split("]")[0] for line in p.stderr.splitlines() if line.startswith("[rank")}
    assert ranks == {"[rank 0/2", "[rank 1/2"}, p.stderr   # both ranks took cases
    assert p.stdout.splitlines() == [p.stdout.strip()]      # stdout: the result line only
    rows = list(csv.DictReader(open(tmp_path / "runs" / "summary.csv")))
    assert len(rows) == 4 and all(r["status"] == "done" for r in rows)
    for r in rows:
        sign = -1 if r["helix.handedness"] == "left" else 1
        assert sign * float(r["speed_um_per_s"]) > 0
        # speed proportional to the rotation rate (Stokes flow is linear)
    s = {(r["helix.rotation_hz"], r["helix.handedness"]): float(r["speed_um_per_s"]) for r in rows}
    assert abs(s[("100.0", "left")] / s[("50.0", "left")] - 2) < 1e-10
    # an unfinished case (no summary.json) is run again, finished ones are skipped
    (tmp_path / "runs" / "case_0002" / "summary.json").unlink()
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "'skipped': 3" in p.stdout and "'done': 1" in p.stdout, p.stdout


def test_bad_sweep_exits_2_without_output(tmp_path, capsys):
    from ibsolver.cli import main
    f = write_sweep(tmp_path, '"helix.pitch" = []')
    assert main(["sweep", str(f)]) == 2
    assert "non-empty list" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


def test_unfinished_swimmer_case_resumes_from_checkpoint(tmp_path):
    """A sweep over tiny swimmers (one process); a case left without summary.json resumes."""
    import json

    from test_driver import TINY
    from ibsolver.sweep import run_sweep
    base = tmp_path / "tiny"
    base.mkdir()
    (base / "case.toml").write_text(TINY.format(t_end=1.0e-5, ckpt=4, extra=""))
    f = tmp_path / "sweep.toml"
    f.write_text('[sweep]\nbase = "tiny"\nout = "runs"\n[grid]\n"swimmer.motors[0]" = [-0.0025, 0.0025]\n')
    res = run_sweep(f, None, echo=False)
    assert res["counts"] == {"done": 2}, res
    s1 = json.loads((tmp_path / "runs" / "case_0001" / "summary.json").read_text())
    (tmp_path / "runs" / "case_0001" / "summary.json").unlink()
    res = run_sweep(f, None, echo=False)
    assert res["counts"] == {"skipped": 1, "resumed": 1}, res
    s2 = json.loads((tmp_path / "runs" / "case_0001" / "summary.json").read_text())
    assert s1["speed_um_per_s"] == s2["speed_um_per_s"] and s1["t"] == s2["t"]


def test_sweep_out_and_its_output_streams(tmp_path, capsys):
    """``--out`` puts the runs there instead of [sweep] out; stdout carries the result line
    only, the per-case lines go to stderr, and --quiet leaves only failures there."""
    from ibsolver.cli import main
    f = write_sweep(tmp_path / "s", '"helix.rotation_hz" = [50.0, 100.0]\n"helix.turns" = [2.0]')
    out = tmp_path / "elsewhere"
    assert main(["sweep", str(f), "--out", str(out)]) == 0
    cap = capsys.readouterr()
    assert cap.out.splitlines() == [f"sweep: 2 cases, {{'done': 2}}; table {out.resolve()}/summary.csv"]
    assert [ln.split(" done ")[0] for ln in cap.err.splitlines() if "[rank" in ln] == \
        ["[rank 0/1] case    0", "[rank 0/1] case    1"]
    assert len(list(csv.DictReader(open(out / "summary.csv")))) == 2
    assert not (tmp_path / "s" / "runs").exists()
    assert main(["sweep", str(f), "--out", str(out), "--quiet"]) == 0    # rerun: skips both
    cap = capsys.readouterr()
    assert "{'skipped': 2}" in cap.out and cap.err == ""
