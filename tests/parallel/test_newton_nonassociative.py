"""Newton with non-associative joints (ψ = 0) on a distributed model against serial.

``mpiexec -n P`` (P = 2, 3) runs tests/mpi/newton_nonassociative_scenes.py: the
44-block jointed slope with ψ = 0 under gravity then a lateral ramp, to half
the push (carried) and to the full push (a collapse). Reason: the frozen-bound
sequence and the true-law Newton take their decisions through the problem's
reductions, so the distributed solve is the serial one cut into rows: where
the slope stands, its state equals the serial one to the solves' accuracy;
where it collapses, λ, the collapse flag and the bracket are the serial ones.
(The last converged state near the collapse is not compared where it is not
unique: a block whose motion differs from serial must hang by at most one
closed contact, see the script.) Skipped without
petsc4py/mpiexec, except with ``FFDEM_REQUIRE_PETSC=1``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from ffdem.laws.constitutive import OPEN

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "tests" / "mpi" / "newton_nonassociative_scenes.py"


@pytest.mark.parametrize("ranks", [2, 3])
def test_psi_zero_slope_matches_serial(petsc: None, tmp_path: Path, ranks: int) -> None:
    """Carried: motion, tractions, plastic history and λ within 1e-8 of serial.
    Collapse: the same λ, a certified collapse on both, the same bracket, and any block
    whose last converged motion differs from serial (beyond 1e-6 of the largest) has at
    most one contact that is not open."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMIX_", "PMI_"))}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    cmd = ["mpiexec", "--allow-run-as-root", "--oversubscribe", "-n", str(ranks), "-x",
           "PYTHONPATH", sys.executable, str(SCRIPT), str(tmp_path)]  # fmt: skip
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"mpiexec failed:\n{proc.stdout}\n{proc.stderr}"
    for r in range(ranks):
        rep = json.loads((tmp_path / f"rank{r}.json").read_text())
        a, b = rep["carried"], rep["collapse"]
        assert a["failed"] == [False, False] and a["lam"] == [1.0, 1.0]
        for key in ("u", "rot", "tau", "plastic"):
            assert a[key] <= 1e-8, (r, key, a[key])
        assert b["failed"] == [True, True] and b["collapse"] == [True, True]
        assert abs(b["lam"][0] - b["lam"][1]) <= 1e-12 * abs(b["lam"][1])
        assert b["bracket"][0] == pytest.approx(b["bracket"][1], rel=1e-12)
        for blk in b["differing_blocks"]:
            closed = sum(st != OPEN for st in blk["contact_states"])
            assert closed <= 1, (r, blk)
