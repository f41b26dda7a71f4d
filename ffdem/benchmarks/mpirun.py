"""Launching a benchmark's MPI worker from its driver: ``mpiexec -n P python -m <module> ...``.

The PETSc benchmarks (:mod:`~ffdem.benchmarks.bench_petsc`,
:mod:`~ffdem.benchmarks.bench_distributed`, :mod:`~ffdem.benchmarks.bench_petsc_sa`)
run without mpiexec and start one worker job per configuration through
:func:`mpiexec`.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def mpiexec(module: str, ranks: int, args: list[str]) -> float:
    """Run ``python -m module *args`` on ``ranks`` MPI processes; its wall time in seconds.

    The repository goes first on ``PYTHONPATH`` (exported to every rank), and
    the launcher variables of an enclosing MPI job (``OMPI_*``, ``PMIX_*``,
    ``PMI_*``) are dropped, so a driver started under MPI still launches a
    job of its own. Raises ``subprocess.CalledProcessError`` when a rank fails.
    """
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMIX_", "PMI_"))}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    cmd = ["mpiexec", "--allow-run-as-root", "--oversubscribe", "-n", str(ranks), "-x"]
    cmd += ["PYTHONPATH", sys.executable, "-m", module, *args]
    t = time.perf_counter()
    subprocess.run(cmd, env=env, check=True, cwd=ROOT)
    return time.perf_counter() - t
