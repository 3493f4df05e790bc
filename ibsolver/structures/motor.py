"""Rotary motors: the torque pair a motor of signed torque tau(t) applies (the schedule tau(t),
:class:`TorqueSchedule`, is configuration and lives in ibsolver/params.py).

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

import numpy as np
from numba import njit
from numpy.typing import NDArray

# the schedule is configuration ([swimmer] motors), defined with the other tables; named here
# too, where the motor term that uses it lives (docs/architecture.md, the layers)
from ibsolver.params import TorqueSchedule

Array = NDArray[np.float64]

__all__ = ["TorqueSchedule", "motor_torque_on_rod"]


@njit(cache=True)
def motor_torque_on_rod(tau: float | Array, E: Array) -> Array:
    """Torque (3,) [g um^2 s^-2] the motor applies to the rod's first point: -tau E, the one
    place of the motor term (compiled: the body solve calls it for the counter-torque).

    Broadcasts (tau (n_F, 1), E (n_F, 3) -> (n_F, 3)). The body receives the opposite, +tau E.
    """
    return -tau * E
