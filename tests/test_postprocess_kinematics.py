"""postprocess kinematics, energies and torsion on synthetic runs with known answers."""
import numpy as np
import pytest

from postprocess import kinematics as kin
from postprocess import synthetic as sy
from postprocess.data import RunError, load_run
from postprocess.energies import energy_means, energy_series, torsion_kymograph


@pytest.fixture(scope="module")
def push(tmp_path_factory):
    return load_run(sy.write_mode_run(tmp_path_factory.mktemp("push"), "push"))


@pytest.fixture(scope="module")
def turn(tmp_path_factory):
    return load_run(sy.write_turn_run(tmp_path_factory.mktemp("turn"), angle_deg=90.0))


def test_window_means_recover_prescribed_rates(push):
    # push: speed +25 um/s body-first, motors -200 Hz (CCW), body +30 Hz about R e_z
    i0 = kin.window(push)
    w = kin.window_means(push, i0)
    assert w["speed_um_per_s"] == pytest.approx(25.0, rel=1e-9)
    assert w["motor_rate_hz"] == pytest.approx([-200.0, -200.0], rel=1e-9)
    assert w["body_rate_hz"] == pytest.approx(30.0, rel=1e-9)
    assert w["motor_torque"] == pytest.approx([-2.5e-3, -2.5e-3])
    # the window is the last 5 motor turns (at most half the run)
    assert w["duration_s"] == pytest.approx(5 / 200.0, abs=1.01 * (push.t[1] - push.t[0]))


def test_time_series_are_constant_for_steady_synthetic_motion(push):
    _, V, sp = kin.axial_velocity(push)
    assert np.allclose(sp, 25.0, rtol=1e-9)
    assert np.allclose(np.linalg.norm(V, axis=1), 25.0, rtol=1e-9)
    _, r = kin.motor_rates(push)
    assert np.allclose(r, -200.0, rtol=1e-9)
    _, wb = kin.body_rates(push)
    assert np.allclose(wb, 30.0, rtol=1e-9)
    assert kin.max_turn_per_frame(push) == pytest.approx(200.0 * (push.t[1] - push.t[0]))
    tr = kin.trajectory(push)
    assert tr["path_length"][-1] == pytest.approx(25.0 * push.t[-1], rel=1e-9)


def test_turning_angle_between_episodes(turn):
    T = turn.t[-1]
    a = kin.turning_angle(turn, (0.0, T / 3), (2 * T / 3, T))
    assert a == pytest.approx(90.0, abs=1e-6)
    b = kin.turning_angle(turn, (0.0, T / 3), (2 * T / 3, T), use="axis")
    assert b == pytest.approx(90.0, abs=1e-6)
    assert kin.turning_angle(turn, (0.0, T / 6), (T / 6, T / 3)) == pytest.approx(0.0, abs=1e-5)
    with pytest.raises(ValueError):
        kin.turning_angle(turn, (0.0, T / 3), (2 * T / 3, T), use="velocity")


def test_turning_angle_from_the_cli(turn, capsys):
    from postprocess.__main__ import main
    import json
    T = turn.t[-1]
    assert main(["summary", str(turn.path.parent), "--json", "--turn", "0", str(T / 3),
                 str(2 * T / 3), str(T)]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["turning_angle_deg"]["displacement"] == pytest.approx(90.0, abs=1e-6)
    assert main(["summary", str(turn.path.parent), "--turn", "1", "2", "3", "4"]) == 2
    assert "no frames" in capsys.readouterr().err


def test_energies_and_torsion(push):
    e = energy_series(push)
    assert e["per_flagellum"].shape == (push.n_frames, 2, 4)
    assert np.allclose(e["total"], e["per_flagellum"].sum(axis=(1, 2)))
    m = energy_means(push, kin.window(push))
    # bending 1.4e-3 and twist 1.5e-3 (+-10 % at 200 Hz, whole periods in a 5-turn window)
    assert m["per_flagellum"][0]["bending"] == pytest.approx(1.4e-3, rel=2e-3)
    assert m["per_flagellum"][0]["twist"] == pytest.approx(1.5e-3, rel=2e-3)
    assert m["per_flagellum"][1]["bending"] == pytest.approx(0.8 * 1.4e-3, rel=2e-3)
    assert m["total"]["total"] == pytest.approx(1.8 * (1.4e-3 + 1.5e-3 + 2e-6 + 1e-7), rel=2e-3)
    # total of flagellum 0: 2.9021e-3 + 1e-5 sin(...): std / mean = 1e-5 / sqrt(2) / 2.9021e-3
    assert m["relative_fluctuation"][0] == pytest.approx(1e-5 / np.sqrt(2) / 2.9021e-3, rel=0.05)
    k = torsion_kymograph(push, 1)
    assert k["omega"].shape == (push.n_frames, sy.M - 1)
    assert k["s"][0] == pytest.approx(0.05) and k["s"][-1] == pytest.approx(4.15)
    assert np.allclose(k["omega"], -0.9)
    with pytest.raises(RunError):
        torsion_kymograph(push, 2)


def test_load_run_errors(tmp_path):
    with pytest.raises(RunError, match="no run.h5"):
        load_run(tmp_path)
    with pytest.raises(RunError, match="no such run"):
        load_run(tmp_path / "nothing")
    (tmp_path / "run.h5").write_text("not hdf5")
    with pytest.raises(RunError, match="not a readable HDF5"):
        load_run(tmp_path)
    d = sy.write_mode_run(tmp_path / "short", "push", t_end=1e-4, n_frames=2)
    with pytest.raises(RunError, match="2 complete trajectory frame"):
        load_run(d)
