"""Shared test helpers."""
import numpy as np
import pytest


@pytest.fixture
def assert_drawn():
    """A check that a PNG figure holds a drawing, not only bytes: at least ``min_px`` pixels
    each way, more than ``min_ink`` of its pixels off the background colour (the most common
    one) and at least ``colours`` distinct colours. A blank or one-colour image fails."""
    def check(path, min_px=200, min_ink=0.01, colours=3):
        from matplotlib.image import imread
        img = imread(str(path))
        assert img.ndim == 3 and min(img.shape[:2]) >= min_px, (path, img.shape)
        px = np.round(img[..., :3].reshape(-1, 3) * 255).astype(np.int64)
        codes = px[:, 0] * 65536 + px[:, 1] * 256 + px[:, 2]
        values, counts = np.unique(codes, return_counts=True)
        ink = 1.0 - counts.max() / codes.size
        assert ink > min_ink and len(values) >= colours, (path, ink, len(values))
        return ink
    return check


@pytest.fixture
def run_mpi_script(tmp_path):
    """Run a script text on ``ranks`` MPI ranks (oversubscribed, allowed as root, this checkout
    on its path) with the given arguments: run(text, name, ranks, *args, timeout) -> the
    CompletedProcess, asserted to have exited 0. Skips when mpirun is missing."""
    import os
    import shutil
    import subprocess
    import sys

    def run(text, name, ranks, *args, timeout=300):
        mpirun = shutil.which("mpirun") or "/usr/bin/mpirun"
        if not os.path.exists(mpirun):
            pytest.skip("mpirun not found")
        script = tmp_path / name
        script.write_text(text)
        env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1",
                   PYTHONPATH=os.getcwd() + os.pathsep + os.environ.get("PYTHONPATH", ""))
        proc = subprocess.run([mpirun, "--oversubscribe", "-n", str(ranks), sys.executable,
                               str(script), *map(str, args)], env=env, capture_output=True,
                              text=True, timeout=timeout)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        return proc
    return run
