"""Output layer: trajectory/field HDF5, XDMF sidecars (ParaView, meshio), VTK frames, checkpoints, reader.

Writing (called by the simulation's observers; physics never writes files)::

    from ibsolver import io
    w = io.TrajectoryWriter(out / "run.h5", model.layout, io.provenance(config=cfg),
                            static={"Z": model.Z, "ZF": model.ZF, "E_ref": model.E_ref})
    w.append(t, step, io.frame_from_state(X, D, C, R, model.layout, motor_angle=ang))
    w.append_field(t, "velocity", origin, spacing, (nx, ny, nz), U_grid)
    io.write_xdmf(out / "run.h5")   # -> run_body/flagella/tracers.xdmf, run_field_velocity.xdmf
    io.save_checkpoint(out / "checkpoint.h5", state, {"writer": w.counts(), "step": step})

Reading: ``io.RunReader(path)``. Format: docs/output-format.md.
"""
from ibsolver.io.checkpoint import load_checkpoint, save_checkpoint
from ibsolver.io.hdf5 import TrajectoryWriter, frame_from_state
from ibsolver.io.mesh import surface_triangles
from ibsolver.io.provenance import provenance
from ibsolver.io.reader import FieldFrame, RunReader
from ibsolver.io.schema import FORMAT_VERSION, FRAME_SERIES
from ibsolver.io.vtk import write_pvd, write_vtk_frame
from ibsolver.io.xdmf import write_xdmf

__all__ = ["TrajectoryWriter", "frame_from_state", "RunReader", "FieldFrame", "write_xdmf",
           "write_vtk_frame", "write_pvd", "save_checkpoint", "load_checkpoint", "provenance",
           "surface_triangles", "FORMAT_VERSION", "FRAME_SERIES"]
