"""Newton on a distributed model (ffdem/analyses/petsc/newton_distributed.py) against serial.

``mpiexec -n P`` (P = 1, 2, 3) runs tests/mpi/newton_distributed_scenes.py: a box grid
on associative Mohr–Coulomb joints, gravity then a lateral ramp to collapse, solved on
the distributed model and serially (method="direct") with the same options. Reason:
the distributed problem is the serial one cut into rows, so its converged states are
the serial ones to the solves' accuracy (tol 1e-11). Skipped without petsc4py/mpiexec,
except with ``FFDEM_REQUIRE_PETSC=1``.

Not asserted here (see docs/petsc.md): the collapse bracket (this serial solve also
certifies along the mechanism candidate of a sparse LU, and the distributed GAMG
iterates of a failed step follow the serial ones only to the Krylov tolerance, so the
bisection may cut differently) and the point states. Both are asserted on the jointed
slope of tests/parallel/test_newton_slope.py, where the serial solve certifies along
the step's own directions and the distributed one factors by MUMPS.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import ffdem

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize(("ranks", "solver"), [(1, "auto"), (2, "auto"), (3, "auto"), (2, "gamg")])
def test_distributed_newton_matches_serial(
    petsc: None, tmp_path: Path, ranks: int, solver: str
) -> None:
    """Displacements, rotations, tractions, plastic history, λ and the collapse flag of the
    distributed Newton solve equal the serial ones to 1e-8 relative on every rank, with
    the default preconditioner (smoothed aggregation of K_e) and with GAMG."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMIX_", "PMI_"))}
    env["FFDEM_TEST_PETSC_SOLVER"] = solver
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    script = ROOT / "tests" / "mpi" / "newton_distributed_scenes.py"
    cmd = ["mpiexec", "--allow-run-as-root", "--oversubscribe", "-n", str(ranks), "-x",
           "PYTHONPATH", "-x", "FFDEM_TEST_PETSC_SOLVER", sys.executable, str(script),
           str(tmp_path)]  # fmt: skip
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"mpiexec failed:\n{proc.stdout}\n{proc.stderr}"
    for r in range(ranks):
        rep = json.loads((tmp_path / f"rank{r}.json").read_text())
        assert rep["size"] == ranks
        for key in ("u", "rot", "sn", "ss", "plastic", "lam"):
            assert rep[key] <= 1e-8, (r, key, rep[key])
        assert rep["failed"] == [True, True]  # the ramp ends in a collapse on both
        assert rep["collapse"] == [True, True]
        assert rep["steps"][0] == rep["steps"][1]


def test_the_distributed_newton_names_its_preconditioner(petsc: None) -> None:
    """'auto' and 'sa' pick the smoothed aggregation of K_e, 'gamg' and 'mumps' stay
    what they name, and anything else is refused by name."""
    from ffdem.analyses.petsc.newton_distributed import newton_solver

    assert newton_solver("auto") == newton_solver("sa") == "sa"
    assert newton_solver("gamg") == "gamg" and newton_solver("mumps") == "mumps"
    with pytest.raises(ffdem.InputError, match="hypre"):
        newton_solver("hypre")
