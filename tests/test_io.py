"""ibsolver.io: trajectory writer/reader round trip, bad input, kill -9 safety, resume,
flow fields, atomic checkpoints, body surface triangulation.

Tolerances: every stored float64 must come back bit for bit (the format only copies bytes), so
most comparisons are exact (np.array_equal); the triangulation checks use the analytic capsule
area/volume with a bound from the inscribed-polyhedron error (see test_surface_triangles).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ibsolver import geometry
from ibsolver.io import (RunReader, TrajectoryWriter, frame_from_state, load_checkpoint,
                         provenance, save_checkpoint, surface_triangles)

ROOT = Path(__file__).resolve().parents[1]
LAYOUT = {"n_body": 0, "n_flagella": 2, "n_points": 6, "n_tracers": 3}


def body_Z() -> np.ndarray:
    return geometry.capsule_markers(2.0, 0.5, 0.25)


def layout_for(Z: np.ndarray) -> dict:
    return dict(LAYOUT, n_body=len(Z))


def make_frame(k: int, lay: dict) -> dict:
    """Deterministic frame number k (so a reader can check any frame without the writer)."""
    rng = np.random.default_rng(1000 + k)
    nb, nf, m, nt = lay["n_body"], lay["n_flagella"], lay["n_points"], lay["n_tracers"]
    fr = {"C": rng.normal(size=3), "R": np.linalg.qr(rng.normal(size=(3, 3)))[0],
          "X_body": rng.normal(size=(nb, 3)), "X_flagella": rng.normal(size=(nf, m, 3)),
          "D_flagella": rng.normal(size=(nf, m, 3, 3)), "motor_angle": rng.normal(size=nf)}
    if nt:
        fr["tracers"] = rng.normal(size=(nt, 3))
    return fr


def write_run(path: Path, n: int, lay: dict, Z: np.ndarray, **kw) -> TrajectoryWriter:
    w = TrajectoryWriter(path, lay, {"config": {"dt": 1e-3, "name": "t"}, "case_text": "[case]\n"},
                         static={"Z": Z, "E_ref": np.tile([0.0, 0.0, -1.0], (lay["n_flagella"], 1))},
                         **kw)
    for k in range(n):
        w.append(1e-3 * (k + 1), 10 * (k + 1), make_frame(k, lay), {"speed": 0.5 * k})
    return w


def assert_frame_equal(got: dict, want: dict, k: int) -> None:
    for key, a in want.items():
        assert np.array_equal(got[key], a), f"frame {k} {key}: max diff {np.abs(got[key] - a).max()}"


# ---------------------------------------------------------------------------------- round trip
def test_roundtrip_is_bit_exact_and_self_describing(tmp_path):
    Z = body_Z()
    lay = layout_for(Z)
    p = tmp_path / "run.h5"
    with write_run(p, 5, lay, Z) as w:
        assert w.n_frames == 5
    with RunReader(p) as run:
        assert run.layout == lay and run.n_frames == 5 and len(run) == 5
        assert np.array_equal(run.times, 1e-3 * np.arange(1, 6))
        assert run.steps.tolist() == [10, 20, 30, 40, 50] and run.steps.dtype == np.int64
        assert np.all(np.diff(run.wall_times) >= 0)
        assert run.config == {"dt": 1e-3, "name": "t"} and run.case_text == "[case]\n"
        for k in range(5):
            fr = run.frame(k)
            assert_frame_equal(fr, make_frame(k, lay), k)
            assert fr["t"] == 1e-3 * (k + 1) and fr["step"] == 10 * (k + 1)
            assert fr["speed"] == 0.5 * k
        assert run.frame(-1)["step"] == 50
        assert run.series("X_flagella").shape == (5, 2, 6, 3)
        assert np.array_equal(run.series("speed"), 0.5 * np.arange(5))
        assert run.units("X_body") == "um" and run.units("time") == "s"
        assert run.units("motor_angle") == "rad" and run.units("D_flagella") == "1"
        assert np.array_equal(run.static("Z"), Z)
        assert run.static("faces").shape[1] == 3
        X = run.markers(2)
        assert X.shape == (lay["n_body"] + 12, 3)
        with pytest.raises(IndexError, match="5 complete frames"):
            run.frame(5)
        with pytest.raises(KeyError, match="not a series"):
            run.series("nope")
    with h5py.File(p, "r") as f:       # dimension scales on axis 0 of every series (STYLE 10)
        for g in ("frames", "diagnostics"):
            for name, d in f[g].items():
                names = {s.name.rsplit("/", 1)[1] for s in d.dims[0].values()}
                assert names == {"time", "step", "wall_time"}, (name, names)
                assert "units" in d.attrs


def test_frame_from_state_splits_layout():
    lay = {"n_body": 4, "n_flagella": 2, "n_points": 3}
    X = np.arange(30.0).reshape(10, 3)
    D = np.zeros((2, 3, 3, 3))
    fr = frame_from_state(X, D, np.zeros(3), np.eye(3), lay, motor_angle=np.zeros(2))
    assert np.array_equal(fr["X_body"], X[:4])
    assert np.array_equal(fr["X_flagella"][1, 2], X[9])
    with pytest.raises(ValueError, match=r"expected shape \(10, 3\)"):
        frame_from_state(X[:9], D, np.zeros(3), np.eye(3), lay)


def test_provenance_has_versions_commit_argv():
    p = provenance(case_text="x", config={"a": 1}, argv=["ibsolver", "run", "c"])
    for k in ("numpy", "h5py", "HDF5", "petsc4py", "PETSc", "mpi4py", "MPI", "ibsolver", "python"):
        assert k in p["versions"], k
    assert p["versions"]["HDF5"] == h5py.version.hdf5_version
    assert p["command_line"] == ["ibsolver", "run", "c"] and p["case_text"] == "x"
    assert p["git_commit"] == "unknown" or len(p["git_commit"].split("-")[0]) == 40
    json.dumps(p)                                    # storable as JSON


# ---------------------------------------------------------------------------------- bad input
def test_bad_input_raises_and_leaves_file_untouched(tmp_path):
    Z = body_Z()
    lay = layout_for(Z)
    p = tmp_path / "run.h5"
    w = write_run(p, 2, lay, Z)
    good = make_frame(9, lay)

    def bad(match, t=1.0, step=100, frame=None, diag=None):
        with pytest.raises(ValueError, match=match):
            w.append(t, step, good if frame is None else frame,
                     {"speed": 1.0} if diag is None else diag)
        assert w.n_frames == 2

    bad(r"'X_flagella': expected shape \(2, 6, 3\), got \(2, 5, 3\)",
        frame=dict(good, X_flagella=np.zeros((2, 5, 3))))
    nan = good["D_flagella"].copy()
    nan[1, 4, 2, 0] = np.nan
    bad(r"'D_flagella': non-finite value nan at index \(1, 4, 2, 0\)", frame=dict(good, D_flagella=nan))
    bad(r"time t = 0.002 s is not after the previous frame's t = 0.002 s", t=2e-3)
    bad(r"time t = 0.001 s is not after", t=1e-3)
    bad(r"step = 20 is not after the previous frame's step = 20", step=20)
    bad(r"unknown key\(s\) \['X'\]", frame=dict(good, X=np.zeros((3, 3))))
    bad(r"missing \['tracers'\]", frame={k: v for k, v in good.items() if k != "tracers"})
    bad(r"diagnostics differ .* missing \['speed'\], new \['sped'\]", diag={"sped": 1.0})
    bad(r"diagnostic 'speed': non-finite", diag={"speed": float("inf")})
    bad(r"time t = nan: not finite", t=float("nan"))
    bad(r"diagnostics given twice", frame=dict(good, diagnostics={"speed": 1.0}))
    bad(r"diagnostic name\(s\) \['C', 't'\] clash", diag={"speed": 1.0, "C": 1.0, "t": 0.0})
    with pytest.raises(ValueError, match="step = -1 must be a non-negative integer"):
        w.append(1.0, -1, good, {"speed": 1.0})
    w.close()
    with RunReader(p) as run:
        assert run.n_frames == 2
        assert_frame_equal(run.frame(1), make_frame(1, lay), 1)
    with pytest.raises(ValueError, match="layout: unknown key"):
        TrajectoryWriter(tmp_path / "x.h5", {"n_body": 1, "n_flagella": 0, "n_points": 0, "n_fl": 1})
    with pytest.raises(ValueError, match="n_points = 1 must be >= 2"):
        TrajectoryWriter(tmp_path / "x.h5", {"n_body": 1, "n_flagella": 1, "n_points": 1})
    with pytest.raises(ValueError, match=r"static 'Z': expected shape \(3, 3\)"):
        TrajectoryWriter(tmp_path / "y.h5", {"n_body": 3, "n_flagella": 0, "n_points": 0},
                         static={"Z": np.zeros((4, 3))})
    with pytest.raises(ValueError, match="reserved"):
        TrajectoryWriter(tmp_path / "z.h5", lay, {"n_body": 3})


def test_never_clobbers_an_existing_file(tmp_path):
    Z = body_Z()
    lay = layout_for(Z)
    p = tmp_path / "run.h5"
    write_run(p, 3, lay, Z).close()
    before = p.read_bytes()
    with pytest.raises(FileExistsError, match="mode='w' to overwrite"):
        TrajectoryWriter(p, lay)
    with pytest.raises(ValueError, match="layout .* differs"):
        TrajectoryWriter(p, dict(lay, n_points=7), mode="a")
    assert p.read_bytes() == before
    with pytest.raises(FileNotFoundError):
        TrajectoryWriter(tmp_path / "missing.h5", lay, mode="a")
    with TrajectoryWriter(p, lay, mode="w") as w:         # explicit overwrite is allowed
        assert w.n_frames == 0
    (tmp_path / "junk.h5").write_bytes(b"not hdf5")
    with pytest.raises(ValueError, match="not a readable HDF5 file"):
        RunReader(tmp_path / "junk.h5")


# ---------------------------------------------------------------------------------- crash safety
KILL_WRITER = textwrap.dedent("""
    import sys, numpy as np
    sys.path.insert(0, {root!r}); sys.path.insert(0, {tests!r})
    from test_io import write_run, make_frame, body_Z, layout_for
    Z = body_Z(); lay = layout_for(Z)
    w = write_run({path!r}, 0, lay, Z)
    k = 0
    while True:
        w.append(1e-3 * (k + 1), 10 * (k + 1), make_frame(k % 50, lay), {{"speed": 0.5 * k}})
        k += 1
        print(k, flush=True)
