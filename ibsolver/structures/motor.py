"""Rotary motors: signed torque schedules tau(t) and the torque pair they apply.

Sign convention (paper eq. 9, docs/model.md §4): tau < 0 is counter-clockwise (CCW, push),
tau > 0 clockwise (CW, pull). A motor of torque tau at a flagellum whose base leaves the body
along the outward unit normal E applies to the rod's first point the torque -tau E and to the body
the opposite torque +tau E, so the pair adds nothing to the swimmer's total torque. (CCW seen from
the flagellum's distal end looking at the cell is a rotation about +E; with a left-handed filament
it pushes the cell body-first. docs/parameters.md explains how this relates to the paper's
"N(-ds/2) = -tau E" and tests/test_swimmer.py checks the direction.)

Torques [g um^2 s^-2], times [s].
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]

__all__ = ["TorqueSchedule", "motor_torque_on_rod"]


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


@njit(cache=True)
def motor_torque_on_rod(tau: float | Array, E: Array) -> Array:
    """Torque (3,) [g um^2 s^-2] the motor applies to the rod's first point: -tau E, the one
    place of the motor term (compiled: the body solve calls it for the counter-torque).

    Broadcasts (tau (n_F, 1), E (n_F, 3) -> (n_F, 3)). The body receives the opposite, +tau E.
    """
    return -tau * E
