"""Sweep analysis: linear fits recover a known slope; the mode map is drawn mirrored."""
import numpy as np
import pytest

from postprocess.sweeps import draw_mode_map, linear_fits


def rows_linear(slope=-8000.0, noise=0.0):
    rng = np.random.default_rng(0)
    rows = []
    for tau in (-0.004, -0.003, -0.002, -0.001, 0.001, 0.002, 0.003, 0.004):
        v = slope * abs(tau) * (1 if tau < 0 else -0.5) + noise * rng.normal()
        rows.append({"tau": [tau, tau], "speed_um_per_s": v, "motor_rate_hz": [7e4 * tau, 7e4 * tau],
                     "body_rate_hz": -2e4 * tau, "mode": "push" if tau < 0 else "pull"})
    rows.append({"tau": [-0.002, 0.002], "speed_um_per_s": 0.0, "motor_rate_hz": [1, 1],
                 "body_rate_hz": 0.0, "mode": "repelling"})   # not an equal-torque run: ignored
    return rows


def test_fits_recover_slopes_and_r2():
    f = linear_fits(rows_linear())
    assert f["push"]["speed_um_per_s"]["slope"] == pytest.approx(-8000.0, rel=1e-12)
    assert f["pull"]["speed_um_per_s"]["slope"] == pytest.approx(4000.0, rel=1e-12)
    assert f["push"]["motor_rate_hz"]["slope"] == pytest.approx(7e4, rel=1e-12)
    assert f["push"]["speed_um_per_s"]["r2"] == pytest.approx(1.0, abs=1e-12)
    assert f["push"]["speed_um_per_s"]["n"] == 4
    noisy = linear_fits(rows_linear(noise=3.0))
    assert 0.5 < noisy["push"]["speed_um_per_s"]["r2"] < 1.0


def test_mode_map_png(tmp_path, assert_drawn):
    p = draw_mode_map(rows_linear(), tmp_path / "map.png")
    assert_drawn(p)


def test_mode_map_markers_mirror_and_visible_transients():
    """Circles for bundled and squares for unbundled runs, each off-diagonal run drawn at
    (τ1, τ2) and (τ2, τ1), transient runs filled (not white on white), legend inside the figure."""
    from matplotlib.path import Path as MPath

    from postprocess.sweeps import mode_map_figure
    rows = [{"tau": [-0.004, -0.004], "mode": "push", "bundled": True},
            {"tau": [-0.004, 0.002], "mode": "repelling", "bundled": False},
            {"tau": [0.002, 0.004], "mode": "transient", "reason": "mode changes"}]
    fig = mode_map_figure(rows)
    ax = fig.axes[0]
    pts, kinds, faces = [], [], []
    for c in ax.collections:
        p = c.get_paths()[0]
        n = len(p.vertices)
        kinds.append("circle" if n > 10 else "square")   # the 'o' path has many vertices, 's' 5
        pts.append(tuple(np.round(c.get_offsets()[0], 6)))
        faces.append(tuple(c.get_facecolor()[0]))
        assert isinstance(p, MPath)
    assert sorted(pts) == sorted([(-0.004, -0.004), (-0.004, 0.002), (0.002, -0.004),
                                  (0.002, 0.004), (0.004, 0.002)])
    assert kinds[pts.index((-0.004, -0.004))] == "circle"
    assert kinds[pts.index((0.002, -0.004))] == "square"
    assert all(f[:3] != (1.0, 1.0, 1.0) for f in faces)       # nothing drawn white
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    FigureCanvasAgg(fig).draw()
    leg = ax.get_legend()
    assert leg is not None and "transient (no steady state)" in [t.get_text() for t in leg.get_texts()]
    renderer = fig.canvas.get_renderer()
    box = leg.get_window_extent(renderer)
    W, H = fig.get_size_inches() * fig.dpi
    assert box.x0 >= 0 and box.x1 <= W + 1 and box.y0 >= 0 and box.y1 <= H + 1


def test_speed_torque_figure_and_own_mode_fits(tmp_path, assert_drawn):
    """The Fig. 4 analogue is drawn (two panels, lines through the synthetic linear data); fits
    over the branch's own mode leave out a run of another mode and a branch with < 3 of its own."""
    from postprocess.sweeps import speed_torque_figure
    rows = rows_linear()
    rows[0]["mode"] = "overwhirling"                      # τ = −0.004: not push any more
    for r in rows[4:6]:
        r["mode"] = "cylindrical-enveloping"              # pull left with 2 of its own
    fig = speed_torque_figure(rows)
    assert len(fig.axes) == 2 and len(fig.axes[0].lines) == 2 and len(fig.axes[1].lines) == 4
    x, y = fig.axes[0].lines[0].get_data()               # push |U| = 8000 |τ|: through 0
    assert y[0] == pytest.approx(0.0, abs=1e-9) and y[1] == pytest.approx(8000 * x[1], rel=1e-9)
    fig.savefig(tmp_path / "st.png", dpi=80)
    assert_drawn(tmp_path / "st.png")
    own = linear_fits(rows, own_mode=True)
    assert own["push"]["speed_um_per_s"]["n"] == 3 and "pull" not in own
    assert linear_fits(rows)["push"]["speed_um_per_s"]["n"] == 4


def test_torque_table_runs_replace_the_sweeps_run_of_the_same_torques(tmp_path):
    """A run continued or rerun outside the sweep replaces the sweep's run of its torques."""
    from postprocess import synthetic as sy
    from postprocess.sweeps import torque_table
    sy.write_mode_run(tmp_path / "sweep" / "case_0000", "push")
    sy.write_mode_run(tmp_path / "sweep" / "case_0001", "pull")
    extra = sy.write_mode_run(tmp_path / "again", "push")
    rows = torque_table(tmp_path / "sweep")
    assert [r["dir"] for r in rows] == ["case_0000", "case_0001"]
    rows = torque_table(tmp_path / "sweep", (extra,))
    assert [r["dir"] for r in rows] == [str(extra), "case_0001"] and rows[0]["mode"] == "push"
    with pytest.raises(Exception, match="no run.h5"):
        torque_table(tmp_path / "sweep", (tmp_path / "missing",))
