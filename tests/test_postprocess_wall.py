"""Near-wall observables (postprocess/wall.py) on synthetic trajectories of known answer."""
import numpy as np
import pytest

from postprocess.wall import (curvature, fit_circle, heading_rate, height, near_wall_summary,
                              sense, swept_angle, tilt)


def circle_path(radius, turns, ccw, n=400, wobble=0.0, centre=(3.0, -2.0)):
    phi = np.linspace(0, 2 * np.pi * turns, n) * (1 if ccw else -1)
    x = centre[0] + radius * np.cos(phi)
    y = centre[1] + radius * np.sin(phi)
    # a small fast wobble (the helical wobble of a swimming body) on top
    w = wobble * np.sin(37 * np.linspace(0, 2 * np.pi * turns, n))
    return np.c_[x + w * np.cos(phi), y + w * np.sin(phi)]


@pytest.mark.parametrize("ccw", [True, False])
@pytest.mark.parametrize("wobble", [0.0, 0.05])
def test_circle_radius_sense_and_curvature(ccw, wobble):
    xy = circle_path(7.5, 0.6, ccw, wobble=wobble)
    c, r = fit_circle(xy)
    assert abs(r - 7.5) < 0.01 + 0.2 * wobble and np.allclose(c, [3.0, -2.0], atol=0.02 + wobble)
    assert sense(xy) == (1 if ccw else -1)
    assert abs(swept_angle(xy, c) - (1 if ccw else -1) * 0.6 * 2 * np.pi) < 0.01
    assert abs(curvature(xy) - (1 if ccw else -1) / 7.5) < (1e-6 + 0.05 * wobble) / 7.5


def test_straight_path_has_no_circle_and_no_sense():
    xy = np.c_[np.linspace(0, 10, 50), 0.5 * np.linspace(0, 10, 50)]
    with pytest.raises(ValueError, match="straight"):
        fit_circle(xy)
    assert sense(xy) == 0 and curvature(xy) == 0.0
    with pytest.raises(ValueError, match="xy"):
        fit_circle(xy[:2])


def test_height_tilt_and_summary():
    t = np.linspace(0, 1, 200)
    xy = circle_path(5.0, 0.5, False, n=200)
    z = 2.0 - 0.3 * t
    C = np.c_[xy, z]
    a = np.c_[np.cos(np.radians(10)) * np.ones(200), np.zeros(200), -np.sin(np.radians(10)) * np.ones(200)]
    assert np.allclose(height(C, -1.0), z + 1.0)
    assert np.allclose(np.degrees(tilt(a)), 10.0) and np.allclose(np.degrees(tilt(-a)), -10.0)
    s = near_wall_summary(t, C, a, 0.0)
    assert s["sense"] == -1 and abs(s["radius_um"] - 5.0) < 1e-6
    assert abs(s["height_um"]["rate_um_per_s"] + 0.3) < 1e-12 and abs(s["tilt_deg"]["mean"] - 10) < 1e-9


@pytest.mark.parametrize("ccw", [True, False])
def test_heading_rate_of_a_cell_circling_at_known_rate(ccw):
    """Axis tangent to a circle of radius 4 µm swum at 20 µm/s, plus a wobble of the axis."""
    t = np.linspace(0, 0.05, 300)
    Om = (1 if ccw else -1) * 20.0 / 4.0          # rad/s
    phi = Om * t + 0.1 * np.sin(2 * np.pi * 90 * t)
    axis = np.c_[np.cos(phi + np.pi / 2 * np.sign(Om)), np.sin(phi + np.pi / 2 * np.sign(Om)),
                 np.zeros_like(t)]
    assert abs(heading_rate(t, axis) - Om) < 0.02 * abs(Om)
    C = np.c_[4 * np.cos(Om * t), 4 * np.sin(Om * t), np.full_like(t, 2.0)]
    s = near_wall_summary(t, C, axis, 0.0)
    assert abs(s["radius_from_heading_um"] - 4.0) < 0.1 and s["sense"] == (1 if ccw else -1)


def test_cli_wall_on_a_synthetic_run(tmp_path, capsys, assert_drawn):
    """A run swimming straight up its axis (+z) at 20 µm/s: height rate 20, tilt −90° (away
    from the wall), no in-plane turning; a run without a wall needs --z0."""
    import json

    from postprocess import synthetic as sy
    from postprocess.__main__ import main
    run = sy.write_run(tmp_path / "r", sy.SHAPES["push"][0], t_end=0.02, n_frames=21,
                       tau=[-0.0025, -0.0025], motor_hz=[-100, -100], speed=20.0)
    assert main(["wall", str(run)]) == 2
    assert "no [fluid] wall" in capsys.readouterr().err
    assert main(["wall", str(run), "--z0", "-1.0", "--out", str(tmp_path / "f")]) == 0
    s = json.loads(capsys.readouterr().out)
    assert abs(s["height_um"]["rate_um_per_s"] - 20.0) < 1e-6
    assert abs(s["tilt_deg"]["mean"] + 90.0) < 1e-6 and s["z0_um"] == -1.0
    assert_drawn(tmp_path / "f" / "wall_topview.png")
