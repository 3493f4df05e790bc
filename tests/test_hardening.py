"""Faults that must not lose data (issue 13): edited or corrupt checkpoints, file modes, stale
temporary files."""
import errno
import json
import os

import h5py
import numpy as np
import pytest

from ibsolver.cli import main
from ibsolver.io.checkpoint import (load_checkpoint, load_latest_checkpoint, previous_path,
                                    remove_stale_temporaries, save_checkpoint)
from test_driver import _series, tiny_case


def assert_same_trajectory(a, b):
    """Every series of two runs bit for bit (the rigid solver's iteration counts aside)."""
    a, b = _series(a), _series(b)
    for k in a:
        assert a[k].shape == b[k].shape, k
        if k != "rigid_iterations":
            assert np.array_equal(a[k], b[k]), k


def _edit_meta(path, **writer):
    with h5py.File(path, "r+") as f:
        meta = json.loads(f.attrs["meta.json"])
        meta["writer"].update(writer)
        f.attrs["meta.json"] = json.dumps(meta, sort_keys=True)


def test_edited_metadata_is_detected(tmp_path):
    p = tmp_path / "c.h5"
    save_checkpoint(p, {"X": np.ones(3), "name": "push"}, {"writer": {"n_frames": 6}})
    _edit_meta(p, n_frames=2)
    with pytest.raises(ValueError, match="metadata checksum mismatch"):
        load_checkpoint(p)
    save_checkpoint(p, {"X": np.ones(3), "name": "push"}, {"writer": {"n_frames": 6}})
    with h5py.File(p, "r+") as f:
        del f["name"]
        f.create_dataset("name", data="pull", dtype=h5py.string_dtype())
        f["name"].attrs["kind"] = "str"
        f["name"].attrs["sha256"] = "0" * 64
    with pytest.raises(ValueError, match="'name': checksum mismatch"):
        load_checkpoint(p)


def test_previous_checkpoint_is_kept_and_used_when_the_newest_is_bad(tmp_path):
    p = tmp_path / "checkpoint.h5"
    save_checkpoint(p, {"k": 1}, {"step": 1}, keep_previous=True)
    assert not previous_path(p).exists()
    save_checkpoint(p, {"k": 2}, {"step": 2}, keep_previous=True)
    assert load_checkpoint(previous_path(p))[0]["k"] == 1
    state, meta, used, why = load_latest_checkpoint(p)
    assert (state["k"], used, why) == (2, p, None)
    p.write_bytes(p.read_bytes()[:100])                       # truncated newest
    state, meta, used, why = load_latest_checkpoint(p)
    assert (state["k"], used) == (1, previous_path(p)) and "not a readable HDF5" in why
    previous_path(p).write_bytes(b"junk")
    with pytest.raises(ValueError, match="the previous one is bad too"):
        load_latest_checkpoint(p)
    assert sorted(x.name for x in tmp_path.iterdir()) == ["checkpoint.h5", "checkpoint.prev.h5"]