""")


@pytest.mark.parametrize("delay", [0.0, 0.013, 0.05])
def test_sigkill_mid_run_leaves_a_readable_file(tmp_path, delay):
    Z = body_Z()
    lay = layout_for(Z)
    p = tmp_path / "run.h5"
    code = KILL_WRITER.format(root=str(ROOT), tests=str(ROOT / "tests"), path=str(p))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    reported = 0
    while reported < 20:
        line = proc.stdout.readline()
        assert line, "writer subprocess died"
        reported = int(line)
    time.sleep(delay)
    os.kill(proc.pid, signal.SIGKILL)
    rest = proc.stdout.read().split()
    proc.wait()
    flushed = int(rest[-1]) if rest else reported     # last frame whose append returned
    with RunReader(p) as run:
        n = run.n_frames
        assert flushed <= n <= flushed + 1, (flushed, n)
        for k in (0, n // 2, n - 1):
            assert_frame_equal(run.frame(k), make_frame(k % 50, lay), k)
        assert np.array_equal(run.steps, 10 * np.arange(1, n + 1))
    with TrajectoryWriter(p, lay, mode="a") as w:     # resume appending after the crash
        assert w.n_frames == n
        w.append(1e-3 * (n + 1), 10 * (n + 1), make_frame(n % 50, lay), {"speed": 0.5 * n})
    with RunReader(p) as run:
        assert run.n_frames == n + 1
        assert_frame_equal(run.frame(n), make_frame(n % 50, lay), n)


def test_reader_uses_common_length_of_a_cut_frame(tmp_path):
    Z = body_Z()
    lay = layout_for(Z)
    p = tmp_path / "run.h5"
    write_run(p, 4, lay, Z).close()
    with h5py.File(p, "a") as f:     # what a kill mid-append leaves: some datasets one longer
        f["frames/C"].resize((5, 3))
        f["frames/C"][4] = 1.0
        f["frames/X_flagella"].resize((5, 2, 6, 3))          # resized, never written: NaN
        for k in ("time", "step", "wall_time"):
            f["scales"][k].resize((5,))
        f["scales/time"][4] = 1.0
    with RunReader(p) as run:
        assert run.n_frames == 4
        assert run.series("C").shape == (4, 3) and len(run.times) == 4
    with h5py.File(p, "a") as f:     # all lengths 5 but X_flagella's row is NaN fill
        for g in ("frames", "diagnostics"):
            for d in f[g].values():
                d.resize((5,) + d.shape[1:])
    with RunReader(p) as run:
        assert run.n_frames == 4


# ---------------------------------------------------------------------------------- resume
def test_open_for_resume_truncates_to_checkpoint_counts(tmp_path):
    Z = body_Z()
    lay = layout_for(Z)
    p = tmp_path / "run.h5"
    rng = np.random.default_rng(3)
    w = write_run(p, 0, lay, Z)
    U = [rng.normal(size=(4, 3, 2, 3)) for _ in range(10)]
    counts = None
    for k in range(10):
        w.append(1e-3 * (k + 1), 10 * (k + 1), make_frame(k, lay), {"speed": 0.5 * k})
        if k % 2 == 0:
            w.append_field(1e-3 * (k + 1), "velocity", [0, 0, 0], [1, 1, 1], (4, 3, 2), U[k],
                           step=10 * (k + 1))
        if k == 5:
            counts = w.counts()
    w.close()
    assert counts == {"n_frames": 6, "field_frames": {"velocity": 3}}
    w = TrajectoryWriter.open_for_resume(p, **counts)
    assert w.n_frames == 6
    for k in range(6, 8):                                   # the replayed steps
        w.append(1e-3 * (k + 1), 10 * (k + 1), make_frame(k, lay), {"speed": 0.5 * k})
    w.close()
    with RunReader(p) as run:
        assert run.n_frames == 8 and run.steps.tolist() == [10 * (k + 1) for k in range(8)]
        assert_frame_equal(run.frame(7), make_frame(7, lay), 7)
        assert len(run.field_times("velocity")) == 3
        assert run.attrs["resume_log"][-1]["n_frames"] == 6
    w = TrajectoryWriter.open_for_resume(p, 4)              # fields cut by time
    w.close()
    with RunReader(p) as run:
        assert run.n_frames == 4 and np.array_equal(run.field_times("velocity"), [1e-3, 3e-3])
    with pytest.raises(ValueError, match="resume needs 9 frames, the file has only 4"):
        TrajectoryWriter.open_for_resume(p, 9)


TOY_RUN = textwrap.dedent("""
    import sys, numpy as np
    sys.path.insert(0, {root!r})
    from ibsolver.io import TrajectoryWriter, save_checkpoint, load_checkpoint
    run, ckpt, resume, n_steps = {run!r}, {ckpt!r}, sys.argv[1] == "resume", 300
    lay = dict(n_body=0, n_flagella=1, n_points=4)
    if resume:
        state, meta = load_checkpoint(ckpt)
        w = TrajectoryWriter.open_for_resume(run, **meta["writer"])
    else:
        state = {{"X": np.linspace(0.0, 1.0, 12).reshape(1, 4, 3), "t": 0.0, "step": 0}}
        w = TrajectoryWriter(run, lay)
    X, t, step = state["X"], state["t"], state["step"]
    while step < n_steps:
        if step % 3 == 0:                            # observer: state at the start of the step
            w.append(t, step, {{"X_flagella": X}}, {{"norm": float(np.abs(X).sum())}})
            if step % 5 == 0:
                w.append_field(t, "u", [0, 0, 0], [1, 1, 1], (1, 2, 2), np.sin(X[0, :, :1].reshape(1, 2, 2)), units="1")
        X = X + 1e-3 * np.sin(X[:, ::-1] * 3.0 + t)  # toy dynamics, deterministic
        t += 1e-4
        step += 1
        if step % 20 == 0:
            save_checkpoint(ckpt, {{"X": X, "t": t, "step": step}}, {{"writer": w.counts()}})
        print(step, flush=True)
    w.close()
