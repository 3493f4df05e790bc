"""Mode classifier: every mode on a synthetic run that shows it, the transient rules, each
criterion's threshold acting, and the decision list on hand-made features."""
import pytest

from postprocess import synthetic as sy
from postprocess.data import load_run
from postprocess.modes import MODES, Thresholds, classify, decide


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("modes")
    return {m: load_run(sy.write_mode_run(d / m, m)) for m in sy.SHAPES}


def test_the_eleven_labels():
    assert set(sy.SHAPES) == set(MODES) and len(MODES) == 11


@pytest.mark.parametrize("mode", sorted(sy.SHAPES))
def test_each_synthetic_mode_is_recognised(runs, mode):
    c = classify(runs[mode])
    assert c["mode"] == mode, (c["reason"], c["features"])
    if mode != "transient":
        assert c["halves"] == [mode, mode]


def test_features_of_the_modes(runs):
    f = {m: classify(r)["features"] for m, r in runs.items()}
    assert f["pull"]["bundled_fraction"] == 1.0 and f["push"]["bundled_fraction"] == 1.0
    for m in ("repelling", "cylindrical-enveloping", "irregular", "semi-wrapping"):
        assert f[m]["bundled_fraction"] == 0.0
    assert f["jamming"]["motor_rate_hz"] == pytest.approx([0.0, 0.0], abs=1e-9)
    assert f["pull"]["speed_um_per_s"] == pytest.approx(-20.0)    # flagella-first
    assert f["push"]["speed_um_per_s"] == pytest.approx(25.0)     # body-first
    assert f["overwhirling"]["bundle_tilt_deg"] == pytest.approx(76.0, abs=2.0)
    assert f["wrapping"]["wrap_fraction"] == pytest.approx([31 / 41] * 2, abs=1e-9)
    assert f["folding"]["wrap_fraction"] == pytest.approx([31 / 41] * 2, abs=1e-9)
    # beside the body both; coiled around it (0.42 turns of the synthetic coil) or not (the
    # folded helix's own turns about its axis move the azimuth by < asin(R/ρ) = 0.054 turns)
    assert f["wrapping"]["coil_turns"] == pytest.approx([0.42] * 2, abs=0.01)
    assert max(f["folding"]["coil_turns"]) < 0.06
    assert f["cylindrical-enveloping"]["torque_ratio"] == pytest.approx(0.125)
    assert f["repelling"]["direction"] == [1, -1]
    assert f["irregular"]["buckled"] == [False, True]
    assert f["transient"]["bundled_fraction"] == pytest.approx(0.5, abs=0.1)


@pytest.mark.parametrize("mode,change,expect", [
    ("push", {"bundle_separation": 1.0}, "cylindrical-enveloping"),   # not bundled any more
    ("push", {"align_tilt_deg": 0.5}, "overwhirling"),                # CCW bundle off the axis
    ("pull", {"bundle_separation": 1.0}, "cylindrical-enveloping"),
    ("overwhirling", {"align_tilt_deg": 80.0}, "push"),               # counted as aligned
    ("wrapping", {"wrapped_fraction": 0.8}, "wrapping"),              # buckled CW: still
    ("wrapping", {"coil_turns": 0.5}, "folding"),                     # not coiled enough
    ("folding", {"coil_turns": 0.01}, "wrapping"),
    ("folding", {"wrapped_fraction": 0.8}, "overwhirling"),           # buckled CCW bundle
    ("semi-wrapping", {"wrapped_fraction": 0.8}, "irregular"),        # nobody wrapped
    ("irregular", {"buckle_tilt_deg": 120.0}, "cylindrical-enveloping"),
    ("repelling", {"weak_torque_ratio": 1.01}, "cylindrical-enveloping"),
    ("cylindrical-enveloping", {"weak_torque_ratio": 0.1}, "cylindrical-enveloping"),
    ("jamming", {"stall_rate_hz": 0.0}, "transient"),   # not stalled: 0 turns < MIN_TURNS
    ("push", {"stall_rate_hz": 300.0}, "jamming"),
    ("repelling", {"irregular_tilt_std_deg": 1.0}, "irregular"),       # tilt std 2.1 deg
])
def test_each_threshold_acts(runs, mode, change, expect):
    assert classify(runs[mode], th=Thresholds(**change))["mode"] == expect


