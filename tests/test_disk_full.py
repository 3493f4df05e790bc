"""A real full disk (issue 13): the output directory of a short run on a small tmpfs that fills
while the run writes. The run must stop in one line naming the problem (no traceback, no
crash), leave run.h5 and the checkpoint readable with everything written before, and continue
with --resume once there is room, bit-identically. Needs root (mount); skipped elsewhere.

ENOSPC on run.log and summary.json is injected (a full disk cannot be aimed at one file)."""
import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ibsolver import io
from ibsolver.cli import main
from ibsolver.io.checkpoint import load_latest_checkpoint
from ibsolver.io.space import MARGIN
from test_driver import tiny_case
from test_hardening import _error_line, assert_same_trajectory

# 200 steps; a flow field (two 16 x 16 planes) every 10 steps grows run.h5 during the run
FIELD = "[output.field]\nevery = 1.0e-5\nshape = [16, 1, 16]\nsize = [4.0, 0.0, 4.0]"
T_END = 2.0e-4


# run.h5 without its free-space check: HDF5 itself meets the full disk, as when another
# process fills it between the check and the write
UNCHECKED = ("import sys; import ibsolver.io.hdf5 as h; h.ensure_space = lambda *a, **k: None; "
             "from ibsolver.cli import main; sys.exit(main(sys.argv[1:]))")


def _run(*args, check=None, unchecked=False):
    env = dict(os.environ, NUMBA_NUM_THREADS=os.environ.get("NUMBA_NUM_THREADS", "1"))
    how = ["-c", UNCHECKED] if unchecked else ["-m", "ibsolver.cli"]
    p = subprocess.run([sys.executable, *how, "run", *map(str, args)],
                       capture_output=True, text=True, env=env, timeout=600)
    if check is not None:
        assert p.returncode == check, p.stderr[-3000:]
    return p


def _footprint(d: Path) -> int:
    """Bytes the files of a run directory take on disk."""
    return sum(p.stat().st_blocks * 512 for p in d.rglob("*") if p.is_file())


@pytest.fixture
def small_disk(tmp_path):
    """mount(kib) -> a fresh tmpfs of that size; remount(kib) resizes it keeping its files."""
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("mounting a small tmpfs needs root and mount(8); the real full-disk test "
                    "is skipped here (the injected ENOSPC tests below still run)")
    mnt = tmp_path / "disk"
    mnt.mkdir()
    mounted = []

    def mount(kib):
        p = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={kib}k", "tmpfs", str(mnt)],
                           capture_output=True, text=True)
        if p.returncode:
            pytest.skip(f"cannot mount a tmpfs here ({p.stderr.strip() or 'mount failed'})")
        mounted.append(mnt)
        return mnt

    def remount(kib):
        subprocess.run(["mount", "-o", f"remount,size={kib}k", str(mnt)], check=True)

    yield mount, remount
    for m in mounted:
        if subprocess.run(["umount", str(m)], capture_output=True).returncode:
            subprocess.run(["umount", "-l", str(m)], capture_output=True)


@pytest.mark.parametrize("ckpt,fills,unchecked", [(1000, "run.h5", False), (20, None, False),
                                                  (1000, "run.h5", True)])
def test_a_real_full_disk_stops_cleanly_and_the_run_resumes(tmp_path, small_disk, ckpt, fills,
                                                            unchecked):
    """ckpt = 1000: only the first and last checkpoints, so during the run only run.h5 grows
    (frames, field snapshots) and the disk fills there; ckpt = 20: checkpoints and the XDMF
    sidecars are rewritten during the run too, and whichever write finds the disk full stops it.
    unchecked: run.h5's free-space check is off, so HDF5 meets the full disk (before: silent
    loss of frames, then SIGSEGV at exit)."""
    mount, remount = small_disk
    case = tiny_case(tmp_path, "case", t_end=T_END, ckpt=ckpt, extra=FIELD)
    ref, first = tmp_path / "ref", tmp_path / "first"
    _run(case, "--out", first, "--steps", "1", "--quiet", check=0)    # the footprint at start
    _run(case, "--out", ref, "--quiet", check=0)
    if fills == "run.h5":
        grows = (ref / "run.h5").stat().st_blocks * 512 - (first / "run.h5").stat().st_blocks * 512
    else:
        grows = _footprint(ref) - _footprint(first)
    assert grows > 100_000
    kib = ((0 if unchecked else MARGIN) + _footprint(first) + grows // 2) // 1024
    out = mount(kib) / "out"

    p = _run(case, "--out", out, unchecked=unchecked)
    assert p.returncode == 1, (p.returncode, p.stderr[-3000:])         # not -11 (segfault)
    line = _error_line(p.stderr)
    assert "Traceback" not in p.stderr and "Exception ignored" not in p.stderr, p.stderr[-3000:]
    assert line.startswith("ibsolver run: stopped: No space left on device"), line
    assert "--resume" in line and str(out) in line, line
    if fills:
        assert f"while writing {out / fills};" in line, line
    assert ("HDF5 failed to write the run file" in line) == unchecked, line
    assert "run failed" in (out / "run.log").read_text().splitlines()[-1]   # the log has room

    # what was written before the disk filled is readable and is the uninterrupted run's
    _, meta, used, why = load_latest_checkpoint(out / "checkpoint.h5")
    assert why is None and used == out / "checkpoint.h5"
    assert f"is at step {meta['step']}," in line
    with io.RunReader(out / "run.h5") as r, io.RunReader(ref / "run.h5") as full:
        n = r.n_frames
        assert 1 <= n < full.n_frames and r.n_frames >= meta["writer"]["n_frames"]
        for k in ("X_flagella", "D_flagella", "C", "R", "time", "step"):
            assert np.array_equal(r.series(k), full.series(k)[:n]), k
    assert not (out / ".ibsolver-lock").exists() and not list(out.glob(".*.tmp*"))
    assert not (out / "summary.json").exists()

    remount(kib + 8192)                                    # room again: continue
    _run(case, "--out", out, "--resume", "--quiet", check=0)
    assert_same_trajectory(ref / "run.h5", out / "run.h5")
    got, want = (json.loads((d / "summary.json").read_text()) for d in (out, ref))
    for k in ("t", "speed_um_per_s", "motor_rate_hz", "body_rate_hz"):
        assert got[k] == want[k], k


# ------------------------------------------------------------------ injected: log and summary
def _enospc(name):
    return OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), name)


