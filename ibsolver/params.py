"""Frozen, validated parameter dataclasses of the swimmer, the fluid and the time integrator.

Every default is defined once, next to its field, and explained in docs/parameters.md. Units:
g, um, s. Build from nested dicts (a case file's tables) with ``X.from_dict(d)``; an unknown key
raises ValueError naming it (and the nearest valid key).

    SimulationParams
      swimmer: SwimmerParams
        body: BodyParams
        flagellum: FlagellumParams      (all flagella identical)
        attachment: AttachmentParams
        repulsion: RepulsionConfig
        motors: tuple[TorqueSchedule, ...]   (one per flagellum)
      fluid: FluidParams
      integrator: IntegratorParams
"""
from __future__ import annotations

import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ibsolver.fluids.base import DEFAULT_KERNEL
from ibsolver.geometry import PLACEMENTS, attachment_layout, min_base_distance
from ibsolver.kinematics import SUMMARY_TURNS

__all__ = ["TorqueSchedule", "BodyParams", "FlagellumParams", "AttachmentParams", "RepulsionConfig",
           "SwimmerParams", "FluidParams", "IntegratorParams", "SimulationParams"]


#: the largest length or blob width a case may give [µm]: far beyond any micro-swimmer, far
#: below what overflows when squared and summed over markers
MAX_LENGTH_UM = 1.0e4


class ParamError(ValueError):
    """A parameter that fails validation: ``owner`` (the parameter class's name), ``field`` (None:
    the table as a whole) and ``why``. str() names it the Python way (``BodyParams.length: ...``);
    :meth:`in_table` the case-file way (``[swimmer.body] length: ...``)."""

    def __init__(self, owner: str, field: str | None, why: str, table: str | None = None) -> None:
        self.owner, self.field, self.why, self.table = owner, field, why, table
        super().__init__(f"{owner}{'.' + field if field else ''}: {why}")

    def in_table(self) -> str:
        """``table`` names a table without a class of its own here (``fluid.mac``)."""
        table = self.table or TABLE_OF.get(self.owner, self.owner)
        return f"[{table}]{' ' + self.field if self.field else ''}: {self.why}"


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _positive(obj: Any, *names: str) -> None:
    for n in names:
        v = getattr(obj, n)
        if not (_number(v) and v > 0):
            raise ParamError(type(obj).__name__, n, f"must be a positive number, got {v!r}")


def _length(obj: Any, *names: str, zero: bool = False) -> None:
    """Lengths [µm]: finite, positive (or >= 0 with ``zero``), at most MAX_LENGTH_UM."""
    for n in names:
        v = getattr(obj, n)
        if not (_number(v) and (v >= 0 if zero else v > 0) and v <= MAX_LENGTH_UM):
            raise ParamError(type(obj).__name__, n, f"must be a length "
                             f"{'>= 0' if zero else '> 0'} and at most {MAX_LENGTH_UM:g} µm, "
                             f"got {v!r}")


def _integer(obj: Any, name: str, allowed: str, ok) -> None:
    v = getattr(obj, name)
    if isinstance(v, bool) or not isinstance(v, int) or not ok(v):
        raise ParamError(type(obj).__name__, name, f"must be {allowed}, got {v!r}")


def _check_keys(cls: type, d: Mapping[str, Any]) -> None:
    if not isinstance(d, Mapping):
        raise ParamError(cls.__name__, None, f"expected a table (dict), got {type(d).__name__}")
    names = [f.name for f in dataclasses.fields(cls)]
    for k in d:
        if k not in names:
            near = difflib.get_close_matches(str(k), names, n=1)
            raise ParamError(cls.__name__, str(k), "unknown key"
                             + (f" (did you mean {near[0]!r}?)" if near else "")
                             + f"; valid keys: {', '.join(names)}")


class _FromDict:
    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None = None):
        """Build from a flat table; unknown keys raise ValueError naming them."""
        d = {} if d is None else d
        _check_keys(cls, d)
        # an integer given for a float field is that float (``range = 1`` is 1.0 µm), also
        # where the default is None: the annotation says what the field holds
        floats = {f.name for f in dataclasses.fields(cls)
                  if str(f.type).split("|")[0].strip() == "float"}
        return cls(**{k: (float(v) if isinstance(v, int) and not isinstance(v, bool)
                          and k in floats else v)
                      for k, v in d.items()})


@dataclass(frozen=True)
class BodyParams(_FromDict):
    """Rigid capsule body (docs/model.md §3).

    length, radius [um]: total length (cylinder + caps) and radius; spacing [um]: target surface
    marker spacing h_B; eps [um]: blob width of body markers; alpha [g s^-2]: penalty spring
    between the fluid and rigid copies."""

    length: float = 2.5
    radius: float = 0.45
    spacing: float = 0.1
    eps: float = 0.1
    alpha: float = 0.1

    def __post_init__(self) -> None:
        _length(self, "length", "radius", "spacing", "eps")
        _positive(self, "alpha")
        if self.length <= 2 * self.radius:
            raise ParamError("BodyParams", "length", f"must exceed 2 radius = {2 * self.radius}, got {self.length}")
        if self.spacing > self.radius:
            raise ParamError("BodyParams", "spacing", f"the marker spacing {self.spacing} µm must not "
                             f"exceed the body radius {self.radius} µm (the surface would not be "
                             "resolved)")


