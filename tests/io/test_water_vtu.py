"""The water in the VTU files: pressure, water table, effective and total normal stress.

Why: an engineer reads the uplift and the effective stress of each joint off the
contact and point files; they must be the values the solve used (the mean of p over
each face, the springs' effective traction, and total = effective − p), and a model
without water must write the files it wrote before.
"""

from __future__ import annotations

import meshio
import numpy as np
import pytest

import ffdem

GW = 9810.0


def _stack(tmp_path, water: bool):
    m = ffdem.Model(ffdem.box_grid((1, 1, 3), 1.0), ffdem.Elastic(1e9, 1e9))
    m.fix([0])
    m.add_gravity(2500.0)
    if water:
        m.set_water(level=2.5)
    r = ffdem.solve(m)
    _, contacts = ffdem.write_vtu(tmp_path / "stack", m, r)
    cells = meshio.read(contacts)
    points = meshio.read(tmp_path / "stack_points.vtu")
    cdata = {k: np.concatenate(v) for k, v in cells.cell_data.items()}
    order = np.argsort(cdata["contact_id"])
    return m, r, {k: v[order] for k, v in cdata.items()}, points.point_data


def test_contacts_and_points_carry_the_water(tmp_path) -> None:
    """A stack under a table at z = 2.5: the joints at z = 1 and 2 have p = γ_w (2.5 − z),
    the water table 2.5 m, effective = what the springs carry, total = effective − p."""
    m, r, cdata, pdata = _stack(tmp_path, True)
    p = GW * np.array([1.5, 0.5])
    assert cdata["pressure"] == pytest.approx(p, rel=1e-12)
    assert cdata["water_table"] == pytest.approx([2.5, 2.5], rel=1e-12)
    assert np.array_equal(cdata["effective_normal_stress"], r.contact_normal_stress)
    W = 2500.0 * 9.81
    assert cdata["total_normal_stress"] == pytest.approx(-np.array([2, 1]) * W, rel=1e-9)
    c = m.system.contacts
    assert pdata["pressure"] == pytest.approx(GW * (2.5 - c.qp_points[:, 2]), rel=1e-12)
    assert pdata["water_table"] == pytest.approx(np.full(len(c.qp_weights), 2.5), rel=1e-12)
    tot = pdata["total_normal_traction"]
    assert tot == pytest.approx(pdata["effective_normal_traction"] - pdata["pressure"])


def test_no_water_no_water_fields(tmp_path) -> None:
    """Without set_water the files have none of the water fields."""
    _, _, cdata, pdata = _stack(tmp_path, False)
    for name in ("pressure", "water_table", "effective_normal_stress", "total_normal_stress"):
        assert name not in cdata
    assert "pressure" not in pdata and "total_normal_traction" not in pdata


def test_dry_points_have_no_water_table(tmp_path) -> None:
    """Points above the table are dry: pressure 0 and water table NaN (not z)."""
    m = ffdem.Model(ffdem.box_grid((1, 1, 3), 1.0), ffdem.Elastic(1e9, 1e9))
    m.set_water(level=1.5)
    ffdem.write_vtu(tmp_path / "dry", m)
    pdata = meshio.read(tmp_path / "dry_points.vtu").point_data
    z = m.system.contacts.qp_points[:, 2]
    assert np.all(np.isnan(pdata["water_table"][z > 1.5]))
    assert np.all(pdata["pressure"][z > 1.5] == 0.0)
