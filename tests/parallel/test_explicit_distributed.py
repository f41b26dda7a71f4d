"""Dynamic relaxation on a distributed model (ffdem/analyses/petsc/explicit_distributed.py).

``mpiexec -n P`` (P = 1, 2, 3) runs tests/mpi/explicit_distributed_scenes.py: a box
grid on elastic and Mohr–Coulomb joints (physical and density-scaled masses, local and
mean ratios, ``K q`` and gathered point forces, a prescribed displacement, two load
stages with slip and opening, a piece with only elastic joints in a nonlinear model,
a run stopped by ``max_steps``, a brick and an RCB
partition), relaxed on the distributed
model and serially with the same options. Reason: every owned row's arithmetic is the
serial one (the same terms, summed in the piece's contact order), ``dt`` and the stopping
ratios are reduced over the ranks, so the runs take the same steps and agree to
rounding; the tolerance, 1e-10 relative, leaves rounding a margin of 10⁵ (measured:
bitwise equal fields, 2e-16 on the mean ratio and the total mass, whose sums are split
over the ranks). Skipped without petsc4py/mpiexec, except with ``FFDEM_REQUIRE_PETSC=1``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import ffdem
from ffdem.parallel import distributed_box_grid

ROOT = Path(__file__).resolve().parents[2]
SCENES = ("elastic", "scaled", "mohr", "gravity", "mixed", "capped", "mohr_rcb")
FIELDS = ("u", "rot", "sn", "ss", "dt", "ratio_local", "ratio_mean", "lam", "mass")


@pytest.mark.parametrize("ranks", [1, 2, 3])
def test_distributed_explicit_matches_serial(petsc: None, tmp_path: Path, ranks: int) -> None:
    """Displacements, rotations, contact tractions, dt, the ratios, λ and the total mass of
    the distributed explicit solve equal the serial ones to 1e-10 relative on every rank,
    after the same number of steps in every stage."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("OMPI_", "PMIX_", "PMI_"))}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    script = ROOT / "tests" / "mpi" / "explicit_distributed_scenes.py"
    cmd = ["mpiexec", "--allow-run-as-root", "--oversubscribe", "-n", str(ranks), "-x",
           "PYTHONPATH", sys.executable, str(script), str(tmp_path)]  # fmt: skip
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, f"mpiexec failed:\n{proc.stdout}\n{proc.stderr}"
    for r in range(ranks):
        rep = json.loads((tmp_path / f"rank{r}.json").read_text())
        assert rep["size"] == ranks
        for scene in SCENES:
            got = rep[scene]
            assert got["distributed"] == [True, False], (r, scene)
            for key in FIELDS:
                assert got[key] <= 1e-10, (r, scene, key, got[key])
            assert got["stages"][0] == got["stages"][1], (r, scene)
            assert got["n_free"][0] == got["n_free"][1], (r, scene)
            assert got["stopped"] == [scene == "capped"] * 2, (r, scene)
        # The nonlinear scenes do leave the elastic range (else they would test little).
        assert rep["mohr"]["slip_or_open"][1] > 0


def _piece_model(size: int = 1) -> ffdem.Model:
    piece = distributed_box_grid((2, 2, 3), 1.0, rank=0, size=size)
    model = ffdem.Model(piece, ffdem.Elastic(kn=1e9, ks=4e8))
    model.fix(piece.centroids[:, 2] < 1.0)
    model.add_gravity(2500.0)
    return model


def test_piece_of_two_ranks_in_one_process_is_refused() -> None:
    """A piece cut for two ranks, relaxed by one process, would step half the model: an
    InputError naming the cut (with or without petsc4py)."""
    with pytest.raises(ffdem.InputError, match="cut for"):
        ffdem.solve(_piece_model(size=2), method="explicit")


def test_unsupported_models_are_refused(petsc: None) -> None:
    """Deformable blocks, rock bolts and a floating model are not distributed yet: each is
    an InputError that names it (decided by reductions, alike on every rank)."""
    m = _piece_model()
    m.set_deformable(E=1e9, nu=0.25)
    with pytest.raises(ffdem.InputError, match="deformable"):
        ffdem.solve(m, method="explicit")
    m = _piece_model()
    m.add_bolt((0.5, 0.5, 0.5), (0.5, 0.5, 2.5), capacity=1e5, area=5e-4)
    with pytest.raises(ffdem.InputError, match="rock bolts"):
        ffdem.solve(m, method="explicit")
    piece = distributed_box_grid((2, 1, 1), 1.0, rank=0, size=1)
    m = ffdem.Model(piece, ffdem.Elastic(kn=1e9, ks=4e8))
    with pytest.raises(ffdem.InputError, match="floating"):
        ffdem.solve(m, method="explicit")
    with pytest.raises(ffdem.InputError, match="dampin"):  # the options are checked too
        ffdem.solve(_piece_model(), method="explicit", damping=1.5)


def test_one_rank_piece_reports_its_distribution(petsc: None) -> None:
    """A piece cut for one rank runs the distributed driver in this process and says so;
    its answer is the serial one (the piece is the whole model, the same arithmetic)."""
    m = _piece_model()
    r = ffdem.solve(m, method="explicit", tol=1e-8)
    s = ffdem.solve(_serial_model(), method="explicit", tol=1e-8)
    assert r.info["distributed"] and r.info["ranks"] == 1
    assert r.iterations == s.iterations
    assert abs(r.displacement - s.displacement).max() <= 1e-10 * abs(s.displacement).max()


def _serial_model() -> ffdem.Model:
    system = ffdem.box_grid((2, 2, 3), 1.0)
    model = ffdem.Model(system, ffdem.Elastic(kn=1e9, ks=4e8))
    model.fix(system.centroids[:, 2] < 1.0)
    model.add_gravity(2500.0)
    return model