@pytest.mark.parametrize("mask,mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_checkpoint_mode_honours_the_umask(tmp_path, mask, mode):
    old = os.umask(mask)
    try:
        p = save_checkpoint(tmp_path / "c.h5", {"X": np.ones(2)})
    finally:
        os.umask(old)
    assert p.stat().st_mode & 0o777 == mode


@pytest.mark.parametrize("mask,mode", [(0o022, 0o644), (0o077, 0o600)])
def test_xdmf_and_other_atomic_text_files_honour_the_umask(tmp_path, mask, mode):
    """The XDMF sidecars and the other files written through a temporary file (mkstemp makes
    0600)."""
    from ibsolver.io.xdmf import atomic_write_text
    old = os.umask(mask)
    try:
        atomic_write_text(tmp_path / "run.xdmf", "<Xdmf/>")
    finally:
        os.umask(old)
    assert (tmp_path / "run.xdmf").stat().st_mode & 0o777 == mode


def test_stale_temporary_checkpoints_are_removed(tmp_path):
    p = tmp_path / "checkpoint.h5"
    save_checkpoint(p, {"X": np.ones(2)})
    stale = [tmp_path / ".checkpoint.h5.abc123.tmp", tmp_path / ".checkpoint.h5.x.tmp.prev"]
    for s in stale:
        s.write_bytes(b"partial")
    keep = tmp_path / "notes.tmp"
    keep.write_text("mine")
    assert remove_stale_temporaries(p) == sorted(stale)
    assert not any(s.exists() for s in stale) and keep.exists() and p.exists()


def test_resume_falls_back_to_the_previous_checkpoint_bit_identically(tmp_path, capsys):
    """meta.json edited (frame count) in the newest checkpoint: the resume uses the previous
    one, and the trajectory is still the uninterrupted one bit for bit."""
    ref = tiny_case(tmp_path, "ref", t_end=2.0e-5, ckpt=5)
    assert main(["run", str(ref)]) == 0
    case = tiny_case(tmp_path, "case", t_end=2.0e-5, ckpt=5)
    assert main(["run", str(case), "--steps", "12"]) == 0       # checkpoints at 0, 5, 10, 12
    out = case / "output"
    assert load_checkpoint(previous_path(out / "checkpoint.h5"))[1]["step"] == 10
    _edit_meta(out / "checkpoint.h5", n_frames=3)                # would drop frames
    (out / ".checkpoint.h5.dead.tmp").write_bytes(b"left by a kill")
    capsys.readouterr()
    assert main(["run", str(case), "--resume"]) == 0
    log = capsys.readouterr().err
    assert "metadata checksum mismatch" in log and "checkpoint.prev.h5" in log
    assert not (out / ".checkpoint.h5.dead.tmp").exists()
    assert_same_trajectory(ref / "output" / "run.h5", out / "run.h5")


def test_resume_with_both_checkpoints_bad_is_refused(tmp_path, capsys):
    case = tiny_case(tmp_path, t_end=1.0e-5, ckpt=4)
    assert main(["run", str(case)]) == 0
    out = case / "output"
    for p in (out / "checkpoint.h5", out / "checkpoint.prev.h5"):
        _edit_meta(p, n_frames=1)
    before = (out / "run.h5").read_bytes()
    assert main(["run", str(case), "--resume"]) == 2
    err = capsys.readouterr().err
    assert "the previous one is bad too" in _error_line(err)
    assert (out / "run.h5").read_bytes() == before


def test_scratch_folders_of_killed_ranks_are_removed(tmp_path):
    import subprocess
    import sys

    from ibsolver.cli import remove_stale_scratch
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()                                               # a pid that is gone
    dead = tmp_path / f"ibsolver-rank1-pid{p.pid}-abc"
    live = tmp_path / f"ibsolver-rank1-pid{os.getpid()}-def"
    other = tmp_path / "ibsolver-rank1-xyz"                # not ours to judge
    for d in (dead, live, other):
        d.mkdir()
        (d / "run.h5").write_bytes(b"x")
    assert remove_stale_scratch(tmp_path) == [dead]
    assert not dead.exists() and live.is_dir() and other.is_dir()


# ------------------------------------------------------------------ bad files, bad arguments
BAD_FILES = {
    "latin-1": ('[case]\ntype = "swimmer"\nname = "caf\xe9"\n'.encode("latin-1"), "not UTF-8 text (byte"),
    "byte-order mark": (b"\xef\xbb\xbf[case]\ntype = 'swimmer'\n", "byte-order mark"),
    "nested arrays": (b"[case]\ntype = 'swimmer'\n[run]\nt_end = " + b"[" * 5000 + b"]" * 5000 + b"\n",
                      "nested"),
    "nested tables": (b"[case]\ntype = 'swimmer'\n[output]\nx = " + b"{a = " * 40 + b"1" + b"}" * 40
                      + b"\n", "nested more than 16 deep"),
    "huge": (b"[case]\ntype = 'swimmer'\n" + b"# padding\n" * 200_000, "more than a case file needs"),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_unreadable_case_files_exit_2_in_one_line(tmp_path, capsys, name):
    raw, msg = BAD_FILES[name]
    case = tmp_path / "case"
    case.mkdir()
    (case / "case.toml").write_bytes(raw)
    assert main(["run", str(case)]) == 2
    err = capsys.readouterr().err
    assert msg in err and "case.toml" in err and len(err.strip().splitlines()) == 1, err
    assert not (case / "output").exists()


def test_sweep_file_with_a_byte_order_mark_exits_2(tmp_path, capsys):
    f = tmp_path / "sweep.toml"
    f.write_bytes(b"\xef\xbb\xbf[sweep]\nbase = 'x'\n")
    assert main(["sweep", str(f)]) == 2
    assert "byte-order mark" in capsys.readouterr().err


@pytest.mark.parametrize("typo,meant", [("-out", "--out"), ("-overwrite", "--overwrite"),
                                        ("-t_end", "--t-end"), ("-resum", "--resume")])
def test_single_dash_typo_of_an_own_option_is_not_passed_to_petsc(tmp_path, capsys, typo, meant):
    case = tmp_path / "case"
    case.mkdir()
    (case / "case.toml").write_text("[case]\ntype = 'rigid-helix'\n")
    assert main(["run", str(case), typo, str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert f"did you mean {meant}?" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x").exists() and not (case / "output").exists()


# ------------------------------------------------------------------------------- disk full
def _enospc(name):
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), name)


@pytest.mark.parametrize("where,last", [("trajectory", 12), ("checkpoint", 4)])
def test_disk_full_stops_cleanly_and_the_run_resumes_bit_identically(tmp_path, capsys,
                                                                     monkeypatch, where, last):
    from ibsolver.io import checkpoint, hdf5
    from ibsolver.io.reader import RunReader
    ref = tiny_case(tmp_path, "ref", t_end=2.0e-5, ckpt=4)
    assert main(["run", str(ref)]) == 0
    case = tiny_case(tmp_path, "case", t_end=2.0e-5, ckpt=4)
    out = case / "output"
    calls = {"n": 0}
    if where == "trajectory":
        real = hdf5.TrajectoryWriter.append

        def full(self, *a, **k):          # the 8th frame (step 14) finds the disk full
            calls["n"] += 1
            if calls["n"] >= 8:
                raise _enospc(str(out / "run.h5"))
            return real(self, *a, **k)
        monkeypatch.setattr(hdf5.TrajectoryWriter, "append", full)
    else:
        real = checkpoint._write

        def full(g, state, path):         # the 3rd checkpoint (step 8) finds the disk full
            if path == "":
                calls["n"] += 1
                if calls["n"] >= 3:
                    raise _enospc(g.file.filename)
            return real(g, state, path)
        monkeypatch.setattr(checkpoint, "_write", full)
    capsys.readouterr()
    assert main(["run", str(case)]) == 1
    err = capsys.readouterr().err
    assert "No space left on device" in err and "--resume" in err and f"step {last}," in err, err
    assert _error_line(err) and "Traceback" not in err
    monkeypatch.undo()
    assert not list(out.glob(".checkpoint.h5.*"))             # no temporary left behind
    assert load_checkpoint(out / "checkpoint.h5")[1]["step"] == last
    with RunReader(out / "run.h5") as r:                       # what was written stays readable
        assert r.n_frames >= 3
    assert main(["run", str(case), "--resume"]) == 0
    assert_same_trajectory(ref / "output" / "run.h5", out / "run.h5")


def test_ctrl_c_stops_without_traceback_says_how_to_resume_and_exits_130(tmp_path):
    import signal
    import subprocess
    import sys
    import time
    case = tiny_case(tmp_path, t_end=1.0e-3, ckpt=5)
    env = dict(os.environ, NUMBA_NUM_THREADS=os.environ.get("NUMBA_NUM_THREADS", "2"))
    p = subprocess.Popen([sys.executable, "-m", "ibsolver.cli", "run", str(case)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env)
    ck = case / "output" / "checkpoint.h5"
    t0 = time.time()
    while time.time() - t0 < 120 and p.poll() is None:
        try:
            if load_checkpoint(ck)[1]["step"] >= 10:
                break
        except (OSError, ValueError):
            pass
        time.sleep(0.05)
    assert p.poll() is None, p.stderr.read()[-800:]
    p.send_signal(signal.SIGINT)
    err = p.communicate(timeout=60)[1]
    assert p.returncode == 130, err[-2000:]
    assert "Traceback" not in err and "interrupted" in err and "--resume" in err, err
    assert not (case / "output" / ".ibsolver-lock").exists()


def _error_line(err: str) -> str:
    """The one error line of a run that started (its log lines come before it on stderr)."""
    errors = [ln for ln in err.strip().splitlines() if ln.startswith("ibsolver run:")]
    assert len(errors) == 1 and err.strip().splitlines()[-1] == errors[0], err
    return errors[0]


# --------------------------------------------------------------------- work that never ends
NEVER = {
    "dt 1e-30": ("[integrator]\nmethod = 'euler'\ndt = 1e-30\n[run]\nt_end = 0.01\n", [], "time steps"),
    "t_end 1e30": ("[run]\nt_end = 1e30\n", [], "time steps"),
    "--t-end 1e30": ("", ["--t-end", "1e30"], "time steps"),
    "--steps 1e11": ("", ["--steps", "100000000000"], "time steps"),
    "--steps 1e20": ("", ["--steps", "1e20"], "time steps"),
    "body spacing 1e-3": ("[swimmer.body]\nspacing = 1e-3\n", [], "[swimmer.body] spacing"),
    "ds 1e-5": ("[swimmer.flagellum]\nds = 1e-5\n", [], "markers"),
    # a tuft of 7 flagella of 1241 points: imex's dense block of 52000 unknowns (~43 GB)
    "imex memory": ("[swimmer]\nn_flagella = 7\nmotors = -0.0025\n[swimmer.attachment]\n"
                    "placement = 'tuft'\n[swimmer.flagellum]\nds = 0.005\n[integrator]\n"
                    "method = 'imex'\ndt = 5e-5\n", [], "GiB of memory"),
    "grid memory": ("[fluid]\nsolver = 'fft'\n[fluid.options]\nbox = 40.0\nn = 1200\n", [],
                    "GiB of memory"),
    "grid memory, backend table": ("[fluid]\nsolver = 'fft'\n[fluid.fft]\nbox = 40.0\nn = 1200\n",
                                   [], "[fluid.fft] n of the 'fft' grid"),
}


@pytest.mark.parametrize("name", sorted(NEVER))
def test_work_that_would_never_finish_is_refused_before_anything_is_built(tmp_path, capsys, name):
    text, args, msg = NEVER[name]
    case = tmp_path / "case"
    case.mkdir()
    (case / "case.toml").write_text("[case]\ntype = 'swimmer'\n" + text)
    assert main(["run", str(case), *args]) == 2
    err = capsys.readouterr().err
    assert msg in err and "--no-limits" in err and len(err.strip().splitlines()) == 1, err
    assert not (case / "output").exists()


def test_the_work_estimate_of_a_small_case_and_a_huge_sweep_grid(tmp_path, capsys):
    import tomllib

    from ibsolver.runner import check_work, load_case_data
    case = tiny_case(tmp_path, t_end=1.0e-4)
    _, cfg = load_case_data(tomllib.loads((case / "case.toml").read_text()))
    est = check_work(cfg)
    assert est["steps"] == 100 and 50 < est["markers"] < 200
    assert 1e4 < est["memory_bytes"] < 1e9      # the tiny case runs (RKC1: no dense blocks)
    f = tmp_path / "sweep.toml"
    f.write_text('[sweep]\nbase = "case"\nout = "runs"\n[grid]\n'
                 f'"swimmer.motors[0]" = {list(range(101))}\n"swimmer.motors[1]" = {list(range(101))}\n')
    assert main(["sweep", str(f)]) == 2
    assert "10201 combinations" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize("table", ["options", "mac"])
def test_solver_settings_are_checked_with_the_stability_check_off(tmp_path, capsys, table):
    from test_security import mac_case
    case = mac_case(tmp_path, "", layout=table)
    text = (case / "case.toml").read_text().replace("n = 16", "n = 2")
    (case / "case.toml").write_text(text.replace("[run]\n", "[run]\ncheck_stability = false\n"))
    assert main(["run", str(case)]) == 2
    err = capsys.readouterr().err
    assert f"[fluid.{table}] of the 'mac' solver" in err and "n:" in err, err
    assert len(err.strip().splitlines()) == 1
    assert not (case / "output").exists()


def test_control_characters_from_a_case_file_are_shown_escaped(tmp_path, capsys):
    case = tmp_path / "case"
    case.mkdir()
    (case / "case.toml").write_text('[case]\ntype = "swimmer"\n[output.field]\n"a\\nb\\u001b[31m" = 1\n')
    assert main(["run", str(case)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "\x1b" not in err, repr(err)
    assert "a\\nb\\x1b[31m: unknown key" in err, err


def test_a_failing_step_says_where_when_and_what_to_try(tmp_path, capsys, monkeypatch):
    """A rigid solve that stops converging (as a too-large step makes it) stops the run with
    one line naming the step, the time, dt and the integrator, plus the hint; the last good
    checkpoint stays readable (formerly: "solve_body_attached: no convergence" alone)."""
    from ibsolver.structures import body
    real, calls = body.solve_rigid, {"n": 0}

    def failing(*a, **kw):
        calls["n"] += 1
        if calls["n"] > 12:
            raise RuntimeError("solve_rigid: no convergence in 60 iterations (residual 1e-3)")
        return real(*a, **kw)
    monkeypatch.setattr(body, "solve_rigid", failing)
    case = tiny_case(tmp_path, t_end=2.0e-5, ckpt=2)
    (case / "case.toml").write_text((case / "case.toml").read_text()
                                    .replace("[run]\n", "[run]\ncheck_stability = false\n"))
    assert main(["run", str(case)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    line = err[-1]
    assert "blew up in step" in line and "t = " in line and "dt = 1.000e-06 s, euler" in line, err
    assert "no convergence" in line and "lower [integrator] dt" in line, line
    state, _ = load_checkpoint(case / "output" / "checkpoint.h5")
    assert np.all(np.isfinite(state["X"]))