@dataclass(frozen=True)
class FlagellumParams(_FromDict):
    """One flagellum: hook + filament (docs/model.md §2, paper eq. 4).

    Lengths are arclengths [um]; helix_radius, pitch [um] of the intrinsic (and initial) helix;
    ramp_c [um^-2] of r(s) = R (1 - exp(-c (s - L_h)^2)); handedness -1 = left; ds [um]; eps [um];
    bend/twist moduli [g um^3 s^-2] for filament and hook; shear/stretch [g um s^-2];
    intrinsic: the rest strains kappa_i(s), "reference" (those of the discrete reference
    flagellum, ramp included, so that t = 0 is stress-free) or "step" (0 on the hook, the full
    helix's constant values on the whole filament: the model before 2026-12-17)."""

    hook_length: float = 0.2
    filament_length: float = 6.0
    helix_radius: float = 0.25
    pitch: float = 2.0
    ramp_c: float = 2.0
    handedness: int = -1
    ds: float = 0.05
    eps: float = 0.1
    bend_filament: float = 3.5e-3
    twist_filament: float = 3.5e-3
    bend_hook: float = 1.0e-3
    twist_hook: float = 3.5e-3
    shear: float = 0.8
    stretch: float = 0.8
    intrinsic: str = "reference"

    def __post_init__(self) -> None:
        if self.intrinsic not in ("reference", "step"):
            raise ParamError("FlagellumParams", "intrinsic", f"must be 'reference' or 'step', "
                             f"got {self.intrinsic!r}")
        _length(self, "filament_length", "helix_radius", "pitch", "ds", "eps")
        _length(self, "hook_length", zero=True)
        _positive(self, "ramp_c", "bend_filament", "twist_filament", "bend_hook", "twist_hook",
                  "shear", "stretch")
        _integer(self, "handedness", "+1 or -1", lambda v: v in (1, -1))
        if self.hook_length + self.filament_length < 4 * self.ds:
            raise ParamError("FlagellumParams", None, "need at least 4 segments (hook + filament >= 4 ds)")

    @property
    def n_points(self) -> int:
        return int(round((self.hook_length + self.filament_length) / self.ds)) + 1


@dataclass(frozen=True)
class AttachmentParams(_FromDict):
    """Where and how stiffly the flagella are attached (docs/model.md §4).

    placement: "ring" (all bases on one ring at polar_angle_deg, equal azimuth steps) or "tuft"
    (a polar tuft of up to 7, ibsolver.geometry.tuft_angles: no two bases closer than
    base_spacing [um], the ring at polar_angle_deg or further from the pole);
    polar_angle_deg: angle of the attachment normals from the body axis at the flagellated pole;
    azimuth0_deg: azimuth of flagellum 0 (the others at equal steps); beta [g s^-2], gamma
    [g um^2 s^-2]: position and orientation penalties."""

    polar_angle_deg: float = 10.0
    azimuth0_deg: float = 0.0
    beta: float = 1.0
    gamma: float = 0.05
    placement: str = "ring"
    base_spacing: float = 0.25

    def __post_init__(self) -> None:
        _positive(self, "beta", "gamma")
        if not _number(self.azimuth0_deg):
            raise ParamError("AttachmentParams", "azimuth0_deg", f"must be a finite angle [deg], got "
                             f"{self.azimuth0_deg!r}")
        if not (_number(self.polar_angle_deg) and 0 <= self.polar_angle_deg < 90):
            raise ParamError("AttachmentParams", "polar_angle_deg", f"must lie in [0, 90), got {self.polar_angle_deg}")
        if self.placement not in PLACEMENTS:
            raise ParamError("AttachmentParams", "placement", f"one of {', '.join(map(repr, PLACEMENTS))}, "
                             f"got {self.placement!r}")
        _length(self, "base_spacing")


#: The repulsion range D in blob widths of the flagellum when a case does not give it: a line of
#: blobs of width ε acts as a filament of radius ≈ 0.61 ε (docs/model.md §1), so two touch at
#: ≈ 1.22 ε; 1.2 keeps the range the default swimmer has always had (0.12 µm at ε = 0.1 µm) and
#: makes a thicker model flagellum (the coarse swimmer's ε = 0.2 µm) repel at its own thickness.
REPULSION_RANGE_PER_EPS = 1.2


