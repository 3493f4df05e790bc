"""Malformed swimmer case files: each gives one clear message naming the field, exit code 2,
and no output directory (issue 4). Plus a property-based fuzz of the loader."""
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from ibsolver.casefile import CaseError
from ibsolver.cli import main
from ibsolver.runner import load_case_data

HEAD = '[case]\ntype = "swimmer"\n'

# name -> (case text after the [case] table, fragment the message must contain)
MALFORMED = {
    "unknown top table": ("[swimer]\nn_flagella = 2\n", "unknown table(s) for a swimmer case: swimer"),
    "unknown swimmer key": ("[swimmer]\nn_flagela = 2\n", "n_flagela"),
    "unknown body key": ("[swimmer.body]\nradus = 0.4\n", "radus"),
    "unknown flagellum key": ("[swimmer.flagellum]\npich = 2.0\n", "pich"),
    "unknown fluid key": ("[fluid]\nviscosity = 1e-6\n", "viscosity"),
    "unknown integrator key": ("[integrator]\nstep = 1e-6\n", "step"),
    "unknown run key": ("[run]\ntend = 0.1\n", "[run] tend: unknown key (did you mean 't_end'?)"),
    "unknown output key": ("[output]\ntrajectory = 1e-4\n", "[output] trajectory: unknown key"),
    "unknown field key": ("[output.field]\nshap = [3, 1, 3]\n", "[output.field] shap: unknown key (did you mean 'shape'?)"),
    "unknown tracer key": ("[output.tracers]\ncount = [2, 2]\n", "[output.tracers] count: unknown key"),
    "negative bending modulus": ("[swimmer.flagellum]\nbend_filament = -3.5e-3\n",
                                 "[swimmer.flagellum] bend_filament: must be a positive number"),
    "zero twist modulus": ("[swimmer.flagellum]\ntwist_hook = 0.0\n", "twist_hook"),
    "negative stretch modulus": ("[swimmer.flagellum]\nstretch = -0.8\n", "stretch"),
    "flagellum eps zero": ("[swimmer.flagellum]\neps = 0.0\n", "eps"),
    "body eps negative": ("[swimmer.body]\neps = -0.1\n", "eps"),
    "capsule too short": ("[swimmer.body]\nlength = 0.8\nradius = 0.45\n", "length"),
    "handedness 0": ("[swimmer.flagellum]\nhandedness = 0\n", "handedness"),
    "too few segments": ("[swimmer.flagellum]\nhook_length = 0.0\nfilament_length = 0.1\nds = 0.05\n", "segments"),
    "attachment angle 95": ("[swimmer.attachment]\npolar_angle_deg = 95.0\n", "polar_angle_deg"),
    "beta negative": ("[swimmer.attachment]\nbeta = -1.0\n", "beta"),
    "placement unknown": ("[swimmer.attachment]\nplacement = 'hex'\n",
                          "[swimmer.attachment] placement"),
    "tuft of eight": ("[swimmer]\nn_flagella = 8\n[swimmer.attachment]\nplacement = 'tuft'\n",
                      "[swimmer.attachment] placement: 'tuft': n_flagella"),
    "tuft spacing too large": ("[swimmer]\nn_flagella = 5\n[swimmer.attachment]\n"
                               "placement = 'tuft'\nbase_spacing = 1.0\n", "base_spacing"),
    "bases collide": ("[swimmer]\nn_flagella = 5\n[swimmer.attachment]\npolar_angle_deg = 2.0\n",
                      "[swimmer.attachment] polar_angle_deg: with placement 'ring'"),
    "motor count mismatch": ("[swimmer]\nn_flagella = 2\nmotors = [-0.0025]\n", "motors"),
    "motor not a number": ("[swimmer]\nmotors = 'fast'\n", "[swimmer] motors = 'fast': expected a torque"),
    "motor schedule kind": ("[swimmer]\nmotors = [{kind = 'wobble', tau = 1.0}, -0.0025]\n", "wobble"),
    "n_flagella text": ("[swimmer]\nn_flagella = 'two'\n", "n_flagella"),
    "repulsion range negative": ("[swimmer.repulsion]\nrange = -0.1\n", "range"),
    "viscosity negative": ("[fluid]\nmu = -1.0e-6\n", "mu"),
    "unknown solver": ("[fluid]\nsolver = 'lattice-boltzmann'\n", "[fluid] solver: 'lattice-boltzmann' is unknown"),
    "integrator method": ("[integrator]\nmethod = 'rk4'\n", "method"),
    "dt negative": ("[integrator]\ndt = -1.0e-6\n", "dt"),
    "dt longer than run": ("[integrator]\ndt = 1.0e-3\n[run]\nt_end = 1.0e-4\n", "longer than [run] t_end"),
    "rkc stages zero": ("[integrator]\nstages = 0\n", "stages"),
    "t_end zero": ("[run]\nt_end = 0.0\n", "[run] t_end: must be a positive number, got 0.0"),
    "t_end text": ("[run]\nt_end = 'long'\n", "[run] t_end: must be a positive number, got 'long'"),
    "checkpoint_every float": ("[output]\ncheckpoint_every = 10.5\n", "[output] checkpoint_every: must be an integer >= 1"),
    "max_stretch 2": ("[output]\nmax_stretch = 2.0\n", "[output] max_stretch: must lie in (0, 1), got 2.0"),
    "field shape short": ("[output.field]\nshape = [3, 3]\n", "[output.field] shape: expected a list of 3 numbers"),
    "field shape zero": ("[output.field]\nshape = [3, 0, 3]\n", "[output.field] shape: counts must be >= 1"),
    "tracers counts text": ("[output.tracers]\ncounts = ['a', 'b']\n", "[output.tracers] counts: expected 2 whole numbers"),
    "vtk not bool": ("[output]\nvtk = 1\n", "[output] vtk: expected true or false, got 1"),
    "body a number": ("[swimmer]\nbody = 3\n", "[swimmer.body]: expected a table"),
    "fluid option unknown": ("[fluid]\nsolver = 'stokeslet'\noptions = {box = 3.0}\n",
                             "[fluid.options] box: not a setting of the 'stokeslet' solver"),
    # per-backend tables (issue 12): every table given is checked, used or not
    "unused backend table, unknown key": ("[fluid]\nsolver = 'stokeslet'\n[fluid.mac]\nbox = 8.0\nnn = 16\n",
                                          "[fluid.mac] nn: not a setting of the 'mac' solver (did you mean 'n'?)"),
    "backend table not a table": ("[fluid]\nfft = 3\n", "[fluid] fft: expected a table"),
    "options beside the selected table": ("[fluid]\nsolver = 'fft'\noptions = {box = 8.0, n = 16}\n"
                                          "[fluid.fft]\nbox = 8.0\nn = 16\n",
                                          "[fluid] options: given together with [fluid.fft]"),
    "kernel the backend cannot do": ("[fluid]\nkernel = 'peskin4'\n",
                                     "[fluid] kernel: 'peskin4' is not available with solver 'stokeslet'"),
    "kernel unknown": ("[fluid]\nsolver = 'fft'\nkernel = 'peskin5'\n[fluid.fft]\nbox = 8.0\nn = 16\n",
                       "[fluid] kernel: 'peskin5' is unknown"),
    "kernel in a backend table": ("[fluid]\nsolver = 'fft'\n[fluid.fft]\nbox = 8.0\nn = 16\nkernel = 'blob'\n",
                                  "[fluid.fft] kernel: the regularization is [fluid] kernel"),
    "kernel twice": ("[fluid]\nsolver = 'mac'\nkernel = 'blob'\n[fluid.options]\nbox = 8.0\nn = 16\n"
                     "kernel = 'peskin4'\n", "given both as [fluid] kernel and in [fluid.options]"),
    "eps in a backend table": ("[fluid]\n[fluid.fft]\neps = 0.1\n", "[fluid.fft] eps: the blob width is the swimmer's"),
    "wall in a backend table": ("[fluid]\n[fluid.stokeslet]\nwall = 0.0\n", "[fluid.stokeslet] wall: the plane wall is [fluid] wall"),
    "blob on the mac grid with walls": ("[fluid]\nsolver = 'mac'\n[fluid.mac]\nbox = 8.0\nn = 16\nwalls = 'z'\n",
                                        "kernel: 'blob' on the MAC grid is for the periodic box only"),
    # issue 13: non-finite, boolean, fractional, overflowing and misplaced values
    "hook_length inf": ("[swimmer.flagellum]\nhook_length = inf\n", "[swimmer.flagellum] hook_length"),
    "filament_length nan": ("[swimmer.flagellum]\nfilament_length = nan\n", "[swimmer.flagellum] filament_length"),
    "azimuth nan": ("[swimmer.attachment]\nazimuth0_deg = nan\n", "[swimmer.attachment] azimuth0_deg"),
    "azimuth inf": ("[swimmer.attachment]\nazimuth0_deg = -inf\n", "[swimmer.attachment] azimuth0_deg"),
    "polar angle nan": ("[swimmer.attachment]\npolar_angle_deg = nan\n", "polar_angle_deg"),
    "n_flagella zero": ("[swimmer]\nn_flagella = 0\nmotors = []\n", "[swimmer] n_flagella"),
    "n_flagella boolean": ("[swimmer]\nn_flagella = true\nmotors = [-0.0025]\n", "[swimmer] n_flagella"),
    "handedness boolean": ("[swimmer.flagellum]\nhandedness = true\n", "[swimmer.flagellum] handedness"),
    "order boolean": ("[integrator]\norder = true\n", "[integrator] order"),
    "body_skip boolean": ("[swimmer.repulsion]\nbody_skip = true\n", "[swimmer.repulsion] body_skip"),
    "bending modulus boolean": ("[swimmer.flagellum]\nbend_hook = true\n", "[swimmer.flagellum] bend_hook"),
    "stages 1e8": ("[integrator]\nstages = 100000000\n", "[integrator] stages"),
    "repulsion strength inf": ("[swimmer.repulsion]\nstrength = inf\n", "[swimmer.repulsion] strength"),
    "helix radius 1e200": ("[swimmer.flagellum]\nhelix_radius = 1e200\n", "[swimmer.flagellum] helix_radius"),
    "flagellum eps 1e300": ("[swimmer.flagellum]\neps = 1e300\n", "[swimmer.flagellum] eps"),
    "body spacing above radius": ("[swimmer.body]\nspacing = 10.0\n", "[swimmer.body] spacing"),
    "string in a torque schedule": ("[swimmer]\nmotors = [{kind = 'constant', tau = 'x'}, -0.0025]\n",
                                    "[swimmer] motors[0]"),
    "array of swimmer tables": ("[[swimmer]]\nn_flagella = 2\n", "[swimmer]: expected a table"),
    "field every text": ("[output.field]\nevery = 'often'\n", "[output.field] every: must be a positive number"),
    "field shape fractional": ("[output.field]\nshape = [3.5, 1, 3]\n", "[output.field] shape: expected 3 whole numbers"),
    "field follow_body text": ("[output.field]\nfollow_body = 'yes'\n", "[output.field] follow_body: expected true or false"),
    "tracer counts fractional": ("[output.tracers]\ncounts = [2.5, 3]\n", "[output.tracers] counts: expected 2 whole numbers"),
    "fluid options not a table": ("[fluid]\noptions = [1, 2]\n", "[fluid] options"),
}


