"""Analysis of ibsolver runs (reads output through ibsolver.io only).

    python -m postprocess summary RUN_DIR [--json]     steady-state numbers and the mode
    python -m postprocess figures RUN_DIR [--out DIR]  standard plots and a snapshot

Modules: data (load_run), kinematics, energies, bundle, modes (classify), summary, figures,
render (pyvista snapshot), synthetic (runs with prescribed motion, for tests). docs/postprocess.md
documents the measures and the mode criteria.
"""
