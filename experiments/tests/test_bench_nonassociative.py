"""The non-associative scheme benchmark runs and prints one row per scheme.

That the schemes reach the same equilibrium where nothing collapses is a
library promise, tested in tests/analyses/test_nonassociative.py; this test only keeps
the command of docs/nonlinear.md working.
"""

from __future__ import annotations

from experiments import bench_nonassociative


def test_bench_nonassociative_prints_every_scheme(capsys) -> None:
    assert bench_nonassociative.main(["--n", "5", "--steps", "2"]) == 0
    rows = [line.split() for line in capsys.readouterr().out.splitlines()[1:]]
    assert [r[0] for r in rows] == ["auto", "frozen", "residual"]
    assert all(float(r[4]) > 0 for r in rows)