@pytest.mark.parametrize("name", sorted(MALFORMED))
def test_malformed_case(tmp_path, capsys, name):
    text, fragment = MALFORMED[name]
    case = tmp_path / "case"
    case.mkdir()
    (case / "case.toml").write_text(HEAD + text)
    assert main(["run", str(case)]) == 2
    err = capsys.readouterr().err
    assert "invalid case" in err and fragment in err, err
    assert err.count("\n") == 1, f"one message, got: {err!r}"
    assert not (case / "output").exists()


def test_there_are_at_least_30_malformed_cases():
    assert len(MALFORMED) >= 30


def test_valid_minimal_case_loads_with_defaults():
    mod, cfg = load_case_data(tomllib.loads(HEAD))
    assert cfg["params"].swimmer.n_flagella == 2
    assert cfg["run"]["t_end"] > 0 and cfg["output"].trajectory_every > 0


def test_an_integer_for_a_float_field_is_a_float_also_where_the_default_is_none():
    # ``range = 1`` is 1.0 µm (resolved.json then writes 1.0); an integer field stays an int
    _, cfg = load_case_data(tomllib.loads(
        HEAD + "\n[swimmer.repulsion]\nrange = 1\nbody_skip = 3\n"
        "[swimmer.attachment]\npolar_angle_deg = 60\n"))   # bases 1 range apart
    rep = cfg["params"].swimmer.repulsion
    assert type(rep.range) is float and rep.range == 1.0
    assert type(rep.body_skip) is int and rep.body_skip == 3


