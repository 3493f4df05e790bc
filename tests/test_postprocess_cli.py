"""python -m postprocess summary/figures: JSON numbers on synthetic runs, agreement with the
driver's own summary on a real (tiny) run, figures, snapshot, and exit code 2 on bad input."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ibsolver.cli import main as ibsolver_main
from postprocess import synthetic as sy
from postprocess.__main__ import main
from test_driver import TINY as TINY_DRIVER

ROOT = Path(__file__).resolve().parent.parent

# the tiny swimmer of the driver tests, with CW motors and tracers
TINY = (TINY_DRIVER.format(t_end=2.4e-5, ckpt=100, extra="[output.tracers]\ncounts = [2, 2]")
        .replace("motors = [-0.0025, -0.002]", "motors = [0.0025, 0.002]"))
assert "motors = [0.0025, 0.002]" in TINY


@pytest.fixture(scope="module")
def pull(tmp_path_factory):
    return sy.write_mode_run(tmp_path_factory.mktemp("pull"), "pull", tracers=True)


def test_summary_json_numbers(pull, capsys):
    assert main(["summary", str(pull), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["mode"] == "pull" and s["mode_halves"] == ["pull", "pull"]
    assert s["speed_um_per_s"] == pytest.approx(-20.0, rel=1e-9)
    assert s["motor_rate_hz"] == pytest.approx([150.0, 150.0], rel=1e-9)
    assert s["body_rate_hz"] == pytest.approx(-25.0, rel=1e-9)
    assert s["motor_torque"] == pytest.approx([2.5e-3, 2.5e-3])
    # 1.5e-3 +- 10 % at 200 Hz averaged over 6.7 periods (window of 5 turns at 150 Hz): the
    # partial period shifts the mean by at most 0.1 / (pi 6.7) = 0.5 %
    assert s["energy"]["per_flagellum"][0]["twist"] == pytest.approx(1.5e-3, rel=5e-3)
    b = s["bundle"]
    assert b["radius_ratio"] == pytest.approx([1.2, 1.2], rel=0.005)
    assert b["pitch_ratio"] == pytest.approx([1.15, 1.15], rel=0.005)
    assert b["winding_turns"] == pytest.approx(-2.25 / 2.3, abs=1e-6)
    assert b["bundled_fraction"] == 1.0 and b["handedness"] == [-1, -1]
    assert s["torsion"]["mean_um^-1"][1] == pytest.approx(-0.9)
    assert s["steady_state"] is True and s["second_half_motor_turns"] == pytest.approx(6.0)
    assert main(["summary", str(pull)]) == 0
    out = capsys.readouterr().out
    assert "mode       pull" in out and "speed      -20.000 um/s" in out
    assert "radius x[1.2, 1.2], pitch x[1.15, 1.15]" in out       # 3 digits, not 17


def test_bad_input_exits_2(tmp_path, capsys):
    assert main(["summary", str(tmp_path)]) == 2
    assert "no run.h5" in capsys.readouterr().err
    assert main(["figures", str(tmp_path / "missing")]) == 2
    assert "no such run" in capsys.readouterr().err
    d = sy.write_mode_run(tmp_path / "two", "push", t_end=1e-3, n_frames=2)
    assert main(["summary", str(d), "--json"]) == 2
    assert "2 complete trajectory frame(s)" in capsys.readouterr().err
    assert main(["nonsense"]) == 2
    p = subprocess.run([sys.executable, "-m", "postprocess", "summary", str(tmp_path)],
                       capture_output=True, text=True, cwd=ROOT)
    assert p.returncode == 2 and "postprocess: error:" in p.stderr


def test_figures_without_snapshot(pull, tmp_path, capsys, assert_drawn):
    out = tmp_path / "figs"
    assert main(["figures", str(pull), "--out", str(out), "--no-snapshot"]) == 0
    for name in ("kinematics", "trajectory", "bundle", "energies", "torsion_kymograph",
                 "tracers"):
        assert_drawn(out / f"{name}.png")


def _gl_works() -> bool:
    code = ("import pyvista as pv; pv.OFF_SCREEN = True; p = pv.Plotter(off_screen=True, "
            "window_size=(64, 64)); p.add_mesh(pv.Sphere()); img = p.screenshot(); "
            "print('ok' if img.std() > 0 else 'blank')")
    try:
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=60)
    except subprocess.TimeoutExpired:
        return False
    return p.returncode == 0 and "ok" in p.stdout


def test_snapshot_rendered_off_screen(pull, tmp_path):
    import matplotlib.image as mpimg
    from postprocess.figures import write_figures
    # the renderer runs in a child process, so a missing GL stack cannot crash this one; the
    # GL probe runs only when rendering failed, to tell "no GL here" (skip) from a bug (fail)
    written, notes = write_figures(pull, tmp_path, snapshot=True, movie_frames=3)
    if ("snapshot" not in written or "movie" not in written) and not _gl_works():
        pytest.skip("no working off-screen GL stack for VTK")
    assert "snapshot" in written and "movie" in written, notes
    img = mpimg.imread(written["snapshot"])
    assert img.shape[:2] == (700, 1000)
    assert img[..., :3].std() > 0.05            # not a blank image
    from PIL import Image
    gif = Image.open(written["movie"])
    assert gif.n_frames == 3 and gif.size == (640, 480)
    frames = []
    for k in range(3):
        gif.seek(k)
        frames.append(np.asarray(gif.convert("RGB"), dtype=float))
    assert np.abs(frames[2] - frames[0]).mean() > 0.1   # the flagella move between frames


def test_real_tiny_run_agrees_with_the_driver_summary(tmp_path, capsys):
    case = tmp_path / "case"
    case.mkdir()
    (case / "case.toml").write_text(TINY)
    assert ibsolver_main(["run", str(case)]) == 0
    out = case / "output"
    ref = json.loads((out / "summary.json").read_text())
    capsys.readouterr()
    assert main(["summary", str(out), "--json"]) == 0
    s = json.loads(capsys.readouterr().out)
    # one definition (ibsolver.kinematics) for summary.json and postprocess: the same numbers
    assert s["speed_um_per_s"] == pytest.approx(ref["speed_um_per_s"], rel=1e-13)
    assert s["motor_rate_hz"] == pytest.approx(ref["motor_rate_hz"], rel=1e-13)
    assert s["body_rate_hz"] == pytest.approx(ref["body_rate_hz"], rel=1e-13)
    assert s["n_frames"] == 13 and s["mode"] == "transient"     # 13 frames, << 10 turns
    assert "turns" in s["mode_reason"]
    E = np.array([[e[k] for k in ("bending", "twist", "shear", "stretch")]
                  for e in s["energy"]["per_flagellum"]])
    assert np.all(E >= 0) and E[:, :2].sum() > 10 * E[:, 2:].sum()   # bending+twist dominate
    assert main(["figures", str(out), "--no-snapshot"]) == 0
    assert (out / "figures" / "tracers.png").is_file()


def test_modes_table_over_several_runs(pull, tmp_path, capsys):
    push = sy.write_mode_run(tmp_path / "push", "push", t_end=0.08, n_frames=81)
    csv = tmp_path / "modes.csv"
    assert main(["modes", str(pull), str(push), "--csv", str(csv)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split("\t")[2] for line in out] == ["pull", "push"]
    import csv as _csv
    rows = list(_csv.DictReader(csv.open()))
    assert [r["mode"] for r in rows] == ["pull", "push"]
    assert float(rows[1]["speed_um_per_s"]) == pytest.approx(25.0, rel=1e-3)
    assert main(["modes", str(pull), str(tmp_path / "none")]) == 2
    assert capsys.readouterr().out.splitlines()[1].split("\t")[2] == "error"


def test_summary_until_restricts_to_an_episode(pull, capsys):
    assert main(["summary", str(pull), "--json"]) == 0
    full = json.loads(capsys.readouterr().out)
    T = 0.5 * full["t_end"]
    assert main(["summary", str(pull), "--json", "--until", str(T)]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["t_end"] <= T and s["window"]["t1"] <= T < full["window"]["t1"]
    assert s["n_frames"] < full["n_frames"]
    assert s["speed_um_per_s"] == pytest.approx(-20.0, rel=1e-9)   # the synthetic run is steady
    # ... but its first half is too short to say so: 3 motor turns in its second half, not 5
    assert s["steady_state"] is False and s["second_half_motor_turns"] == pytest.approx(3.0)
    assert main(["summary", str(pull), "--until", str(T)]) == 0
    out = capsys.readouterr().out
    assert "speed      none: too short for a steady state" in out and "um/s" not in out, out
    assert main(["summary", str(pull), "--json", "--since", str(T)]) == 0
    late = json.loads(capsys.readouterr().out)
    assert late["window"]["t0"] >= T and late["t_end"] == full["t_end"]
    assert late["n_frames"] + s["n_frames"] in (full["n_frames"], full["n_frames"] + 1)
    assert main(["summary", str(pull), "--until", "-1"]) == 2
    assert "frame(s) in t = [None, -1.0] s" in capsys.readouterr().err


def test_plot_functions_return_figures_and_leave_matplotlib_alone(pull, tmp_path):
    """Each plot function returns a Figure (drawn into a caller's SubFigure if given), does not
    switch the backend or touch pyplot's current figure; write_figures takes --format."""
    import matplotlib
    from matplotlib.figure import Figure

    from postprocess import figures as F
    from postprocess.data import load_run
    backend = matplotlib.get_backend()
    run = load_run(pull)
    for fn in (F.plot_kinematics, F.plot_trajectory, F.plot_bundle, F.plot_energies,
               F.plot_torsion):
        fig = fn(run)
        assert isinstance(fig, Figure) and fig.axes, fn.__name__
    outer = Figure(figsize=(10, 6), layout="constrained")
    left, right = outer.subfigures(1, 2)
    assert F.plot_kinematics(run, left) is left and F.plot_bundle(run, right) is right
    assert len(outer.axes) == 3 + 4
    # into the caller's Axes: one grid holding three figures' panels, nothing else added
    mine = Figure(figsize=(12, 8), layout="constrained")
    ax = mine.subplots(3, 3)
    assert F.plot_kinematics(run, ax=ax[:, 0]) is mine
    assert F.plot_trajectory(run, ax=ax[0]) is mine
    assert run.tracers is not None and F.plot_tracers(run, ax=ax[1, 1:]) is mine
    assert all(a.has_data() for a in ax[:, 0]) and all(a.has_data() for a in ax[0])
    n_axes = len(mine.axes)
    with pytest.raises(ValueError, match="ax: plot_bundle draws 4 panel"):
        F.plot_bundle(run, ax=ax[2])
    assert len(mine.axes) == n_axes
    from postprocess.sweeps import mode_map_figure
    from postprocess.wall import topview_figure
    one = Figure()
    a1 = one.subplots()
    rows = [{"tau": [-0.002, -0.002], "mode": "push", "bundled": True}]
    assert mode_map_figure(rows, ax=a1) is one and len(one.axes) == 1 and a1.collections
    two = Figure(layout="constrained")
    b = two.subplots(1, 2)
    t = np.linspace(0, 1e-3, 11)
    C = np.c_[np.cos(t * 1e3), np.sin(t * 1e3), 2 + t]
    assert topview_figure(t, C, 0.0, ax=b) is two and b[1].lines
    assert isinstance(topview_figure(t, C, 0.0), Figure)
    assert matplotlib.get_backend() == backend
    for fmt in ("pdf", "svg"):
        written, _ = F.write_figures(pull, tmp_path / fmt, snapshot=False, fmt=fmt)
        assert all(p.suffix == f".{fmt}" and p.stat().st_size > 1000 for p in written.values())
    with pytest.raises(ValueError, match="format 'gif'"):
        F.write_figures(pull, tmp_path / "x", snapshot=False, fmt="gif")
