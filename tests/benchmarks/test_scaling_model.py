"""The scaling model of docs/scaling.md: measured per-rank costs times block counts.

Synthetic benchmark rows with round numbers, so that every figure the model
prints can be checked by hand (the model's formulas are in
``ffdem/benchmarks/scaling_model.py``'s docstring).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from ffdem.benchmarks import scaling_model as sm

GIB = 2**30


def _rows(n_blocks: int, its2: int) -> list[dict]:
    """P = 1 and P = 2 rows: floor 0.1 GiB, 10 kB per block on one rank, 15 kB per owned on two."""
    owned = n_blocks // 2
    base = {"mode": "distributed", "n_blocks": n_blocks, "rss_floor_gb": 0.1, "load_avg": 1.0}
    one = {**base, "ranks": 1, "rank": 0, "owned": n_blocks, "local": n_blocks,
           "iterations": its2 - 2, "build": 2.0, "assemble": 4.0, "setup": 6.0, "solve": 8.0,
           "total": 20.0, "wall": 30.0}  # fmt: skip
    one.update({f"rss_{s}_gb": 0.1 + n_blocks * 1e4 / GIB for s in sm.STAGES[2:]})
    one["rss_build_gb"] = 0.1 + n_blocks * 4e3 / GIB
    two = []
    for rank in (0, 1):
        r = {**base, "ranks": 2, "rank": rank, "owned": owned, "local": int(owned * 1.1),
             "iterations": its2, "build": 1.1, "assemble": 2.0, "setup": 4.0, "solve": 4.0,
             "total": 12.0, "wall": 18.0}  # fmt: skip
        r.update({f"rss_{s}_gb": 0.1 + owned * 1.5e4 / GIB for s in sm.STAGES[3:]})
        r["rss_build_gb"] = 0.1 + int(owned * 1.1) * 4e3 / GIB
        r["rss_assemble_gb"] = 0.1 + owned * 1e4 / GIB
        two.append(r)
    return [one, *two]


def test_costs_ratios_and_stages() -> None:
    """Raw and floor-removed peak ratios, bytes and seconds per owned block, by hand."""
    c = sm.costs_at(_rows(10**5, 20), 10**5)
    raw = (0.1 + 5e4 * 1.5e4 / GIB) / (0.1 + 1e5 * 1e4 / GIB)
    assert c.peak_ratio == pytest.approx(raw)
    assert c.peak_ratio_above_floor == pytest.approx(0.75)  # 15 kB × N/2 over 10 kB × N
    assert c.bytes_owned == pytest.approx(1.5e4, rel=1e-9)
    assert c.bytes_owned_p1 == pytest.approx(1e4, rel=1e-9)
    assert c.stage_bytes["setup"] == pytest.approx(5e3, rel=1e-6)  # 10 → 15 kB per owned
    assert c.seconds["cg_iteration"] == pytest.approx(4.0 / 20 / 5e4)
    assert c.wall_ratio == pytest.approx(0.6) and c.solve_ratio == pytest.approx(0.6)


def test_iteration_fit_and_extrapolation() -> None:
    """its = a + b log10 N through (10⁴, 16) and (10⁵, 20): b = 4, and at 10⁷ it is 28.

    Memory at 10⁷ on 100 ranks: floor + 15 kB × 10⁵ owned + the halo beyond
    the measured 10 % at 4 kB per block; a cubic brick of 10⁵ blocks
    (m = 46.4) has (m + 2)³ − m³ = 13,492 halo blocks.
    """
    rows = _rows(10**4, 16) + _rows(10**5, 20)
    a, b = sm.iteration_fit(rows)
    assert b == pytest.approx(4.0) and a + b * 5 == pytest.approx(20.0)
    c = sm.costs_at(rows, 10**5)
    e = sm.extrapolate(c, (a, b), 10**7, 100)
    assert e["iterations"] == pytest.approx(28.0)
    halo = (1e5 ** (1 / 3) + 2) ** 3 - 1e5
    assert halo == pytest.approx(13492, abs=1)
    mem = 0.1 + (1.5e4 * 1e5 + 4e3 * (halo - 0.1 * 1e5)) / GIB
    assert e["mem_rank_gb"] == pytest.approx(mem, rel=1e-3)
    assert e["t_cg"] == pytest.approx(4.0 / 20 / 5e4 * 28 * 1e5)


def test_main_prints_the_tables(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bench_distributed_10.json"
    path.write_text(json.dumps(_rows(1000, 17)))
    assert sm.main([str(path), "--scale", "1e7:128"]) == 0
    out = capsys.readouterr().out
    assert "| 1,000 |" in out and "| 1e+07 | 128 |" in out and "0.75" in out


def test_pair_at_a_million() -> None:
    """The 10⁶-block pair: P = 1 at 10 kB per block, P = 2 at 15 kB per owned block."""
    c = sm.costs_at(_rows(10**5, 20), 10**5)
    one, two = sm.pair_at(c, 10**6)
    assert one == pytest.approx(0.1 + 1e10 / GIB, rel=1e-6)
    assert two == pytest.approx(0.1 + 7.5e9 / GIB, rel=1e-6)


def test_rows_of_two_solvers_are_refused(tmp_path) -> None:
    """GAMG's and ffdem's own hierarchy's per-rank costs differ: a mix would be garbage."""
    import json

    row = {"mode": "distributed", "solver": "gamg"}
    (tmp_path / "a.json").write_text(json.dumps([row]))
    (tmp_path / "b.json").write_text(json.dumps([{**row, "solver": "sa"}]))
    with pytest.raises(ValueError, match="several solvers"):
        sm.load_rows([tmp_path / "a.json", tmp_path / "b.json"])
    old = {"mode": "distributed"}  # written before --solver: GAMG's
    (tmp_path / "c.json").write_text(json.dumps([old]))
    assert len(sm.load_rows([tmp_path / "a.json", tmp_path / "c.json"])) == 2
