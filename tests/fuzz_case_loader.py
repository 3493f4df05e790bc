"""Long fuzz run of the case loader (the tables of tests/test_case_validation.py, plus the work
estimate) and of read_toml on random bytes: only CaseError may come out, in one line.

    NUMBA_NUM_THREADS=1 .venv/bin/python tests/fuzz_case_loader.py 15000

Not collected by pytest (the default suite runs the short version in test_case_validation.py).
"""
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from hypothesis import given, settings, HealthCheck, strategies as st
import test_case_validation as T
from ibsolver.casefile import CaseError, read_toml
from ibsolver.cli import one_line
from ibsolver.runner import load_case_data, check_work

N = int(sys.argv[1])

@settings(max_examples=N, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(T.case_tables())
def loader(data):
    try:
        _, cfg = load_case_data(data)
        check_work(cfg)
    except CaseError as exc:
        shown = one_line(exc)             # what the command line prints
        assert shown and shown.isprintable(), repr(exc)

d = Path(tempfile.mkdtemp())
@settings(max_examples=N, deadline=None, suppress_health_check=list(HealthCheck), database=None)
@given(st.binary(max_size=400) | st.text(max_size=400).map(lambda t: t.encode("utf-8", "surrogatepass")))
def files(raw):
    p = d / "case.toml"
    p.write_bytes(raw)
    try:
        read_toml(p)
    except CaseError:
        pass

t0 = time.time()
loader()
t1 = time.time()
files()
print(f"loader: {N} examples in {t1 - t0:.0f} s; read_toml: {N} examples in {time.time() - t1:.0f} s; no exception but CaseError")
