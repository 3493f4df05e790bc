"""The one interface every fluid solver implements, and the registry that names them.

A fluid solver turns point forces G and point torques M exerted **on the fluid** at markers X
into the fluid velocity U and angular velocity W = ½∇×u at the same markers. It knows nothing
about rods, bodies or motors.

Lifecycle (identical for every backend)
---------------------------------------
``solver = make_solver(name, mu=..., eps=..., **settings)``
    unknown name or bad setting -> ValueError at once
``U, W = solver.velocities(X, G, M)``
    any number of times; X changes every step
``U, W = solver.velocities_at(targets, X, G, M)``
    (U, W) at passive targets from the sources (X, G, M) (flow fields, tracers)
``solver.close()``
    release backend resources (PETSc objects, FFT plans); idempotent
``solver.domain``
    a :class:`Domain`: where the fluid is (free space, above a plane wall, a periodic box,
    between two walls), so callers ask "is this point inside" instead of reading settings
``solver.n_solves``
    the solves made so far (a grid backend's spread-and-solve; the Stokeslet sums' evaluations)

Conventions: arrays (N, 3) float64, lab frame, units g–µm–s; M may be None (no torques), W is
still returned. ``eps`` is a scalar or one value per marker [µm].
"""
from __future__ import annotations

import abc
import dataclasses
import difflib
import importlib
from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Mapping

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = [
    "Array", "FluidSolver", "SolverInfo", "register", "available", "registered",
    "make_solver", "as_points", "set_default_comm", "accepts_comm", "as_triple", "scalar_eps",
    "recorded_eps", "as_real", "settings_class", "case_setting_names", "build_settings", "CASE_LEVEL",
    "DEFAULT_KERNEL", "Domain", "GridSolver",
]


@dataclass(frozen=True)
class SolverInfo:
    """What a solver reports about itself (name, the domain's kind, viscosity, resolved
    settings such as the Ewald ξ chosen), for benchmarks' and cross-checks' records."""

    name: str
    domain: str
    mu: float
    options: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Domain:
    """Where a backend's fluid is: ``period`` the length [µm] of each periodic axis (None:
    unbounded), ``walls`` the heights z [µm] of its no-slip planes, ascending — one: the fluid
    lies above it; two: between them. ``kind`` names it in provenance (SolverInfo.domain)."""

    kind: str
    period: tuple[float | None, float | None, float | None] = (None, None, None)
    walls: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        if len(self.period) != 3 or len(self.walls) > 2 or list(self.walls) != sorted(self.walls):
            raise ValueError(f"Domain: period needs 3 entries and walls at most 2 ascending "
                             f"heights, got {self.period!r}, {self.walls!r}")

    def contains(self, P: Array) -> NDArray[np.bool_]:
        """Whether each point of P (K, 3) lies in the fluid (strictly off the walls); a
        periodic axis holds every coordinate (its images)."""
        z = np.asarray(P, dtype=np.float64)[:, 2]
        ok = np.ones(z.shape, dtype=bool)
        if self.walls:
            ok &= z > self.walls[0]
        if len(self.walls) == 2:
            ok &= z < self.walls[1]
        return ok

    def misfit(self, X: Array, what: str = "the swimmer") -> str | None:
        """Why the markers X (N, 3) do not fit this domain (a marker past a wall, or ``what``
        wider than a periodic box, so that its images overlap it), or None when they fit."""
        X = np.asarray(X, dtype=np.float64)
        inside = self.contains(X)
        if not np.all(inside):
            z = X[:, 2]
            if len(self.walls) == 1:
                return (f"{int(np.count_nonzero(~inside))} marker(s) crossed the no-slip wall "
                        f"z = {self.walls[0]:g} µm (lowest z = {z.min():.4f} µm)")
            i = int(np.argmax(~inside))
            return (f"marker {i} at z = {z[i]:.4f} µm crossed a wall "
                    f"({self.walls[0]:g} < z < {self.walls[1]})")
        axes = [d for d in range(3) if self.period[d] is not None]
        if axes:
            extent = np.ptp(X, axis=0)[axes]
            box = np.array([self.period[d] for d in axes])
            if np.any(extent >= box):
                j = int(np.argmax(extent / box))
                return (f"{what} spans {extent[j]:.3f} µm along axis {'xyz'[axes[j]]}, more "
                        f"than the periodic box ({self.period[axes[j]]} µm)")
        return None


#: unbounded fluid
FREE = Domain("free")