@dataclass(frozen=True)
class RepulsionConfig(_FromDict):
    """Steric repulsion (docs/model.md §5): strength [g um s^-2] = pair force at contact,
    range [um] = D (None: REPULSION_RANGE_PER_EPS × the flagellum's ε, set by SwimmerParams);
    same-flagellum pairs closer than ``range`` along the arc are skipped; body_skip first
    points (s <= body_skip ds, the paper's L' = 5 ds) do not feel the body."""

    strength: float = 5.0e-3
    range: float | None = None
    body_skip: int = 5

    def __post_init__(self) -> None:
        if not (_number(self.strength) and self.strength >= 0):
            raise ParamError("RepulsionConfig", "strength", f"must be >= 0 and finite, got {self.strength!r}")
        if self.range is not None:
            _length(self, "range")
        _integer(self, "body_skip", "an integer >= 0", lambda v: v >= 0)


# A motor's schedule is the value of [swimmer] motors: configuration, so it is defined here and
# params imports nothing from structures/ (docs/architecture.md, the layers).
@dataclass(frozen=True)
class TorqueSchedule:
    """A piecewise-linear motor torque tau(t), constant before the first and after the last knot.

    Attributes
    ----------
    times : tuple of float
        Knot times [s], non-decreasing (a repeated time makes a jump, e.g. an instant reversal).
    values : tuple of float
        tau at the knots [g um^2 s^-2].

    Build it with :meth:`constant`, :meth:`ramp`, :meth:`reversal`, :meth:`pause` or directly
    from knots (any protocol: pull -> overwhirl -> push is a list of knots).
    """

    times: tuple[float, ...]
    values: tuple[float, ...]

    def __post_init__(self) -> None:
        t = tuple(float(v) for v in self.times)
        v = tuple(float(x) for x in self.values)
        object.__setattr__(self, "times", t)
        object.__setattr__(self, "values", v)
        if len(t) == 0 or len(t) != len(v):
            raise ValueError(f"times/values: need equal, non-zero lengths, got {len(t)} and {len(v)}")
        if not all(np.isfinite(t)) or not all(np.isfinite(v)):
            raise ValueError("times/values: non-finite entries")
        if any(b < a for a, b in zip(t, t[1:])):
            raise ValueError(f"times: must be non-decreasing, got {t}")

    def __call__(self, t: float) -> float:
        """tau at time t [s]; at a jump the value after the jump."""
        ts, vs = self.times, self.values
        if t >= ts[-1]:
            return vs[-1]
        if t < ts[0]:
            return vs[0]
        k = int(np.searchsorted(ts, t, side="right"))  # ts[k-1] <= t < ts[k]
        t0, t1, v0, v1 = ts[k - 1], ts[k], vs[k - 1], vs[k]
        return v0 + (v1 - v0) * (t - t0) / (t1 - t0)

    @classmethod
    def constant(cls, tau: float) -> "TorqueSchedule":
        return cls((0.0,), (tau,))

    @classmethod
    def ramp(cls, tau0: float, tau1: float, t0: float, t1: float) -> "TorqueSchedule":
        """tau0 until t0, linear to tau1 at t1, tau1 after."""
        return cls((t0, t1), (tau0, tau1))

    @classmethod
    def reversal(cls, tau: float, t_switch: float, duration: float = 0.0) -> "TorqueSchedule":
        """tau until t_switch, then linearly (over ``duration``; 0 = a jump) to -tau."""
        return cls((t_switch, t_switch + duration), (tau, -tau))

    @classmethod
    def pause(cls, tau: float, t_start: float, t_end: float, ramp: float = 0.0) -> "TorqueSchedule":
        """tau, zero on [t_start, t_end] (reached over ``ramp`` on each side), tau again."""
        return cls((t_start - ramp, t_start, t_end, t_end + ramp), (tau, 0.0, 0.0, tau))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | float) -> "TorqueSchedule":
        """From a number (constant) or {"times": [...], "values": [...]} / {"kind": ..., ...}.

        kinds: "constant" (tau), "ramp" (tau0, tau1, t0, t1), "reversal" (tau, t_switch,
        duration), "pause" (tau, t_start, t_end, ramp), "knots" (times, values).
        """
        if isinstance(d, (int, float)):
            return cls.constant(float(d))
        d = dict(d)
        kind = d.pop("kind", "knots")
        makers = {"constant": cls.constant, "ramp": cls.ramp, "reversal": cls.reversal,
                  "pause": cls.pause, "knots": cls}
        if kind not in makers:
            raise ValueError(f"motor schedule kind: unknown {kind!r}; known: {sorted(makers)}")
        try:
            return makers[kind](**d)
        except TypeError as exc:
            raise ValueError(f"motor schedule {kind!r}: {exc}") from None


#: the default swimmer: two flagella, each motor at the paper's push torque [g µm² s⁻²]
#: (CCW seen from the distal end; Park et al. 2024)
N_FLAGELLA = 2
MOTOR_TORQUE = -0.0025