def test_a_full_disk_under_summary_json_stops_cleanly_and_resume_writes_it(tmp_path, capsys,
                                                                         monkeypatch):
    from ibsolver.cases import swimmer
    case = tiny_case(tmp_path, t_end=1.0e-5, ckpt=4)
    out = case / "output"

    def full(path, text):
        raise _enospc(str(path))
    monkeypatch.setattr(swimmer, "atomic_write_text", full)
    assert main(["run", str(case)]) == 1
    line = _error_line(capsys.readouterr().err)
    assert f"No space left on device while writing {out / 'summary.json'};" in line, line
    assert "step 10," in line and "--resume" in line       # the end-of-steps checkpoint
    assert not (out / "summary.json").exists()              # absent, never half written
    monkeypatch.undo()
    assert main(["run", str(case), "--resume"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["t"] == pytest.approx(1.0e-5)
    with io.RunReader(out / "run.h5") as r:
        assert r.n_frames == 6 and r.times[-1] == pytest.approx(1.0e-5)


def test_a_full_disk_under_run_log_is_reported_once_and_loses_no_data(tmp_path, capsys,
                                                                     monkeypatch):
    """run.log is not data: lines it cannot take go to stderr only, with one warning; the
    run's files are written in full."""
    from ibsolver import runner
    case = tiny_case(tmp_path, t_end=1.0e-5, ckpt=4)
    out = case / "output"
    real_open = open
    state = {"lines": 0}

    class Full:
        def __init__(self, f):
            self.f = f

        def write(self, b):
            state["lines"] += 1
            if state["lines"] > 2:
                raise _enospc(str(out / "run.log"))
            return self.f.write(b)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self.f.close()

    def fake_open(path, *a, **k):
        f = real_open(path, *a, **k)
        return Full(f) if Path(path).name == "run.log" else f
    monkeypatch.setattr(runner, "open", fake_open, raising=False)
    assert main(["run", str(case)]) == 0
    err = capsys.readouterr().err
    warn = [ln for ln in err.splitlines() if "run.log: cannot write" in ln]
    assert len(warn) == 1 and "No space left on device" in warn[0], err
    assert "done in" in err                                       # later lines still on stderr
    assert len((out / "run.log").read_text().splitlines()) == 2
    assert json.loads((out / "summary.json").read_text())["t"] == pytest.approx(1.0e-5)
    with io.RunReader(out / "run.h5") as r:
        assert r.n_frames == 6


def test_writers_refuse_a_write_they_have_no_room_for_and_touch_nothing(tmp_path, monkeypatch):
    """The free-space check itself: with less room than a frame's new chunks (or a second copy
    of the checkpoint) plus MARGIN, DiskFull comes before any byte is written."""
    from ibsolver.io import space
    from ibsolver.io.checkpoint import load_checkpoint, save_checkpoint
    from ibsolver.io.space import DiskFull
    lay = {"n_body": 4, "n_flagella": 1, "n_points": 3, "n_tracers": 0}
    frame = {"C": np.zeros(3), "R": np.eye(3), "X_body": np.ones((4, 3)),
             "X_flagella": np.ones((1, 3, 3)), "D_flagella": np.ones((1, 3, 3, 3))}
    w = io.TrajectoryWriter(tmp_path / "run.h5", lay, {"case_text": "x"})
    w.append(0.0, 0, frame)
    save_checkpoint(tmp_path / "c.h5", {"X": np.ones(1000)}, {"step": 0})
    before = (tmp_path / "run.h5").read_bytes(), (tmp_path / "c.h5").read_bytes()
    free = {"bytes": MARGIN + 1000}
    monkeypatch.setattr(space, "free_bytes", lambda path: free["bytes"])
    with pytest.raises(DiskFull, match="No space left on device") as e:
        w.append(1e-6, 1, frame)          # row 1 of every series lies in the chunks of row 0 ...
    assert e.value.errno == errno.ENOSPC and e.value.filename == str(tmp_path / "run.h5")
    with pytest.raises(DiskFull):
        save_checkpoint(tmp_path / "c.h5", {"X": np.zeros(1000)}, {"step": 1})
    assert w.n_frames == 1 and not list(tmp_path.glob(".*tmp*"))
    assert ((tmp_path / "run.h5").read_bytes(), (tmp_path / "c.h5").read_bytes()) == before
    free["bytes"] = MARGIN + 80_000   # ... but the metadata margin is asked for all the same
    w.append(1e-6, 1, frame)
    w.close()
    with io.RunReader(tmp_path / "run.h5") as r:
        assert r.n_frames == 2
    assert load_checkpoint(tmp_path / "c.h5")[1] == {"step": 0}