def as_points(name: str, A: Any, n: int | None = None, *, allow_none: bool = False) -> Array | None:
    """Return ``A`` as a C-contiguous (n, 3) float64 array, or raise ValueError naming ``name``.

    ``n`` (if given) is the required number of rows. With ``allow_none``, None passes through.
    Non-finite entries are rejected: a NaN in a force would silently poison every velocity.
    """
    if A is None:
        if allow_none:
            return None
        raise ValueError(f"{name}: expected an (N, 3) array, got None")
    A = np.ascontiguousarray(A, dtype=np.float64)
    if A.ndim != 2 or A.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3), got {A.shape}")
    if n is not None and A.shape[0] != n:
        raise ValueError(f"{name}: expected {n} rows (one per marker), got {A.shape[0]}")
    if not np.all(np.isfinite(A)):
        bad = np.argwhere(~np.isfinite(A))[0]
        raise ValueError(f"{name}: non-finite value at row {bad[0]}, column {bad[1]}")
    return A


class FluidSolver(abc.ABC):
    """Base class of all fluid solvers.

    Subclasses set ``name`` and ``domain`` (a :class:`Domain`; free space unless set), parse
    their own settings in ``__init__`` (an unknown setting is a ``TypeError``/``ValueError``
    from the constructor, never swallowed) and implement :meth:`velocities_at`;
    :meth:`velocities` (targets = sources) follows from it.
    """

    name: ClassVar[str]
    domain: Domain = FREE

    def __init__(self, mu: float) -> None:
        mu = float(mu)
        if not np.isfinite(mu) or mu <= 0.0:
            raise ValueError(f"mu: viscosity must be positive and finite, got {mu!r}")
        self.mu = mu
        self._closed = False
        #: solves made so far: grid solves (GridSolver), or direct evaluations
        self.n_solves = 0

    def velocities(self, X: Array, G: Array, M: Array | None = None, *,
                   keep: bool = False) -> tuple[Array, Array]:
        """Return (U, W), each (N, 3), at the markers X (N, 3) [µm/s, 1/s].

        G (N, 3) [g µm s⁻²] and M (N, 3) or None [g µm² s⁻²] are the point forces and torques
        exerted on the fluid at X. The map (G, M) -> (U, W) is linear and symmetric
        (reciprocity); the conformance tests hold every backend to it. ``keep``: a grid
        backend keeps this solve, so that :meth:`velocities_at` for the same sources
        interpolates from it instead of solving again (:class:`GridSolver`); a direct
        backend has nothing to keep.
        """
        return self.velocities_at(X, X, G, M, _self_targets=True)

    @abc.abstractmethod
    def velocities_at(self, targets: Array, X: Array, G: Array, M: Array | None = None,
                      *, _self_targets: bool = False) -> tuple[Array, Array]:
        """Return (U, W), each (K, 3), at passive points ``targets`` (K, 3) from the sources
        (X, G, M). ``_self_targets`` tells the backend that targets are the source markers
        themselves (so per-marker blob widths pair up target by target)."""

    def info(self) -> SolverInfo:
        """Name, domain, viscosity and resolved options, for provenance."""
        return SolverInfo(self.name, self.domain.kind, self.mu, self._options())

    def _options(self) -> Mapping[str, Any]:
        return {}

    def close(self) -> None:
        """Release backend resources; idempotent."""
        self._closed = True

    def __enter__(self) -> "FluidSolver":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass(frozen=True)
class _Kept:
    """A grid solve kept for targets: the sources it was solved for (copies) and its solution."""

    X: Array
    G: Array
    M: Array | None
    solved: Any

    def solved_for(self, X: Array, G: Array, M: Array | None) -> bool:
        """Whether (X, G, M) are the very sources of this solve (equal to the bit)."""
        return (np.array_equal(self.X, X) and np.array_equal(self.G, G)
                and (M is None) == (self.M is None) and (M is None or np.array_equal(self.M, M)))