@dataclass(frozen=True)
class SwimmerParams:
    """The whole swimmer: body, n_flagella identical flagella, attachment, repulsion, motors.

    motors: one TorqueSchedule per flagellum (tau [g um^2 s^-2]; tau < 0 CCW push).
    position [um], orientation (the body axis e_z, body-first, any length) and roll [deg] place
    the swimmer at t = 0: body rotation R = rotation_taking(e_z, orientation) · R_z(roll),
    centre C = position (initial_pose)."""

    body: BodyParams = field(default_factory=BodyParams)
    flagellum: FlagellumParams = field(default_factory=FlagellumParams)
    n_flagella: int = N_FLAGELLA
    attachment: AttachmentParams = field(default_factory=AttachmentParams)
    repulsion: RepulsionConfig = field(default_factory=RepulsionConfig)
    motors: tuple[TorqueSchedule, ...] = (TorqueSchedule.constant(MOTOR_TORQUE),) * N_FLAGELLA
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    orientation: tuple[float, float, float] = (0.0, 0.0, 1.0)
    roll: float = 0.0

    def __post_init__(self) -> None:
        # >= 0 here (a bare body serves the integrator's tests); a case file needs >= 1
        _integer(self, "n_flagella", "an integer >= 0", lambda v: v >= 0)
        if self.repulsion.range is None:          # tied to the filament's thickness
            object.__setattr__(self, "repulsion", dataclasses.replace(
                self.repulsion, range=REPULSION_RANGE_PER_EPS * self.flagellum.eps))
        for name in ("position", "orientation"):
            v = getattr(self, name)
            if (not isinstance(v, (list, tuple)) or len(v) != 3 or not all(map(_number, v))
                    or max(abs(x) for x in v) > MAX_LENGTH_UM):
                raise ParamError("SwimmerParams", name, f"expected 3 numbers of at most "
                                 f"{MAX_LENGTH_UM:g} in size, got {v!r}")
            object.__setattr__(self, name, tuple(float(x) for x in v))
        if math.hypot(*self.orientation) < 1e-12:
            raise ParamError("SwimmerParams", "orientation", "the body axis must not be zero, "
                             f"got {self.orientation!r}")
        if not (_number(self.roll) and abs(self.roll) <= 360.0):
            raise ParamError("SwimmerParams", "roll", f"degrees in [-360, 360], got {self.roll!r}")
        motors = tuple(self.motors)
        object.__setattr__(self, "motors", motors)
        if len(motors) != self.n_flagella:
            raise ParamError("SwimmerParams", "motors", f"need one schedule per flagellum "
                             f"({self.n_flagella}), got {len(motors)}")
        if not all(isinstance(m, TorqueSchedule) for m in motors):
            raise ParamError("SwimmerParams", "motors", "entries must be TorqueSchedule")
        self._check_bases()

    def _check_bases(self) -> None:
        """Refuse bases that collide: two closer than half the repulsion range start deep inside
        each other's repulsion (the pair force above half its contact value) at the motors."""
        if self.n_flagella == 0:
            return
        a, b = self.attachment, self.body
        try:
            Y, _ = attachment_layout(b.length, b.radius, self.n_flagella, placement=a.placement,
                                     polar_angle_deg=a.polar_angle_deg,
                                     azimuth0_deg=a.azimuth0_deg, base_spacing=a.base_spacing)
        except ValueError as exc:
            raise ParamError("AttachmentParams", "placement", f"{a.placement!r}: {exc}") from None
        d, lim = min_base_distance(Y), 0.5 * self.repulsion.range
        if d < lim:
            name = "polar_angle_deg" if a.placement == "ring" else "base_spacing"
            raise ParamError(
                "AttachmentParams", name, f"with placement {a.placement!r}, polar_angle_deg "
                f"{a.polar_angle_deg} and {self.n_flagella} flagella two bases are {d:.3g} µm "
                f"apart, closer than half the repulsion range ({lim:.3g} µm): they collide; "
                "use placement = 'tuft' or a larger polar_angle_deg")

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None = None) -> "SwimmerParams":
        """Nested tables body/flagellum/attachment/repulsion, n_flagella (1 to 1000 from a table:
        a case file always describes a swimmer), and motors: a list (one
        entry per flagellum; a number = constant torque, or a schedule table, see
        TorqueSchedule.from_dict) or a single entry used for every flagellum."""
        d = {} if d is None else d
        _check_keys(cls, d)
        n = d.get("n_flagella", N_FLAGELLA)
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 1000:   # a swimmer
            raise ParamError("SwimmerParams", "n_flagella", f"must be an integer from 1 to 1000, got {n!r}")
        motors = d.get("motors", MOTOR_TORQUE)
        if isinstance(motors, (int, float, Mapping)):
            motors = [motors] * n
        if not isinstance(motors, (list, tuple)):
            raise ParamError("SwimmerParams", "motors", f"expected a torque, a schedule table or a "
                             f"list of those, got {type(motors).__name__}")
        built = []
        for i, m in enumerate(motors):
            try:
                built.append(m if isinstance(m, TorqueSchedule) else TorqueSchedule.from_dict(m))
            except (ValueError, TypeError) as exc:
                raise ParamError("SwimmerParams", f"motors[{i}]", str(exc)) from None
        return cls(body=BodyParams.from_dict(d.get("body")),
                   flagellum=FlagellumParams.from_dict(d.get("flagellum")),
                   n_flagella=n,
                   attachment=AttachmentParams.from_dict(d.get("attachment")),
                   repulsion=RepulsionConfig.from_dict(d.get("repulsion")),
                   motors=tuple(built),
                   **{k: d[k] for k in ("position", "orientation", "roll") if k in d})