def test_transient_rules(tmp_path):
    few = load_run(sy.write_mode_run(tmp_path / "few", "push", t_end=0.02, n_frames=6))
    c = classify(few)
    assert c["mode"] == "transient" and "only 6 frames" in c["reason"]
    short = load_run(sy.write_mode_run(tmp_path / "short", "push", t_end=0.02, n_frames=41))
    c = classify(short)          # 4 turns at 200 Hz < MIN_TURNS = 10
    assert c["mode"] == "transient" and "4 turns" in c["reason"]
    jam = load_run(sy.write_mode_run(tmp_path / "jam", "jamming", t_end=0.005, n_frames=21))
    c = classify(jam)            # stalled, but only for 5 ms < MIN_STALL_S
    assert c["mode"] == "transient" and "stalled" in c["reason"]
    coarse = load_run(sy.write_mode_run(tmp_path / "coarse", "push", t_end=0.08, n_frames=25))
    c = classify(coarse)         # 0.67 motor turns per frame: aliased, said so
    assert any("aliased" in n for n in c["notes"])


def _f(**kw):
    base = {"direction": [1, 1], "stalled": [False, False], "bundled": False,
            "wrapped": [False, False], "aligned": True, "buckled": [False, False],
            "erratic": False, "torque_ratio": 1.0}
    base.update(kw)
    base.setdefault("coiled", list(base["wrapped"]))      # wrapped flagella coil, unless given
    d = base["direction"]                       # travel as pull / push would, unless given
    base.setdefault("speed_um_per_s", -10.0 if all(x > 0 for x in d) else
                    10.0 if all(x < 0 for x in d) else 0.0)
    return base


@pytest.mark.parametrize("kw,expect", [
    ({"stalled": [True, True], "direction": [-1, -1]}, "jamming"),
    ({"stalled": [True, False]}, "cylindrical-enveloping"),
    ({"bundled": True}, "pull"),
    ({"bundled": True, "direction": [-1, -1]}, "push"),
    ({"bundled": True, "direction": [1, -1]}, "irregular"),
    ({"bundled": True, "speed_um_per_s": 2.0}, "irregular"),          # CW bundle drifting body-first
    ({"bundled": True, "direction": [-1, -1], "speed_um_per_s": -1.0}, "irregular"),
    ({"bundled": True, "aligned": False, "direction": [1, -1]}, "irregular"),
    ({"bundled": True, "aligned": False}, "wrapping"),
    ({"bundled": True, "aligned": False, "direction": [-1, -1]}, "overwhirling"),
    ({"bundled": True, "wrapped": [True, False], "direction": [-1, -1]}, "wrapping"),
    ({"bundled": True, "wrapped": [True, True], "coiled": [False, False],
      "direction": [-1, -1]}, "folding"),
    ({"bundled": True, "wrapped": [True, True], "coiled": [True, False]}, "wrapping"),
    ({"wrapped": [True, False]}, "semi-wrapping"),
    ({"wrapped": [True, True]}, "wrapping"),
    ({"wrapped": [True, True], "coiled": [False, False]}, "folding"),
    ({"buckled": [False, True]}, "irregular"),
    ({"erratic": True}, "irregular"),
    ({"direction": [1, -1]}, "repelling"),
    ({"direction": [1, -1], "torque_ratio": 0.1}, "cylindrical-enveloping"),
    ({"direction": [1, 0], "torque_ratio": 0.0}, "cylindrical-enveloping"),
    ({"direction": [-1, -1, -1], "stalled": [False] * 3, "wrapped": [True, True, False],
      "buckled": [False] * 3}, "semi-wrapping"),
])
def test_decision_list(kw, expect):
    assert decide(_f(**kw))[0] == expect


