"""Running one user script on several MPI processes.

Every rank of ``mpiexec -n P python script.py`` builds the same model from the
same script; only the linear solve (``method="petsc"``) is distributed, unless
the model is built by :func:`distributed_box_grid` (or cut from a serial
geometry by :func:`distribute_system`), which gives each rank only its own
blocks plus one halo layer (:mod:`ffdem.parallel.distributed`). These
helpers tell a rank who it is **without importing MPI**, so the serial install
(no mpi4py, no PETSc) uses them too: the rank comes from mpi4py when it is
already imported and initialised, otherwise from the environment variables that
the MPI launchers set (Open MPI, MPICH/Hydra, PMIx, Slurm).
"""

from __future__ import annotations

import os
import sys

from .distributed import (
    DistributedBlockSystem,
    distribute_system,
    distributed_box_grid,
    gather_owned,
)
from .partition import contiguous_layout, rcb

#: Environment variables that MPI launchers set to the rank of a process.
_RANK_VARS = ("OMPI_COMM_WORLD_RANK", "PMIX_RANK", "PMI_RANK", "SLURM_PROCID")
_SIZE_VARS = ("OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "SLURM_NTASKS")


def _from_mpi4py() -> tuple[int, int] | None:
    mpi = sys.modules.get("mpi4py.MPI")
    if mpi is None or not mpi.Is_initialized() or mpi.Is_finalized():
        return None
    comm = mpi.COMM_WORLD
    return int(comm.Get_rank()), int(comm.Get_size())


def _from_env(names: tuple[str, ...], default: int) -> int:
    for name in names:
        value = os.environ.get(name)
        if value is not None and value.strip().isdigit():
            return int(value)
    return default


def rank() -> int:
    """Rank of this process in ``MPI_COMM_WORLD`` (0 when not run under MPI)."""
    got = _from_mpi4py()
    return got[0] if got is not None else _from_env(_RANK_VARS, 0)


def size() -> int:
    """Number of processes in ``MPI_COMM_WORLD`` (1 when not run under MPI)."""
    got = _from_mpi4py()
    return got[1] if got is not None else _from_env(_SIZE_VARS, 1)


def is_root() -> bool:
    """True on rank 0, the rank that writes files (and on a serial run)."""
    return rank() == 0


__all__ = [
    "DistributedBlockSystem",
    "contiguous_layout",
    "distribute_system",
    "distributed_box_grid",
    "gather_owned",
    "is_root",
    "rank",
    "rcb",
    "size",
]