class GridSolver(FluidSolver):
    """A backend that spreads the sources onto a grid, solves there and interpolates: one
    solve serves any set of points. The solve of the markers asked to be kept
    (``velocities(..., keep=True)``: the step's first evaluation, whose forces the flow-field
    and tracer outputs use) is reused by :meth:`velocities_at` for those very sources, so
    those outputs cost an interpolation, not a second spread-and-solve. Subclasses implement
    :meth:`_solve` and :meth:`_interpolate`."""

    def __init__(self, mu: float) -> None:
        super().__init__(mu)
        self._kept: _Kept | None = None
        #: wall times [s] of the phases of the last call: spread, solve, interpolate (+ near)
        self.timings: dict[str, float] = {}

    def velocities(self, X: Array, G: Array, M: Array | None = None, *,
                   keep: bool = False) -> tuple[Array, Array]:
        X, G, M = self._sources(X, G, M)
        solved = self._solve(X, G, M)
        self.n_solves += 1
        if keep:
            self._kept = _Kept(X.copy(), G.copy(), None if M is None else M.copy(),
                               self._retained(solved))
        return self._interpolate(solved, X, X, G, M)

    def velocities_at(self, targets: Array, X: Array, G: Array, M: Array | None = None,
                      *, _self_targets: bool = False) -> tuple[Array, Array]:
        X, G, M = self._sources(X, G, M)
        T = as_points("targets", targets)
        if self._kept is not None and self._kept.solved_for(X, G, M):
            self.timings.update(spread=0.0, solve=0.0)
            return self._interpolate(self._kept.solved, T, X, G, M)
        solved = self._solve(X, G, M)
        self.n_solves += 1
        return self._interpolate(solved, T, X, G, M)

    @staticmethod
    def _sources(X: Array, G: Array, M: Array | None) -> tuple[Array, Array, Array | None]:
        X = as_points("X", X)
        return X, as_points("G", G, X.shape[0]), as_points("M", M, X.shape[0], allow_none=True)

    @abc.abstractmethod
    def _solve(self, X: Array, G: Array, M: Array | None) -> Any:
        """The grid solution of the sources (X, G, M): what :meth:`_interpolate` reads."""

    @abc.abstractmethod
    def _interpolate(self, solved: Any, T: Array, X: Array, G: Array, M: Array | None
                     ) -> tuple[Array, Array]:
        """(U, W) (K, 3) at the points T (K, 3) from a solution of :meth:`_solve` for (X, G, M)
        (the sources again for what the grid does not carry: an Ewald split's near part)."""

    def _retained(self, solved: Any) -> Any:
        """The solution as kept past the next solve (a copy where a solve reuses storage)."""
        return solved

    def close(self) -> None:
        self._kept = None
        super().close()


# name -> (module that defines it, class once imported). Backends with optional dependencies
# are imported only when asked for, so `import ibsolver` works without petsc4py.
_REGISTRY: dict[str, type[FluidSolver]] = {}
_LAZY: dict[str, str] = {
    "stokeslet": "ibsolver.fluids.stokeslet",
    "fft": "ibsolver.fluids.fft",
    "mac": "ibsolver.fluids.mac",
}


# name -> "module:class" of the backend's settings, a dataclass that holds every setting and
# its default (the one place) and imports without the backend's own dependencies (PETSc), so a
# case's tables are checked wherever the case is read
_SETTINGS: dict[str, str] = {
    "stokeslet": "ibsolver.fluids.stokeslet:StokesletOptions",
    "fft": "ibsolver.fluids.fft:FFTOptions",
    "mac": "ibsolver.fluids.mac_options:MACOptions",
}

#: settings a case gives once in [fluid] (their meaning is the same on every backend) or takes
#: from the swimmer (eps, one per marker), never in a backend's own table
CASE_LEVEL = ("eps", "kernel", "wall")

#: the regularization when none is asked for, on every backend and from Python as from a case
#: file ([fluid] kernel): the regularized Stokeslet of blob width eps (docs/model.md §1)
DEFAULT_KERNEL = "blob"


def settings_class(name: str) -> type:
    """The settings dataclass of the case-file backend ``name`` (ValueError if it has none)."""
    if name not in _SETTINGS:
        raise ValueError(f"fluid solver {name!r} has no case-file settings; known: "
                         f"{', '.join(_SETTINGS)}")
    module, cls = _SETTINGS[name].split(":")
    return getattr(importlib.import_module(module), cls)


def case_setting_names(name: str) -> tuple[str, ...]:
    """The settings of backend ``name`` that its own case-file table may hold."""
    return tuple(f.name for f in dataclasses.fields(settings_class(name))
                 if f.name not in CASE_LEVEL)


def build_settings(cls: type, solver: str, settings: Mapping[str, Any]) -> Any:
    """``cls(**settings)``; an unknown setting (with the nearest valid name) or a missing one is
    a ValueError naming it and the solver."""
    names = [f.name for f in dataclasses.fields(cls)]
    for key in settings:
        if key not in names:
            near = difflib.get_close_matches(str(key), names, n=1)
            raise ValueError(f"{key}: not a setting of the {solver!r} solver"
                             + (f" (did you mean {near[0]!r}?)" if near else "")
                             + f"; its settings: {', '.join(names)}")
    missing = [f.name for f in dataclasses.fields(cls) if f.name not in settings
               and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ValueError(f"{', '.join(missing)}: required by the {solver!r} solver")
    return cls(**settings)


def register(name: str) -> Callable[[type[FluidSolver]], type[FluidSolver]]:
    """Class decorator adding a solver under ``name``; a duplicate name raises ValueError."""

    def deco(cls: type[FluidSolver]) -> type[FluidSolver]:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"fluid solver {name!r} is already registered")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return deco


