"""The Boussinesq validation at coarse sizes: its key numbers and convergence."""

from __future__ import annotations

import json

import numpy as np
import pytest

from validation import boussinesq as bq


def test_nu0_matches_boussinesq_closely() -> None:
    """With ν = 0 the lattice represents the continuum (DESIGN §3): at 15³ blocks the interior
    errors are discretisation only (DESIGN measured 0.60 %, 0.58 %, 1.5 %, 2.4 %)."""
    _, result, err = bq.run(bq.Case(n=15, nu=0.0))
    assert result.info["floating"]
    assert err["displacement"] < 0.008
    assert err["w"] < 0.008
    assert err["sigma_z"] < 0.02
    assert err["stress"] < 0.03


def test_nu03_shows_the_missing_poisson_effect() -> None:
    """ν = 0.3 (the paper's case): w stays close but the outward motion of the compressed zone
    under the load is nearly absent, the rigid-block lattice having ν_eff = 0 (the seed's
    finding; DESIGN at 15³: w 6.0 %, 24 % for the whole displacement)."""
    _, _, err = bq.run(bq.Case(n=15, nu=0.3))
    assert 0.03 < err["w"] < 0.09
    assert err["displacement"] > 0.15
    assert err["outward_analytic"] > 0
    assert abs(err["outward"]) < 0.2 * err["outward_analytic"]


def test_displacement_error_converges_with_refinement() -> None:
    """ν = 0: the interior displacement error falls as the blocks shrink (DESIGN: 0.60 % at
    15³, 0.35 % at 25³); the observed order between 9³ and 17³ must be at least 0.7."""
    e9 = bq.run(bq.Case(n=9, nu=0.0))[2]["displacement"]
    e17 = bq.run(bq.Case(n=17, nu=0.0))[2]["displacement"]
    order = np.log(e9 / e17) / np.log(17 / 9)
    assert e17 < e9
    assert order > 0.7


def test_main_writes_report(tmp_path) -> None:
    """main() writes the report, figures, VTU and the error table it prints."""
    assert bq.main(["--n", "9", "--nu", "0.3", "--compare-nu0", "--out", str(tmp_path)]) == 0
    for name in ("report.md", "axis.png", "line.png", "blocks.vtu", "blocks_contacts.vtu"):
        assert (tmp_path / name).is_file(), name
    rows = json.loads((tmp_path / "errors.json").read_text())
    assert [r["case"]["nu"] for r in rows] == [0.3, 0.0]
    assert rows[1]["errors"]["displacement"] < rows[0]["errors"]["displacement"]
    assert "| 9³ | 0.3 |" in (tmp_path / "report.md").read_text()


def test_even_n_rejected() -> None:
    """The load must act at a block-face centre, so n must be odd."""
    with pytest.raises(bq.ffdem.InputError, match="odd"):
        bq.build_model(bq.Case(n=10))
