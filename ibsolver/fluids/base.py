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
    "DEFAULT_KERNEL",
]


@dataclass(frozen=True)
class SolverInfo:
    """What a solver reports about itself, stored in output metadata."""

    name: str
    domain: str
    mu: float
    options: Mapping[str, Any] = field(default_factory=dict)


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

    Subclasses set ``name`` and ``domain``, parse their own settings in ``__init__`` (an unknown
    setting is a ``TypeError``/``ValueError`` from the constructor, never swallowed) and
    implement :meth:`velocities_at`; :meth:`velocities` (targets = sources) follows from it.
    """

    name: ClassVar[str]
    domain: ClassVar[str]  # "free", "periodic", ...

    def __init__(self, mu: float) -> None:
        mu = float(mu)
        if not np.isfinite(mu) or mu <= 0.0:
            raise ValueError(f"mu: viscosity must be positive and finite, got {mu!r}")
        self.mu = mu
        self._closed = False

    def velocities(self, X: Array, G: Array, M: Array | None = None) -> tuple[Array, Array]:
        """Return (U, W), each (N, 3), at the markers X (N, 3) [µm/s, 1/s].

        G (N, 3) [g µm s⁻²] and M (N, 3) or None [g µm² s⁻²] are the point forces and torques
        exerted on the fluid at X. The map (G, M) -> (U, W) is linear and symmetric
        (reciprocity); the conformance tests hold every backend to it.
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
        return SolverInfo(self.name, self.domain, self.mu, self._options())

    def _options(self) -> Mapping[str, Any]:
        return {}

    def close(self) -> None:
        """Release backend resources; idempotent."""
        self._closed = True

    def __enter__(self) -> "FluidSolver":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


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
