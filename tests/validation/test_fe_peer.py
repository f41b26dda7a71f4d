"""The finite-element peer of the seed case and the model families of the report.

The peer (:mod:`ffdem.validation.fe_peer`, scikit-fem) is checked against scikit-fem's
own assembly, on affine fields and for convergence at coarse sizes (n ≤ 11); the report
test checks that the deformable and FE rows are added beside the rigid-block rows and
leave those unchanged. Bounds are measured values (quoted) with a margin.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import ffdem
from ffdem.cli import main as cli_main

pytest.importorskip("skfem")
from ffdem.validation import fe_peer  # noqa: E402


@pytest.mark.parametrize("element", ["hex1", "tet1"])
def test_fe_stiffness_matches_scikit_fem_assembly(element: str) -> None:
    """Gold reference of the fast path: one element matrix per shape, scattered, equals
    scikit-fem's own full assembly (5³ cubes), and the rigid modes are its null space."""
    fc = fe_peer.FECase(n=5, nu=0.3, element=element)
    basis = fe_peer.make_basis(fc)
    K = fe_peer.stiffness(fc, basis)
    K_ref = fe_peer.reference_stiffness(fc, basis)
    scale = abs(K_ref).max()
    assert abs(K - K_ref).max() <= 1e-13 * scale
    R = fe_peer.rigid_modes(basis)
    assert np.abs(K @ R).max() <= 1e-12 * scale * 70.0


def test_fe_loads_balance_and_cube_fields_are_exact_on_affine_fields() -> None:
    """The Boussinesq side tractions plus the point load are self-equilibrated to quadrature
    accuracy (net force below 1e-6 P), the load sits at the top centre, and an affine nodal
    field gives exact displacements at the cube centres and exact uniform stress (patch
    test of the read-out)."""
    fc = fe_peer.FECase(n=5, nu=0.3, element="hex1")
    basis = fe_peer.make_basis(fc)
    f = fe_peer.traction_load(fc, basis) + fe_peer.point_load(fc, basis)
    nd = basis.nodal_dofs
    net = np.array([f[nd[i]].sum() for i in range(3)])
    assert np.abs(net).max() < 1e-6 * fc.P
    pz = fe_peer.point_load(fc, basis)[nd[2]]
    loaded = np.flatnonzero(pz)
    assert len(loaded) == 4 and np.allclose(pz[loaded], -fc.P / 4)  # a facet centre, odd n
    rng = np.random.default_rng(7)
    A, b = rng.normal(size=(3, 3)) * 1e-4, rng.normal(size=3)
    p = basis.mesh.p.T
    u = np.zeros(basis.N)
    for i in range(3):
        u[nd[i]] = p @ A[i] + b[i]
    x, disp, stress, rot = fe_peer.cube_fields(fc, basis, u)
    np.testing.assert_allclose(disp, x @ A.T + b, atol=1e-12)
    eps = 0.5 * (A + A.T)
    lam, mu = fe_peer._lame(fc)
    sig = 2 * mu * eps + lam * np.trace(eps) * np.eye(3)
    np.testing.assert_allclose(stress, np.broadcast_to(sig, stress.shape), atol=1e-9 * mu)
    w = 0.5 * (A - A.T)
    np.testing.assert_allclose(rot, np.broadcast_to([w[2, 1], w[0, 2], w[1, 0]], rot.shape))
    np.testing.assert_allclose(x, ffdem.box_grid((5, 5, 5), fc.size / 5).centroids)


def test_fe_peer_converges() -> None:
    """Hex1 at ν = 0.3, n = 7, 9, 11: over the fixed region R ≥ 20 m the displacement and
    σ_z errors fall each step with fitted orders 1.66 and 1.58 (measured); at 11³ the
    displacement error over R ≥ 5h is 1.11 % and σ_z 3.87 % (measured)."""
    out = fe_peer.ladder([7, 9, 11], nu=0.3, element="hex1")
    rows = out["rows"]
    fixed = np.array([r["fixed_displacement"] for r in rows])
    assert np.all(np.diff(fixed) < 0)
    assert np.all(np.diff([r["fixed_sigma_z"] for r in rows]) < 0)
    assert out["order"]["displacement"] > 1.5
    assert out["order"]["sigma_z"] > 1.4
    assert rows[-1]["displacement"] < 1.25
    assert rows[-1]["sigma_z"] < 4.3
    assert rows[-1]["n_free"] == 3 * 12**3 - 6  # floating: six DOFs pinned, no more


def test_fe_bad_case_rejected() -> None:
    """An unknown element, a degenerate grid and ν = 0.5 are input errors."""
    for bad in (
        fe_peer.FECase(element="hex2"),
        fe_peer.FECase(n=1),
        fe_peer.FECase(nu=0.5),
    ):
        with pytest.raises(ffdem.InputError):
            bad.check()