#: the fluid backends a case can select; each may have its own table [fluid.<name>]
FLUID_BACKENDS = ("stokeslet", "fft", "mac")

# where a setting a backend table may not hold is given instead (ibsolver.fluids.base.CASE_LEVEL)
_CASE_LEVEL_HINT = {
    "eps": "the blob width is the swimmer's ([swimmer.body] eps, [swimmer.flagellum] eps), "
           "the same on every backend",
    "kernel": "the regularization is [fluid] kernel, the same on every backend",
    "wall": "the plane wall is [fluid] wall",
}


@dataclass(frozen=True)
class FluidParams(_FromDict):
    """solver: registry name of the fluid backend; mu [g um^-1 s^-1]; kernel: the
    regularization, the same on every backend ("blob": the regularized Stokeslet of the
    swimmer's eps; an IB kernel such as "peskin4" only on the grid backends); wall: None (free
    space) or the height z0 [um] of a no-slip plane z = z0 below the swimmer (Stokeslet backend
    only; docs/wall.md); stokeslet, fft, mac: each backend's own settings (its [fluid.<name>]
    table; only the selected one is used, every one given is checked); options: the selected
    backend's settings under the older name [fluid.options] (not together with its own table)."""

    solver: str = "stokeslet"
    mu: float = 1.0e-6
    kernel: str = DEFAULT_KERNEL
    wall: float | None = None
    stokeslet: Mapping[str, Any] | None = None
    fft: Mapping[str, Any] | None = None
    mac: Mapping[str, Any] | None = None
    options: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None = None) -> "FluidParams":
        """As every table, but a [fluid.options] table of an older case may hold kernel and
        wall: they are taken as [fluid] kernel and wall (given in both places: an error)."""
        d = {} if d is None else d
        _check_keys(cls, d)
        d = dict(d)
        opts = d.get("options")
        if isinstance(opts, Mapping):
            for k in ("kernel", "wall"):
                if k in opts:
                    if k in d:
                        raise ParamError("FluidParams", k, f"given both as [fluid] {k} and in "
                                         f"[fluid.options]; give it once, as [fluid] {k}")
                    d[k] = opts[k]
            d["options"] = {k: v for k, v in opts.items() if k not in ("kernel", "wall")}
        return super().from_dict(d)

    def __post_init__(self) -> None:
        _positive(self, "mu")
        if not isinstance(self.solver, str) or self.solver not in FLUID_BACKENDS:
            near = difflib.get_close_matches(str(self.solver), FLUID_BACKENDS, n=1)
            raise ParamError("FluidParams", "solver", f"{self.solver!r} is unknown"
                             + (f" (did you mean {near[0]!r}?)" if near else "")
                             + f"; known: {', '.join(FLUID_BACKENDS)}")
        for name in FLUID_BACKENDS + ("options",):
            self._check_table(name)
        if self.options and getattr(self, self.solver) is not None:
            raise ParamError("FluidParams", "options", f"given together with [fluid.{self.solver}]:"
                             f" the {self.solver!r} solver's settings go in one table, "
                             f"[fluid.{self.solver}] ([fluid.options] is its older name)")
        self._check_kernel()
        if self.wall is not None:
            if not (_number(self.wall) and abs(self.wall) <= MAX_LENGTH_UM):
                raise ParamError("FluidParams", "wall", f"must be the height z0 of the wall, a number "
                                 f"of at most {MAX_LENGTH_UM:g} µm in size, got {self.wall!r}")
            if self.solver != "stokeslet":
                raise ParamError("FluidParams", "wall", f"only the 'stokeslet' solver has a plane wall "
                                 f"(solver = {self.solver!r}; the mac grid has walls = 'z')")

    def _check_table(self, name: str) -> None:
        """A backend table (or [fluid.options], for the selected backend): a table, safe
        (_check_fluid_options), every key a setting of its backend (the nearest named)."""
        table = getattr(self, name)
        if table is None or (name == "options" and isinstance(table, Mapping) and not table):
            return
        where, backend = f"fluid.{name}", self.solver if name == "options" else name
        if not isinstance(table, Mapping):
            raise ParamError("FluidParams", name, f"expected a table of {backend!r} solver "
                             f"settings, [{where}], got {table!r}")
        _check_fluid_options(table, name)
        from ibsolver.fluids.base import case_setting_names
        names = case_setting_names(backend)
        for key in table:
            if key in names:
                continue
            near = difflib.get_close_matches(str(key), names, n=1)
            why = (_CASE_LEVEL_HINT[key] if key in _CASE_LEVEL_HINT else
                   f"not a setting of the {backend!r} solver"
                   + (f" (did you mean {near[0]!r}?)" if near else ""))
            raise ParamError(f"FluidParams.{name}", str(key), f"{why}; its settings: "
                             f"{', '.join(names) or 'none'}", table=where)

    def _check_kernel(self) -> None:
        from ibsolver.fluids.base import settings_class
        ok = settings_class(self.solver).KERNELS
        if not isinstance(self.kernel, str) or self.kernel not in ok:
            known = sorted({k for b in FLUID_BACKENDS for k in settings_class(b).KERNELS})
            why = (f"{self.kernel!r} is not available with solver {self.solver!r} (it takes "
                   f"{', '.join(ok)})" if self.kernel in known else
                   f"{self.kernel!r} is unknown; known: {', '.join(known)}")
            raise ParamError("FluidParams", "kernel", why)

    @property
    def settings_table(self) -> str:
        """The table the selected backend's settings come from, for messages."""
        return "fluid.options" if self.options else f"fluid.{self.solver}"

    def backend_settings(self) -> dict[str, Any]:
        """The selected backend's own settings: its table, or the older [fluid.options]."""
        return dict(self.options or getattr(self, self.solver) or {})

    def solver_settings(self) -> dict[str, Any]:
        """The keyword settings of make_solver besides mu and eps: the selected backend's own,
        the kernel, and the wall when there is one."""
        s = dict(self.backend_settings(), kernel=self.kernel)
        return s if self.wall is None else dict(s, wall=self.wall)


