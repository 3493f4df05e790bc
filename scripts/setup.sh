#!/usr/bin/env bash
# Build the project environment .venv/ from scratch on Debian 12 (bookworm).
#
# Route (see README "Installation"): PETSc/petsc4py, MPI, numpy, scipy, h5py, mpi4py and mpi4py-fft
# (the distributed FFT of the MAC blob route) come from Debian's packages (PETSc 3.18 with hypre,
# MUMPS, SuperLU_dist; OpenMPI 4.1; mpi4py-fft 2.0.4 built against them), because PyPI has no
# PETSc wheels and building PETSc from source takes well over 10 minutes here and has no hypre.
# The venv sees them through --system-site-packages; pure-Python and wheel-only packages (numba,
# pyvista/VTK, meshio, matplotlib, ...) are pip-installed on top, with numpy pinned to Debian's
# version by constraints.txt so nothing compiled against it breaks.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(
  python3 python3-venv python3-dev
  python3-numpy python3-scipy python3-h5py python3-mpi4py python3-petsc4py
  python3-mpi4py-fft
  openmpi-bin libopenmpi-dev
  libosmesa6 libgl1 libxrender1
)

need_apt=0
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || { need_apt=1; break; }
done
if [ "$need_apt" = 1 ]; then
  if [ "$(id -u)" != 0 ]; then SUDO=sudo; else SUDO=; fi
  echo "[setup] installing Debian packages: ${APT_PACKAGES[*]}"
  $SUDO apt-get update -q
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -q --no-install-recommends "${APT_PACKAGES[@]}"
fi

# petsc4py lives in PETSc's own dist-packages; find the real (not complex) build.
PETSC_PY=$(ls -d /usr/lib/petscdir/petsc3.*/x86_64-linux-gnu-real/lib/python3/dist-packages 2>/dev/null | sort -V | tail -n 1 || true)
if [ -z "$PETSC_PY" ]; then
  PETSC_PY=$(ls -d /usr/lib/petscdir/petsc3.*/*-real/lib/python3/dist-packages 2>/dev/null | sort -V | tail -n 1 || true)
fi
[ -n "$PETSC_PY" ] || { echo "[setup] error: petsc4py from python3-petsc4py not found under /usr/lib/petscdir" >&2; exit 1; }

if [ ! -x .venv/bin/python ]; then
  echo "[setup] creating .venv with /usr/bin/python3 --system-site-packages"
  /usr/bin/python3 -m venv --system-site-packages .venv
fi
SITE=$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
echo "$PETSC_PY" > "$SITE/petsc4py-debian.pth"

NUMPY_VERSION=$(/usr/bin/python3 -c 'import numpy; print(numpy.__version__)')
sed "s/@NUMPY_VERSION@/$NUMPY_VERSION/" scripts/constraints.txt.in > .venv/constraints.txt
export PIP_DISABLE_PIP_VERSION_CHECK=1
.venv/bin/python -m pip install -q -c .venv/constraints.txt -r scripts/requirements.txt
.venv/bin/python -m pip install -q -c .venv/constraints.txt --no-deps --no-build-isolation -e .
.venv/bin/python -c "import numpy, scipy, h5py, mpi4py, mpi4py_fft, petsc4py, numba, meshio, pyvista, ibsolver" \
  || { echo "[setup] error: the environment does not import" >&2; exit 1; }
echo "[setup] .venv ready (numpy $NUMPY_VERSION, petsc4py from $PETSC_PY)"
