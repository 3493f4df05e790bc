"""Analysis of ibsolver runs (reads output through ibsolver.io only)."""