def _control_chars(where: str, v: Any, depth: int = 0) -> None:
    """Refuse control characters (newlines included) in any key or string of ``v``."""
    if depth > 8:
        raise ValueError(f"{where}: nested too deeply")
    if isinstance(v, str):
        if any(ord(c) < 32 or ord(c) == 127 for c in v):
            raise ValueError(f"{where} = {v!r}: control characters (newlines included) are "
                             "not allowed")
    elif isinstance(v, Mapping):
        for k, x in v.items():
            _control_chars(f"{where}.{k!r}" if isinstance(k, str) else where, k, depth + 1)
            _control_chars(f"{where}.{k}", x, depth + 1)
    elif isinstance(v, (list, tuple)):
        for i, x in enumerate(v):
            _control_chars(f"{where}[{i}]", x, depth + 1)


def _check_fluid_options(options: Mapping[str, Any], name: str) -> None:
    """A table of solver settings, [fluid.<name>]: no control characters anywhere, and PETSc
    options only of the families that choose solvers and tolerances (no viewers, monitors or
    files; ibsolver/fluids/petsc_options.py), before any solver is built."""
    from ibsolver.fluids.petsc_options import check_case_petsc_options, check_case_prefix
    _control_chars(f"[fluid] {name}", options)
    if "petsc" in options:
        check_case_petsc_options(options["petsc"], f"[fluid.{name}.petsc]")
    if "prefix" in options:
        check_case_prefix(options["prefix"], f"[fluid.{name}] prefix")


