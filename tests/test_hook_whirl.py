"""benchmarks/hook_whirl.py's measures on a synthetic swimmer whose answers are known by
construction: a body translating along and spinning about its axis, each base triad tilted by
α off its attachment normal E and precessing about E at f (the kHz hook whirl it must detect),
the hook's last triad bent by β from the base."""
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


@pytest.fixture(scope="module")
def hook_whirl():
    sys.path.insert(0, str(BENCH))
    spec = importlib.util.spec_from_file_location("hook_whirl", BENCH / "hook_whirl.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def rot(axis, angle):
    """Rotation matrix about a unit axis (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def synthetic(f_whirl, alpha, beta, dt=2.5e-5, n=2000, U=20.0, f_body=50.0, j_hook=4):
    """t, C, R, D (rows of each triad = D^1, D^2, D^3), E for two flagella on a 10° ring."""
    t = dt * np.arange(n)
    E = np.array([[np.sin(np.radians(10)), 0, -np.cos(np.radians(10))],
                  [-np.sin(np.radians(10)), 0, -np.cos(np.radians(10))]])
    R = np.array([rot([0, 0, 1], 2 * np.pi * f_body * tk) for tk in t])
    C = np.outer(U * t, [0, 0, 1.0])
    D = np.zeros((n, 2, j_hook + 2, 3, 3))
    for i, e in enumerate(E):
        u = np.cross(e, [0, 1.0, 0])
        u /= np.linalg.norm(u)
        F0 = np.array([u, np.cross(e, u), e])             # rows: D^1, D^2, D^3 = E at rest
        for k, tk in enumerate(t):
            Q = rot(e, 2 * np.pi * f_whirl * tk) @ rot(u, alpha)   # tilt α, precess about E
            base = (Q @ F0.T).T                            # body-frame triad, rows directors
            bent = (rot(Q @ u, beta) @ base.T).T           # the hook's end: bent by β more
            D[k, i, :j_hook] = base @ R[k].T               # to the lab frame
            D[k, i, j_hook:] = bent @ R[k].T
    return t, C, R, D, E


def test_whirl_frequency_tilt_and_bend(hook_whirl):
    f, alpha, beta = 3000.0, np.radians(4.0), np.radians(15.0)
    t, C, R, D, E = synthetic(f, alpha, beta)
    m = hook_whirl.whirl_measures(t, C, R, D, E, 4, 0.0, t[-1])
    for n in range(2):
        assert abs(abs(m["transverse_peak"][n]["freq_hz"]) - f) <= 1.0 / t[-1]    # one bin
        assert m["tilt_deg_mean"][n] == pytest.approx(4.0, abs=1e-6)
        assert m["hook_bend_deg_mean"][n] == pytest.approx(np.degrees(beta), abs=1e-6)
        assert m["max_turns_per_sample"][n] == pytest.approx(f * 2.5e-5, rel=1e-6)
        assert abs(m["window"]["motor_rate_hz"][n]) == pytest.approx(f, rel=1e-3)
    assert m["window"]["speed_um_per_s"] == pytest.approx(20.0, rel=1e-6)
    assert abs(m["window"]["body_rate_hz"]) == pytest.approx(50.0, rel=1e-3)


def test_repeated_final_frame_is_dropped(hook_whirl):
    """A run file ends with the final state, which may repeat the last frame's time."""
    t, C, R, D, E = synthetic(1000.0, np.radians(2.0), 0.0, n=400)
    rep = lambda a: np.concatenate([a, a[-1:]])            # noqa: E731
    m = hook_whirl.whirl_measures(rep(t), rep(C), rep(R), rep(D), E, 4, 0.0, t[-1])
    assert m["sample_dt_s"] == pytest.approx(2.5e-5)
    assert abs(abs(m["transverse_peak"][0]["freq_hz"]) - 1000.0) <= 1.0 / t[-1]
