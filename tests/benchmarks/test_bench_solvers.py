"""A coarse run of the solver benchmark suite, checking the numbers it reports.

Why these must hold: the suite is how ffdem's speed claims are measured, so
its scenes must be the physics its docstring states, and its key numbers
must be right at a size the default suite can afford: AMG converges in few
iterations on every scene (rigid-mode aggregation scales only if that holds
already at 10³ blocks), its error against the direct reference shrinks with
the tolerance, and the summary reports what was measured.
"""

import json

import numpy as np
import pytest

import ffdem
from ffdem.benchmarks import bench_solvers as bs


@pytest.fixture(scope="module")
def coarse_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("bench")
    # No --explicit: the explicit cases run only when asked for (they take minutes).
    args = ["--sizes", "1e3", "--repeat", "1", "--in-process"]
    assert bs.main([*args, "--out", str(out)]) == 0
    data = json.loads((out / "bench_solvers.json").read_text())
    data["out"] = out
    return data


def _rec(data: dict, scene: str, method: str, tol: float) -> dict:
    return next(
        r
        for r in data["records"]
        if r["scene"] == scene and r["method"] == method and r["tol"] == tol
    )


@pytest.mark.parametrize("scene", bs.SCENES)
def test_amg_iterations_and_error(coarse_run: dict, scene: str) -> None:
    ref = _rec(coarse_run, scene, "direct", 1e-8)
    assert ref["reference"] and not ref["failed"]
    errors = []
    for tol in bs.AMG_TOLS:
        r = _rec(coarse_run, scene, "amg", tol)
        assert not r["failed"], r["failed"]
        assert r["residual"] <= tol
        assert r["iterations"] <= bs.TARGET_ITERATIONS
        # ‖e‖/‖u‖ ≤ κ(K)·‖r‖/‖F‖ in general; on these 10³-block scenes the
        # measured error was 0.002–0.5 × tol (the loads excite smooth, well
        # conditioned modes), so 10·tol leaves margin without hiding a bad solve.
        assert r["error"] <= 10 * tol
        errors.append(r["error"])
    # Tighter tolerances help until the reference's own accuracy is reached
    # (the layered scene's direct reference carries its residual floor, ~1e-9).
    # On the flat-block scene at 10³ blocks the anisotropic rule's coarse level
    # (max_coarse=2000) holds the whole system, so every tolerance gets the
    # direct answer in one iteration: its error is round-off from the start.
    assert errors[-1] < errors[0] or errors[0] <= 1e-12


def test_summary_files(coarse_run: dict) -> None:
    out = coarse_run["out"]
    md = (out / "bench_solvers.md").read_text()
    assert "| seed | 1,331 | amg 1e-08 |" in md
    assert "threads" in md and "AMG iterations" in md
    assert (out / "scaling.png").stat().st_size > 0
    assert (out / "seed_speed_error.png").stat().st_size > 0
    # Resumable: a second run loads the case files instead of solving again.
    again = bs.run_planned(
        bs.Planned(bs.CaseSpec("seed", "1e3", "amg", 1e-8), 1), out, True, False, 60.0
    )
    assert again == _rec(coarse_run, "seed", "amg", 1e-8)


def test_scenes_are_what_the_docstring_says() -> None:
    col = bs.build_scene("column", 1000)
    assert bs.scene_shape("column", 1000) == (4, 4, 80)
    F = col.loads[:, :3].sum(axis=0)
    assert F[0] == pytest.approx(-0.1 * F[2])  # 0.1 g sideways
    lay = bs.build_scene("layered", 1000)
    kn, _ = lay.spring_stiffness()
    assert kn.max() / kn.min() == pytest.approx(1e6)
    el = bs.build_scene("elongated", 1000)
    kn, _ = el.spring_stiffness()
    vertical = np.abs(el.system.contacts.normals[:, 2]) > 0.5
    assert np.allclose(kn[vertical] / kn[~vertical].max(), 10.0)
    assert el.system.volumes == pytest.approx(0.1)
    assert bs.scene_shape("seed", 35**3) == (35, 35, 35)
    assert [bs.scene_shape("seed", bs.SIZES[s])[0] for s in ("1e3", "1e4", "1e5", "1e6")] == [
        11,
        21,
        47,
        101,
    ]


def test_child_process_case(tmp_path) -> None:
    """One case in a child process, as the suite runs them, records its own peak RSS."""
    spec = bs.CaseSpec("seed", "1e3", "amg", 1e-6)
    rec = bs.run_planned(bs.Planned(spec, 1), tmp_path, False, False, 300.0)
    assert not rec["failed"], rec["failed"]
    assert rec["peak_rss"] > rec["rss_model"] > 0
    assert any(t.get("num_threads") for t in rec["threads"])
    # Issue 17: the peak per DOF of every size, from this child's own peak.
    assert rec["n_dofs_total"] == 6 * rec["n_blocks"]
    assert rec["peak_rss_per_dof"] == pytest.approx(rec["peak_rss"] / rec["n_dofs_total"])
    table = bs.markdown_table([rec])
    assert "peak RSS per DOF (B)" in table
    assert f"{rec['peak_rss_per_dof']:,.0f}" in table


@pytest.mark.slow
def test_amg_smoke_1e5_blocks() -> None:
    """10⁵ blocks (47³ seed geometry) by AMG: 18 s at a load of 2–4, 2× the default suite."""
    model = bs.build_scene("seed", bs.SIZES["1e5"])
    r = ffdem.solve(model, method="amg", tol=1e-8)
    assert r.info["residual"] <= 1e-8
    assert r.iterations <= bs.TARGET_ITERATIONS


def test_ffdem_bench_hands_its_options_to_the_suite(capsys) -> None:
    """``ffdem bench --help`` reaches the suite's own parser (not ffdem's)."""
    import pytest

    from ffdem import cli

    with pytest.raises(SystemExit) as exc:
        cli.main(["bench", "--help"])
    assert exc.value.code == 0
    assert "--large" in capsys.readouterr().out


def test_explicit_cases_run_only_on_request(coarse_run: dict) -> None:
    # Why: a "tiny" `ffdem bench` took minutes because explicit ran by default.
    assert coarse_run["records"]
    assert all(r["method"] != "explicit" for r in coarse_run["records"])


def test_no_empty_figures_and_no_warnings(coarse_run: dict, tmp_path) -> None:
    # Why: without the seed scene, scaling.png was written empty and matplotlib warned.
    import warnings

    records = [r for r in coarse_run["records"] if r["scene"] == "column"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert bs.figures(records, tmp_path) == []
        seed = [r for r in coarse_run["records"] if r["scene"] == "seed"]
        names = [p.name for p in bs.figures(seed, tmp_path)]
    assert names == ["scaling.png", "seed_speed_error.png"]