def _load(name: str) -> type[FluidSolver]:
    if name not in _REGISTRY:
        if name not in _LAZY:
            raise ValueError(f"unknown fluid solver {name!r}; known: {', '.join(registered())}")
        importlib.import_module(_LAZY[name])
        if name not in _REGISTRY:
            raise ImportError(f"module {_LAZY[name]} did not register fluid solver {name!r}")
    return _REGISTRY[name]


def registered() -> tuple[str, ...]:
    """All solver names known to the registry (importable or not)."""
    return tuple(sorted(set(_LAZY) | set(_REGISTRY)))


def available() -> tuple[str, ...]:
    """Names of the registered solvers whose dependencies import here."""
    names = []
    for name in registered():
        try:
            _load(name)
        except ImportError:
            continue
        names.append(name)
    return tuple(names)


# Set only by ``ibsolver run`` launched on several MPI ranks: solvers that take ``comm`` and
# were given none get this one (a library user passes ``comm`` explicitly).
_DEFAULT_COMM: Any = None


def set_default_comm(comm: Any) -> None:
    """Communicator that :func:`make_solver` hands to solvers taking ``comm`` (None: none)."""
    global _DEFAULT_COMM
    _DEFAULT_COMM = comm


def accepts_comm(name: str) -> bool:
    """Whether the registered solver ``name`` can be distributed over a communicator."""
    import inspect
    return "comm" in inspect.signature(_load(name).__init__).parameters


def make_solver(name: str, **settings: Any) -> FluidSolver:
    """Build the registered solver ``name`` with its settings (mu, eps, and the backend's own).

    An unknown name raises ValueError listing the known ones; the case file's [fluid] table is
    turned into exactly this call.
    """
    cls = _load(name)
    if _DEFAULT_COMM is not None and "comm" not in settings and accepts_comm(name):
        settings = dict(settings, comm=_DEFAULT_COMM)
    try:
        return cls(**settings)
    except TypeError as exc:  # unknown or missing keyword: say which solver rejected it
        raise ValueError(f"fluid solver {name!r}: {exc}") from None


# ---- settings shared by the grid backends ------------------------------------------------
def as_real(name: str, v: Any) -> float:
    """A numeric setting as a float (a bool or a string is refused); ValueError naming it."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name}: expected a number, got {v!r}")
    return float(v)


def as_triple(name: str, v: Any, kind: type) -> tuple:
    """Return a scalar or 3-sequence setting as a 3-tuple of ``kind``; ValueError naming it."""
    if np.ndim(v) == 0:
        v = (v, v, v)
    v = tuple(v)
    if len(v) != 3:
        raise ValueError(f"{name}: expected a scalar or 3 values, got {v!r}")
    try:
        out = tuple(kind(x) for x in v)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected numbers, got {v!r}") from None
    if kind is int and any(int(x) != x for x in v):
        raise ValueError(f"{name}: expected integers, got {v!r}")
    if any(not np.isfinite(x) or x <= 0 for x in out):
        raise ValueError(f"{name}: values must be positive, got {v!r}")
    return out


def scalar_eps(eps: Any) -> float:
    """Grid solvers use one blob width: accept a scalar or an array of equal values [µm]."""
    e = np.atleast_1d(np.asarray(eps, dtype=np.float64))
    if e.size == 0 or not np.all(np.isfinite(e)) or np.any(e <= 0):
        raise ValueError(f"eps: must be positive and finite, got {eps!r}")
    if np.ptp(e) > 1e-14 * e.max():
        raise ValueError("eps: the grid solvers support a single blob width; got several values "
                         f"({e.min()} … {e.max()})")
    return float(e[0])


def recorded_eps(eps: Any) -> float | tuple[float, float] | None:
    """IB kernels ignore the blob width; keep it for provenance: one value, or (min, max) when
    the markers carry several (a per-marker ε is fine here, unlike for the blob)."""
    if eps is None:
        return None
    e = np.atleast_1d(np.asarray(eps, dtype=np.float64))
    if e.size == 0 or not np.all(np.isfinite(e)) or np.any(e <= 0):
        raise ValueError(f"eps: must be positive and finite, got {eps!r}")
    return float(e[0]) if np.ptp(e) == 0 else (float(e.min()), float(e.max()))
