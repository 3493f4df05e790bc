"""Fluid solvers behind one interface (see :mod:`ibsolver.fluids.base`)."""
from ibsolver.fluids.base import FluidSolver, SolverInfo, available, make_solver, register, registered

__all__ = ["FluidSolver", "SolverInfo", "available", "make_solver", "register", "registered"]
