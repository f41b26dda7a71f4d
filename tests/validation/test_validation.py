"""The Boussinesq validation at coarse sizes (n ≤ 11): its key numbers and convergence.

The bounds are the errors these sizes measured when the report was built
(quoted in each docstring), with a margin of about 10 %, so that a regression
of the solver, the stress recovery or the set-up fails here. The 35³ targets of
issue 3 are checked by ``make validate`` and by the slow test at the end.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

import ffdem
from ffdem.cli import main as cli_main
from ffdem.validation import boussinesq as bq


def test_nu0_matches_boussinesq_at_11() -> None:
    """ν = 0 (the lattice is exact, docs/theory.md §4), 11³: measured displacement 0.738 %,
    w 0.678 %, σ_z 2.11 %, stress tensor 3.09 % (R ≥ 5h, rigid fit)."""
    r = bq.run(bq.Case(n=11, nu=0.0))
    e = r.metrics["errors"]
    assert r.result.info["floating"]
    assert e["displacement"]["l2"] < 0.0082
    assert e["w"]["l2"] < 0.0075
    assert e["sigma_z"]["l2"] < 0.023
    assert e["stress"]["l2"] < 0.034
    assert e["displacement"]["max"] < 0.022  # measured 1.95 %
    # The paper's datum (relative to z = 0) is looser but still close (measured 2.0 %).
    assert e["displacement_z0"]["l2"] < 0.023


def test_displacement_error_converges() -> None:
    """ν = 0, n = 7, 9, 11: the fitted order of the displacement error is 0.93 over R ≥ 5h
    and 1.69 over the fixed region R ≥ 20 m (measured), and the error falls each step."""
    runs = [bq.run(bq.Case(n=n, nu=0.0)) for n in (7, 9, 11)]
    h = np.array([r.case.h for r in runs])
    e5 = np.array([r.metrics["errors"]["displacement"]["l2"] for r in runs])
    ef = np.array([r.metrics["errors_fixed"]["displacement"]["l2"] for r in runs])
    assert np.all(np.diff(e5) < 0) and np.all(np.diff(ef) < 0)
    assert bq.fitted_rate(h, e5) > 0.8
    assert bq.fitted_rate(h, ef) > 1.5


def test_nu03_shows_the_missing_poisson_effect() -> None:
    """ν = 0.3 (the paper's case), 11³: w stays within 5.1 % and σ_z within 7.2 %, but the
    displacement vector is 24 % off and the compressed zone under the load hardly moves
    outwards; at ν = 0 the same lattice moves outwards as the continuum does."""
    r3 = bq.run(bq.Case(n=11, nu=0.3))
    r0 = bq.run(bq.Case(n=11, nu=0.0))
    e = r3.metrics["errors"]
    assert 0.045 < e["w"]["l2"] < 0.057
    assert 0.065 < e["sigma_z"]["l2"] < 0.08
    assert e["displacement"]["l2"] > 0.2
    o3, o0 = r3.metrics["outward"], r0.metrics["outward"]
    assert o3["analytic"] > 0 and o0["analytic"] > 0
    assert abs(o3["ffdem"]) < 0.2 * o3["analytic"]
    assert o0["ffdem"] == pytest.approx(o0["analytic"], rel=0.15)


def test_displacement_bc_variant() -> None:
    """Prescribed analytic displacement on the five faces, ν = 0, 11³: measured displacement
    0.58 %, σ_z 2.33 %; the prescribed blocks sit on the analytic field and are not measured."""
    case = bq.Case(n=11, nu=0.0, bc="displacement")
    r = bq.run(case)
    shell = r.model.constrained.any(axis=1)
    assert shell.sum() == 11**3 - 9 * 9 * 10  # every block but the top layer's inner ones
    u_a, _ = bq.analytic(case, r.model.system.centroids[shell])
    np.testing.assert_allclose(r.result.displacement[shell], u_a, rtol=1e-12)
    assert not r.result.info["floating"]
    assert r.metrics["n_interior"] == int((bq.interior_mask(case, r.model)).sum())
    assert not np.any(bq.interior_mask(case, r.model) & shell)
    e = r.metrics["errors"]
    assert e["displacement"]["l2"] < 0.0065
    assert e["sigma_z"]["l2"] < 0.026


def test_rigid_fit_and_z0_datum() -> None:
    """rigid_fit removes an exact rigid motion; z0_datum is zero on the bottom layer and
    removes a per-column shift."""
    rng = np.random.default_rng(3)
    case = bq.Case(n=5)
    x = ffdem.box_grid((5, 5, 5), case.h).centroids
    u = rng.normal(size=x.shape)
    T, w = rng.normal(size=3), rng.normal(size=3)
    moved = u + T + np.cross(w, x - x.mean(axis=0))
    np.testing.assert_allclose(bq.rigid_fit(x, moved, u), u, atol=1e-12)
    rel = bq.z0_datum(case, u)
    np.testing.assert_array_equal(rel[:25], 0.0)
    shift = np.tile(rng.normal(size=(25, 3)), (5, 1))
    np.testing.assert_allclose(bq.z0_datum(case, u + shift), rel, atol=1e-12)


def test_bad_cases_rejected() -> None:
    """The load must act at a block-face centre (odd n); bc is traction or displacement."""
    with pytest.raises(ffdem.InputError, match="odd"):
        bq.build_model(bq.Case(n=10))
    with pytest.raises(ffdem.InputError, match="bc"):
        bq.build_model(bq.Case(n=5, bc="mixed"))


def test_progress_without_tqdm_logs(caplog: pytest.LogCaptureFixture) -> None:
    """The fallback progress display logs one line per item."""
    with caplog.at_level("INFO", logger="ffdem.validation.boussinesq"):
        assert list(bq._logged([1, 2], "demo")) == [1, 2]
    assert "demo: 2/2 2" in caplog.text


def test_cli_writes_coarse_report(tmp_path) -> None:
    """``ffdem validate boussinesq`` on a coarse plan writes every figure, a metrics entry
    with the required fields for every case and a report whose tables hold those numbers."""
    out = tmp_path / "rep"
    argv = ["validate", "boussinesq", "--n", "9", "--ladder", "7,9,11", "--out", str(out)]
    argv += ["--ladder-solvers", "direct"]
    assert cli_main(argv) == 0
    for name in (
        "report.md",
        "metrics.json",
        "vectors.png",
        "w_depth.png",
        "w_lines.png",
        "sigma_z.png",
        "sigma_maps.png",
        "lateral.png",
        "convergence.png",
        "speed.png",
    ):
        assert (out / name).is_file(), name
    data = json.loads((out / "metrics.json").read_text())
    cases = data["cases"]
    mains = [c for c in cases if c["role"] == "main"]
    assert {(c["nu"], c["bc"]) for c in mains} == {
        (0.3, "traction"),
        (0.0, "traction"),
        (0.3, "displacement"),
        (0.0, "displacement"),
    }
    assert {c["n"] for c in cases if c["role"] == "speed"} == {7, 9, 11}
    # ν ≠ 0 runs the ladder up to the main size only (beyond it, ν = 0 speed runs).
    assert {(c["n"], c["nu"]) for c in cases if c["role"] == "convergence"} == {
        (7, 0.3),
        (9, 0.3),
    }
    assert all(c["nu"] == 0.0 for c in cases if c["role"] == "speed")
    for c in cases:
        for key in ("n", "nu", "bc", "solver", "wall_time"):
            assert key in c
        for q in ("displacement", "w", "sigma_z"):
            assert set(c["errors"][q]) == {"l2", "max", "max_abs"}
    assert data["rates"]["0"]["errors"]["displacement"] > 0.8  # measured 0.93 (7, 9, 11)
    assert data["rates"]["0"]["errors_fixed"]["displacement"] > 1.5  # measured 1.69
    text = (out / "report.md").read_text()
    t0 = next(c for c in mains if c["nu"] == 0.0 and c["bc"] == "traction")
    assert f"{100 * t0['errors']['displacement']['l2']:.2f} %" in text
    assert "missing Poisson effect" in text
    assert "ffdem validate boussinesq --n 9" in text


def test_single_case_runs_no_ladder(tmp_path) -> None:
    """A case option without --ladder runs that case only (the quick command)."""
    args = ["validate", "boussinesq", "--n", "7", "--nu", "0", "--bc", "traction"]
    assert cli_main([*args, "--out", str(tmp_path)]) == 0
    cases = json.loads((tmp_path / "metrics.json").read_text())["cases"]
    assert [(c["n"], c["nu"], c["bc"], c["role"]) for c in cases] == [(7, 0.0, "traction", "main")]


def test_targets_at_35() -> None:
    """Issue 3's targets, ν = 0, traction, 35³: displacement ≤ 0.3 % after the rigid fit and
    σ_z ≤ 1.5 % over R ≥ 5h (about 30 s)."""
    e = bq.run(bq.Case(n=35, nu=0.0)).metrics["errors"]
    assert e["displacement"]["l2"] <= 0.003
    assert e["sigma_z"]["l2"] <= 0.015


@pytest.mark.parametrize(
    ("extra", "message"),
    [(["--n", "8"], "odd"), (["--nu", "0.7"], "Poisson"), (["--solver", "foo"], "unknown solver")],
)
def test_cli_rejects_bad_options_before_running(
    extra: list[str], message: str, capsys: pytest.CaptureFixture[str], tmp_path
) -> None:
    """Bad options end with a usage error (exit status 2) naming the problem, and no report."""
    with pytest.raises(SystemExit) as exc:
        cli_main(["validate", "boussinesq", *extra, "--out", str(tmp_path / "r")])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
