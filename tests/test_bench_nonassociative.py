"""The non-associative scheme benchmark runs, and its schemes agree where nothing collapses.

On a small Mohr–Coulomb seed cube every step converges, so "auto", "frozen"
and "residual" must reach the same equilibrium; a scheme that returned a
different state (or failed) would break the comparison the benchmark reports.
"""

from __future__ import annotations

from ffdem.benchmarks import bench_nonassociative


def test_schemes_agree_on_a_small_seed_cube(capsys) -> None:
    assert bench_nonassociative.main(["--n", "7", "--steps", "3"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()[1:]]
    assert [r[0] for r in rows] == ["auto", "frozen", "residual"]
    settle = [float(r[4]) for r in rows]
    assert settle[0] > 0
    assert max(settle) - min(settle) <= 1e-10 * settle[0]