@dataclass(frozen=True)
class IntegratorParams(_FromDict):
    """method: "imex" (Rosenbrock-W with the local stiffness implicit; ibsolver/implicit.py),
    "euler" (forward Euler, the reference) or "rkc" (damped first-order Runge-Kutta-Chebyshev);
    dt [s]; stages s and damping eta of RKC (stability interval ~ (2 - 4 eta / 3) s^2 times
    forward Euler's). imex: order 2 = ROS2 (two fluid solves per step), 1 = linearly implicit
    Euler (one), 3 = ROS34PW2 (four); jacobian: "local" (the flagella's exact Jacobian) or "model" (Gauss-Newton
    stiffness); max_displacement [ds], max_rotation [rad], max_strain_change: a step moving a
    flagellar point, turning a triad or changing a segment's length (relative to ds) further
    is halved; near_xi [um]: width of the near-field split that couples
    the body markers near the flagella to them implicitly (0: no coupling); body_coupling:
    "none" or "full" (every body marker coupled to the flagella in W); coupling_interval [s]:
    how long the body-mediated term of W is kept with "full" (0: rebuilt every step)."""

    method: str = "rkc"
    dt: float = 5.0e-6
    stages: int = 10
    damping: float = 0.3
    order: int = 2
    max_displacement: float = 1.0
    max_rotation: float = 0.3
    max_strain_change: float = 0.05
    jacobian: str = "local"
    near_xi: float = 0.0
    body_coupling: str = "none"
    coupling_interval: float = 1.0e-4

    def __post_init__(self) -> None:
        if self.method not in ("euler", "rkc", "imex"):
            raise ParamError("IntegratorParams", "method", f"'imex', 'euler' or 'rkc', got {self.method!r}")
        _positive(self, "dt", "max_displacement", "max_rotation", "max_strain_change")
        _integer(self, "stages", "an integer from 1 to 1000", lambda v: 1 <= v <= 1000)
        if not (_number(self.damping) and 0 <= self.damping < 1):
            raise ParamError("IntegratorParams", "damping", f"must lie in [0, 1), got {self.damping!r}")
        if self.jacobian not in ("local", "model"):
            raise ParamError("IntegratorParams", "jacobian", f"'local' or 'model', got {self.jacobian!r}")
        _integer(self, "order", "1, 2 or 3 (imex)", lambda v: v in (1, 2, 3))
        if not (_number(self.near_xi) and 0 <= self.near_xi < 10):
            raise ParamError("IntegratorParams", "near_xi", f"a width in [0, 10) um, got {self.near_xi!r}")
        if self.body_coupling not in ("none", "full"):
            raise ParamError("IntegratorParams", "body_coupling",
                             f"'none' or 'full', got {self.body_coupling!r}")
        if not (_number(self.coupling_interval) and 0 <= self.coupling_interval <= 1e-3):
            raise ParamError("IntegratorParams", "coupling_interval",
                             f"a time in [0, 1e-3] s, got {self.coupling_interval!r}")
        if self.body_coupling == "full" and self.near_xi > 0:
            raise ParamError("IntegratorParams", "near_xi", "must be 0 with body_coupling = "
                             "'full' (which couples every body marker already)")


@dataclass(frozen=True)
class SimulationParams:
    """A whole case: swimmer, fluid and integrator."""

    swimmer: SwimmerParams = field(default_factory=SwimmerParams)
    fluid: FluidParams = field(default_factory=FluidParams)
    integrator: IntegratorParams = field(default_factory=IntegratorParams)

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None = None) -> "SimulationParams":
        d = {} if d is None else d
        _check_keys(cls, d)
        return cls(swimmer=SwimmerParams.from_dict(d.get("swimmer")),
                   fluid=FluidParams.from_dict(d.get("fluid")),
                   integrator=IntegratorParams.from_dict(d.get("integrator")))


@dataclass(frozen=True)
class RunParams(_FromDict):
    """[run]: t_end [s] simulated time; summary_turns, the motor turns averaged by the summary;
    check_stability: refuse a dt above the integrator's estimated stability limit."""

    t_end: float = 0.01
    summary_turns: float = SUMMARY_TURNS
    check_stability: bool = True

    def __post_init__(self) -> None:
        _positive(self, "t_end", "summary_turns")
        if not isinstance(self.check_stability, bool):
            raise ParamError("RunParams", "check_stability",
                             f"expected true or false, got {self.check_stability!r}")


def _vec(owner: str, name: str, v: Any, n: int = 3, kind: type = float) -> tuple:
    if not isinstance(v, (list, tuple)) or len(v) != n:
        raise ParamError(owner, name, f"expected a list of {n} numbers, got {v!r}")
    if kind is int and not all((isinstance(x, int) and not isinstance(x, bool))
                               or (isinstance(x, float) and x.is_integer()) for x in v):
        raise ParamError(owner, name, f"expected {n} whole numbers (counts), got {v!r}")
    try:
        out = tuple(kind(x) for x in v)
    except (TypeError, ValueError, OverflowError):
        raise ParamError(owner, name, f"expected numbers, got {v!r}") from None
    if any(isinstance(x, bool) for x in v) or not all(math.isfinite(x) for x in out):
        raise ParamError(owner, name, f"expected finite numbers, got {v!r}")
    return out