def test_one_flagellum_is_its_own_bundle_and_three_bundle_together(tmp_path):
    import numpy as np

    one = sy.write_run(tmp_path / "one", lambda t: sy.SHAPES["push"][0](t)[:1], t_end=0.08,
                       n_frames=81, tau=(-2.5e-3,), motor_hz=(-200.0,), body_hz=30.0,
                       speed=25.0)
    assert classify(load_run(one))["mode"] == "push"

    def three(t):  # the pull pair plus a copy of flagellum 1 shifted by 0.05 um
        Y = sy.SHAPES["pull"][0](t)
        return np.concatenate([Y, Y[:1] + [0.05, 0.0, 0.0]])
    d = sy.write_run(tmp_path / "three", three, t_end=0.08, n_frames=81, tau=(2.5e-3,) * 3,
                     motor_hz=(150.0,) * 3, body_hz=-20.0, speed=-20.0)
    c = classify(load_run(d))
    assert c["mode"] == "pull" and c["features"]["direction"] == [1, 1, 1]


def test_bundle_groups_are_the_connected_groups_of_the_contact_graph():
    from postprocess.modes import bundle_groups
    # pairs of 5: (0,1) (0,2) (0,3) (0,4) (1,2) (1,3) (1,4) (2,3) (2,4) (3,4)
    c = [False] * 10
    c[0] = c[8] = True                       # 0-1 and 2-4: two pairs, 3 free
    assert bundle_groups(c, 5) == [[0, 1], [2, 4], [3]]
    c[4] = True                              # 1-2 joins them: a chain is one bundle
    assert bundle_groups(c, 5) == [[0, 1, 2, 4], [3]]
    assert bundle_groups([True], 2) == [[0, 1]] and bundle_groups([False], 2) == [[0], [1]]
    assert bundle_groups([], 1) == [[0]]
    with pytest.raises(ValueError, match="in_contact"):
        bundle_groups([True, False], 3)


def test_two_flagella_bundles_as_before(runs):
    """n = 2: the pair is one bundle exactly when the old all-pairs criterion said bundled."""
    for m, r in runs.items():
        f = classify(r)["features"]
        if f is None:
            continue
        assert f["bundled"] == (f["bundled_fraction"] >= Thresholds().bundled_fraction), m
        assert (f["bundles"], f["free"]) == (([[0, 1]], []) if f["bundled"] else ([], [0, 1])), m
    assert classify(runs["push"])["features"]["n_bundles"] == 1
    assert classify(runs["cylindrical-enveloping"])["features"]["n_bundles"] == 0


@pytest.mark.parametrize("groups, bundles, free, mode", [
    ([[0, 1, 2, 3, 4]], [[0, 1, 2, 3, 4]], [], "pull"),
    ([[0, 2, 4], [1], [3]], [[0, 2, 4]], [1, 3], "cylindrical-enveloping"),
    ([[0, 1], [2, 3], [4]], [[0, 1], [2, 3]], [4], "cylindrical-enveloping"),
    ([[0], [1], [2], [3], [4]], [], [0, 1, 2, 3, 4], "cylindrical-enveloping"),
])
def test_five_flagella_bundles_and_free_flagella(tmp_path, groups, bundles, free, mode):
    """A tuft of five CW flagella behind the body, grouped into twisted bundles several helix
    radii apart: the classifier finds each bundle's members; only a bundle of all five is pull."""
    d = sy.write_run(tmp_path / "tuft", sy.tuft_shape(groups), t_end=0.08, n_frames=81,
                     tau=(2.5e-3,) * 5, motor_hz=(150.0,) * 5, body_hz=-20.0, speed=-20.0)
    c = classify(load_run(d))
    f = c["features"]
    assert (f["bundles"], f["free"], f["n_bundles"]) == (bundles, free, len(bundles)), f
    assert c["mode"] == mode, c["reason"]
