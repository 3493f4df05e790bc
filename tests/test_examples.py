"""The scripts in examples/ run (the Python API page, docs/python-api.md, points to them)."""
import os
import subprocess
import sys
from pathlib import Path

from test_driver import tiny_case

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "NUMBA_NUM_THREADS": "1"}


def _run(*args, cwd=ROOT):
    p = subprocess.run([sys.executable, *map(str, args)], cwd=cwd, env=ENV, capture_output=True,
                       text=True, timeout=600)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-3000:]
    return p


def test_run_case_and_read(tmp_path):
    case = tiny_case(tmp_path, t_end=2.0e-5)
    p = _run(ROOT / "examples" / "run_case_and_read.py", case, tmp_path / "out", 1.0e-5)
    assert "summary:" in p.stdout
    assert "frames from t = 0.00e+00 to 1.00e-05 s" in p.stdout, p.stdout
    assert "elastic energy components: ('bending', 'twist', 'shear', 'stretch')" in p.stdout
    assert "done in" in p.stderr                       # the run's log, through logging
    assert (tmp_path / "out" / "summary.json").exists()
    pdf = tmp_path / "out" / "overview.pdf"
    assert f"figure: {pdf}" in p.stdout and pdf.read_bytes().startswith(b"%PDF")


def test_observe_in_memory():
    p = _run(ROOT / "examples" / "observe_in_memory.py", 1.0e-4)
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("t = ")]
    assert len(lines) >= 3 and "50 steps, " in p.stdout and "speed" in p.stdout, p.stdout