""")


def _toy(tmp, name, *args):
    code = TOY_RUN.format(root=str(ROOT), run=str(tmp / f"{name}.h5"), ckpt=str(tmp / f"{name}.ckpt"))
    return subprocess.Popen([sys.executable, "-c", code, *args], stdout=subprocess.PIPE, text=True)


def test_kill_and_resume_reproduces_the_uninterrupted_run_bit_for_bit(tmp_path):
    """The resume protocol: checkpoint meta holds writer.counts(); open_for_resume cuts the
    trajectory back to it and the replayed steps rewrite the same frames."""
    ref = _toy(tmp_path, "ref", "new")
    ref.communicate()
    assert ref.returncode == 0
    p = _toy(tmp_path, "cut", "new")
    while int(p.stdout.readline()) < 150:
        pass
    os.kill(p.pid, signal.SIGKILL)
    p.communicate()
    with RunReader(tmp_path / "cut.h5") as run:
        assert 0 < run.n_frames < 100, run.n_frames          # really cut mid-run
    r = _toy(tmp_path, "cut", "resume")
    r.communicate()
    assert r.returncode == 0
    with RunReader(tmp_path / "ref.h5") as a, RunReader(tmp_path / "cut.h5") as b:
        assert a.n_frames == b.n_frames == 100
        for name in ("time", "step", "X_flagella", "norm"):
            assert a.series(name).tobytes() == b.series(name).tobytes(), name
        assert a.field_times("u").tobytes() == b.field_times("u").tobytes()
        for k in range(len(a.field_times("u"))):
            assert a.field("u", k).values.tobytes() == b.field("u", k).values.tobytes(), k
        assert len(b.attrs["resume_log"]) == 1


# ---------------------------------------------------------------------------------- fields
def test_field_roundtrip_box_plane_and_bad_grids(tmp_path):
    p = tmp_path / "run.h5"
    rng = np.random.default_rng(5)
    lay = {"n_body": 0, "n_flagella": 0, "n_points": 0}
    V = [rng.normal(size=(5, 4, 3, 3)) for _ in range(3)]
    P = rng.normal(size=(6, 1, 4))                           # a scalar on a plane y = const
    with TrajectoryWriter(p, lay) as w:
        for k in range(3):
            assert w.append_field(0.1 * k, "velocity", [1.0, -2.0, 0.5], [0.5, 0.25, 1.0],
                                  (5, 4, 3), V[k], step=k) == k
        w.append_field(0.0, "pressure", [0, 0, 0], [1, 1, 1], (6, 1, 4), P, units="g um^-1 s^-2")
        with pytest.raises(ValueError, match="grid .* differs from its first snapshot"):
            w.append_field(0.5, "velocity", [1.0, -2.0, 0.5], [0.5, 0.25, 2.0], (5, 4, 3), V[0])
        with pytest.raises(ValueError, match=r"values shape \(5, 4, 3, 3\), expected \(5, 4, 2\)"):
            w.append_field(0.5, "v2", [0, 0, 0], [1, 1, 1], (5, 4, 2), V[0])
        with pytest.raises(ValueError, match="not after its previous snapshot"):
            w.append_field(0.2, "velocity", [1.0, -2.0, 0.5], [0.5, 0.25, 1.0], (5, 4, 3), V[0])
        with pytest.raises(ValueError, match="spacing .* must be positive"):
            w.append_field(0.5, "v3", [0, 0, 0], [1, 0, 1], (5, 4, 3), V[0])
    with RunReader(p) as run:
        assert set(run.field_names) == {"velocity", "pressure"}
        assert np.array_equal(run.field_times("velocity"), [0.0, 0.1, 0.2])
        for k in range(3):
            ff = run.field("velocity", k)
            assert np.array_equal(ff.values, V[k]) and ff.step == k and ff.shape == (5, 4, 3)
        x, y, z = run.field("velocity", 0).axes()
        assert np.array_equal(x, 1.0 + 0.5 * np.arange(5)) and np.array_equal(z, [0.5, 1.5, 2.5])
        pp = run.field("pressure", -1)
        assert np.array_equal(pp.values, P) and pp.units == "g um^-1 s^-2"
    with h5py.File(p, "r") as f:     # stored in XDMF (z, y, x, c) order
        assert f["fields/velocity/values"].shape == (3, 3, 4, 5, 3)
        assert f["fields/velocity/values"][1, 2, 3, 4, 0] == V[1][4, 3, 2, 0]


# ---------------------------------------------------------------------------------- checkpoints
def test_checkpoint_roundtrip_bit_exact(tmp_path):
    rng = np.random.default_rng(7)
    X = rng.normal(size=(50, 3))
    X[0, 0], X[0, 1], X[0, 2] = -0.0, 5e-324, np.nan                  # signed zero, subnormal, NaN
    X[1, 0] = np.frombuffer(np.uint64(0x7FF8DEADBEEF0001).tobytes(), np.float64)[0]   # NaN payload
    state = {"X": X, "D": rng.normal(size=(2, 6, 3, 3)), "t": 0.1 + 0.2, "step": 2**40,
             "ok": True, "name": "push", "nothing": None, "tau": np.float64(1.5),
             "ids": np.arange(5, dtype=np.int32), "motor": {"angle": rng.normal(size=2), "n": 3}}
    meta = {"writer": {"n_frames": 6, "field_frames": {"velocity": 3}}, "config_hash": "abc"}
    p = save_checkpoint(tmp_path / "ckpt.h5", state, meta)
    got, m = load_checkpoint(p)
    assert m == meta
    assert got["X"].tobytes() == X.tobytes() and got["X"].dtype == np.float64
    assert got["D"].tobytes() == state["D"].tobytes()
    assert got["t"] == 0.1 + 0.2 and type(got["t"]) is float
    assert got["step"] == 2**40 and type(got["step"]) is int
    assert got["ok"] is True and got["name"] == "push" and got["nothing"] is None
    assert got["tau"] == 1.5 and isinstance(got["tau"], np.float64)
    assert got["ids"].dtype == np.int32 and np.array_equal(got["ids"], np.arange(5))
    assert got["motor"]["n"] == 3 and np.array_equal(got["motor"]["angle"], state["motor"]["angle"])
    assert sorted(os.listdir(tmp_path)) == ["ckpt.h5"]                # no temp files left


def test_checkpoint_failure_keeps_previous_and_corruption_is_detected(tmp_path):
    p = tmp_path / "ckpt.h5"
    save_checkpoint(p, {"X": np.ones(4)}, {"k": 1})
    before = p.read_bytes()
    with pytest.raises(ValueError, match="'bad': type object not supported"):
        save_checkpoint(p, {"X": np.zeros(4), "bad": object()}, {"k": 2})
    with pytest.raises(ValueError, match="meta: not JSON-serialisable"):
        save_checkpoint(p, {"X": np.zeros(4)}, {"k": object()})
    assert p.read_bytes() == before and sorted(os.listdir(tmp_path)) == ["ckpt.h5"]
    with h5py.File(p, "r") as f:
        off = f["X"].id.get_offset()
    raw = bytearray(before)
    raw[off + 3] ^= 0x01
    (tmp_path / "bad.h5").write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="'X': checksum mismatch"):
        load_checkpoint(tmp_path / "bad.h5")
    with pytest.raises(FileNotFoundError):
        load_checkpoint(tmp_path / "none.h5")


KILL_CKPT = textwrap.dedent("""
    import sys, numpy as np
    sys.path.insert(0, {root!r})
    from ibsolver.io import save_checkpoint
    k = 0
    while True:
        save_checkpoint({path!r}, {{"X": np.full((20000, 3), float(k)), "k": k}}, {{"k": k}})
        print(k, flush=True)
        k += 1
