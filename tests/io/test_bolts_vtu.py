"""The bolts file of write_vtu (ffdem/io/bolts.py), read back with meshio.

Reference: the model's bolts and the result's spring forces themselves: the
file must hold one line per bolt from its start to its end, one vertex per
spring at its point, and the forces and states the solve reported.
"""

from __future__ import annotations

import meshio
import numpy as np
import pytest

import ffdem
from ffdem.io import bolts_path


def _model() -> ffdem.Model:
    s = ffdem.box_grid((1, 1, 3), (2.0, 2.0, 0.5))
    m = ffdem.Model(s, ffdem.MohrCoulomb(kn=1e9, ks=1e9, friction_angle=30.0,
                                          dilation_angle=30.0))  # fmt: skip
    m.fix([0])
    t = np.radians(40.0)
    m.add_gravity(2500.0, g=(9.81 * np.sin(t), 0.0, -9.81 * np.cos(t)))
    m.add_bolt((1.0, 1.0, 1.4), (1.0, 1.0, 0.1), capacity=1e5, stiffness=2e7)
    m.add_bolt((0.5, 0.5, 1.4), (0.5, 0.5, 0.1), capacity=1e5, stiffness=2e7,
               kind="end_anchored")  # fmt: skip
    return m


def test_bolts_file_has_lines_springs_and_forces(tmp_path) -> None:
    """Two bolts (one grouted across two joints, one end-anchored): 2 lines, 3 vertices,
    the axial forces of ``result.info`` on the vertices, the larger one on each line."""
    m = _model()
    r = ffdem.solve(m, steps=2)
    out, _ = ffdem.write_vtu(tmp_path / "b", m, r)
    mesh = meshio.read(bolts_path(out))
    lines = mesh.cells_dict["line"]
    verts = mesh.cells_dict["vertex"][:, 0]
    assert len(lines) == 2 and len(verts) == 3
    assert np.allclose(mesh.points[lines[0]], [m.bolts[0].start, m.bolts[0].end])
    b = r.info["bolts"]
    assert np.allclose(mesh.points[verts], 0.5 * (b["points_a"] + b["points_b"]))
    ax_line, ax_vert = mesh.cell_data["axial_force"]
    assert np.allclose(ax_vert, b["axial_force"])
    grouted = b["bolt"] == 0
    big = b["axial_force"][grouted][np.argmax(np.abs(b["axial_force"][grouted]))]
    assert ax_line[0] == pytest.approx(big)
    assert list(mesh.cell_data["bolt_kind"][0]) == [0, 1]
    assert "displacement" in mesh.point_data
    assert "axial_force: N (tension positive)" in bolts_path(out).read_text()


def test_limit_result_and_a_model_without_bolts(tmp_path) -> None:
    """A limit result writes its spring forces (and which are at capacity); a model without
    bolts writes no bolts file; a result of other bolts is refused before any file."""
    m = _model()
    lr = ffdem.limit_analysis(m)
    out, _ = ffdem.write_vtu(tmp_path / "l", m, lr.as_result(m))
    mesh = meshio.read(bolts_path(out))
    assert "at_capacity" in mesh.cell_data
    assert np.allclose(mesh.cell_data["axial_force"][1], lr.info["bolts"]["axial_force"])
    plain = ffdem.Model(m.system, m.laws[0])
    out2, _ = ffdem.write_vtu(tmp_path / "p", plain)
    assert not bolts_path(out2).exists()
    r = ffdem.solve(m, steps=1)
    fewer = ffdem.Model(m.system, m.laws[0])
    fewer.fix([0])
    fewer.add_bolt((1.0, 1.0, 1.4), (1.0, 1.0, 0.1), capacity=1e5, stiffness=2e7)
    with pytest.raises(ffdem.InputError, match="bolts do not belong"):
        ffdem.write_vtu(tmp_path / "x", fewer, r)
    assert not (tmp_path / "x.vtu").exists()