# Property-based fuzz: any TOML-representable junk in any table either loads or raises
# CaseError — never another exception, never executed.
scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
values = st.recursive(scalars.filter(lambda v: v is not None),
                      lambda inner: st.one_of(st.lists(inner, max_size=3),
                                              st.dictionaries(st.text(min_size=1, max_size=6), inner, max_size=3)),
                      max_leaves=6)
KEYS = {"swimmer": ["n_flagella", "motors", "body", "flagellum", "attachment", "repulsion", "x"],
        "fluid": ["solver", "mu", "kernel", "options", "fft", "mac", "stokeslet", "x"], "integrator": ["method", "dt", "stages", "damping"],
        "run": ["t_end", "summary_turns", "x"],
        "output": ["trajectory_every", "checkpoint_every", "max_stretch", "vtk", "field", "tracers"]}


@st.composite
def case_tables(draw):
    data = {"case": {"type": "swimmer"}}
    for table in draw(st.lists(st.sampled_from(sorted(KEYS)), max_size=3, unique=True)):
        data[table] = draw(st.dictionaries(st.sampled_from(KEYS[table]), values, max_size=3))
    return data


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case_tables())
def test_loader_fuzz_raises_only_case_errors(data):
    try:
        load_case_data(data)
    except CaseError as exc:
        assert str(exc)