""")


def test_sigkill_during_checkpoint_keeps_a_complete_one(tmp_path):
    p = tmp_path / "ckpt.h5"
    proc = subprocess.Popen([sys.executable, "-c", KILL_CKPT.format(root=str(ROOT), path=str(p))],
                            stdout=subprocess.PIPE, text=True)
    for _ in range(3):
        assert proc.stdout.readline()
    time.sleep(0.01)
    os.kill(proc.pid, signal.SIGKILL)
    done = [int(s) for s in proc.stdout.read().split()] or [2]
    proc.wait()
    state, meta = load_checkpoint(p)
    k = state["k"]
    assert meta["k"] == k and done[-1] <= k <= done[-1] + 1
    assert np.all(state["X"] == float(k))


# ---------------------------------------------------------------------------------- surface
@pytest.mark.parametrize("length,radius,spacing", [(2.0, 0.5, 0.1), (6.0, 0.4, 0.15), (1.01, 0.5, 0.1)])
def test_surface_triangles_tile_the_capsule(length, radius, spacing):
    Z = geometry.capsule_markers(length, radius, spacing)
    tri = surface_triangles(Z)
    assert np.array_equal(np.unique(tri), np.arange(len(Z))), "every marker is a vertex"
    edges = np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]), axis=1)
    _, cnt = np.unique(edges, axis=0, return_counts=True)
    assert np.all(cnt == 2), "closed 2-manifold: each edge in exactly two triangles"
    assert len(Z) - len(cnt) + len(tri) == 2, "Euler characteristic of a sphere"
    a, b, c = Z[tri[:, 0]], Z[tri[:, 1]], Z[tri[:, 2]]
    n = np.cross(b - a, c - a)
    assert np.all(np.einsum("ij,ij->i", n, (a + b + c) / 3) > 0), "outward orientation"
    area = 0.5 * np.linalg.norm(n, axis=1).sum()
    vol = np.einsum("ij,ij->i", a, n).sum() / 6
    A = 2 * np.pi * radius * (length - 2 * radius) + 4 * np.pi * radius**2
    V = np.pi * radius**2 * (length - 2 * radius) + 4 / 3 * np.pi * radius**3
    # inscribed polyhedron with edges ~ h: relative deficit ~ h^2 / (4 r^2) (chord sagitta);
    # allow 1.5x that (the cap rings are up to ~1.5 h apart).
    h = spacing
    bound = 1.5 * h**2 / (4 * radius**2) * 2
    assert 0 < 1 - area / A < bound, f"area deficit {1 - area / A:.4f} vs bound {bound:.4f}"
    assert 0 < 1 - vol / V < 2 * bound, f"volume deficit {1 - vol / V:.4f} vs bound {2 * bound:.4f}"
    if length - 2 * radius >= 4 * spacing:
        # why not ConvexHull(Z) alone: it drops the middle markers of collinear generators
        from scipy.spatial import ConvexHull
        assert len(ConvexHull(Z).vertices) < len(Z)


# ---------------------------------------------------------------------------------- property-based
@settings(max_examples=25, deadline=None)
@given(hnp.arrays(dtype=st.sampled_from([np.float64, np.float32, np.int64, np.uint8, np.complex128]),
                  shape=hnp.array_shapes(min_dims=0, max_dims=4, max_side=5)))
def test_checkpoint_any_numeric_array_roundtrips_bit_exact(a):
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        save_checkpoint(Path(d) / "c.h5", {"a": a}, {})
        got = load_checkpoint(Path(d) / "c.h5")[0]["a"]
    assert got.dtype == a.dtype and got.shape == a.shape and got.tobytes() == a.tobytes()


@settings(max_examples=15, deadline=None)
@given(nf=st.integers(0, 3), m=st.integers(2, 6), nt=st.integers(0, 4), n=st.integers(1, 4),
       data=st.data())
def test_any_layout_roundtrips(nf, m, nt, n, data):
    import tempfile
    lay = {"n_body": 0, "n_flagella": nf, "n_points": m, "n_tracers": nt}
    floats = hnp.from_dtype(np.dtype(np.float64), allow_nan=False, allow_infinity=False)
    frames = [{"X_flagella": data.draw(hnp.arrays(np.float64, (nf, m, 3), elements=floats)),
               "tracers": data.draw(hnp.arrays(np.float64, (nt, 3), elements=floats)),
               "diagnostics": {"e": data.draw(floats)}} for _ in range(n)]
    for fr in frames:                       # zero-size keys are refused: leave them out
        for key in ("X_flagella", "tracers"):
            if fr[key].size == 0:
                del fr[key]
    with tempfile.TemporaryDirectory() as d:
        with TrajectoryWriter(Path(d) / "r.h5", lay) as w:
            for k, fr in enumerate(frames):
                w.append(float(k), k, fr)
        with RunReader(Path(d) / "r.h5") as run:
            assert run.n_frames == n
            for k, fr in enumerate(frames):
                got = run.frame(k)
                for key in set(fr) - {"diagnostics"}:
                    assert got[key].tobytes() == fr[key].tobytes(), key
                assert got["e"] == fr["diagnostics"]["e"]
