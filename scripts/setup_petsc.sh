#!/usr/bin/env bash
# Idempotent install of the PETSc (MPI) back end into .venv (docs/petsc.md):
# - petsc-dev: Debian's PETSc 3.18 (built with MUMPS, PT-Scotch, hypre, SuperLU_DIST);
# - libopenmpi-dev: Open MPI, its mpicc and mpiexec;
# - mpi4py, then petsc4py 3.18.5 compiled against Debian's real-scalar PETSc. petsc4py's
#   sdist has no pyproject.toml, so it must be built without build isolation (it needs
#   numpy's headers from the venv, and `wheel` for setuptools < 70). About 2.5 min.
# A machine where all of that is present returns at once.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
if [ ! -x "$PY" ]; then
    bash scripts/setup_env.sh
fi

have_py() { "$PY" -c "import mpi4py, petsc4py" >/dev/null 2>&1; }
need_apt=0
for pkg in petsc-dev libopenmpi-dev; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need_apt=1
done
if [ "$need_apt" = 0 ] && command -v mpiexec >/dev/null && have_py; then
    exit 0
fi

if [ "$need_apt" = 1 ]; then
    if [ "$(id -u)" != 0 ]; then
        echo "setup_petsc: petsc-dev and libopenmpi-dev are missing; run as root" >&2
        exit 1
    fi
    echo "setup_petsc: apt-get install petsc-dev libopenmpi-dev" >&2
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq petsc-dev libopenmpi-dev >/dev/null
fi

# The real-scalar PETSc 3.18 directory (its lib/petsc/conf/petscvariables marks it).
# awk reads the whole listing: `grep -m1` would stop early, dpkg would then die of
# SIGPIPE and, under pipefail, fail the script (exit 141) whenever the listing is long.
conf=$(dpkg -L libpetsc-real3.18-dev | awk '/\/lib\/petsc\/conf\/petscvariables$/ && !f {print; f = 1}')
PETSC_DIR=${conf%/lib/petsc/conf/petscvariables}
echo "setup_petsc: building petsc4py 3.18.5 against $PETSC_DIR (about 2.5 min)" >&2
.venv/bin/pip install -q "mpi4py>=3.1" wheel "setuptools>=64" numpy
PETSC_DIR="$PETSC_DIR" PETSC_ARCH="" .venv/bin/pip install -q --no-build-isolation "petsc4py==3.18.5"
have_py || { echo "setup_petsc: petsc4py does not import after the install" >&2; exit 1; }
