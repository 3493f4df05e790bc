"""Rigid bodies of regularized Stokeslets against analytic answers (docs/verification.md Kernels)."""
import numpy as np
import pytest

from ibsolver.fluids.rigid import resistance_matrix, swim_with_prescribed_rotation

MU = 1.0e-6


def fibonacci_sphere(n, a):
    i = np.arange(n) + 0.5
    polar = np.arccos(1 - 2 * i / n)
    az = np.pi * (1 + 5 ** 0.5) * i
    return a * np.stack([np.cos(az) * np.sin(polar), np.sin(az) * np.sin(polar), np.cos(polar)], 1)


def test_sphere_drag_and_torque_converge_first_order():
    """Drag → 6πμaU, torque → 8πμa³Ω; −3.9 % at 200 points to −1.4 % at 1600 (ε = h/4), O(h)."""
    a = 1.0
    hs, drag, torque = [], [], []
    for n in (200, 400, 800, 1600):
        h = np.sqrt(4 * np.pi * a * a / n)
        Rm = resistance_matrix(fibonacci_sphere(n, a), np.zeros(3), 0.25 * h, MU)
        hs.append(h)
        drag.append(np.mean(np.diag(Rm)[:3]) / (6 * np.pi * MU * a) - 1)
        torque.append(np.mean(np.diag(Rm)[3:]) / (8 * np.pi * MU * a ** 3) - 1)
        # isotropy and no translation–rotation coupling for a sphere
        assert np.abs(Rm[:3, 3:]).max() < 2e-3 * Rm[0, 0] * a
    drag, torque = np.abs(drag), np.abs(torque)
    assert drag[0] < 0.045 and drag[-1] < 0.016, f"drag errors {drag}"
    assert torque[0] < 0.065 and torque[-1] < 0.024, f"torque errors {torque}"
    p_d = np.polyfit(np.log(hs), np.log(drag), 1)[0]
    p_t = np.polyfit(np.log(hs), np.log(torque), 1)[0]
    assert 0.8 < p_d < 1.2 and 0.8 < p_t < 1.2, f"observed orders: drag {p_d:.2f}, torque {p_t:.2f}"


def helix(R, lam, turns, ds, handedness):
    arc = turns * np.hypot(2 * np.pi * R, lam)
    phi = np.linspace(0, 2 * np.pi * turns, int(round(arc / ds)) + 1)
    return np.stack([R * np.cos(phi), handedness * R * np.sin(phi), lam * phi / (2 * np.pi)], 1), arc


def lighthill(R, lam, a):
    """Lighthill (1976) resistive-force coefficients for a helix of filament radius a."""
    theta = np.arctan(2 * np.pi * R / lam)
    q = 0.09 * lam / np.cos(theta)
    KN = 4 * np.pi * MU / (np.log(2 * q / a) + 0.5)
    KT = 2 * np.pi * MU / np.log(2 * q / a)
    return theta, KN, KT


@pytest.mark.parametrize("handedness", [-1, +1])
def test_rotating_helix_swims_like_resistive_force_theory(handedness):
    """Force-free rigid helix rotated about its axis: speed and torque vs Lighthill's RFT.

    Filament radius 0.61ε (a line of blobs). Direction: a left-handed helix rotated with ω about
    +z (counter-clockwise seen from behind, i.e. from +z) swims toward −z, away from the viewer.
    """
    R, lam, eps, omega = 0.25, 2.0, 0.05, 2 * np.pi * 100.0
    X, arc = helix(R, lam, 5, 0.025, handedness)
    res = swim_with_prescribed_rotation(X, X.mean(0), [0, 0, 1], omega, eps, MU)
    th, KN, KT = lighthill(R, lam, 0.61 * eps)
    s, c = np.sin(th), np.cos(th)
    U_rft = omega * R * s * c * (KN - KT) / (KT * c * c + KN * s * s)   # right-handed: +z
    assert np.sign(res["speed"]) == handedness, f"{handedness=}: speed {res['speed']:.3f} µm/s"
    err_u = abs(res["speed"]) / U_rft - 1
    assert abs(err_u) < 0.03, f"speed {res['speed']:.3f} vs RFT {U_rft:.3f} µm/s ({err_u:+.2%})"
    vt, vn = omega * R * s + U_rft * c, omega * R * c - U_rft * s
    L_rft = R * (KT * vt * s + KN * vn * c) * arc
    err_l = res["torque"] / L_rft - 1
    assert abs(err_l) < 0.04, f"torque {res['torque']:.3e} vs RFT {L_rft:.3e} ({err_l:+.2%})"
    # lateral drift of a finite helix is small next to the axial speed
    assert np.linalg.norm(res["U"][:2]) < 0.1 * abs(res["speed"])