def test_report_families_beside_rigid_rows(tmp_path) -> None:
    """A coarse report with the deformable and FE families: their rows are added after the
    rigid ones, whose records are identical to a rigid-only report of the same plan (the
    committed rigid numbers stay the same), and at ν = 0.3 deformable blocks and the FE
    peer are far below the rigid blocks (9³: measured 1.6 %, 1.4 % and 21 %)."""
    base = ["validate", "boussinesq", "--n", "9", "--ladder", "7,9", "--ladder-solvers", "direct"]
    assert cli_main([*base, "--families", "none", "--out", str(tmp_path / "a")]) == 0
    assert cli_main([*base, "--out", str(tmp_path / "b")]) == 0
    a = json.loads((tmp_path / "a" / "metrics.json").read_text())
    b = json.loads((tmp_path / "b" / "metrics.json").read_text())
    k = len(a["cases"])
    assert [c["role"] for c in b["cases"][:k]] == [c["role"] for c in a["cases"]]
    strip = ("wall_time", "cpu_time", "timings")
    for ca, cb in zip(a["cases"], b["cases"][:k], strict=True):
        assert {q: v for q, v in ca.items() if q not in strip} == {
            q: v for q, v in cb.items() if q not in strip
        }
    assert a["rates"] == b["rates"]
    extra = b["cases"][k:]
    assert {(c["family"], c["n"], c["nu"]) for c in extra} == {
        (f, n, nu) for f in ("deformable", "fe-hex1") for n in (7, 9) for nu in (0.3, 0.0)
    }
    trac = [c for c in b["cases"] if c["bc"] == "traction"]
    by = {(c.get("family", "rigid"), c["n"], c["nu"]): c for c in trac}
    rigid = by[("rigid", 9, 0.3)]["errors"]["displacement"]["l2"]
    for fam in ("deformable", "fe-hex1"):
        assert by[(fam, 9, 0.3)]["errors"]["displacement"]["l2"] < 0.1 * rigid
    assert all(c["deformable"] for c in extra if c["family"] == "deformable")
    assert "fe-hex1" in b["family_rates"] and "deformable" in b["family_rates"]
    text = (tmp_path / "b" / "report.md").read_text()
    assert "Three model families" in text
    d9 = by[("deformable", 9, 0.3)]
    assert f"{100 * d9['errors']['displacement']['l2']:.2f} %" in text
    assert (tmp_path / "b" / "speed.png").is_file()
    # The wall-time ratio at equal error, deformable blocks against FE hex1, from this run.
    eq = b["equal_error"]
    assert {d["measure"] for d in eq} == {"displacement", "sigma_z", "sigma_z_recovered"}
    for d in eq:
        blk = by[("deformable", d["n"], d["nu"])]
        assert d["wall"] == blk["wall_time"] and d["ratio"] == d["wall"] / d["fe_wall"]
    assert "Deformable blocks against the FE peer at equal error" in text
    assert "errors_recovered" in d9 and "errors_recovered" not in by[("rigid", 9, 0.3)]


def test_family_budget_skips_predicted_overruns() -> None:
    """With no family budget left, a family's first size runs (nothing to predict from)
    and the larger ones are left out with their predicted time, named in the suite."""
    from ffdem.validation.report import Plan, Suite, run_families

    plan = Plan(n=9, nus=(0.3,), ladder=(7, 9), families=("fe",), family_budget=0.0)
    suite = Suite([], [])
    run_families(plan, suite)
    assert [(f.fe.n, f.fe.element) for f in suite.fe] == [(7, "hex1")]
    (sk,) = suite.skipped_families
    assert (sk["family"], sk["n"], sk["nu"]) == ("fe-hex1", 9, 0.3)
    assert sk["predicted_s"] > sk["left_s"]


def test_cli_rejects_unknown_family(capsys: pytest.CaptureFixture[str], tmp_path) -> None:
    """--families names deformable and fe only: anything else is a usage error, no report."""
    with pytest.raises(SystemExit) as exc:
        cli_main(["validate", "boussinesq", "--families", "fem", "--out", str(tmp_path / "r")])
    assert exc.value.code == 2
    assert "unknown family" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_family_cases_plan() -> None:
    """Deformable blocks run the ladder up to n, the FE peer (a direct solve) up to
    direct_max_n, each for every ν, by increasing n; nothing without a ladder."""
    from ffdem.validation.report import Plan

    plan = Plan(n=21, nus=(0.3, 0.0), ladder=(7, 21, 35, 45), direct_max_n=35)
    cases = plan.family_cases()
    assert {(f, n) for f, n, _ in cases if f == "deformable"} == {
        ("deformable", 7),
        ("deformable", 21),
    }
    assert {n for f, n, _ in cases if f == "fe-hex1"} == {7, 21, 35}
    assert [n for _, n, _ in cases] == sorted(n for _, n, _ in cases)
    assert {nu for _, _, nu in cases} == {0.3, 0.0}
    assert Plan(ladder=()).family_cases() == []
