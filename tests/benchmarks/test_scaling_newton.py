"""The nonlinear scaling model (ffdem/benchmarks/scaling_newton.py) on made-up rows.

Why: docs/scaling.md quotes its extrapolations; these check its arithmetic on
numbers chosen so the answers are known by hand: bytes per owned block above
the floor, CPU per owned block and Krylov iteration, the 10⁶ pair.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ffdem.benchmarks import scaling_newton as sn

GIB = 2**30


def _row(ranks: int, owned: int, local: int, end: float, elastic: float, cpu: float) -> dict:
    return {"n_blocks": 1000, "ranks": ranks, "rank": 0, "owned": owned, "local": local,
            "rss_floor_gb": 0.1, "rss_elastic_gb": elastic, "rss_end_gb": end,
            "newton_cpu": cpu, "newton_wall": cpu, "krylov_iterations": 50,
            "newton_iterations": 10, "ratio": 4.0, "load_avg": 1.0}  # fmt: skip


ROWS = [_row(1, 1000, 1000, 1.1, 0.6, 10.0), _row(2, 500, 550, 0.6, 0.35, 6.0),
        _row(2, 500, 540, 0.5, 0.3, 5.0)]  # fmt: skip


def test_costs_take_the_largest_rank() -> None:
    """(0.6 − 0.1) GiB over 500 owned blocks; P = 1: 1 GiB over 1000; halo 50 of 500."""
    c = sn.costs_at(ROWS, 1000)
    assert c.bytes_owned == pytest.approx(0.5 * GIB / 500)
    assert c.bytes_owned_p1 == pytest.approx(1.0 * GIB / 1000)
    assert c.halo_fraction == pytest.approx(0.1)
    assert c.newton_bytes == pytest.approx(0.25 * GIB / 500)
    assert c.cpu_krylov == pytest.approx(6.0 / 50 / 500)
    assert c.peak_ratio == pytest.approx(0.6 / 1.1)


def test_extrapolation_of_the_pair_and_a_large_run() -> None:
    """P = 1 at its own bytes per block, P = 2 with the measured one-sided halo, P > 2 with
    a brick's whole halo; time = CPU per block-iteration × iterations × owned blocks."""
    c = sn.costs_at(ROWS, 1000)
    one = sn.extrapolate(c, (50.0, 0.0), 10**6, 1)
    assert one["mem_rank_gb"] == pytest.approx(0.1 + 1e6 * c.bytes_owned_p1 / GIB)
    two = sn.extrapolate(c, (50.0, 0.0), 10**6, 2)
    assert two["mem_rank_gb"] == pytest.approx(0.1 + 5e5 * c.bytes_owned / GIB)
    assert two["t_newton"] == pytest.approx(c.cpu_krylov * 50 * 5e5)
    big = sn.extrapolate(c, (50.0, 0.0), 10**7, 128)
    owned = 10**7 / 128
    extra = sn.halo_blocks(owned) - 0.1 * owned
    assert big["mem_rank_gb"] == pytest.approx(0.1 + c.bytes_owned * (owned + extra) / GIB)


def test_main_prints_the_tables(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The command reads the rows and prints the measured and the scale tables."""
    p = tmp_path / "bench_newton_distributed_10.json"
    p.write_text(json.dumps(ROWS))
    assert sn.main([str(p)]) == 0
    out = capsys.readouterr().out
    assert "At 10⁶ blocks" in out and "| 1e+07 | 128 |" in out