@dataclass(frozen=True)
class FieldSpec(_FromDict):
    """[output.field]: flow-field output on a box of ``shape`` (nx, ny, nz) points spanning
    ``size`` [µm] from ``origin`` [µm] (a plane when one count is 1), written every ``every``
    seconds. ``follow_body = false``: the box is fixed in the lab, ``origin`` relative to the
    body's initial centroid. ``follow_body = true``: the box moves with the body, ``origin``,
    ``size`` and the box axes given in the body frame about the current centroid, i.e. grid
    point (i, j, k) lies at C(t) + R(t) (origin + (i h_x, j h_y, k h_z)) at each snapshot.
    The values are lab-frame velocities either way."""

    every: float = 1.0e-3
    origin: tuple = (-4.0, 0.0, -8.0)
    size: tuple = (8.0, 0.0, 12.0)
    shape: tuple = (33, 1, 49)
    follow_body: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "origin", _vec("FieldSpec", "origin", self.origin))
        object.__setattr__(self, "size", _vec("FieldSpec", "size", self.size))
        object.__setattr__(self, "shape", _vec("FieldSpec", "shape", self.shape, kind=int))
        _positive(self, "every")
        if any(n < 1 for n in self.shape) or math.prod(self.shape) > 2_000_000:
            raise ParamError("FieldSpec", "shape", f"counts must be >= 1, at most 2e6 points, "
                             f"got {self.shape}")
        if any(s < 0 for s in self.size):
            raise ParamError("FieldSpec", "size", f"must be >= 0, got {self.size}")
        if not isinstance(self.follow_body, bool):
            raise ParamError("FieldSpec", "follow_body",
                             f"expected true or false, got {self.follow_body!r}")

    def spacing(self) -> tuple:
        return tuple(s / (n - 1) if n > 1 else 1.0 for s, n in zip(self.size, self.shape))

    def placement(self, C0: Any, C: Any, R: Any) -> tuple[Any, Any]:
        """(lab position of grid point (0, 0, 0) (3,), basis (3, 3): rows the lab directions
        of the grid's x, y, z axes) for the body at centroid C, rotation R (body -> lab);
        C0 the initial centroid (the reference of a lab-fixed box)."""
        import numpy as np
        if self.follow_body:
            R = np.asarray(R, dtype=float)
            return np.asarray(C, dtype=float) + R @ np.asarray(self.origin), R.T.copy()
        return np.asarray(self.origin) + np.asarray(C0, dtype=float), np.eye(3)


@dataclass(frozen=True)
class TracerSpec(_FromDict):
    """[output.tracers]: passive tracers seeded on the plane origin + a·u + b·v, a, b ∈ [0, 1],
    with ``counts`` (n_u, n_v) points, relative to the initial body centroid [µm]."""

    origin: tuple = (-3.0, 0.0, -8.0)
    u: tuple = (6.0, 0.0, 0.0)
    v: tuple = (0.0, 0.0, 10.0)
    counts: tuple = (7, 11)

    def __post_init__(self) -> None:
        for k in ("origin", "u", "v"):
            object.__setattr__(self, k, _vec("TracerSpec", k, getattr(self, k)))
        object.__setattr__(self, "counts", _vec("TracerSpec", "counts", self.counts, 2, int))
        if any(n < 1 for n in self.counts) or math.prod(self.counts) > 100_000:
            raise ParamError("TracerSpec", "counts", f">= 1 each, at most 1e5 tracers, "
                             f"got {self.counts}")

    def seeds(self, center: Any) -> Any:
        import numpy as np
        a = np.linspace(0, 1, self.counts[0]) if self.counts[0] > 1 else np.zeros(1)
        b = np.linspace(0, 1, self.counts[1]) if self.counts[1] > 1 else np.zeros(1)
        A, B = np.meshgrid(a, b, indexing="ij")
        pts = (np.asarray(self.origin) + A.ravel()[:, None] * np.asarray(self.u)
               + B.ravel()[:, None] * np.asarray(self.v))
        return pts + center


@dataclass(frozen=True)
class OutputParams(_FromDict):
    """[output]: what a run writes and how often: trajectory_every [s] (HDF5 frames);
    checkpoint_every [steps]; max_stretch: abort when a flagellar segment is strained by more;
    vtk: also one .vtu set per frame; field, tracers: the [output.field] / [output.tracers]
    tables (None: not written)."""

    trajectory_every: float = 1.0e-4
    checkpoint_every: int = 2000
    max_stretch: float = 0.5
    vtk: bool = False
    field: FieldSpec | None = None
    tracers: TracerSpec | None = None

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None = None) -> "OutputParams":
        d = dict(d or {})
        _check_keys(cls, d)
        for k, sub in (("field", FieldSpec), ("tracers", TracerSpec)):
            if k in d:
                if not isinstance(d[k], Mapping):
                    raise ParamError("OutputParams", k, f"expected a table, got {d[k]!r}")
                d[k] = sub.from_dict(d[k])
        return super().from_dict(d)

    def __post_init__(self) -> None:
        _positive(self, "trajectory_every")
        _integer(self, "checkpoint_every", "an integer >= 1", lambda v: v >= 1)
        if not (_number(self.max_stretch) and 0 < self.max_stretch < 1):
            raise ParamError("OutputParams", "max_stretch",
                             f"must lie in (0, 1), got {self.max_stretch!r}")
        if not isinstance(self.vtk, bool):
            raise ParamError("OutputParams", "vtk", f"expected true or false, got {self.vtk!r}")

# parameter classes -> the case-file tables they are read from (ParamError.in_table)
TABLE_OF = {"BodyParams": "swimmer.body", "FlagellumParams": "swimmer.flagellum",
            "AttachmentParams": "swimmer.attachment", "RepulsionConfig": "swimmer.repulsion",
            "SwimmerParams": "swimmer", "FluidParams": "fluid", "IntegratorParams": "integrator",
            "SimulationParams": "top level", "RunParams": "run", "OutputParams": "output",
            "FieldSpec": "output.field", "TracerSpec": "output.tracers"}