def test_time_step_above_estimated_stability_limit_is_refused(tmp_path, capsys):
    """Forward Euler at 1e-4 s is far above this swimmer's limit: exit 2, no output; with
    check_stability = false it runs (and the health check stops the blow-up)."""
    from test_driver import TINY
    case = tmp_path / "case"
    case.mkdir()
    text = TINY.format(t_end=1.0e-3, ckpt=10, extra="").replace("dt = 1.0e-6", "dt = 1.0e-4") \
        .replace("trajectory_every = 2.0e-6", "trajectory_every = 1.0e-4")
    (case / "case.toml").write_text(text)
    assert main(["run", str(case)]) == 2
    err = capsys.readouterr().err
    assert "[integrator] dt = 0.0001 s exceeds the estimated stability limit of forward Euler" in err, err
    assert not (case / "output").exists()
    (case / "case.toml").write_text(text.replace("[run]\n", "[run]\ncheck_stability = false\n"))
    assert main(["run", str(case)]) == 1
    err = capsys.readouterr().err
    assert "runaway stretch" in err or "non-finite" in err, err


def test_stability_estimate_matches_measured_forward_euler_limits():
    """|λ|max by power iteration vs the measured forward-Euler limits of docs/stability.md
    (rod, ds = 0.05 µm: ε = 2ds stable at 1.14e−7, unstable at 1.71e−7; ε = 4ds: 8.6e−7 / 1.3e−6)."""
    from ibsolver.params import IntegratorParams, SimulationParams
    from ibsolver.simulation import Simulation
    from ibsolver.stability import stable_dt
    fe = IntegratorParams(method="euler", dt=1e-7)
    for eps, lo, hi in ((0.1, 1.14e-7, 1.71e-7), (0.2, 8.6e-7, 1.30e-6)):
        sim = Simulation(SimulationParams.from_dict({"swimmer": {"flagellum": {"eps": eps}}}))
        est = stable_dt(sim, fe)
        assert lo * 0.9 < est.dt_max < hi * 1.1, (eps, est)
        assert est.spread < 0.02, est


@pytest.mark.parametrize("case_dir", sorted(p.parent.name for p in
                                            (Path(__file__).resolve().parent.parent / "cases")
                                            .glob("*/case.toml")))
def test_every_shipped_case_validates(case_dir):
    """The case directories in cases/ load, resolve and pass the pre-flight (stability) check."""
    from ibsolver.runner import load_case, preflight
    mod, cfg, _ = load_case(Path(__file__).resolve().parent.parent / "cases" / case_dir)
    preflight(mod, cfg)


def test_fluid_backend_tables_from_python():
    """Only the selected backend's table reaches make_solver (with the kernel); every table is
    checked; the Python name of a table's key and its case-file name."""
    from ibsolver.params import FluidParams, ParamError
    tables = {"mac": {"box": 8.0, "n": 16, "linear_solver": "fft"}, "fft": {"box": 6.0, "n": 24}}
    assert FluidParams(solver="mac", **tables).solver_settings() == dict(tables["mac"], kernel="blob")
    assert FluidParams(solver="fft", kernel="bkp6", **tables).solver_settings() == \
        dict(tables["fft"], kernel="bkp6")
    assert FluidParams(**tables).solver_settings() == {"kernel": "blob"}
    with pytest.raises(ParamError) as err:
        FluidParams(solver="fft", mac={"box": 8.0, "nn": 16})
    assert str(err.value).startswith("FluidParams.mac.nn: not a setting of the 'mac' solver")
    assert err.value.in_table().startswith("[fluid.mac] nn: not a setting of the 'mac' solver")
    with pytest.raises(ParamError, match=r"FluidParams.options.kernel: the regularization is "):
        FluidParams(solver="mac", options={"kernel": "peskin4", "box": 8.0, "n": 16})
