"""postprocess.bundle: helix fits, winding of the joining vector, separation, tilt, wrapping,
on analytic curves with known answers."""
import numpy as np
import pytest

from postprocess import synthetic as sy
from postprocess.bundle import fit_helix, frame_geometry, helix_axis, winding_number

BODY = {"length": sy.BODY_LENGTH, "radius": sy.BODY_RADIUS, "z_pole": -sy.BODY_LENGTH / 2}
J0, J1 = 2, 17   # filament_indices of the synthetic flagella (hook 0.2, ds 0.1, ramp 2/sqrt(2))


@pytest.mark.parametrize("radius,pitch,hand,n,axis", [
    (0.25, 2.0, -1, 40, (0, 0, -1.0)), (0.3, 2.3, -1, 12, (0.3, 0.2, -1.0)),
    (0.2, 1.5, 1, 25, (1.0, 0.0, 0.0)), (0.5, 4.0, -1, 8, (0.0, 1.0, 1.0))])
def test_fit_helix_is_exact_for_any_partial_turn(radius, pitch, hand, n, axis):
    P = sy.helix([0.1, -0.2, 0.3], axis, radius, pitch, 0.7, n, 0.09, handedness=hand,
                 ramp_c=None)
    f = fit_helix(P)
    assert f["radius"] == pytest.approx(radius, rel=1e-9)
    assert f["pitch"] == pytest.approx(pitch, rel=1e-9)
    assert f["handedness"] == hand
    assert f["turns"] == pytest.approx((n - 1) * 0.09 / pitch, rel=1e-9)
    a = helix_axis(P)
    assert abs(a @ np.asarray(axis) / np.linalg.norm(axis)) == pytest.approx(1.0, abs=1e-12)


def test_helix_axis_of_a_straight_line_is_its_direction():
    P = np.outer(np.arange(10.0), [0.0, 0.6, 0.8])
    assert np.allclose(helix_axis(P), [0.0, 0.6, 0.8])
    assert np.isnan(fit_helix(P[:5])["radius"])


def test_winding_twisted_pair_vs_phase_locked_pair():
    a = (0, 0, -1.0)
    P0 = sy.helix([0, 0, 0], a, 0.25, 2.0, 0.0, 40, 0.1, ramp_c=None)
    P1 = sy.helix([0, 0, 0], a, 0.25, 2.0, np.pi, 40, 0.1, ramp_c=None)
    # two left-handed helices twisted about a common axis: the joining vector turns once per
    # pitch, left-handed (negative) about the axis pointing from base to tip
    assert winding_number(P0, P1, a) == pytest.approx(-3.9 / 2.0, abs=1e-12)
    Q1 = P0 + np.array([0.6, 0.0, 0.0])          # side-by-side copy: phase-locked
    assert winding_number(P0, Q1, a) == pytest.approx(0.0, abs=1e-12)
    R0 = sy.helix([0, 0, 0], a, 0.25, 2.0, 0.0, 40, 0.1, handedness=1, ramp_c=None)
    R1 = sy.helix([0, 0, 0], a, 0.25, 2.0, np.pi, 40, 0.1, handedness=1, ramp_c=None)
    assert winding_number(R0, R1, a) == pytest.approx(+1.95, abs=1e-12)


@pytest.mark.parametrize("mode,bundled,tilt,wrap", [
    ("pull", True, (0, 10), (0, 0)), ("push", True, (0, 15), (0, 0)),
    ("wrapping", True, (150, 180), (31 / 41, 31 / 41)), ("overwhirling", True, (70, 82), (0, 0)),
    ("repelling", False, (32, 42), (0, 0)), ("cylindrical-enveloping", False, (10, 25), (0, 0)),
    ("semi-wrapping", False, None, (31 / 41, 0.0))])
def test_frame_geometry_of_the_mode_shapes(mode, bundled, tilt, wrap):
    Y = sy.SHAPES[mode][0](0.013)
    g = frame_geometry(Y, J0, J1, sy.HELIX_RADIUS, BODY)
    assert bool(g["separation"][0] < 3.0) == bundled
    if tilt is not None:
        assert all(tilt[0] <= x <= tilt[1] for x in g["tilt"]), g["tilt"]
    assert g["wrap"] == pytest.approx(list(wrap), abs=0.02)


def test_bundle_radius_and_pitch_relative_to_intrinsic():
    # pull pair: R 0.30, pitch 2.3 (larger than the intrinsic 0.25, 2.0); push: 0.24, 1.9
    g = frame_geometry(sy.SHAPES["pull"][0](0.01), J0, J1, sy.HELIX_RADIUS, BODY)
    assert g["radius"] == pytest.approx([0.30, 0.30], rel=0.005)   # ramp residue < 0.5 %
    assert g["pitch"] == pytest.approx([2.3, 2.3], rel=0.005)
    assert g["handedness"] == [-1, -1]
    # past the ramp (points 17.., z = 1.35 .. 3.6 um) the joining vector turns once per pitch
    assert g["winding"] == pytest.approx(-2.25 / 2.3, abs=1e-9)
    assert g["winding_per_um"] == pytest.approx(-1 / 2.3, rel=0.02)   # extent includes radius
    g = frame_geometry(sy.SHAPES["push"][0](0.01), J0, J1, sy.HELIX_RADIUS, BODY)
    assert g["radius"] == pytest.approx([0.24, 0.24], rel=0.005)
    assert g["pitch"] == pytest.approx([1.9, 1.9], rel=0.005)
    assert g["winding"] == pytest.approx(0.0, abs=1e-9)   # phase-locked copies
